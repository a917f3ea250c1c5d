"""Uncertainty of every comparison: paired bootstrap over test clips or time blocks.

With 10-40 test clips a difference of a few hundredths of a pixel is probably noise. Every
method is compared with the paper's model (``full``) metric by metric, *paired*: both are
scored on the same units (test clips of a split into clips, blocks of the test part for the
paper's half split, :func:`facedyn.evaluate.protocol.half_split_units`), and the units are resampled
with replacement, the same resamples for every method and metric (one fixed seed), so reruns
give identical intervals.

For each method and metric the table holds the method's mean over units with its 95 %
interval, the difference ``method - full`` with its 95 % percentile interval, and the fraction
of resamples in which ``full`` is the better of the two. A difference whose interval contains
0 is a tie (:data:`READINGS`).

References
----------
B. Efron, R. J. Tibshirani, An Introduction to the Bootstrap, Chapman & Hall, 1993 (chapter 13,
percentile intervals; chapter 15, paired comparisons). H. R. Kuensch, "The jackknife and the
bootstrap for general stationary observations", Annals of Statistics 17(3), 1989 (blocks).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from facedyn.errors import InvalidSignalError
from facedyn.evaluate.params import EvaluateParams

__all__ = ["READINGS", "REPORTED", "SENSE", "TRUTH", "PairedBootstrap", "compare_methods", "loss"]

#: How each compared metric is judged: lower or higher is better, a target value (coverage:
#: the distance ``|value - target|`` is compared), or ``"truth"``: the distance from the
#: tracked truth's own value on the same unit (the audio-visual offset and the peak
#: audio-visual correlation have no better direction of their own; the truth's are what a
#: synthesis should reproduce, as ``kurtosis_gap`` does for ``increment_kurtosis``). The other
#: columns of :data:`facedyn.evaluate.protocol.COLUMNS` are counts (``samples``,
#: ``scored_frames``), the
#: same quantity in other units (``av_offset_frames``), compared through a gap
#: (``increment_kurtosis``), or a description of the samples rather than a score
#: (``diversity_px``: zero for every deterministic method); they are reported, not compared.
SENSE: dict[str, str | float] = {
    "rmse_px": "lower",
    "rmse_norm": "lower",
    "rmse_motion_px": "lower",
    "lmd_px": "lower",
    "lve_px2": "lower",
    "velocity_error_px": "lower",
    "energy_score": "lower",
    "energy_score_motion": "lower",
    "variogram_score": "lower",
    "coverage_50": 0.5,
    "coverage_90": 0.9,
    "pit_deviation": "lower",
    "aperture_corr": "higher",
    "aperture_corr_landmarks": "higher",
    "lsd_aperture_db": "lower",
    "lsd_velocity_db": "lower",
    "w1_velocity_px": "lower",
    "kurtosis_gap": "lower",
    "av_offset_ms": "truth",
    "av_peak_corr": "truth",
}
#: The method whose per-unit values the ``"truth"`` metrics are measured from.
TRUTH = "truth"
#: Columns of the evaluation that are reported but not compared (see :data:`SENSE`).
REPORTED = ("samples", "scored_frames", "increment_kurtosis", "av_offset_frames", "diversity_px")
#: Columns of the table of :func:`compare_methods`.
_COLUMNS = (
    "method",
    "metric",
    "sense",
    "units",
    "value",
    "value_low",
    "value_high",
    "reference_value",
    "diff",
    "diff_low",
    "diff_high",
    "reference_wins",
    "reading",
)
#: What a comparison with the reference says.
READINGS = ("reference better", "tie", "reference worse")


def loss(metric: str, values: ArrayLike, truth: ArrayLike | None = None) -> NDArray[np.float64]:
    """Values of ``metric`` as a loss (lower is better): ``-v`` for "higher", ``|v - target|``
    for a target, ``|v - truth|`` for "truth" (``truth``: the truth's values on the same
    units), ``v`` otherwise.

    Raises
    ------
    InvalidSignalError
        ``metric`` is judged against the truth and ``truth`` is not given.
    """
    v = np.asarray(values, dtype=np.float64)
    sense = SENSE[metric]
    if sense == "higher":
        return -v
    if sense == TRUTH:
        if truth is None:
            raise InvalidSignalError(
                f"{metric} is judged by its distance from the truth's value on the same unit; "
                "pass the truth's values (the 'truth' rows of the units table)."
            )
        return np.abs(v - np.asarray(truth, dtype=np.float64))
    if isinstance(sense, float):
        return np.abs(v - sense)
    return v


@dataclass(frozen=True)
class _Interval:
    point: float
    low: float
    high: float
    draws: NDArray[np.float64]


class PairedBootstrap:
    """Resamples of a fixed list of units, shared by every statistic.

    Parameters
    ----------
    n_units : int
    n_resamples : int, default ``EvaluateParams.bootstrap``
    seed : int, default ``EvaluateParams.bootstrap_seed``
    level : float, default 0.95

    Notes
    -----
    Resample ``r`` draws ``n_units`` units with replacement; ``counts_[r, i]`` is how often
    unit ``i`` was drawn. A statistic over units with missing values (NaN) uses, in each
    resample, the drawn units where it is defined (for a difference: where both are).
    """

    def __init__(
        self,
        n_units: int,
        n_resamples: int = EvaluateParams.bootstrap,
        seed: int = EvaluateParams.bootstrap_seed,
        level: float = 0.95,
    ) -> None:
        if n_units < 1 or n_resamples < 1 or not 0 < level < 1:
            raise InvalidSignalError(
                f"bootstrap needs >= 1 unit and resample and a level in (0, 1), got "
                f"{n_units}, {n_resamples}, {level}."
            )
        rng = np.random.default_rng(int(seed))
        idx = rng.integers(0, n_units, size=(int(n_resamples), int(n_units)))
        self.counts_ = np.stack([np.bincount(r, minlength=n_units) for r in idx]).astype(float)
        self.level = float(level)
        self.n_units = int(n_units)

    def _means(self, x: NDArray[np.float64], ok: NDArray[np.bool_]) -> NDArray[np.float64]:
        w = self.counts_ * ok[None]
        n = w.sum(axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(n > 0, w @ np.where(ok, x, 0.0) / n, np.nan)

    def _interval(self, point: float, draws: NDArray[np.float64], n_ok: int) -> _Interval:
        if n_ok < 2 or not np.isfinite(draws).any():
            return _Interval(point, math.nan, math.nan, draws)
        a = (1.0 - self.level) / 2.0
        lo, hi = np.nanquantile(draws, [a, 1.0 - a])
        return _Interval(point, float(lo), float(hi), draws)

    def mean(self, x: ArrayLike) -> _Interval:
        """Mean over the units where ``x`` is finite, with its percentile interval."""
        v = np.asarray(x, dtype=np.float64)
        ok = np.isfinite(v)
        point = float(v[ok].mean()) if ok.any() else math.nan
        return self._interval(point, self._means(v, ok), int(ok.sum()))

    def diff(self, x: ArrayLike, y: ArrayLike) -> _Interval:
        """``mean(x) - mean(y)`` over the units where both are finite (paired)."""
        a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        ok = np.isfinite(a) & np.isfinite(b)
        point = float((a[ok] - b[ok]).mean()) if ok.any() else math.nan
        return self._interval(point, self._means(a - b, ok), int(ok.sum()))

    def ratio(self, x: ArrayLike, y: ArrayLike) -> _Interval:
        """``mean(x) / mean(y)`` over the units where both are finite (paired)."""
        a, b = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
        ok = np.isfinite(a) & np.isfinite(b)
        point = float(a[ok].mean() / b[ok].mean()) if ok.any() else math.nan
        with np.errstate(invalid="ignore", divide="ignore"):
            draws = self._means(a, ok) / self._means(b, ok)
        return self._interval(point, draws, int(ok.sum()))


def compare_methods(
    units: pd.DataFrame,
    reference: str = "full",
    metrics: Sequence[str] | None = None,
    n_resamples: int = EvaluateParams.bootstrap,
    seed: int = EvaluateParams.bootstrap_seed,
    level: float = 0.95,
) -> pd.DataFrame:
    """Every method against ``reference``, metric by metric, by a paired bootstrap over units.

    Parameters
    ----------
    units : pandas.DataFrame
        One row per (unit, method): a ``unit`` key column (any hashable, e.g. ``clip/block``),
        ``method``, and the metric columns.
    reference : str, default "full"
        The method every other one is compared with (the paper's model).
    metrics : sequence of str, optional
        Metric columns (default: every column of :data:`SENSE` present).
    n_resamples, seed, level
        Of :class:`PairedBootstrap`.

    Returns
    -------
    pandas.DataFrame
        Long format, one row per (method, metric) in the order of the input: ``method``,
        ``metric``, ``sense``, ``units`` (where the method's value is defined), ``value``,
        ``value_low``, ``value_high`` (its mean over units and interval), ``reference_value``,
        ``diff`` = ``value - reference_value`` over the paired units with ``diff_low``,
        ``diff_high``, ``reference_wins`` (fraction of resamples in which the reference is
        better; for a target metric "better" is closer to the target, for a "truth" metric
        closer to the truth's value on the same unit) and ``reading``
        (:data:`READINGS`; a difference whose interval contains 0 is a tie). The reference's
        own rows carry its value and interval, no difference.
    """
    if "unit" not in units.columns or "method" not in units.columns:
        raise InvalidSignalError("units needs 'unit' and 'method' columns (one row per pair).")
    keys = list(dict.fromkeys(units["unit"]))
    methods = list(dict.fromkeys(units["method"]))
    # a metric judged against the truth is compared only where the truth was scored
    metrics = [
        m
        for m in (metrics or SENSE)
        if m in units.columns and (SENSE[m] != TRUTH or TRUTH in methods)
    ]
    if reference not in methods:
        raise InvalidSignalError(
            f"the reference method {reference!r} is not in the table (methods: {methods})."
        )
    boot = PairedBootstrap(len(keys), n_resamples, seed, level)
    wide = {m: units[units["method"] == m].set_index("unit").reindex(keys) for m in methods}
    rows = []
    for method in methods:
        for metric in metrics:
            v = wide[method][metric].to_numpy(dtype=np.float64, na_value=np.nan)
            r = wide[reference][metric].to_numpy(dtype=np.float64, na_value=np.nan)
            truth = None
            if SENSE[metric] == TRUTH:
                truth = wide[TRUTH][metric].to_numpy(dtype=np.float64, na_value=np.nan)
            val = boot.mean(v)
            ref = boot.mean(r)
            row = {
                "method": method,
                "metric": metric,
                "sense": str(SENSE[metric]),
                "units": int(np.isfinite(v).sum()),
                "value": val.point,
                "value_low": val.low,
                "value_high": val.high,
                "reference_value": ref.point,
                "diff": math.nan,
                "diff_low": math.nan,
                "diff_high": math.nan,
                "reference_wins": math.nan,
                "reading": "",
            }
            if method != reference:
                d = boot.diff(v, r)
                lv, lr = loss(metric, v, truth), loss(metric, r, truth)
                dl = boot.diff(lv, lr)  # > 0: the reference has the lower loss
                row.update(diff=d.point, diff_low=d.low, diff_high=d.high)
                if np.isfinite(dl.draws).any() and math.isfinite(dl.low):
                    row["reference_wins"] = float(np.nanmean(dl.draws > 0))
                    if dl.low > 0:
                        row["reading"] = READINGS[0]
                    elif dl.high < 0:
                        row["reading"] = READINGS[2]
                    else:
                        row["reading"] = READINGS[1]
            rows.append(row)
    return pd.DataFrame(rows, columns=list(_COLUMNS))
