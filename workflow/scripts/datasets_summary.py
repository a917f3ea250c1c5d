"""Snakemake adapter of rule datasets_summary: the methods compared across datasets."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.summary import summarize_datasets

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    summarize_datasets,
    list(sm.input.tables),
    list(sm.params.names),
    sm.output.tsv,
    html=sm.output.html,
    figure=sm.output.figure,
)
