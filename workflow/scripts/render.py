"""Snakemake adapter of the render rules: side-by-side video and the Fig. 4 filmstrip of
each test clip of a batch."""

from facedyn.pipeline._common import for_each_clip, run_logged
from facedyn.pipeline.render import render_test

sm = snakemake  # noqa: F821 (injected by Snakemake)
i, o = sm.input, sm.output
# (trajectories, tracks, video, sound, out_video, out_filmstrip): render_test's order
clips = list(
    zip(i.trajectories, i.tracks, i.videos, sm.params.sounds, o.videos, o.filmstrips, strict=True)
)


def render_one(clip):
    render_test(i.model, *clip, split=sm.params.split, n_filmstrip=sm.params.n_frames)


run_logged(sm.log[0], for_each_clip, render_one, clips, "render", lambda c: c[4])
