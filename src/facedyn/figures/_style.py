"""The one style of every figure (Okabe-Ito palette, sizes in inches), the checks of figure
inputs, and :func:`save_figure`, which makes reruns byte-identical.

References
----------
M. Okabe, K. Ito, "Color Universal Design (CUD): how to make figures and presentations that
are friendly to colorblind people", 2008.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import matplotlib
import numpy as np
from cycler import cycler
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from facedyn._atomic import atomic_path
from facedyn._validation import as_array, check_finite
from facedyn.errors import InvalidSignalError

__all__ = [
    "save_figure",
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
    "aperture_corr": "mouth-aperture correlation",
    "velocity_error_px": "velocity error (px/frame)",
    "energy_score": "energy score (px)",
    "rmse_motion_px": "RMS error of the motion about each clip's mean (px)",
    "energy_score_motion": "energy score of the motion about each clip's mean (px)",
    "n_det": "deterministic order $n_d$",
    "n_stoch": "stochastic order $n_s$",
    "u_dim": "speech inputs $m$",
}


def _label(name: str) -> str:
    return _LABELS.get(name, name.replace("_", " "))


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------
_PLOT_FIX = "remove or interpolate the bad values before plotting"


def _finite(arr: NDArray[Any], what: str) -> None:
    check_finite(arr, what, fix=_PLOT_FIX)


def _as_array(x: ArrayLike, what: str) -> NDArray[np.float64]:
    return as_array(x, what, None, finite=False)


def _as_points(x: ArrayLike, what: str, n_points: int | None = None) -> NDArray[np.float64]:
    """Validate finite points of shape (l, 2)."""
    arr = as_array(x, what, ("n_points", 2), layout="with (x, y) pixel columns", finite=False)
    if n_points is not None and arr.shape[0] != n_points:
        raise InvalidSignalError(
            f"{what} has {arr.shape[0]} points but the other point set has {n_points}; pass "
            "the same points (same order) for both."
        )
    _finite(arr, what)
    return arr


def _as_trajectories(x: ArrayLike, what: str) -> NDArray[np.float64]:
    """Validate finite point trajectories of shape (T, l, 2)."""
    shape = ("n_frames", "n_points", 2)
    return as_array(x, what, shape, layout="with time on axis 0", nan_fix=_PLOT_FIX)


def _as_series(
    x: ArrayLike, what: str, n: int | None = None, gaps: bool = False
) -> NDArray[np.float64]:
    """Validate a finite 1-D series (of length ``n`` if given; NaN allowed with ``gaps``, as
    long as some value is finite)."""
    fix = "average the channels first" if np.ndim(x) == 2 else ""
    arr = as_array(x, what, ("n_samples",), finite=False, fix=fix)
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
