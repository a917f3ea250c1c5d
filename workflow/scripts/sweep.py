"""Snakemake adapter of the sweep rules: fit a batch of grid points (one speech feature set
and input dimension) on the training clips of the dataset's list (rule train_list), score
validation and test."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.sweep import sweep_points
from facedyn.pipeline.train_list import with_train_list

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    with_train_list,
    sm.input.train,
    sweep_points,
    {"train_tracks": "tracks", "train_sounds": "sounds"},
    test_tracks=list(sm.input.test_tracks),
    test_sounds=list(sm.params.test_sounds),
    points=sm.params.points,
    outs=list(sm.output.metrics),
    audio_params=sm.params.audio,
    fit_params=sm.params.model,
    split=sm.params.split,
    samples=sm.params.samples,
    seed=sm.params.seed,
    validation_fraction=sm.params.validation_fraction,
)
