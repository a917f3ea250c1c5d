"""Snakemake adapter of rule demo_clip: the synthetic demo clip (video, wav, ground truth),
written by facedyn.data.demo.make_demo into the folder of the rule's outputs."""

from pathlib import Path

from facedyn.data.demo import make_demo
from facedyn.pipeline._common import run_logged

sm = snakemake  # noqa: F821 (injected by Snakemake)
run_logged(
    sm.log[0],
    make_demo,
    Path(sm.output.video).parent,  # demo.mp4, demo.wav and truth.npz, as the rule names them
    seed=sm.params.seed,
    seconds=sm.params.seconds,
    progress=True,  # one summary line in the log (not a terminal)
)
