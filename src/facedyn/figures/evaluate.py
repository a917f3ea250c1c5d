"""Figures of the cross-validation (section 6): metric bars, PIT histograms, spectra, paired
score differences and the summary across datasets.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import matplotlib
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from facedyn.errors import InvalidSignalError
from facedyn.figures._style import (
    _LINESTYLES,
    _STYLE,
    OKABE_ITO,
    PathLike,
    _as_array,
    _check_table,
    _label,
    _numeric,
    _save,
)

__all__ = [
    "plot_dataset_summary",
    "plot_metrics_bars",
    "plot_pit_histograms",
    "plot_score_differences",
    "plot_spectra",
]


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


# --------------------------------------------------------------------------------------
# scores of sampled motion: calibration, spectra, differences from the paper's model
# --------------------------------------------------------------------------------------
def plot_pit_histograms(counts: Mapping[str, ArrayLike], path: PathLike) -> None:
    """PIT histograms of the sampled methods, one panel each (calibration).

    Parameters
    ----------
    counts : dict of str to array_like of shape (K,)
        Counts of the probability integral transform of every scored coordinate in ``K``
        equal bins of [0, 1] (:func:`facedyn.evaluate.scores.pit_histogram`), per method.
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
    uniform (:func:`facedyn.evaluate.scores.pit_deviation`).
    """
    from facedyn.evaluate.scores import pit_deviation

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
        Long comparison table (:func:`facedyn.evaluate.bootstrap.compare_methods`): ``method``,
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
        :func:`facedyn.evaluate.summary.across_datasets`: columns ``dataset``, ``method``,
        ``metric``,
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
