"""How far ahead the speech drives the face, and how much memory the model keeps: the look-ahead
``L``, the horizon and ``n_det`` chosen together by leave-clips-out cross-validation.

The lips and the jaw move before the sound they shape: on GRID s1 an FIR filter on the speech
features explains more of the shape when its taps reach 100-360 ms into the future than when
they reach into the past (the issue that added this module). The deterministic subsystem of
eq. (3) is causal, so it can use the future of the speech only as a delay of the output
against the input: ``u(t)`` is computed from the audio at ``t + L`` (``AudioParams.lead_ms``),
in identification, batch synthesis and streaming alike (the live path then waits ``L`` longer
for its audio). With the input at ``t + L`` and a state that remembers ``M`` seconds, the
output at ``t`` sees the speech from ``t + L - M`` to ``t + L``.

:func:`choose_lookahead` scores each candidate ``(L, horizon, n_det)`` by the held-out error of
the deterministic simulation, each held-out clip simulated exactly as a test clip is (state at
rest for its first input, level of a typical training clip: ``det_initial="rest"`` of
:class:`~facedyn.identify.sysid.DecoupledSubspaceID`), and keeps the smallest pooled error. This is
an
addition beyond the paper, which fixes neither.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from facedyn.errors import InsufficientDataError, InvalidSignalError
from facedyn.identify.sysid import DecoupledSubspaceID

__all__ = ["LookaheadChoice", "choose_lookahead", "horizon_candidates", "lead_candidates"]

Array = NDArray[np.float64]
#: the orders each (lead, horizon) candidate is scored at (a coarse grid: every order at every
#: candidate would cost minutes per fit); the order itself is then chosen on every candidate
#: order at the chosen lead and horizon
SEARCH_ORDERS = (0, 1, 2, 4, 6, 8, 12, 16)


@dataclass(frozen=True)
class LookaheadChoice:
    """The chosen look-ahead, horizon and deterministic order, and every score behind them.

    Attributes
    ----------
    lead_ms : float
        Look-ahead ``L`` (the audio at ``t + L`` drives frame ``t``).
    horizon : int
        Block rows of the subspace method (frames of memory its regressions see).
    n_det : int
        Order of the deterministic subsystem at that lead and horizon.
    score : float
        Pooled held-out squared error per output sample at the choice (px^2 per shape
        coordinate).
    table : list of dict
        One row per candidate scored: ``lead_ms``, ``horizon``, ``n_det`` (its best order),
        ``score``.
    at_bound : dict of str to bool
        Whether a choice is the largest candidate (``lead_ms``, ``horizon``) or the largest
        order allowed (``n_det``): a bound, not a count.
    reason : str
        Empty, or why no cross-validation could be run (the defaults were kept).
    """

    lead_ms: float
    horizon: int | None
    n_det: int | None
    score: float
    table: list[dict[str, Any]] = field(default_factory=list)
    at_bound: dict[str, bool] = field(default_factory=dict)
    reason: str = ""

    def as_dict(self) -> dict[str, Any]:
        """JSON-able summary (for ``model.json``)."""
        return {
            "lead_ms": float(self.lead_ms),
            "horizon": self.horizon,
            "n_det": self.n_det,
            "score": None if not math.isfinite(self.score) else float(self.score),
            "at_bound": dict(self.at_bound),
            "reason": self.reason,
            "table": self.table,
        }


def lead_candidates(fps: float, max_lead_ms: float) -> list[float]:
    """Leads from 0 to ``max_lead_ms`` in whole frames (at most 11 values: a coarser step of
    whole frames at high frame rates), in ms."""
    k_max = math.floor(max_lead_ms * 1e-3 * fps + 1e-9)
    step = max(1, math.ceil(k_max / 10)) if k_max else 1
    return [k * 1000.0 / fps for k in range(0, k_max + 1, step)]


def horizon_candidates(fps: float, max_seconds: float) -> list[int]:
    """Horizons of 0.2 s, 0.4 s, 0.8 s ... (doubling) up to ``max_seconds``, in frames (>= 2)."""
    out, sec = [], 0.2
    while sec <= max_seconds + 1e-9:
        out.append(max(2, round(sec * fps)))
        sec *= 2
    if not out or out[-1] < max(2, round(max_seconds * fps)):
        out.append(max(2, round(max_seconds * fps)))
    return sorted(set(out))


def _reasons(failed: list[tuple[float, int, str]]) -> str:
    """Why candidates could not be scored, each reason once with the candidates it stopped:
    ``horizon 8, leads 0-400 ms: <why>``."""
    by_why: dict[tuple[int, str], list[float]] = {}
    for lead, h, why in failed:
        by_why.setdefault((h, why), []).append(lead)
    parts = []
    for (h, why), leads in by_why.items():
        lo, hi = min(leads), max(leads)
        at = f"lead {lo:.0f} ms" if lo == hi else f"leads {lo:.0f}-{hi:.0f} ms"
        parts.append(f"horizon {h}, {at}: {why}")
    return "; ".join(parts)


def _best(cv: dict[str, Any], n_det: int | None) -> tuple[int, float, int | None]:
    """Best admissible order of one cross-validation (or the fixed one), its score and its
    row in the cross-validation's arrays."""
    score = np.asarray(cv["score"], float)
    orders = list(cv["orders"])
    if n_det is not None:
        if n_det not in orders:
            return n_det, math.inf, None
        i = orders.index(n_det)
        v = score[i]
        return n_det, (float(v) if np.isfinite(v) else math.inf), i
    if not np.isfinite(score).any():
        return 0, math.inf, None
    i = int(np.nanargmin(score))
    return int(orders[i]), float(score[i]), i


