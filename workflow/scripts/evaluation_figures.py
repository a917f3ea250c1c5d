"""Snakemake adapter of rule evaluation_figures: PIT, spectra and score differences."""

from facedyn.stages import evaluation_figures, run_logged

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
