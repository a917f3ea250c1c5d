"""Snakemake adapter of the track rules: facedyn.pipeline.track.track_clip on each clip of a
batch."""

from facedyn.pipeline._common import for_each_clip, run_logged
from facedyn.pipeline.track import track_clip

sm = snakemake  # noqa: F821 (injected by Snakemake)
# output.stats (tracks.json) is written by Tracks.save beside each tracks.npz
clips = list(zip(sm.input.videos, sm.output.tracks, sm.params.figures, strict=True))


def track_one(clip):
    video, tracks, figure = clip
    track_clip(
        video,
        tracks,
        sm.params.tracking,
        reference=sm.input.reference or None,
        figure=figure,
    )


run_logged(sm.log[0], for_each_clip, track_one, clips, "track", lambda c: c[0])
