"""Snakemake adapter of rule sweep_point: fit one grid point on the training clips of the
dataset's list (rule train_list), score validation and test."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.sweep import sweep_point
from facedyn.pipeline.train_list import with_train_list

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    with_train_list,
    sm.input.train,
    sweep_point,
    {"train_tracks": "tracks", "train_sounds": "sounds"},
    test_tracks=list(sm.input.test_tracks),
    test_sounds=list(sm.input.test_sounds),
    out=sm.output.metrics,
    n_det=None if sm.wildcards.nd == "auto" else int(sm.wildcards.nd),
    n_stoch=None if sm.wildcards.ns == "auto" else int(sm.wildcards.ns),
    u_dim=int(sm.wildcards.u),
    features=sm.wildcards.features,
    audio_params=sm.params.audio,
    fit_params=sm.params.model,
    split=sm.params.split,
    samples=sm.params.samples,
    seed=sm.params.seed,
    validation_fraction=sm.params.validation_fraction,
)
