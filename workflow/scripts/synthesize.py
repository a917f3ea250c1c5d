"""Snakemake adapter of the synthesize rules: the test part's motion from its speech, for
each test clip of a batch."""

from facedyn.pipeline._common import for_each_clip, run_logged
from facedyn.pipeline.synthesize import synthesize_test

sm = snakemake  # noqa: F821 (injected by Snakemake)
s = sm.params.synthesis
clips = list(zip(sm.input.tracks, sm.input.sounds, sm.output.trajectories, strict=True))


def synthesize_one(clip):
    tracks, sound, out = clip
    synthesize_test(
        sm.input.model,
        tracks,
        sound,
        out,
        split=sm.params.split,
        samples=s["samples"],
        seed=s["seed"],
        calibrated=s["calibrated"],
    )


run_logged(sm.log[0], for_each_clip, synthesize_one, clips, "synthesize", lambda c: c[2])
