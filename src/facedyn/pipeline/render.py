"""The render rule: textured faces of a test clip's synthesized motion."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from facedyn.evaluate.params import EvaluateParams
from facedyn.pipeline._common import PathLike, face_model
from facedyn.pipeline._inputs import _present_model_points, _test_part


def render_test(
    model_path: PathLike,
    trajectories: PathLike,
    tracks: PathLike,
    video: PathLike,
    sound: PathLike,
    out_video: PathLike,
    out_filmstrip: PathLike,
    *,
    split: Mapping[str, Any],
    n_filmstrip: int = EvaluateParams.filmstrip_frames,
) -> None:
    """Side-by-side video (actual | synthesized, with sound) and the Fig. 4 filmstrip."""
    from facedyn.figures.synthesis import plot_filmstrip
    from facedyn.io.media import read_video
    from facedyn.render.texture import render_video

    model = face_model(model_path)
    tr, (a, b), audio = _test_part(model, tracks, sound, split)
    with np.load(trajectories, allow_pickle=False) as z:
        pts = z["points"][0].astype(np.float64)
    present, idx = _present_model_points(tr, model)
    actual = present[a:b]
    render_video(
        model,
        pts,
        audio,
        out_video,
        actual_video=video,
        actual_frames=(a, b),
        actual_points=actual,
        draw=True,
        progress=True,
    )
    n = pts.shape[0]
    shown = np.linspace(0, n - 1, n_filmstrip + 2)[1:-1].round().astype(int).tolist()
    rendered = [model.renderer.render(pts[t]) for t in shown]
    frames = [read_video(video, start=a + t, stop=a + t + 1)[0][0] for t in shown]
    plot_filmstrip(
        audio.samples,
        audio.rate,
        model.fps,
        pts,
        rendered,
        frames,
        shown,
        model.triangles,
        out_filmstrip,
        actual_points=actual if idx.size == model.n_points else None,
    )
