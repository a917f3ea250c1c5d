"""Snakemake adapter of rule fit: one call into facedyn.pipeline.fit.fit_dataset on the
training clips of the dataset's list (rule train_list)."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.fit import fit_dataset
from facedyn.pipeline.train_list import with_train_list

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    with_train_list,
    sm.input.train,
    fit_dataset,
    {"tracks": "tracks", "sounds": "sounds", "videos": "videos"},
    out=sm.output.model,
    split=sm.params.split,
    audio_params=sm.params.audio,
    fit_params=sm.params.model,
    summary=sm.output.summary,
    chosen=sm.input.get("chosen"),  # the sweep's chosen.json with model.from_sweep, else None
    sweep=sm.params.sweep,
)
