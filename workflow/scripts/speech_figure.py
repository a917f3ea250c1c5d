"""Snakemake adapter of the speech_figure rules: the model's own u(t) for each test clip of a
batch."""

from facedyn.pipeline._common import for_each_clip, run_logged
from facedyn.pipeline.speech import speech_figure

sm = snakemake  # noqa: F821 (injected by Snakemake)
clips = list(zip(sm.input.tracks, sm.input.sounds, sm.params.roles, sm.output.figures, strict=True))


def draw_one(clip):
    tracks, sound, role, out = clip
    speech_figure(sm.input.model, tracks, sound, out, split=sm.params.split, role=role)


run_logged(sm.log[0], for_each_clip, draw_one, clips, "speech figure", lambda c: c[3])
