"""The methods compared across datasets (speakers): one table from each dataset's metrics.tsv.

Each dataset's ``metrics.tsv`` (:func:`facedyn.evaluate.bootstrap.compare_methods`) holds, per
method
and metric, the mean over that dataset's test units with its paired-bootstrap interval and
the difference from the paper's model. Across datasets the unit is the dataset: the mean of
the per-dataset values with a Student-t 95 % interval over datasets, the mean difference from
the reference with its interval, and in how many datasets the reference was better, tied or
worse (each dataset's own reading). With one dataset the across-dataset intervals are
undefined (NaN), never invented.

References
----------
B. Efron, R. J. Tibshirani, An Introduction to the Bootstrap, Chapman & Hall, 1993 (the
per-dataset intervals). W. S. Gosset ("Student"), "The probable error of a mean",
Biometrika 6(1), 1908 (the interval over datasets).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from facedyn.errors import InvalidSignalError
from facedyn.evaluate.bootstrap import READINGS, SENSE, TRUTH

__all__ = ["ACROSS", "COLUMNS", "across_datasets", "read_dataset_tables"]

#: The ``dataset`` value of the rows that summarise every dataset.
ACROSS = "all"
#: Columns of the summary table.
COLUMNS = (
    "dataset",
    "method",
    "metric",
    "sense",
    "datasets",
    "test_clips",
    "value",
    "value_low",
    "value_high",
    "reference_value",
    "diff",
    "diff_low",
    "diff_high",
    "reference_wins",
    "reading",
    "reference_better",
    "ties",
    "reference_worse",
    "interval",
)
#: What the interval of a row is over.
INTERVALS = {"dataset": "bootstrap over test units", ACROSS: "t over datasets"}
_NEEDED = ("method", "metric", "value", "value_low", "value_high", "reference_value", "diff")


def read_dataset_tables(
    tables: Sequence[str | os.PathLike[str]], names: Sequence[str]
) -> pd.DataFrame:
    """The datasets' ``metrics.tsv`` tables stacked, with a ``dataset`` column first.

    Raises
    ------
    InvalidSignalError
        The lists differ in length, a name repeats, or a table lacks a needed column (the
        file is named).
    """
    if len(tables) != len(names) or not names:
        raise InvalidSignalError(
            f"need one metrics table per dataset name, got {len(tables)} tables for "
            f"{len(names)} names."
        )
    if len(set(names)) != len(names):
        raise InvalidSignalError(f"dataset names repeat: {list(names)}.")
    frames = []
    for path, name in zip(tables, names, strict=True):
        df = pd.read_csv(path, sep="\t", keep_default_na=False, na_values=["nan", ""])
        missing = [c for c in _NEEDED if c not in df.columns]
        if missing:
            raise InvalidSignalError(
                f"{path} is not a dataset's metrics.tsv (missing column(s) "
                f"{', '.join(missing)}); rerun rule metrics_summary for dataset {name}."
            )
        df.insert(0, "dataset", name)
        frames.append(df)
    return pd.concat(frames, ignore_index=True)


def _t_interval(x: NDArray[np.float64], level: float) -> tuple[float, float, float]:
    """Mean and Student-t interval of the finite values (NaN interval below two).

    The quantile is scipy.special's ``stdtrit``, which is what ``scipy.stats.t.ppf`` returns,
    without importing scipy.stats (0.6 s of the job that writes the table across datasets)."""
    from scipy.special import stdtrit

    x = x[np.isfinite(x)]
    if x.size == 0:
        return math.nan, math.nan, math.nan
    m = float(x.mean())
    if x.size < 2:
        return m, math.nan, math.nan
    half = float(stdtrit(x.size - 1, 0.5 + level / 2) * x.std(ddof=1) / math.sqrt(x.size))
    return m, m - half, m + half


def _loss_gap(rows: pd.DataFrame, metric: str, truth: pd.Series | None) -> NDArray[np.float64]:
    """Per dataset: the method's loss minus the reference's (> 0: the reference is better)."""
    v = rows["value"].to_numpy(np.float64)
    r = rows["reference_value"].to_numpy(np.float64)
    sense = SENSE.get(metric)
    if sense == "higher":
        return r - v
    if sense == TRUTH:
        if truth is None:
            return np.full(v.shape, math.nan)
        t = rows["dataset"].map(truth).to_numpy(np.float64)
        return np.abs(v - t) - np.abs(r - t)
    if isinstance(sense, float):
        return np.abs(v - sense) - np.abs(r - sense)
    return v - r


def across_datasets(
    table: pd.DataFrame, reference: str = "full", level: float = 0.95
) -> pd.DataFrame:
    """Every method against ``reference`` over datasets, and each dataset's own rows.

    Parameters
    ----------
    table : pandas.DataFrame
        :func:`read_dataset_tables`: the datasets' comparison tables with a ``dataset`` column.
    reference : str, default "full"
        The paper's model, as in each dataset's table.
    level : float, default 0.95
        Of the intervals over datasets.

    Returns
    -------
    pandas.DataFrame
        :data:`COLUMNS`. First the rows with ``dataset`` = :data:`ACROSS`, one per (method,
        metric) in the order met: ``value`` is the mean over datasets of the per-dataset
        means and ``value_low``/``value_high`` its t interval over datasets; ``diff`` the mean
        of the per-dataset differences from the reference with its interval;
        ``reference_wins`` the fraction of datasets in which the reference has the lower loss;
        ``reading`` from the interval of the per-dataset loss gaps (:data:`READINGS`; empty
        with fewer than two datasets); ``reference_better``, ``ties``, ``reference_worse`` the
        datasets' own readings counted. Then every dataset's rows as they are in its table
        (intervals over its test units; the counts are 1 or 0).
    """
    if not 0 < level < 1:
        raise InvalidSignalError(f"level must lie in (0, 1), got {level}.")
    datasets = list(dict.fromkeys(table["dataset"]))
    per = table.copy()
    if "reading" not in per.columns:
        per["reading"] = ""
    per["reading"] = per["reading"].fillna("").astype(str)
    for col in ("sense", "test_clips", "reference_wins", "diff_low", "diff_high"):
        if col not in per.columns:
            per[col] = math.nan
    rows = []
    for (method, metric), g in per.groupby(["method", "metric"], sort=False):
        truth = None
        if SENSE.get(metric) == TRUTH:
            t = per[(per["method"] == TRUTH) & (per["metric"] == metric)]
            truth = t.set_index("dataset")["value"] if not t.empty else None
        value = _t_interval(g["value"].to_numpy(np.float64), level)
        row = {
            "dataset": ACROSS,
            "method": method,
            "metric": metric,
            "sense": g["sense"].iloc[0],
            "datasets": int(np.isfinite(g["value"].to_numpy(np.float64)).sum()),
            "test_clips": int(np.nansum(g["test_clips"].to_numpy(np.float64))),
            "value": value[0],
            "value_low": value[1],
            "value_high": value[2],
            "reference_value": float(np.nanmean(g["reference_value"].to_numpy(np.float64)))
            if np.isfinite(g["reference_value"].to_numpy(np.float64)).any()
            else math.nan,
            "diff": math.nan,
            "diff_low": math.nan,
            "diff_high": math.nan,
            "reference_wins": math.nan,
            "reading": "",
            "reference_better": int((g["reading"] == READINGS[0]).sum()),
            "ties": int((g["reading"] == READINGS[1]).sum()),
            "reference_worse": int((g["reading"] == READINGS[2]).sum()),
            "interval": INTERVALS[ACROSS],
        }
        if method != reference:
            d = _t_interval(g["diff"].to_numpy(np.float64), level)
            row.update(diff=d[0], diff_low=d[1], diff_high=d[2])
            gap = _loss_gap(g, metric, truth)
            ok = np.isfinite(gap)
            if ok.any():
                row["reference_wins"] = float(np.mean(gap[ok] > 0))
            _, lo, hi = _t_interval(gap, level)
            if math.isfinite(lo):
                row["reading"] = READINGS[0] if lo > 0 else READINGS[2] if hi < 0 else READINGS[1]
        rows.append(row)
    across = pd.DataFrame(rows, columns=list(COLUMNS))
    own = per.assign(
        datasets=np.isfinite(per["value"].to_numpy(np.float64)).astype(np.int64),
        reference_better=(per["reading"] == READINGS[0]).astype(np.int64),
        ties=(per["reading"] == READINGS[1]).astype(np.int64),
        reference_worse=(per["reading"] == READINGS[2]).astype(np.int64),
        interval=INTERVALS["dataset"],
    )
    own["dataset"] = pd.Categorical(own["dataset"], categories=datasets, ordered=True)
    own = own.sort_values("dataset", kind="stable").astype({"dataset": str})
    return pd.concat([across, own[list(COLUMNS)]], ignore_index=True)
