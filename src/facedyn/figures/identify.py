"""Figures of the identified model: the innovations' histograms of Fig. 1 (section 4.2).

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, ECCV 2004, Fig. 1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from facedyn._validation import int_in_range
from facedyn.errors import InvalidSignalError, NotFittedError
from facedyn.figures._style import _STYLE, OKABE_ITO, PathLike, _finite, _save

__all__ = [
    "plot_innovation_histograms",
    "typical_component",
]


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
    ica : facedyn.identify.ica.DynamicICA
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
    ica : facedyn.identify.ica.DynamicICA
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
    comp = (
        typical_component(ica)
        if component is None
        else int_in_range(component, "component", 0, k - 1)
    )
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
