"""Snakemake adapter of the error_figures rules: Fig. 3 (error field, point error) and the
metric bars of each test clip of a batch."""

from facedyn.pipeline._common import for_each_clip, run_logged
from facedyn.pipeline.error_figures import error_figures

sm = snakemake  # noqa: F821 (injected by Snakemake)
i, o = sm.input, sm.output
clips = list(zip(i.evaluations, i.metrics, i.tsv, i.videos, o.field, o.trace, o.bars, strict=True))


def draw_one(clip):
    evaluation, metrics, tsv, video, field, trace, bars = clip
    error_figures(
        evaluation, metrics, tsv, video, field=field, trace=trace, bars=bars, point=sm.params.point
    )


run_logged(sm.log[0], for_each_clip, draw_one, clips, "error figures", lambda c: c[4])
