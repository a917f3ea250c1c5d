"""Snakemake adapter of rule evaluate: metrics of every method on one test clip."""

from facedyn.stages import evaluate_clip, run_logged

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    evaluate_clip,
    sm.input.model,
    list(sm.input.tracks),
    list(sm.input.sounds),
    sm.input.test_tracks,
    sm.input.test_sound,
    sm.output.tsv,
    sm.output.json,
    sm.output.npz,
    split=sm.params.split,
    params=sm.params.evaluate,
    seed=sm.params.seed,
    out_units=sm.output.units,
    video=sm.input.video,
    truth=sm.input.truth or None,
    baselines=sm.input.baselines,
    out_observed_tsv=sm.output.observed,
    calibrated=sm.params.calibrated,
)
