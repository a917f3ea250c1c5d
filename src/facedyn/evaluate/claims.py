"""The paper's claims, and the project's goals, as measured true/false statements.

Each statement is checked on one dataset's test units with the numbers that decide it:

- the paper's claims (section 4.2 and 6): the innovations are non-Gaussian; samples with the
  ICA innovations score better than samples with Gaussian innovations of the same covariance
  (energy score, spectral distances, increment kurtosis); the deterministic part follows the
  mouth. A claim about two methods holds when the 95 % paired-bootstrap interval of their
  difference excludes 0 on the claimed side (a tie does not hold);
- the goals of issue 13 (deterministic RMSE at most 0.85 of the mean shape's, aperture
  correlation at least 0.75, better than the lagged ridge; the full model's energy score below
  the deterministic part's and the Gaussian model's; its spectra and kurtosis closer to the
  truth than the Gaussian model's). A goal holds on its point estimate; its interval says
  whether that is more than noise.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import pandas as pd

from facedyn.evaluate.bootstrap import READINGS, PairedBootstrap, loss
from facedyn.evaluate.params import EvaluateParams

__all__ = ["CLAIM_COLUMNS", "paper_claims"]

#: Columns of the claims table.
CLAIM_COLUMNS = ("id", "kind", "statement", "holds", "measured", "criterion")


def _fmt(v: float, digits: int = 3) -> str:
    return "n/a" if v is None or not math.isfinite(v) else f"{v:.{digits}g}"


def _ci(iv: Any) -> str:
    return f"{_fmt(iv.point)} [{_fmt(iv.low)}, {_fmt(iv.high)}]"


class _Units:
    """Per-unit values of (method, metric), aligned on one list of units."""

    def __init__(self, units: pd.DataFrame, n_resamples: int, seed: int) -> None:
        self.keys = list(dict.fromkeys(units["unit"]))
        self.wide = {
            m: g.set_index("unit").reindex(self.keys)
            for m, g in units.groupby("method", sort=False)
        }
        self.boot = PairedBootstrap(len(self.keys), n_resamples, seed)

    def has(self, *methods: str) -> bool:
        return all(m in self.wide for m in methods)

    def get(self, method: str, metric: str) -> np.ndarray:
        if method not in self.wide or metric not in self.wide[method]:
            return np.full(len(self.keys), np.nan)
        return self.wide[method][metric].to_numpy(dtype=np.float64, na_value=np.nan)


def _better(u: _Units, metric: str, a: str, b: str) -> tuple[bool, str]:
    """Is ``a`` better than ``b`` on ``metric`` (paired 95 % interval), and the numbers."""
    la, lb = loss(metric, u.get(a, metric)), loss(metric, u.get(b, metric))
    d = u.boot.diff(lb, la)  # > 0: a has the lower loss
    raw = u.boot.diff(u.get(b, metric), u.get(a, metric))
    wins = float(np.nanmean(d.draws > 0)) if np.isfinite(d.draws).any() else math.nan
    if not math.isfinite(d.low):
        reading = "undefined"
    elif d.low > 0:
        reading = f"{a} better"
    elif d.high < 0:
        reading = f"{a} worse"
    else:
        reading = READINGS[1]
    text = (
        f"{metric}: {a} {_ci(u.boot.mean(u.get(a, metric)))}, {b} "
        f"{_ci(u.boot.mean(u.get(b, metric)))}; {b} - {a} = {_ci(raw)}; {a} better in "
        f"{_fmt(100 * wins, 3)} % of resamples ({reading})"
    )
    return bool(math.isfinite(d.low) and d.low > 0), text


def _point_better(u: _Units, metric: str, a: str, b: str) -> bool:
    """Is ``a``'s mean loss on ``metric`` below ``b``'s, over the units where both are defined."""
    la, lb = loss(metric, u.get(a, metric)), loss(metric, u.get(b, metric))
    ok = np.isfinite(la) & np.isfinite(lb)
    return bool(ok.any() and la[ok].mean() < lb[ok].mean())


def paper_claims(
    units: pd.DataFrame,
    model_summary: Mapping[str, Any],
    n_resamples: int = EvaluateParams.bootstrap,
    seed: int = EvaluateParams.bootstrap_seed,
    alpha: float = 0.05,
) -> pd.DataFrame:
    """The claims and goals on one dataset, each true or false with the numbers behind it.

    Parameters
    ----------
    units : pandas.DataFrame
        Per-unit metrics (``unit``, ``method`` and the columns of
        :data:`facedyn.evaluate.protocol.COLUMNS`), e.g. every test clip's ``units.tsv``.
    model_summary : mapping
        ``model.json`` of the fitted model (``innovation_kurtosis``,
        ``innovation_normality_p``).
    n_resamples, seed
        Of the paired bootstrap (the same resamples as the metrics table).
    alpha : float, default 0.05
        Level of the normality test of the innovations (Bonferroni over the sources).

    Returns
    -------
    pandas.DataFrame
        Columns :data:`CLAIM_COLUMNS`; ``holds`` is a bool.
    """
    u = _Units(units, n_resamples, seed)
    rows: list[dict[str, Any]] = []

    def add(id_: str, kind: str, statement: str, holds: bool, measured: str, criterion: str):
        rows.append(
            {
                "id": id_,
                "kind": kind,
                "statement": statement,
                "holds": bool(holds),
                "measured": measured,
                "criterion": criterion,
            }
        )

    kurt = [float(k) for k in model_summary.get("innovation_kurtosis", [])]
    pvals = [float(p) for p in model_summary.get("innovation_normality_p", [])]
    if pvals:
        thr = alpha / len(pvals)
        add(
            "innovations_non_gaussian",
            "claim",
            "The innovations are non-Gaussian (at least one independent component).",
            min(pvals) < thr,
            f"excess kurtosis of the {len(kurt)} sources "
            f"{', '.join(_fmt(k) for k in kurt)}; normality-test p "
            f"{', '.join(_fmt(p, 2) for p in pvals)}",
            f"smallest p below {alpha:g} / {len(pvals)} (Bonferroni)",
        )
    if u.has("full", "gaussian"):
        for metric, what in (
            ("energy_score", "energy score"),
            ("lsd_aperture_db", "log-spectral distance of the lip-aperture PSD"),
            ("lsd_velocity_db", "log-spectral distance of the point-velocity PSD"),
            ("kurtosis_gap", "distance of the increment kurtosis from the truth's"),
        ):
            ok, text = _better(u, metric, "full", "gaussian")
            add(
                f"full_beats_gaussian_{metric}",
                "claim",
                f"Samples with the non-Gaussian innovations beat samples with Gaussian "
                f"innovations of the same covariance on the {what}.",
                ok,
                text,
                "95 % paired-bootstrap interval of the difference excludes 0 in favour of full",
            )
    for metric, what in (
        ("aperture_corr", "the tracked mouth points' aperture"),
        ("aperture_corr_landmarks", "the landmark detector's inner-lip opening"),
    ):
        v = u.boot.mean(u.get("deterministic", metric))
        if math.isfinite(v.point):
            add(
                f"deterministic_follows_mouth_{metric}",
                "claim",
                f"The deterministic part follows the mouth: its aperture correlates positively "
                f"with {what}.",
                math.isfinite(v.low) and v.low > 0,
                f"{metric} of deterministic {_ci(v)}",
                "lower end of the 95 % interval above 0",
            )
    # ------------------------------------------------------------------------- goals
    if u.has("deterministic", "mean_shape"):
        r = u.boot.ratio(u.get("deterministic", "rmse_px"), u.get("mean_shape", "rmse_px"))
        add(
            "goal_deterministic_rmse",
            "goal",
            "Deterministic part RMSE <= 0.85 x the mean shape's.",
            math.isfinite(r.point) and r.point <= 0.85,
            f"RMSE ratio deterministic / mean_shape {_ci(r)}",
            "point estimate <= 0.85 (interval shown)",
        )
    for metric in ("aperture_corr", "aperture_corr_landmarks"):
        v = u.boot.mean(u.get("deterministic", metric))
        if math.isfinite(v.point):
            add(
                f"goal_deterministic_{metric}",
                "goal",
                f"Deterministic part {metric} >= 0.75.",
                v.point >= 0.75,
                f"{metric} of deterministic {_ci(v)}",
                "point estimate >= 0.75 (interval shown)",
            )
    if u.has("deterministic", "lagged_ridge"):
        pair = ("deterministic", "lagged_ridge")
        metrics = ("rmse_px", "aperture_corr")
        texts = [_better(u, metric, *pair)[1] for metric in metrics]
        point_ok = all(_point_better(u, metric, *pair) for metric in metrics)
        add(
            "goal_deterministic_beats_lagged_ridge",
            "goal",
            "The deterministic part beats the lagged ridge on both RMSE and aperture correlation.",
            point_ok,
            "; ".join(texts),
            "point estimates better on both (intervals shown)",
        )
    goals = [
        (
            f"goal_full_energy_below_{other}",
            "energy_score",
            other,
            f"The full model's energy score is below the {other} model's.",
        )
        for other in ("deterministic", "gaussian")
    ] + [
        (
            f"goal_full_closer_than_gaussian_{metric}",
            metric,
            "gaussian",
            f"The full model's {metric} is closer to the truth than the Gaussian model's.",
        )
        for metric in ("lsd_aperture_db", "lsd_velocity_db", "kurtosis_gap")
    ]
    for id_, metric, other, statement in goals:
        if u.has("full", other):
            add(
                id_,
                "goal",
                statement,
                _point_better(u, metric, "full", other),
                _better(u, metric, "full", other)[1],
                "point estimate lower (interval shown)",
            )
    return pd.DataFrame(rows, columns=list(CLAIM_COLUMNS))
