"""Snakemake adapter of rule summary_tables: HTML tables of model.json and of every clip's
tracks.json, for the report."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.fit import summary_tables

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    summary_tables,
    sm.input.model,
    list(sm.input.tracks),
    sm.output.model,
    sm.output.tracks,
)
