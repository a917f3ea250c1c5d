"""Snakemake adapter of rule baselines: fit every baseline once on the training sequences."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.baselines import fit_baselines_dataset

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    fit_baselines_dataset,
    sm.input.model,
    list(sm.input.tracks),
    list(sm.input.sounds),
    sm.output.baselines,
    split=sm.params.split,
    params=sm.params.evaluate,
    summary=sm.output.summary,
)
