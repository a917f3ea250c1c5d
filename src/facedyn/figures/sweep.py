"""Figures of the order sweep: metrics over the grid of state orders and speech dimensions."""

from __future__ import annotations

import numbers
from collections.abc import Mapping
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from numpy.typing import NDArray

from facedyn.errors import InvalidSignalError
from facedyn.figures._style import _STYLE, PathLike, _check_table, _finite, _label, _numeric, _save

__all__ = [
    "plot_sweep_heatmap",
]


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
