"""Snakemake adapter of the evaluate rules: every method's metrics on each test clip of a
batch (the model, its training sequences and the baselines read once)."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.evaluate import evaluate_clips

sm = snakemake  # noqa: F821 (injected by Snakemake)
columns = {  # each clip's keywords of facedyn.pipeline.evaluate.evaluate_clip
    "test_tracks": sm.input.test_tracks,
    "test_sound": sm.input.test_sounds,
    "video": sm.input.videos,
    "truth": sm.params.truths,
    "out_tsv": sm.output.tsv,
    "out_json": sm.output.json,
    "out_npz": sm.output.npz,
    "out_units": sm.output.units,
    "out_observed_tsv": sm.output.observed,
}
run_logged(
    sm.log[0],
    evaluate_clips,
    sm.input.model,
    list(sm.input.train_tracks),
    sm.input.baselines,
    [dict(zip(columns, row, strict=True)) for row in zip(*columns.values(), strict=True)],
    split=sm.params.split,
    params=sm.params.evaluate,
    seed=sm.params.seed,
    calibrated=sm.params.calibrated,
)
