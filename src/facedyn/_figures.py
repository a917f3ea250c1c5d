"""The paper's figures (Fig. 1, 3 and 4) and the evaluation figures (metric bars, order sweeps).

Private module: the public names are re-exported by :mod:`facedyn.plots`. Every figure is drawn
inside one local style (readable fonts, the Okabe-Ito colour-blind-safe palette, sizes in
inches) and written through :func:`facedyn.plots.save_figure`, so reruns are byte-identical.

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, LNCS 3023, pp. 456-467, Fig. 1, 3 and 4.

M. Okabe, K. Ito, "Color Universal Design (CUD): how to make figures and presentations that
are friendly to colorblind people", 2008.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib
import numpy as np
from cycler import cycler
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from numpy.typing import ArrayLike, NDArray

from facedyn._atomic import atomic_path
from facedyn.errors import InvalidSignalError, NotFittedError

__all__ = [
    "plot_dataset_summary",
    "plot_error_field",
    "plot_filmstrip",
    "plot_innovation_histograms",
    "plot_metrics_bars",
    "plot_pit_histograms",
    "plot_point_error_trace",
    "plot_score_differences",
    "plot_spectra",
    "plot_sweep_heatmap",
    "save_figure",
    "typical_component",
]

PathLike = str | os.PathLike[str]

#: Okabe-Ito palette (colour-blind safe), in the order lines are drawn.
OKABE_ITO = (
    "#0072B2",  # blue
    "#D55E00",  # vermillion
    "#009E73",  # bluish green
    "#CC79A7",  # reddish purple
    "#E69F00",  # orange
    "#56B4E9",  # sky blue
    "#F0E442",  # yellow
    "#000000",  # black
)
_LINESTYLES = ("-", "--", "-.", ":")

_STYLE = {
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.labelsize": 9.0,
    "xtick.labelsize": 8.0,
    "ytick.labelsize": 8.0,
    "legend.fontsize": 8.0,
    "figure.titlesize": 11.0,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.prop_cycle": cycler(color=list(OKABE_ITO)),
    "image.cmap": "viridis",
    "svg.fonttype": "path",
}

#: Axis labels (with units) of the columns the evaluation and sweep tables use.
_LABELS = {
    "rmse_px": "RMS point error (px)",
    "mae_px": "mean point error (px)",
    "max_px": "max point error (px)",
    "aperture_corr": "mouth-aperture correlation",
    "aperture_rmse_px": "mouth-aperture RMS error (px)",
    "velocity_error_px": "velocity error (px/frame)",
    "energy_score": "energy score (px)",
    "rmse_motion_px": "RMS error of the motion about each clip's mean (px)",
    "energy_score_motion": "energy score of the motion about each clip's mean (px)",
    "n_det": "deterministic order $n_d$",
    "n_stoch": "stochastic order $n_s$",
    "u_dim": "speech inputs $m$",
    "horizon": "horizon $i$",
    "deterministic_rmse_px": "RMS error of E[y|u] (px)",
    "full_rmse_px": "RMS error, full model (px)",
    "deterministic_aperture_corr": "aperture correlation of E[y|u]",
    "full_aperture_corr": "aperture correlation, full model",
}


def _label(name: str) -> str:
    return _LABELS.get(name, name.replace("_", " "))


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------
def _finite(arr: NDArray[Any], what: str) -> None:
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise InvalidSignalError(
            f"{what} of shape {arr.shape} contains NaN/Inf (first at index {bad}); remove or "
            "interpolate the bad values before plotting."
        )


def _as_array(x: ArrayLike, what: str) -> NDArray[np.float64]:
    try:
        return np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidSignalError(
            f"{what} must be a real numeric array; it could not be converted to float ({exc})."
        ) from exc


def _as_points(x: ArrayLike, what: str, n_points: int | None = None) -> NDArray[np.float64]:
    """Validate finite points of shape (l, 2)."""
    arr = _as_array(x, what)
    if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
        raise InvalidSignalError(
            f"{what} must have shape (n_points, 2) with (x, y) pixel columns, got shape "
            f"{arr.shape}."
        )
    if n_points is not None and arr.shape[0] != n_points:
        raise InvalidSignalError(
            f"{what} has {arr.shape[0]} points but the other point set has {n_points}; pass "
            "the same points (same order) for both."
        )
    _finite(arr, what)
    return arr


def _as_trajectories(x: ArrayLike, what: str) -> NDArray[np.float64]:
    """Validate finite point trajectories of shape (T, l, 2)."""
    arr = _as_array(x, what)
    if arr.ndim != 3 or arr.shape[2] != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
        raise InvalidSignalError(
            f"{what} must have shape (n_frames, n_points, 2) with time on axis 0, got shape "
            f"{arr.shape}."
        )
    _finite(arr, what)
    return arr


def _as_series(
    x: ArrayLike, what: str, n: int | None = None, gaps: bool = False
) -> NDArray[np.float64]:
    """Validate a finite 1-D series (of length ``n`` if given; NaN allowed with ``gaps``, as
    long as some value is finite)."""
    arr = _as_array(x, what)
    if arr.ndim != 1 or arr.shape[0] < 1:
        raise InvalidSignalError(
            f"{what} must be a 1-D array of shape (n_samples,), got shape {arr.shape}"
            + ("; average the channels first." if arr.ndim == 2 else ".")
        )
    if n is not None and arr.shape[0] != n:
        raise InvalidSignalError(
            f"{what} has {arr.shape[0]} samples but the reference series has {n}; pass series "
            "over the same frames."
        )
    if gaps and np.isfinite(arr).any() and not np.isinf(arr).any():
        return arr
    _finite(arr, what)
    return arr


def _as_image(img: ArrayLike, what: str) -> NDArray[Any]:
    """Validate an (H, W, 3) RGB or (H, W) grey image (uint8, or float in [0, 1])."""
    arr = np.asarray(img)
    ok_shape = (arr.ndim == 2 or (arr.ndim == 3 and arr.shape[2] in (3, 4))) and min(
        arr.shape[:2], default=0
    ) >= 1
    if not ok_shape or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise InvalidSignalError(
            f"{what} must be a uint8 image of shape (height, width, 3) (or (height, width) "
            f"grey), got shape {arr.shape} and dtype {arr.dtype}."
        )
    if arr.dtype != np.uint8:
        arr = arr.astype(np.float64)
        _finite(arr, what)
    return arr


def _positive(value: Any, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidSignalError(f"{what}={value!r} must be a positive number.") from exc
    if not (math.isfinite(v) and v > 0.0):
        raise InvalidSignalError(f"{what}={value!r} must be a positive finite number.")
    return v


def _index(value: Any, what: str, upper: int | None = None) -> int:
    if not isinstance(value, numbers.Integral) or isinstance(value, bool) or value < 0:
        raise InvalidSignalError(f"{what}={value!r} must be a non-negative integer.")
    if upper is not None and value >= upper:
        raise InvalidSignalError(f"{what}={value!r} is out of range; it must be < {upper}.")
    return int(value)


def save_figure(fig: Figure, path: PathLike, dpi: int = 120) -> None:
    """Save ``fig`` to ``path`` (format from the suffix), reproducibly and atomically.

    Figures are :class:`matplotlib.figure.Figure` objects drawn without pyplot, so no backend
    is switched (importing facedyn leaves a notebook's backend alone); the file is rendered by
    the canvas of its format (Agg for png). The SVG hash salt is fixed and the date dropped
    from the metadata, so reruns write byte-identical files.
    """
    suffix = os.fspath(path).rsplit(".", 1)[-1].lower()
    metadata = {"Date": None} if suffix in {"svg", "pdf"} else {"Software": None}
    with matplotlib.rc_context({"svg.hashsalt": "facedyn"}), atomic_path(path) as tmp:
        fig.savefig(tmp, format=suffix, dpi=dpi, metadata=metadata, bbox_inches="tight")


def _save(fig: Any, path: PathLike) -> None:
    """Save through :func:`save_figure` (inside the local style)."""
    save_figure(fig, path)


# --------------------------------------------------------------------------------------
# Fig. 1: innovation densities
# --------------------------------------------------------------------------------------
def _fitted_sources(ica: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    if not hasattr(ica, "sources_") or not hasattr(ica, "kurtosis_"):
        raise NotFittedError(
            f"{type(ica).__name__} has no sources_/kurtosis_: fit the DynamicICA on the "
            "innovations (DynamicICA().fit(e)) before plotting its histograms."
        )
    S = np.asarray(ica.sources_, dtype=np.float64)
    kurt = np.asarray(ica.kurtosis_, dtype=np.float64)
    if S.ndim != 2 or S.shape[0] < 2 or kurt.shape != (S.shape[1],):
        raise InvalidSignalError(
            f"ica.sources_ must have shape (T, k) with T >= 2 and ica.kurtosis_ shape (k,); got "
            f"{S.shape} and {kurt.shape}. Refit the DynamicICA."
        )
    _finite(S, "ica.sources_")
    _finite(kurt, "ica.kurtosis_")
    return S, kurt


def typical_component(ica: Any) -> int:
    """Index of the "typical" independent component: the one of median ``|kurtosis|``.

    Parameters
    ----------
    ica : facedyn.ica.DynamicICA
        A fitted dynamic ICA (uses ``kurtosis_`` of shape (k,)).

    Returns
    -------
    int
        Column of ``ica.sources_`` whose absolute excess kurtosis is the median of the ``k``
        values; for even ``k`` the lower of the two middle values (the less non-Gaussian one),
        ties broken by the lower index. This is what the paper's Fig. 1 shows: neither the
        most nor the least non-Gaussian source.

    Raises
    ------
    NotFittedError
        ``ica`` is not fitted.
    """
    _, kurt = _fitted_sources(ica)
    order = np.argsort(np.abs(kurt), kind="stable")
    return int(order[(kurt.size - 1) // 2])


def _histogram_panel(
    ax: Any,
    s: NDArray[np.float64],
    edges: NDArray[np.float64] | None,
    kurt: float,
    color: str,
    small: bool,
) -> None:
    """Density histogram of one source with the Gaussian of equal mean and variance."""
    if edges is None or edges.ndim != 1 or edges.size < 2:
        edges = np.histogram_bin_edges(s, bins="fd")
    dens, edges = np.histogram(s, bins=edges, density=True)
    ax.stairs(dens, edges, fill=True, color=color, alpha=0.45, lw=0)
    ax.stairs(dens, edges, color=color, lw=0.8 if small else 1.0, label="histogram")
    mu, sd = float(s.mean()), float(s.std())
    sd = sd if sd > 0 else 1.0
    lim = max(abs(edges[0] - mu), abs(edges[-1] - mu), 3.0 * sd)
    xs = np.linspace(mu - lim, mu + lim, 400)
    gauss = np.exp(-0.5 * ((xs - mu) / sd) ** 2) / (sd * math.sqrt(2.0 * math.pi))
    ax.plot(
        xs,
        gauss,
        color="black",
        ls="--",
        lw=0.9 if small else 1.3,
        label="Gaussian, equal variance",
    )
    ax.plot([], [], " ", label=f"excess kurtosis {kurt:+.2f}")
    ax.set_xlim(mu - lim, mu + lim)
    ax.set_ylim(0, (1.08 if small else 1.45) * max(float(dens.max()), float(gauss.max())))


def plot_innovation_histograms(ica: Any, path: PathLike, component: int | None = None) -> None:
    """Histograms of the independent components of the innovations (the paper's Fig. 1).

    Left, large: the histogram of one source ``v_i = (D^-1 e)_i`` (by default the
    :func:`typical_component`, of median ``|kurtosis|``) with the Gaussian of equal mean and
    variance overlaid and its excess kurtosis in the legend. Right: the same for every source
    as small multiples, the one enlarged on the left framed in vermillion.

    Parameters
    ----------
    ica : facedyn.ica.DynamicICA
        Fitted; uses ``sources_`` of shape (T, k), ``kurtosis_`` of shape (k,) and the bin edges
        of ``densities_`` (the histograms ``q_i`` synthesis samples from).
    path : str or os.PathLike
        Output figure (format from the suffix: ``.png``, ``.svg``, ``.pdf``).
    component : int or None, default None
        Source to enlarge; ``None`` picks :func:`typical_component`.

    Raises
    ------
    NotFittedError
        ``ica`` is not fitted.
    InvalidSignalError
        ``component`` is not an integer in ``[0, k)`` or the fitted arrays are malformed.

    Notes
    -----
    What to look for: heavier tails and a sharper peak than the Gaussian (positive excess
    kurtosis), which is why eq. (10) models ``e(t) = D v(t)`` with non-Gaussian IID ``v_i``
    instead of a Gaussian innovation. The sources have unit variance by convention, so the
    x axis is in standard deviations.

    References
    ----------
    P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion
    Driven by Speech", ECCV 2004, section 4.2, eq. (9)-(10), Fig. 1.
    """
    S, kurt = _fitted_sources(ica)
    k = S.shape[1]
    comp = typical_component(ica) if component is None else _index(component, "component", k)
    dens = list(getattr(ica, "densities_", []) or [])

    def edges_of(i: int) -> NDArray[np.float64] | None:
        if i < len(dens) and isinstance(dens[i], Mapping) and "bin_edges" in dens[i]:
            e = np.asarray(dens[i]["bin_edges"], dtype=np.float64)
            return e if np.all(np.isfinite(e)) and np.all(np.diff(e) > 0) else None
        return None

    ncols = max(1, math.ceil(math.sqrt(k)))
    nrows = max(1, math.ceil(k / ncols))
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(4.8 + 1.8 * ncols, max(3.4, 1.45 * nrows + 0.6)))
        outer = fig.add_gridspec(1, 2, width_ratios=[4.8, 1.8 * ncols], wspace=0.18)
        ax = fig.add_subplot(outer[0])
        _histogram_panel(ax, S[:, comp], edges_of(comp), float(kurt[comp]), OKABE_ITO[0], False)
        ax.set_xlabel(f"$v_{{{comp + 1}}}$ (standard deviations)")
        ax.set_ylabel("probability density")
        ax.set_title(f"source $v_{{{comp + 1}}}$ of $D^{{-1}}e$ (T = {S.shape[0]})")
        ax.legend(loc="upper left", frameon=False, handlelength=1.6)
        grid = outer[1].subgridspec(nrows, ncols, hspace=0.75, wspace=0.25)
        for i in range(k):
            sub = fig.add_subplot(grid[i // ncols, i % ncols])
            _histogram_panel(sub, S[:, i], edges_of(i), float(kurt[i]), OKABE_ITO[0], True)
            sub.set_title(f"$v_{{{i + 1}}}$: kurt {kurt[i]:+.1f}", fontsize=8, pad=2)
            sub.set_yticks([])
            sub.tick_params(axis="x", labelsize=6.5, pad=1, length=2)
            sub.spines["left"].set_visible(False)
            if i == comp:
                for side in ("left", "bottom", "top", "right"):
                    sub.spines[side].set_visible(True)
                    sub.spines[side].set_color(OKABE_ITO[1])
                    sub.spines[side].set_linewidth(1.6)
        fig.suptitle(f"Innovation sources of the dynamic ICA vs a Gaussian ({k} components)", y=1.0)
        _save(fig, path)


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
    frame_index = _index(frame_index, "frame_index")
    scale = _positive(scale, "scale")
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
    fps = _positive(fps, "fps")
    point_index = _index(point_index, "point_index")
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
        Mesh triangles (indices into the ``l`` points), e.g. ``facedyn.render.triangulate``.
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
    rate = _positive(rate, "rate")
    fps = _positive(fps, "fps")
    P = _as_trajectories(synth_points, "synth_points")
    T, n_pts = P.shape[:2]
    try:
        idx_list = list(frame_indices)
    except TypeError as exc:
        raise InvalidSignalError("frame_indices must be a list of integer frame indices.") from exc
    if not idx_list:
        raise InvalidSignalError("frame_indices is empty; give at least one frame to show.")
    idx = [_index(i, f"frame_indices[{j}]", T) for j, i in enumerate(idx_list)]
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


# --------------------------------------------------------------------------------------
# evaluation tables
# --------------------------------------------------------------------------------------
def _check_table(table: Any, columns: Sequence[str], what: str) -> Any:
    import pandas as pd

    if not isinstance(table, pd.DataFrame):
        raise InvalidSignalError(f"{what} must be a pandas.DataFrame, got {type(table).__name__}.")
    if table.shape[0] < 1:
        raise InvalidSignalError(f"{what} has no rows; there is nothing to plot.")
    missing = [c for c in columns if c not in table.columns]
    if missing:
        raise InvalidSignalError(
            f"{what} has no column(s) {missing}; available columns are {list(table.columns)}. "
            "Pass the names of existing columns."
        )
    return table


def _numeric(table: Any, col: str, what: str) -> NDArray[np.float64]:
    try:
        return table[col].to_numpy(dtype=np.float64, na_value=np.nan)
    except (TypeError, ValueError) as exc:
        raise InvalidSignalError(f"column {col!r} of {what} is not numeric ({exc}).") from exc


def plot_metrics_bars(
    table: Any, path: PathLike, metrics: Sequence[str] = ("rmse_px", "aperture_corr")
) -> None:
    """Bar chart of evaluation metrics per method, one panel per metric, values on the bars.

    Parameters
    ----------
    table : pandas.DataFrame
        One row per method (e.g. full model, deterministic, Gaussian innovations, mean shape),
        one column per metric. Method names are the ``"method"`` column if there is one, else
        the index.
    path : str or os.PathLike
        Output figure (format from the suffix).
    metrics : sequence of str, default ("rmse_px", "aperture_corr")
        Columns to plot, one panel each; NaN values are drawn as "n/a".

    Raises
    ------
    InvalidSignalError
        ``table`` is not a non-empty DataFrame, ``metrics`` is empty, a metric column is
        missing or not numeric.

    Notes
    -----
    Every method keeps its colour in every panel. What to look for: the full model (eq. 3 with
    the ICA innovations of eq. 10) with an error no worse than its deterministic part and a
    higher mouth-aperture correlation than the trivial baselines.
    """
    metrics = [metrics] if isinstance(metrics, str) else list(metrics)
    if not metrics:
        raise InvalidSignalError("metrics is empty; name at least one column to plot.")
    _check_table(table, metrics, "table")
    if "method" in table.columns:
        names = [str(v) for v in table["method"]]
    else:
        names = [str(v) for v in table.index]
    values = {m: _numeric(table, m, "table") for m in metrics}
    n_methods = len(names)
    colors = [OKABE_ITO[i % len(OKABE_ITO)] for i in range(n_methods)]
    panel_w = max(2.6, 0.55 * n_methods + 1.0)
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(panel_w * len(metrics), 3.3))
        axes = fig.subplots(1, len(metrics), squeeze=False)
        pos = np.arange(n_methods)
        for ax, m in zip(axes[0], metrics, strict=True):
            v = values[m]
            heights = np.where(np.isfinite(v), v, 0.0)
            bars = ax.bar(pos, heights, color=colors, width=0.7, edgecolor="black", lw=0.4)
            labels = [f"{val:.3g}" if np.isfinite(val) else "n/a" for val in v]
            ax.bar_label(bars, labels=labels, padding=2, fontsize=7.5)
            ax.set_xticks(
                pos,
                names,
                rotation=30 if n_methods > 3 else 0,
                ha="right" if n_methods > 3 else "center",
            )
            ax.set_ylabel(_label(m))
            ax.set_title(_label(m).split(" (")[0])
            ax.axhline(0.0, color="black", lw=0.6)
            finite = heights[np.isfinite(v)]
            top = float(finite.max()) if finite.size else 1.0
            bottom = float(finite.min()) if finite.size else 0.0
            span = max(top, 0.0) - min(bottom, 0.0)
            span = span if span > 0 else 1.0
            ax.set_ylim(
                min(bottom, 0.0) - (0.12 * span if bottom < 0 else 0.0), max(top, 0.0) + 0.15 * span
            )
            ax.grid(True, axis="y", color="0.9", lw=0.6)
            ax.set_axisbelow(True)
        fig.suptitle(f"Evaluation metrics of {n_methods} method(s)")
        fig.tight_layout()
        _save(fig, path)


def _grid_axis(table: Any, col: str) -> tuple[NDArray[np.float64], list[str] | None]:
    """A grid column as positions: numbers as they are, text as sorted categories."""
    import pandas as pd

    if pd.api.types.is_numeric_dtype(table[col]):
        return _numeric(table, col, "table"), None
    cats = sorted({str(v) for v in table[col]})
    return np.asarray([cats.index(str(v)) for v in table[col]], np.float64), cats


def plot_sweep_heatmap(
    table: Any,
    path: PathLike,
    x: str = "n_det",
    y: str = "n_stoch",
    value: str = "rmse_px",
    chosen: tuple[int, int] | Mapping[Any, tuple[int, int]] | None = None,
    facet: str | None = None,
) -> None:
    """Heatmap of a validation metric over a 2-D grid of model orders, annotated cells.

    Parameters
    ----------
    table : pandas.DataFrame
        Long format: one row per sweep point with columns ``x``, ``y``, ``value`` (and
        ``facet``).
    path : str or os.PathLike
        Output figure (format from the suffix).
    x, y : str, default "n_det", "n_stoch"
        Grid columns for the horizontal and vertical axes (numbers, or text such as the
        speech features, shown as sorted categories).
    value : str, default "rmse_px"
        Metric shown as colour and printed in every cell (grid points without a row are grey).
    chosen : (x, y) tuple, or dict of facet value to (x, y), optional
        The automatically selected orders, framed with a red box (one tuple applies to every
        panel; a dict gives one per facet value).
    facet : str, optional
        Column with one panel per distinct value (e.g. ``"u_dim"``); all panels share one colour
        scale.

    Raises
    ------
    InvalidSignalError
        Missing or non-numeric columns, NaN/Inf in ``x`` / ``y``, or two rows for the same
        grid cell (add the column that distinguishes them as ``facet``, or aggregate first).

    Notes
    -----
    The best (smallest, or largest for a correlation column ``*corr*``) value of every panel
    is printed in bold. What to look for: a broad valley of low error around the chosen
    orders (well-posed order selection), rather than a minimum on the grid's edge.
    """
    import pandas as pd

    cols = [x, y, value] + ([facet] if facet is not None else [])
    if len(set(cols)) != len(cols):
        raise InvalidSignalError(f"x, y, value and facet must be distinct columns, got {cols}.")
    _check_table(table, cols, "table")
    X, x_cats = _grid_axis(table, x)
    Y, y_cats = _grid_axis(table, y)
    V = _numeric(table, value, "table")
    _finite(X, f"column {x!r}")
    _finite(Y, f"column {y!r}")
    higher_better = "corr" in value
    df = pd.DataFrame({"x": X, "y": Y, "v": V})
    df["f"] = table[facet].to_numpy() if facet is not None else 0
    dup = df.duplicated(subset=["f", "x", "y"], keep=False)
    if dup.any():
        r = df[dup].iloc[0]
        raise InvalidSignalError(
            f"table has {int(dup.sum())} rows sharing a grid cell (e.g. {x}={r['x']:g}, "
            f"{y}={r['y']:g}); pass the column that distinguishes them as facet, or aggregate "
            "the table (e.g. groupby + mean) before plotting."
        )
    facets = sorted(df["f"].unique().tolist()) if facet is not None else [0]
    xs = np.sort(df["x"].unique())
    ys = np.sort(df["y"].unique())
    finite_v = V[np.isfinite(V)]
    vmin = float(finite_v.min()) if finite_v.size else 0.0
    vmax = float(finite_v.max()) if finite_v.size else 1.0
    if vmax <= vmin:
        vmax = vmin + 1.0
    cmap = matplotlib.colormaps["viridis" if higher_better else "viridis_r"]
    cmap = cmap.with_extremes(bad="0.85")

    def fmt(v: float) -> str:
        return f"{v:.3g}" if np.isfinite(v) else "-"

    def tick(v: float, cats: list[str] | None = None) -> str:
        if cats is not None:
            return cats[int(v)]
        return str(int(v)) if float(v).is_integer() else f"{v:g}"

    n = len(facets)
    cell = 0.52
    pw = max(2.4, cell * xs.size + 1.0)
    ph = max(2.2, cell * ys.size + 0.9)
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(pw * n + 1.0, ph), layout="constrained")
        axes = fig.subplots(1, n, squeeze=False)
        im = None
        for ax, fv in zip(axes[0], facets, strict=True):
            sub = df[df["f"] == fv]
            grid = np.full((ys.size, xs.size), np.nan)
            ix = np.searchsorted(xs, sub["x"].to_numpy())
            iy = np.searchsorted(ys, sub["y"].to_numpy())
            grid[iy, ix] = sub["v"].to_numpy()
            im = ax.imshow(
                np.ma.masked_invalid(grid),
                origin="lower",
                cmap=cmap,
                vmin=vmin,
                vmax=vmax,
                aspect="auto",
                interpolation="nearest",
            )
            best = None
            if np.isfinite(grid).any():
                flat = np.where(np.isfinite(grid), grid, -np.inf if higher_better else np.inf)
                best = np.unravel_index(
                    int(np.argmax(flat) if higher_better else np.argmin(flat)), grid.shape
                )
            for (i, j), v in np.ndenumerate(grid):
                rgba = cmap((v - vmin) / (vmax - vmin)) if np.isfinite(v) else (0.85,) * 3
                lum = 0.299 * rgba[0] + 0.587 * rgba[1] + 0.114 * rgba[2]
                ax.text(
                    j,
                    i,
                    fmt(v),
                    ha="center",
                    va="center",
                    fontsize=7 if xs.size > 6 else 8,
                    color="black" if lum > 0.5 else "white",
                    fontweight="bold" if best == (i, j) else "normal",
                )
            ax.set_xticks(np.arange(xs.size), [tick(v, x_cats) for v in xs])
            ax.set_yticks(np.arange(ys.size), [tick(v, y_cats) for v in ys])
            ax.set_xlabel(_label(x))
            ax.set_ylabel(_label(y))
            for side in ("top", "right"):
                ax.spines[side].set_visible(True)
            ax.tick_params(length=0)
            title = (
                f"{_label(facet)} = {tick(fv) if isinstance(fv, numbers.Real) else fv}"
                if facet is not None
                else ""
            )
            pick = chosen.get(fv) if isinstance(chosen, Mapping) else chosen
            if pick is not None:
                try:
                    cx = float(x_cats.index(str(pick[0])) if x_cats else pick[0])
                    cy = float(y_cats.index(str(pick[1])) if y_cats else pick[1])
                except (TypeError, ValueError, IndexError) as exc:
                    raise InvalidSignalError(
                        f"chosen={pick!r} must be an ({x}, {y}) pair of numbers."
                    ) from exc
                jx = np.flatnonzero(np.isclose(xs, cx))
                jy = np.flatnonzero(np.isclose(ys, cy))
                if not (jx.size and jy.size):
                    raise InvalidSignalError(
                        f"chosen ({x}, {y}) = ({cx:g}, {cy:g}) is not on the grid of the table "
                        f"({x} in {[tick(v) for v in xs]}, {y} in {[tick(v) for v in ys]})."
                    )
                ax.add_patch(
                    Rectangle(
                        (jx[0] - 0.5, jy[0] - 0.5),
                        1.0,
                        1.0,
                        fill=False,
                        edgecolor="#E41A1C",
                        lw=2.4,
                        zorder=5,
                        clip_on=False,
                    )
                )
                note = f"red box: automatic ({tick(cx)}, {tick(cy)})"
                title = f"{title}\n{note}" if title else note
            if title:
                ax.set_title(title)
        cb = fig.colorbar(im, ax=axes[0].tolist(), shrink=0.9, pad=0.02)
        cb.set_label(_label(value))
        what = "higher is better" if higher_better else "lower is better"
        fig.suptitle(f"Validation {_label(value).split(' (')[0]} over the order grid ({what})")
        _save(fig, path)


# --------------------------------------------------------------------------------------
# scores of sampled motion: calibration, spectra, differences from the paper's model
# --------------------------------------------------------------------------------------
def plot_pit_histograms(counts: Mapping[str, ArrayLike], path: PathLike) -> None:
    """PIT histograms of the sampled methods, one panel each (calibration).

    Parameters
    ----------
    counts : dict of str to array_like of shape (K,)
        Counts of the probability integral transform of every scored coordinate in ``K``
        equal bins of [0, 1] (:func:`facedyn.scores.pit_histogram`), per method.
    path : str or os.PathLike

    Raises
    ------
    InvalidSignalError
        No method, or counts that are not 1-D non-negative with a positive total.

    Notes
    -----
    Bars are densities (1 = uniform, the dashed line). What to look for: a flat histogram
    (calibrated); a U shape means the samples spread too little (under-dispersed), a hump too
    much, a slope a bias. The title of each panel gives the total-variation distance from
    uniform (:func:`facedyn.scores.pit_deviation`).
    """
    from facedyn.scores import pit_deviation

    if not counts:
        raise InvalidSignalError("counts is empty: no sampled method to draw.")
    items = []
    for name, c in counts.items():
        arr = _as_array(c, f"counts[{name!r}]")
        if arr.ndim != 1 or arr.size < 2 or np.any(arr < 0) or arr.sum() <= 0:
            raise InvalidSignalError(
                f"counts[{name!r}] must be non-negative bin counts of shape (K >= 2,) with a "
                f"positive total, got shape {arr.shape}."
            )
        items.append((str(name), arr))
    n = len(items)
    cols = min(4, n)
    rows = math.ceil(n / cols)
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(2.5 * cols + 0.4, 2.1 * rows + 0.6), layout="constrained")
        axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).reshape(-1)
        for i, (name, c) in enumerate(items):
            ax = axes[i]
            k = c.size
            dens = c / c.sum() * k
            ax.bar(
                (np.arange(k) + 0.5) / k,
                dens,
                width=1.0 / k,
                color=OKABE_ITO[i % 8],
                edgecolor="black",
                lw=0.4,
            )
            ax.axhline(1.0, color="black", ls="--", lw=0.8)
            ax.set_xlim(0, 1)
            ax.set_ylim(0, max(2.0, float(dens.max()) * 1.1))
            ax.set_title(f"{name}\nTV from uniform {pit_deviation(c):.3f}", fontsize=8.5)
            ax.set_xlabel("PIT")
            if i % cols == 0:
                ax.set_ylabel("density")
        for ax in axes[n:]:
            ax.set_axis_off()
        fig.suptitle("Calibration: PIT of the truth among the samples (flat = calibrated)")
        _save(fig, path)


def plot_spectra(
    freqs: Mapping[str, ArrayLike], psd: Mapping[str, Mapping[str, ArrayLike]], path: PathLike
) -> None:
    """Power spectra of the lip aperture and of the point velocities, truth against methods.

    Parameters
    ----------
    freqs : dict with keys "aperture", "velocity" of array_like of shape (F,)
        Frequencies in Hz.
    psd : dict with keys "aperture", "velocity" of dict of str to array_like of shape (F,)
        Per method (``truth`` drawn in black), e.g. averaged over the test clips.
    path : str or os.PathLike

    Notes
    -----
    Log-log axes without the DC bin; a method drawn as NaN (e.g. the mean shape, whose
    aperture never moves) is left out. What to look for: the sampled motion following the
    truth's spectrum at high frequencies, where the conditional mean (the deterministic part)
    falls below it.
    """
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(10.0, 3.8), layout="constrained")
        axes = fig.subplots(1, 2)
        for ax, kind, title in zip(
            axes,
            ("aperture", "velocity"),
            ("lip aperture (px$^2$/Hz)", "point velocity ((px/frame)$^2$/Hz)"),
            strict=True,
        ):
            f = _as_array(freqs.get(kind, []), f"freqs[{kind!r}]").reshape(-1)
            by = psd.get(kind, {})
            drawn = 0
            for i, (name, p) in enumerate(sorted(by.items(), key=lambda kv: kv[0] != "truth")):
                v = _as_array(p, f"psd[{kind!r}][{name!r}]").reshape(-1)
                if (
                    v.size != f.size
                    or v.size < 2
                    or not np.all(np.isfinite(v[1:]))
                    or np.any(v[1:] <= 0)
                ):
                    continue
                style = (
                    {"color": "black", "lw": 2.0}
                    if name == "truth"
                    else {
                        "color": OKABE_ITO[i % 8],
                        "ls": _LINESTYLES[i % len(_LINESTYLES)],
                        "lw": 1.1,
                    }
                )
                ax.loglog(f[1:], v[1:], label=name, **style)
                drawn += 1
            ax.set_xlabel("frequency (Hz)")
            ax.set_title(title)
            ax.grid(True, which="both", color="0.92", lw=0.5)
            if drawn:
                ax.legend(fontsize=6.5, ncol=2)
        fig.suptitle("Power spectra, truth against the methods (mean over the test clips)")
        _save(fig, path)


#: Metrics of the score-difference figure, in panel order.
SCORE_PANELS = (
    "energy_score",
    "variogram_score",
    "rmse_px",
    "aperture_corr",
    "lsd_aperture_db",
    "lsd_velocity_db",
    "w1_velocity_px",
    "kurtosis_gap",
)


def plot_score_differences(
    table: Any, path: PathLike, metrics: Sequence[str] = SCORE_PANELS
) -> None:
    """Difference of every method from the paper's model with its 95 % bootstrap interval.

    Parameters
    ----------
    table : pandas.DataFrame
        Long comparison table (:func:`facedyn.bootstrap.compare_methods`): ``method``,
        ``metric``, ``diff``, ``diff_low``, ``diff_high``, ``sense``.
    path : str or os.PathLike
    metrics : sequence of str
        One panel each (those absent from the table are skipped).

    Notes
    -----
    A point right of 0 means the method's value is larger than the paper's model's; for a
    loss (the title says "lower is better") that is the model winning. An interval crossing 0
    is a tie.
    """
    _check_table(table, ("method", "metric", "diff", "diff_low", "diff_high", "sense"), "table")
    metrics = [m for m in metrics if (table["metric"] == m).any()]
    if not metrics:
        raise InvalidSignalError("table has none of the metrics to draw.")
    cols = min(4, len(metrics))
    rows = math.ceil(len(metrics) / cols)
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(3.2 * cols + 0.6, 3.4 * rows + 0.4), layout="constrained")
        axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False)).reshape(-1)
        for ax, m in zip(axes, metrics, strict=False):
            sub = table[(table["metric"] == m) & np.isfinite(_numeric(table, "diff", "table"))]
            y = np.arange(len(sub))
            d = sub["diff"].to_numpy(float)
            lo = d - sub["diff_low"].to_numpy(float)
            hi = sub["diff_high"].to_numpy(float) - d
            err = np.nan_to_num(np.vstack([lo, hi]))
            ax.errorbar(
                d, y, xerr=err, fmt="o", ms=3.5, color=OKABE_ITO[0], ecolor="0.3", capsize=2, lw=0.9
            )
            ax.axvline(0.0, color="black", lw=0.8)
            ax.set_yticks(y, [str(v) for v in sub["method"]], fontsize=7)
            ax.invert_yaxis()
            sense = str(sub["sense"].iloc[0]) if len(sub) else ""
            what = {"lower": "lower is better", "higher": "higher is better"}.get(
                sense, f"closer to {sense} is better"
            )
            ax.set_title(f"{_label(m)}\n({what})", fontsize=8.5)
            ax.set_xlabel("method - full")
            ax.grid(True, axis="x", color="0.9", lw=0.6)
        for ax in axes[len(metrics) :]:
            ax.set_axis_off()
        fig.suptitle("Every method against the paper's model (95 % paired-bootstrap intervals)")
        _save(fig, path)


#: Metrics drawn by :func:`plot_dataset_summary` when present (one panel each).
SUMMARY_METRICS = ("rmse_px", "energy_score", "aperture_corr", "velocity_error_px")


def plot_dataset_summary(
    summary: Any,
    path: PathLike,
    metrics: Sequence[str] = SUMMARY_METRICS,
    across: str = "all",
) -> None:
    """Every method on every dataset and over datasets, one panel per metric.

    Parameters
    ----------
    summary : pandas.DataFrame
        :func:`facedyn.summary.across_datasets`: columns ``dataset``, ``method``, ``metric``,
        ``value``, ``value_low``, ``value_high``; the rows with ``dataset == across`` hold
        the mean over datasets and its interval.
    path : str or os.PathLike
        Output figure (format from the suffix).
    metrics : sequence of str
        Metrics to draw, those present in ``summary`` (at least one must be).
    across : str, default "all"
        The ``dataset`` value of the rows over datasets.

    Raises
    ------
    InvalidSignalError
        ``summary`` is not a non-empty table with those columns, or holds none of ``metrics``.

    Notes
    -----
    Each dataset is a coloured dot with its 95 % bootstrap interval over its test units,
    side by side per method; the black bar is the mean over datasets with its 95 % t interval
    over datasets (missing with one dataset). A method whose black bar overlaps the paper's
    model's (``full``) is not distinguishable from it across speakers.
    """
    cols = ("dataset", "method", "metric", "value", "value_low", "value_high")
    _check_table(summary, cols, "summary")
    present = list(dict.fromkeys(summary["metric"]))
    chosen = [m for m in metrics if m in present]
    if not chosen:
        raise InvalidSignalError(
            f"summary holds none of the metrics {list(metrics)}; it has {present}."
        )
    table = summary[summary["method"] != "truth"]
    names = [d for d in dict.fromkeys(table["dataset"]) if d != across]
    methods = list(dict.fromkeys(table["method"]))
    n = len(names)
    width = 0.7
    offsets = (np.arange(n) - (n - 1) / 2) * (width / max(n, 1)) if n else np.zeros(0)
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=(max(4.0, 0.6 * len(methods) + 1.5), 2.4 * len(chosen) + 0.6))
        axes = fig.subplots(len(chosen), 1, squeeze=False)[:, 0]
        pos = np.arange(len(methods))
        for ax, metric in zip(axes, chosen, strict=True):
            t = table[table["metric"] == metric]
            for k, name in enumerate(names):
                g = t[t["dataset"] == name].set_index("method").reindex(methods)
                v, lo, hi = (_numeric(g, c, "summary") for c in cols[3:])
                err = np.vstack([v - lo, hi - v])
                err = np.where(np.isfinite(err), err, 0.0)
                ax.errorbar(
                    pos + offsets[k], v, yerr=err, fmt="o", ms=3.5, lw=0.8, capsize=1.5,
                    color=OKABE_ITO[k % (len(OKABE_ITO) - 1)], label=name,
                )  # fmt: skip
            g = t[t["dataset"] == across].set_index("method").reindex(methods)
            v, lo, hi = (_numeric(g, c, "summary") for c in cols[3:])
            ok = np.isfinite(lo) & np.isfinite(hi)
            ax.hlines(v, pos - width / 2, pos + width / 2, color="black", lw=1.4, label="mean")
            band = {"color": "black", "lw": 3.0, "alpha": 0.35, "label": "95 % over datasets"}
            ax.vlines(pos[ok], lo[ok], hi[ok], **band)
            ax.set_xticks(pos, methods, rotation=30, ha="right")
            ax.set_ylabel(_label(metric))
            ax.grid(True, axis="y", color="0.9", lw=0.6)
            ax.set_axisbelow(True)
        axes[0].legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), frameon=False)
        fig.suptitle(f"{len(methods)} methods on {n} dataset(s): dots per dataset, bar = mean")
        fig.tight_layout()
        _save(fig, path)
