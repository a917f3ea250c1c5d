"""The error_figures rule: the error vector field, the per-point error trace and the metric
bars of each test clip (Fig. 3).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from facedyn.pipeline._common import PathLike


# ----------------------------------------------------------------------------------- figures
def error_figures(
    evaluation: PathLike,
    metrics_json: PathLike,
    metrics_tsv: PathLike,
    video: PathLike,
    *,
    field: PathLike,
    trace: PathLike,
    bars: PathLike,
    point: int | None = None,
) -> None:
    """The paper's Fig. 3 (error vector field of a typical frame; one point's error over
    time) and a bar chart of the metrics of every method."""
    import pandas as pd

    from facedyn.figures.evaluate import plot_metrics_bars
    from facedyn.figures.synthesis import plot_error_field, plot_point_error_trace
    from facedyn.io.media import read_video

    with np.load(evaluation, allow_pickle=False) as z:
        truth = z["synth_truth"].astype(np.float64)
        full = z["synth_full"].astype(np.float64)
        err = {str(m): z[f"error_{m}"] for m in z["methods"] if str(m) != "truth"}
        a, _ = (int(v) for v in z["test_frames"])
        fps = float(z["fps"])
    meta = json.loads(Path(metrics_json).read_text())["meta"]
    measured = np.isfinite(truth).all(axis=2)  # (T, l): the scored samples
    with np.errstate(invalid="ignore"):
        frame_err = np.where(measured.any(axis=1), np.nanmean(err["full"], axis=1), np.inf)
    order = np.argsort(frame_err)
    n_scored = int(np.isfinite(frame_err).sum())
    t = int(order[n_scored // 2])  # the typical (median-error) scored frame
    image = read_video(video, start=a + t, stop=a + t + 1)[0][0]
    ok = measured[t]
    plot_error_field(image, truth[t, ok], full[t, ok], field, frame_index=a + t)
    n_points = truth.shape[1]
    if point is None:
        if n_points > 100:
            point = 100
        else:
            mouth = meta["mouth_idx"]
            spread = np.nanstd(truth[:, mouth], axis=0).sum(axis=1)
            point = int(mouth[int(np.nanargmax(spread))])
    others = {k: err[k][:, point] for k in ("deterministic", "mean_shape") if k in err}
    plot_point_error_trace(err["full"][:, point], fps, trace, point, others=others)
    table = pd.read_csv(metrics_tsv, sep="\t")
    plot_metrics_bars(
        table[table["method"] != "truth"],
        bars,
        metrics=("rmse_px", "energy_score", "aperture_corr"),
    )
