"""Snakemake adapter of rule fit: one call into facedyn.pipeline.fit.fit_dataset."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.fit import fit_dataset

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    fit_dataset,
    list(sm.input.tracks),
    list(sm.input.sounds),
    list(sm.input.videos),
    sm.output.model,
    split=sm.params.split,
    audio_params=sm.params.audio,
    fit_params=sm.params.model,
    summary=sm.output.summary,
    chosen=sm.input.get("chosen"),  # the sweep's chosen.json with model.from_sweep, else None
    sweep=sm.params.sweep,
)
