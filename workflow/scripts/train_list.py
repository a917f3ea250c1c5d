"""Snakemake adapter of rule train_list: the training clips' tracks, sounds and videos as one
list (facedyn.pipeline.train_list), the one input of the rules that read them all."""

from facedyn.pipeline._common import run_logged
from facedyn.pipeline.train_list import write_train_list

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    write_train_list,
    sm.params.clips,
    list(sm.input.tracks),
    list(sm.params.sounds),
    list(sm.input.videos),
    sm.output.list,
)
