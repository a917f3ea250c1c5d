"""Snakemake adapter of rule innovations_figure: Fig. 1, the histograms of the independent
components of the innovations."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.fit import innovations_figure

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(sm.log[0], innovations_figure, sm.input.model, sm.output.figure)
