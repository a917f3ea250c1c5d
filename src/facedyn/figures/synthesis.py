"""Figures of synthesized motion against the truth: the error vector field, the per-point error
trace (Fig. 3) and the filmstrip of rendered faces (Fig. 4).

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, ECCV 2004, Fig. 3 and 4.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from facedyn._validation import int_in_range, positive
from facedyn.errors import InvalidSignalError
from facedyn.figures._style import (
    _LINESTYLES,
    _STYLE,
    OKABE_ITO,
    PathLike,
    _as_image,
    _as_points,
    _as_series,
    _as_trajectories,
    _save,
)

__all__ = [
    "plot_error_field",
    "plot_filmstrip",
    "plot_point_error_trace",
]


# --------------------------------------------------------------------------------------
# Fig. 3: error field and error trace
# --------------------------------------------------------------------------------------
def _crop_box(
    points: NDArray[np.float64], h: int, w: int, margin: float = 0.2, min_margin: float = 8.0
) -> tuple[int, int, int, int]:
    """Integer box ``(x0, x1, y0, y1)`` around ``points`` (..., 2) plus a margin, in the image."""
    p = points.reshape(-1, 2)
    lo, hi = p.min(axis=0), p.max(axis=0)
    pad = np.maximum(margin * (hi - lo), min_margin)
    x0 = int(np.clip(np.floor(lo[0] - pad[0]), 0, w - 1))
    x1 = int(np.clip(np.ceil(hi[0] + pad[0]) + 1, x0 + 1, w))
    y0 = int(np.clip(np.floor(lo[1] - pad[1]), 0, h - 1))
    y1 = int(np.clip(np.ceil(hi[1] + pad[1]) + 1, y0 + 1, h))
    return x0, x1, y0, y1


def _show_crop(ax: Any, img: NDArray[Any], box: tuple[int, int, int, int]) -> None:
    """Show ``img[y0:y1, x0:x1]`` at its pixel coordinates (pixel centres on integers)."""
    x0, x1, y0, y1 = box
    h, w = img.shape[:2]
    cx0, cx1 = min(x0, w - 1), max(min(x1, w), min(x0, w - 1) + 1)
    cy0, cy1 = min(y0, h - 1), max(min(y1, h), min(y0, h - 1) + 1)
    crop = img[cy0:cy1, cx0:cx1]
    kw = (
        {"cmap": "gray", "vmin": 0, "vmax": 255 if img.dtype == np.uint8 else 1}
        if crop.ndim == 2
        else {}
    )
    ax.imshow(
        crop,
        extent=(cx0 - 0.5, cx1 - 0.5, cy1 - 0.5, cy0 - 0.5),
        interpolation="nearest",
        **kw,
    )
    ax.set_xlim(x0 - 0.5, x1 - 0.5)
    ax.set_ylim(y1 - 0.5, y0 - 0.5)


def plot_error_field(
    image: ArrayLike,
    truth_points: ArrayLike,
    synth_points: ArrayLike,
    path: PathLike,
    frame_index: int,
    scale: float = 1.0,
) -> None:
    """Error vectors of every point on the face image (the paper's Fig. 3, left).

    Parameters
    ----------
    image : array_like of shape (H, W, 3) uint8, or (H, W)
        The actual frame (RGB, or grey).
    truth_points : array_like of shape (l, 2)
        Tracked (data) points ``(x, y)`` in pixels on this frame.
    synth_points : array_like of shape (l, 2)
        Synthesized points for the same frame, same order.
    path : str or os.PathLike
        Output figure (format from the suffix).
    frame_index : int
        Index of the frame (shown in the title).
    scale : float, default 1.0
        Arrow length magnification: an arrow is ``scale * (synthesis - data)`` long in image
        pixels (the title says so when ``scale != 1``); colours are always the true magnitude.

    Raises
    ------
    InvalidSignalError
        A point set is not (l, 2), the two differ in length, contain NaN/Inf, the image is not
        (H, W, 3) / (H, W), or ``scale`` / ``frame_index`` are invalid.

    Notes
    -----
    Arrows start at the data point and point to the synthesized one; colour is the error
    magnitude ``||s_j - y_j||`` in pixels (colour bar). The title gives the RMS error
    ``sqrt(mean_j ||s_j - y_j||^2)``. The image is cropped to the points' bounding box plus a
    margin. What to look for: errors concentrated on the lips and jaw (the moving parts) and
    no systematic drift of the whole face.

    References
    ----------
    P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion
    Driven by Speech", ECCV 2004, section 6, Fig. 3.
    """
    img = _as_image(image, "image")
    truth = _as_points(truth_points, "truth_points")
    synth = _as_points(synth_points, "synth_points", truth.shape[0])
    frame_index = int_in_range(frame_index, "frame_index", 0)
    scale = positive(scale, "scale")
    d = synth - truth
    mag = np.hypot(d[:, 0], d[:, 1])
    rms = float(np.sqrt(np.mean(mag**2)))
    h, w = img.shape[:2]
    box = _crop_box(np.concatenate([truth, truth + scale * d]), h, w)
    bw, bh = box[1] - box[0], box[3] - box[2]
    width = 5.6
    height = float(np.clip(width * bh / max(bw, 1) * 0.88, 2.8, 7.5))
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(width, height))
        ax = fig.subplots()
        _show_crop(ax, img, box)
        vmax = max(float(mag.max()), 1e-9)
        q = ax.quiver(
            truth[:, 0],
            truth[:, 1],
            scale * d[:, 0],
            scale * d[:, 1],
            mag,
            angles="xy",
            scale_units="xy",
            scale=1.0,
            cmap="viridis",
            clim=(0.0, vmax),
            width=0.004,
            headwidth=3.5,
            headlength=4.0,
            headaxislength=3.5,
            minlength=0.0,
            pivot="tail",
            edgecolor="white",
            linewidth=0.35,
            zorder=3,
        )
        ax.scatter(
            truth[:, 0], truth[:, 1], s=4, c="white", edgecolors="black", linewidths=0.3, zorder=4
        )
        cb = fig.colorbar(q, ax=ax, fraction=0.046, pad=0.03)
        cb.set_label("error magnitude (px)")
        ax.set_xlabel("x (px)")
        ax.set_ylabel("y (px)")
        mag_note = f", arrows x{scale:g}" if scale != 1.0 else ""
        ax.set_title(
            f"frame {frame_index}: synthesis - data, {truth.shape[0]} points\n"
            f"RMS error {rms:.2f} px{mag_note}"
        )
        _save(fig, path)


def plot_point_error_trace(
    errors: ArrayLike,
    fps: float,
    path: PathLike,
    point_index: int,
    label: str = "full model",
    others: Mapping[str, ArrayLike] | None = None,
) -> None:
    """Error of one point over time, optionally with baselines (the paper's Fig. 3, right).

    Parameters
    ----------
    errors : array_like of shape (T,)
        Error of point ``point_index`` in every frame, in pixels (e.g. ``||s_j(t) - y_j(t)||``);
        NaN where the point was not measured (drawn as a gap).
    fps : float
        Frame rate; frame ``t`` is drawn at ``t / fps`` seconds.
    path : str or os.PathLike
        Output figure (format from the suffix).
    point_index : int
        Which point the errors are of (shown in the title).
    label : str, default "full model"
        Legend label of ``errors``.
    others : dict of str to array_like of shape (T,), optional
        Baselines (e.g. ``{"deterministic": ..., "gaussian": ...}``) drawn in other colours and
        line styles.

    Raises
    ------
    InvalidSignalError
        A series is not 1-D, lengths differ, values are NaN/Inf, or ``fps`` is not positive.

    Notes
    -----
    Each legend entry carries the series' mean over time. What to look for: the full model's
    error stays of the order of the tracking noise and below the baselines' during speech.

    References
    ----------
    P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion
    Driven by Speech", ECCV 2004, section 6, Fig. 3.
    """
    e = _as_series(errors, "errors", gaps=True)
    fps = positive(fps, "fps")
    point_index = int_in_range(point_index, "point_index", 0)
    series = {str(label): e}
    for name, values in (others or {}).items():
        if str(name) in series:
            raise InvalidSignalError(
                f"baseline name {name!r} repeats the label of another series; give each a "
                "distinct name."
            )
        series[str(name)] = _as_series(values, f"others[{name!r}]", e.shape[0], gaps=True)
    t = np.arange(e.shape[0]) / fps
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(6.4, 2.9))
        ax = fig.subplots()
        for i, (name, v) in enumerate(series.items()):
            ax.plot(
                t,
                v,
                color=OKABE_ITO[i % len(OKABE_ITO)],
                ls=_LINESTYLES[i % len(_LINESTYLES)],
                lw=1.6 if i == 0 else 1.1,
                zorder=3 if i == 0 else 2,
                label=f"{name} (mean {float(np.nanmean(v)):.2f} px)",
            )
        ax.set_xlabel("time (s)")
        ax.set_ylabel("error (px)")
        ax.set_xlim(t[0], t[-1] if t[-1] > t[0] else t[0] + 1.0 / fps)
        lo = min(0.0, min(float(np.nanmin(v)) for v in series.values()))
        hi = max(float(np.nanmax(v)) for v in series.values())
        ax.set_ylim(lo, hi * 1.08 if hi > 0 else 1.0)
        ax.grid(True, color="0.9", lw=0.6)
        ax.set_axisbelow(True)
        ax.legend(
            loc="lower left",
            bbox_to_anchor=(0.0, 1.0),
            frameon=False,
            ncol=min(3, len(series)),
            borderaxespad=0.2,
        )
        ax.set_title(f"synthesis error of point {point_index} over time", pad=24)
        _save(fig, path)


# --------------------------------------------------------------------------------------
# Fig. 4: filmstrip
# --------------------------------------------------------------------------------------
def _pick_frames(frames: Sequence[Any], indices: list[int], what: str) -> list[NDArray[Any]]:
    """Frames at ``indices``: positional if ``len(frames) == len(indices)``, else by index."""
    try:
        n = len(frames)
    except TypeError as exc:
        raise InvalidSignalError(
            f"{what} must be a list of images, got {type(frames).__name__}."
        ) from exc
    if n == len(indices):
        chosen = [frames[j] for j in range(n)]
    elif n > max(indices):
        chosen = [frames[i] for i in indices]
    else:
        raise InvalidSignalError(
            f"{what} has {n} images: give one per frame index ({len(indices)}) or the whole "
            f"sequence (at least {max(indices) + 1} frames)."
        )
    return [_as_image(f, f"{what}[{j}]") for j, f in enumerate(chosen)]


def plot_filmstrip(
    waveform: ArrayLike,
    rate: float,
    fps: float,
    synth_points: ArrayLike,
    rendered_frames: Sequence[ArrayLike],
    actual_frames: Sequence[ArrayLike],
    frame_indices: Sequence[int],
    triangles: ArrayLike,
    path: PathLike,
    actual_points: ArrayLike | None = None,
) -> None:
    """Speech, synthesized mesh, textured synthesis and actual video at chosen frames (Fig. 4).

    Parameters
    ----------
    waveform : array_like of shape (n_samples,)
        The (novel) speech driving the synthesis, mono.
    rate : float
        Its sample rate in Hz.
    fps : float
        Video frame rate; frame ``t`` is at ``t / fps`` seconds.
    synth_points : array_like of shape (T, l, 2)
        Synthesized point trajectories ``(x, y)`` in pixels.
    rendered_frames, actual_frames : list of (H, W, 3) uint8 images
        Either one image per entry of ``frame_indices`` (used in that order; this rule wins
        when both readings are possible) or the whole sequence (indexed by frame index).
    frame_indices : list of int
        The frames to show, each in ``[0, T)``.
    triangles : array_like of shape (M, 3)
        Mesh triangles (indices into the ``l`` points), e.g. ``facedyn.render.texture.triangulate``.
    path : str or os.PathLike
        Output figure (format from the suffix).
    actual_points : array_like of shape (T, l, 2), optional
        Tracked points, drawn in grey under the synthesized mesh in row 2.

    Raises
    ------
    InvalidSignalError
        Any shape mismatch, NaN/Inf, an index outside ``[0, T)``, a triangle index outside
        ``[0, l)``, or non-positive rates.

    Notes
    -----
    Row 1: the waveform with the shown frames' times marked. Row 2: the synthesized points and
    mesh. Row 3: the piecewise-affine textured reconstruction (section 5). Row 4: the actual
    frames. Rows 2-4 share one crop, the bounding box of the shown points plus a margin, so
    the mouth's motion between columns is visible. What to look for: the mouth opening in the
    synthesis following that of the actual video at the waveform's syllables.

    References
    ----------
    P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion
    Driven by Speech", ECCV 2004, section 5-6, Fig. 4.
    """
    x = _as_series(waveform, "waveform")
    rate = positive(rate, "rate")
    fps = positive(fps, "fps")
    P = _as_trajectories(synth_points, "synth_points")
    T, n_pts = P.shape[:2]
    try:
        idx_list = list(frame_indices)
    except TypeError as exc:
        raise InvalidSignalError("frame_indices must be a list of integer frame indices.") from exc
    if not idx_list:
        raise InvalidSignalError("frame_indices is empty; give at least one frame to show.")
    idx = [int_in_range(i, f"frame_indices[{j}]", 0, T - 1) for j, i in enumerate(idx_list)]
    tri = np.asarray(triangles)
    if (
        tri.ndim != 2
        or tri.shape[1] != 3
        or tri.shape[0] < 1
        or not np.issubdtype(tri.dtype, np.integer)
    ):
        raise InvalidSignalError(
            f"triangles must be an integer array of shape (n_triangles, 3), got shape "
            f"{tri.shape} and dtype {tri.dtype}."
        )
    if tri.min() < 0 or tri.max() >= n_pts:
        raise InvalidSignalError(
            f"triangles index points {int(tri.min())}..{int(tri.max())} but synth_points has "
            f"{n_pts} points; use the mesh of the same point set."
        )
    A = None
    if actual_points is not None:
        A = _as_trajectories(actual_points, "actual_points")
        if A.shape[1] != n_pts or A.shape[0] <= max(idx):
            raise InvalidSignalError(
                f"actual_points has shape {A.shape}; it needs {n_pts} points and more than "
                f"{max(idx)} frames to match synth_points {P.shape}."
            )
    rendered = _pick_frames(rendered_frames, idx, "rendered_frames")
    actual = _pick_frames(actual_frames, idx, "actual_frames")
    shapes = {f.shape[:2] for f in rendered + actual}
    if len(shapes) != 1:
        raise InvalidSignalError(
            f"rendered_frames and actual_frames must all have the same (height, width), got "
            f"{sorted(shapes)}."
        )
    h, w = shapes.pop()

    shown = P[idx] if A is None else np.concatenate([P[idx], A[idx]])
    box = _crop_box(shown, h, w, margin=0.15)
    bw, bh = box[1] - box[0], box[3] - box[2]
    n = len(idx)
    aspect = bh / max(bw, 1)
    # layout in inches: waveform on top, then three rows of equal-aspect face crops
    left, right, top, bottom = 0.62, 0.08, 0.42, 0.08
    gap, wave_h, wave_gap, title_h = 0.06, 1.15, 0.5, 0.2
    cw = float(np.clip(9.0 / n, 1.0, 2.0))
    cw = min(cw, 2.3 / aspect)  # keep each crop row at most ~2.3 in tall
    ch = cw * aspect
    fig_w = left + n * cw + (n - 1) * gap + right
    fig_h = top + wave_h + wave_gap + title_h + 3 * ch + 2 * gap + bottom
    t_audio = np.arange(x.size) / rate
    t_frames = np.asarray(idx, dtype=float) / fps
    amp = max(float(np.abs(x).max()), 1e-6)
    row_names = (
        "synthesized points" + ("\n(grey: tracked)" if A is not None else ""),
        "textured\nsynthesis",
        "actual\nvideo",
    )

    def rect(x0: float, y0: float, wi: float, hi: float) -> list[float]:
        """Axes rectangle from inches (origin bottom-left) to figure fractions."""
        return [x0 / fig_w, y0 / fig_h, wi / fig_w, hi / fig_h]

    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(fig_w, fig_h))
        ax_w = fig.add_axes(rect(left, fig_h - top - wave_h, fig_w - left - right, wave_h))
        ax_w.plot(t_audio, x, color="0.35", lw=0.5)
        half = 0.5 / fps
        for j, tf in enumerate(t_frames):
            ax_w.axvspan(tf - half, tf + half, color=OKABE_ITO[1], alpha=0.25, lw=0)
            ax_w.axvline(tf, color=OKABE_ITO[1], lw=1.0)
            ax_w.annotate(
                str(j + 1),
                (tf, 1.0),
                xycoords=("data", "axes fraction"),
                xytext=(0, 2),
                textcoords="offset points",
                ha="center",
                va="bottom",
                fontsize=7.5,
                fontweight="bold",
                color=OKABE_ITO[1],
            )
        t_end = max(float(t_audio[-1]), (T - 1) / fps)
        ax_w.set_xlim(0.0, t_end if t_end > 0 else 1.0 / fps)
        ax_w.set_ylim(-1.08 * amp, 1.08 * amp)
        ax_w.set_xlabel("time (s)", labelpad=1)
        ax_w.set_ylabel("speech")
        ax_w.set_title(f"Speech-driven synthesis at {n} frames (marked 1-{n} above)", pad=12)
        for j, fi in enumerate(idx):
            x0 = left + j * (cw + gap)
            rows = []
            for r in range(3):
                y0 = bottom + (2 - r) * (ch + gap)
                rows.append(fig.add_axes(rect(x0, y0, cw, ch)))
            ax_p, ax_r, ax_a = rows
            if A is not None:
                ax_p.triplot(A[fi, :, 0], A[fi, :, 1], tri, color="0.72", lw=0.5)
            ax_p.triplot(P[fi, :, 0], P[fi, :, 1], tri, color=OKABE_ITO[0], lw=0.6)
            ax_p.plot(P[fi, :, 0], P[fi, :, 1], ".", color=OKABE_ITO[0], ms=1.8)
            ax_p.set_xlim(box[0] - 0.5, box[1] - 0.5)
            ax_p.set_ylim(box[3] - 0.5, box[2] - 0.5)
            ax_p.set_title(f"{j + 1}: frame {fi}, {fi / fps:.2f} s", fontsize=7.5, pad=3)
            _show_crop(ax_r, rendered[j], box)
            _show_crop(ax_a, actual[j], box)
            for r, a in enumerate(rows):
                a.set_aspect("auto")
                a.set_xticks([])
                a.set_yticks([])
                for side in ("left", "bottom", "top", "right"):
                    a.spines[side].set_visible(True)
                    a.spines[side].set_color("0.6")
                    a.spines[side].set_linewidth(0.6)
                if j == 0:
                    a.set_ylabel(row_names[r], fontsize=8)
        _save(fig, path)
