"""Snakemake adapter of rule evaluation_figures: PIT, spectra and score differences."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.summary import evaluation_figures

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    evaluation_figures,
    list(sm.input.evaluations),
    sm.input.tsv,
    pit=sm.output.pit,
    spectra=sm.output.spectra,
    scores=sm.output.scores,
)
