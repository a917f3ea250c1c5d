"""Snakemake adapter of rule sweep_summary: the grid's table, heatmaps and chosen point."""

from facedyn.stages import run_logged, sweep_summary

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    sweep_summary,
    list(sm.input.points),
    sm.input.model,
    sm.output.tsv,
    sm.output.heatmap,
    criterion=sm.params.criterion,
    chosen=sm.output.chosen,
)
