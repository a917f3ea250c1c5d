"""Snakemake adapter of the evaluate rules: every method's metrics on a batch of test clips."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.evaluate import evaluate_clips
from facedyn.pipeline.train_list import with_train_list

sm = snakemake  # noqa: F821 (injected by Snakemake)
columns = {  # each clip's keywords of facedyn.pipeline.evaluate.evaluate_clip
    "test_tracks": sm.input.test_tracks,
    "test_sound": sm.params.test_sounds,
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
    with_train_list,
    sm.input.train,
    evaluate_clips,
    {"train_tracks": "tracks"},
    model_path=sm.input.model,
    baselines=sm.input.baselines,
    clips=[dict(zip(columns, row, strict=True)) for row in zip(*columns.values(), strict=True)],
    params=sm.params.evaluate,
    **{k: sm.params[k] for k in ("split", "seed", "calibrated")},
)
