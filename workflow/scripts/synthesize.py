"""Snakemake adapter of rule synthesize: the test part's motion from its speech."""

from facedyn.stages import run_logged, synthesize_test

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    synthesize_test,
    sm.input.model,
    sm.input.tracks,
    sm.input.sound,
    sm.output.trajectories,
    split=sm.params.split,
    samples=sm.params.synthesis["samples"],
    seed=sm.params.synthesis["seed"],
    calibrated=sm.params.synthesis["calibrated"],
)
