"""Snakemake adapter of rule baselines: fit every baseline once on the training sequences
(the clips of the dataset's list, rule train_list)."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.baselines import fit_baselines_dataset
from facedyn.pipeline.train_list import with_train_list

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    with_train_list,
    sm.input.train,
    fit_baselines_dataset,
    {"train_tracks": "tracks", "train_sounds": "sounds"},
    model_path=sm.input.model,
    out=sm.output.baselines,
    split=sm.params.split,
    params=sm.params.evaluate,
    summary=sm.output.summary,
)
