"""Snakemake adapter of rule sweep_summary: the grid's table, heatmaps and chosen point."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.sweep import sweep_summary

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    sweep_summary,
    list(sm.input.points),
    sm.input.get("model"),  # none with model.from_sweep (that model is fitted from the choice)
    sm.output.tsv,
    sm.output.heatmap,
    params=sm.params.criteria,
    chosen=sm.output.chosen,
)