def _smallest_within_se(leads, h, best, units, score) -> float:
    """The smallest lead at horizon ``h`` whose held-out error is within one standard error
    (of the paired, per-clip difference) of the best lead's: a longer look-ahead that does
    not predict measurably better only adds latency (a pure delay is representable by any
    larger lead, so the scores beyond the true look-ahead are flat up to noise)."""
    if (best, h) not in units:
        return best
    sb, db = units[(best, h)]
    pb = sb / db
    w = db / db.sum()
    K = sb.size
    for lead in sorted(v for v in leads if v < best):
        if (lead, h) not in units:
            continue
        s, d = units[(lead, h)]
        diff = s / d - pb
        mean = float(np.sum(w * diff))
        se = float(np.sqrt(np.sum(w**2 * (diff - mean) ** 2) * K / max(K - 1, 1)))
        if score(lead, h) - score(best, h) <= se:
            return lead
    return best


def choose_lookahead(
    inputs: Callable[[float], list[Array]],
    ys: Sequence[Array],
    estimator: Callable[[int], DecoupledSubspaceID],
    leads_ms: Sequence[float],
    horizons: Sequence[int],
    *,
    n_det: int | None = None,
    rule: str = "min",
    progress: Callable[[str], None] | None = None,
) -> LookaheadChoice:
    """Choose the look-ahead, the horizon and ``n_det`` by leave-clips-out cross-validation.

    Parameters
    ----------
    inputs : callable
        ``inputs(lead_ms)`` -> the speech input ``u`` of every training sequence at that
        lead, list of ndarray of shape (T_k, m) (aligned with ``ys``).
    ys : sequence of ndarray of shape (T_k, p)
        Shape coordinates of the training sequences (eq. 2).
    estimator : callable
        ``estimator(horizon)`` -> the :class:`~facedyn.identify.sysid.DecoupledSubspaceID` whose
        :meth:`~facedyn.identify.sysid.DecoupledSubspaceID.deterministic_cv` scores a candidate.
    leads_ms : sequence of float
        Candidate leads (see :func:`lead_candidates`).
    horizons : sequence of int
        Candidate horizons (see :func:`horizon_candidates`); one value fixes it.
    n_det : int, optional
        A fixed deterministic order (then only the lead and horizon are chosen).
    rule : {"min", "one_se"}, default "min"
        The lead with the smallest held-out error, or the smallest lead within one paired
        standard error of it (less latency for a look-ahead that does not measurably help).
    progress : callable, optional
        Called with one line per candidate scored.

    Returns
    -------
    LookaheadChoice

    Notes
    -----
    The search is coordinate-wise, so its cost is a few cross-validations rather than the
    whole grid: every lead at the middle horizon, then every horizon at the best lead, then
    (if the horizon moved) every lead again at the best horizon. Each candidate is scored at
    its own best order, and the smallest pooled held-out error wins (the folds are whole
    clips; with 40+ held-out clips per fold the optimism of a minimum over a few dozen
    candidates is small). With ``rule="one_se"`` the lead is then the smallest one within one
    paired standard error of that best (Breiman et al. 1984, over clips), since a look-ahead
    beyond the true one is representable by a delay and adds only latency; the face model
    uses the minimum (``FitParams.order_rule``): on GRID s1 the unknown level of each held-out
    clip makes the paired errors noisy, and the rule fell back to 80 ms where the minimum,
    280-320 ms, matches the look-ahead an FIR on the same speech prefers. A horizon the data
    cannot support is skipped.
    """
    leads = [float(v) for v in leads_ms]
    hs = sorted({int(h) for h in horizons})
    cache: dict[float, list[Array]] = {}
    rows: dict[tuple[float, int], dict[str, Any]] = {}
    units: dict[tuple[float, int], tuple[Array, Array]] = {}
    reasons: list[tuple[float, int, str]] = []

    def score(lead: float, h: int) -> float:
        key = (lead, h)
        if key not in rows:
            if lead not in cache:
                cache[lead] = inputs(lead)
            try:
                est = estimator(h)
                cv = est.deterministic_cv(
                    cache[lead], list(ys), orders=[n_det] if n_det is not None else SEARCH_ORDERS
                )
            except (InsufficientDataError, InvalidSignalError) as exc:
                # too few samples for this horizon, or (a clip shorter than the look-ahead)
                # an input that is silence throughout: not a candidate
                reasons.append((lead, h, str(exc)))
                rows[key] = {"lead_ms": lead, "horizon": h, "n_det": None, "score": None}
                return math.inf
            n, v, i = _best(cv, n_det)
            if i is not None:
                units[key] = (np.asarray(cv["ss"][i], float), np.asarray(cv["dof"][i], float))
            rows[key] = {
                "lead_ms": lead,
                "horizon": int(cv["horizon"]),
                "n_det": int(n),
                "max_order": int(cv["max_order"]),
                "score": v if math.isfinite(v) else None,
            }
            if progress is not None:
                progress(f"lead {lead:.0f} ms, horizon {h}: n_det {n}, held-out {v:.4g}")
        v = rows[key]["score"]
        return math.inf if v is None else float(v)

    def best_lead(h: int) -> float:
        return min(leads, key=lambda lead: (score(lead, h), lead))

    h0 = hs[len(hs) // 2] if len(hs) > 2 else hs[-1] if len(hs) == 2 else hs[0]
    lead = best_lead(h0)
    h = min(hs, key=lambda hh: (score(lead, hh), hh))
    if h != h0:
        lead = best_lead(h)
    if rule == "one_se":
        lead = _smallest_within_se(leads, h, lead, units, score)
    v = score(lead, h)
    if not math.isfinite(v):
        return LookaheadChoice(
            lead_ms=0.0,
            horizon=None,
            n_det=n_det,
            score=math.inf,
            table=list(rows.values()),
            reason=_reasons(reasons) or "no candidate could be cross-validated",
        )
    row = rows[(lead, h)]
    return LookaheadChoice(
        lead_ms=lead,
        horizon=int(row["horizon"]),
        n_det=int(row["n_det"]),
        score=v,
        table=sorted(rows.values(), key=lambda r: (r["horizon"], r["lead_ms"])),
        at_bound={
            "lead_ms": bool(len(leads) > 1 and lead >= max(leads)),
            "horizon": bool(len(hs) > 1 and h >= max(hs)),
            "n_det": bool(n_det is None and row["n_det"] >= row["max_order"]),
        },
        reason=_reasons(reasons),
    )
