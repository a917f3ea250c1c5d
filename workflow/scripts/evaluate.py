"""Snakemake adapter of the evaluate rules: metrics of every method on each test clip of a
batch (the model, its training sequences and the baselines read once)."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.evaluate import evaluate_clips

sm = snakemake  # noqa: F821 (injected by Snakemake)
i, o = sm.input, sm.output
clips = [
    {
        "test_tracks": tracks,
        "test_sound": sound,
        "out_tsv": tsv,
        "out_json": js,
        "out_npz": npz,
        "out_units": units,
        "out_observed_tsv": observed,
        "video": video,
        "truth": truth,
    }
    for tracks, sound, video, truth, tsv, js, npz, units, observed in zip(
        i.test_tracks,
        i.test_sounds,
        i.videos,
        sm.params.truths,
        o.tsv,
        o.json,
        o.npz,
        o.units,
        o.observed,
        strict=True,
    )
]
run_logged(
    sm.log[0],
    evaluate_clips,
    i.model,
    list(i.train_tracks),
    i.baselines,
    clips,
    split=sm.params.split,
    params=sm.params.evaluate,
    seed=sm.params.seed,
    calibrated=sm.params.calibrated,
)
