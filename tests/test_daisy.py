"""facedyn.identify.sysid on the DaISy benchmark records against the published MOESP figures, under
one protocol declared here (and used by ``bench/sysid.py``) for every record.

The protocol (:func:`protocol`): the horizon is the published ``s``; the order is the
literature's where one is published (CSTR 5, steam generator 9; Sima 2000 does not print the
orders of the other five), else the automatic rule of :class:`DecoupledSubspaceID`; the model
class is the published figures' deterministic one, ``n_stoch=0``; every other setting is the
default, for every record. With ``n_stoch=0`` the default instruments are past inputs and
outputs (PO-MOESP, as the published MOESP) and the default ``stabilize="auto"`` keeps an
unstable pole only where the record demonstrates it (the ball and beam is open-loop
unstable).

Metric (../shared/data/daisy/README.md; Sima 2000, Table 7): ``norm(y - ye, 1) /
norm(y, 1)`` (matrix 1-norm: the largest column sum), ``ye`` the simulation of
``(A_d, B_d, C_d, D_d)`` driven by the measured input from the fitted initial state and
offset, on the identification record. CSTR and the steam generator (detrended, their
literature setup) have no published MOESP figure: they are held-out checks of the protocol,
which must hold there without change (both methods fit, the refinement never worsens the
fit it refines, and the error stays below that of the order one less).
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import detrend

from facedyn.identify.sysid import DecoupledSubspaceID

pytestmark = pytest.mark.data

#: record -> (input columns, output columns, s, published order or None, published MOESP
#: error or None, detrended)
RECORDS = {
    "dryer": ([0], [1], 15, None, 0.0150, False),
    "flutter": ([0], [1], 20, None, 0.237, False),
    "robot_arm": ([0], [1], 20, None, 0.0360, False),
    "ballbeam": ([0], [1], 20, None, 0.254, False),
    "thermic_res_wall": ([0, 1], [2], 20, None, 0.138, False),
    "cstr": ([1], [2, 3], 15, 5, None, True),
    "steamgen": ([1, 2, 3, 4], [5, 6, 7, 8], 15, 9, None, True),
}
PUBLISHED = [k for k, v in RECORDS.items() if v[4] is not None]
HELD_OUT = [k for k, v in RECORDS.items() if v[4] is None]


def protocol(name: str, method: str, n_det: int | None = None) -> DecoupledSubspaceID:
    """The one DaISy protocol (see the module docstring)."""
    s, published_n = RECORDS[name][2], RECORDS[name][3]
    n = published_n if n_det is None else n_det
    return DecoupledSubspaceID(n_det=n, n_stoch=0, horizon=s, method=method)


def record(daisy_dir: Path, name: str) -> tuple[np.ndarray, np.ndarray]:
    ucols, ycols, *_, trend = RECORDS[name]
    X = np.loadtxt(daisy_dir / f"{name}.dat")
    u, y = X[:, ucols], X[:, ycols]
    return (detrend(u, axis=0), detrend(y, axis=0)) if trend else (u, y)


def error(est: DecoupledSubspaceID, u: np.ndarray, y: np.ndarray) -> float:
    """``norm(y - ye, 1) / norm(y, 1)`` with the matrix 1-norm (largest column sum)."""
    ye = est.simulate_deterministic(u, x0=est.initial_states_[0], offset=est.offsets_[0])
    return float(np.abs(y - ye).sum(axis=0).max() / np.abs(y).sum(axis=0).max())


def peer_moesp_error(u: np.ndarray, y: np.ndarray, s: int, n: int) -> float:
    """The metric for SIPPY's MOESP (``sippy_unipi``, a bench extra) at order ``n`` and
    horizon ``s``, with the same least-squares initial state and offset."""
    from sippy_unipi import system_identification

    from facedyn.identify import _subspace as ss

    uc, yc = u - u.mean(axis=0), y - y.mean(axis=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mdl = system_identification(
            yc.T, uc.T, "MOESP", SS_f=s, SS_p=s, SS_fixed_order=n, SS_D_required=True
        )
        A, B, C, D = (np.asarray(getattr(mdl, k), float) for k in "ABCD")
        r = yc - ss.simulate(A, B, C, D, uc)
        O = ss.nuisance_regressors(A, C, u.shape[0], True).reshape(r.size, -1)
        r = r - (O @ np.linalg.lstsq(O, r.reshape(-1), rcond=None)[0]).reshape(r.shape)
        return float(np.abs(r).sum(axis=0).max() / np.abs(y).sum(axis=0).max())


def identify(daisy_dir: Path, name: str, method: str, n_det: int | None = None):
    u, y = record(daisy_dir, name)
    with warnings.catch_warnings():
        # an unstable pole kept (ball and beam) warns; that is the protocol's outcome
        warnings.simplefilter("ignore")
        est = protocol(name, method, n_det).fit(u, y)
    return est, error(est, u, y)


@pytest.mark.parametrize("method", ["paper", "refined", "oe"])
@pytest.mark.parametrize("name", PUBLISHED)
def test_daisy_at_or_below_published_moesp(daisy_dir: Path, name: str, method: str) -> None:
    est, err = identify(daisy_dir, name, method)
    published = RECORDS[name][4]
    print(f"{name} {method}: n_det={est.n_det_} error {err:.4f} (published MOESP {published})")
    assert err <= published, f"{name} ({method}, n_det={est.n_det_}): {err:.4f} > {published}"
    assert est.order_selection_["criterion"] == "bic"
    assert not est.order_selection_["n_det"]["at_cap"]


@pytest.mark.parametrize("name", HELD_OUT)
def test_daisy_held_out_records_under_the_same_protocol(daisy_dir: Path, name: str) -> None:
    """The same protocol, unchanged, on records it was not written against: both methods
    fit at the literature's order, and the refinement (which minimises this output error in
    the 2-norm) ends at or below the estimate it starts from (measured CSTR 0.0598 ->
    0.0592, steam generator 0.1545 -> 0.1545)."""
    paper, e_paper = identify(daisy_dir, name, "paper")
    refined, e_refined = identify(daisy_dir, name, "refined")
    assert paper.n_det_ == refined.n_det_ == RECORDS[name][3]
    assert refined.refinement_["ran"] and refined.refine_steps_ >= 1
    assert e_refined <= e_paper
    print(f"{name}: n_det={paper.n_det_} paper {e_paper:.4f} refined {e_refined:.4f}")


@pytest.mark.parametrize("name", HELD_OUT)
def test_daisy_held_out_records_against_a_peer_moesp(daisy_dir: Path, name: str) -> None:
    """Against SIPPY's MOESP at the same order and horizon (a bench extra: skipped without
    it), the default method is at or below it (measured CSTR 0.0592 vs 0.0597, steam
    generator 0.1545 vs 0.1639)."""
    pytest.importorskip("sippy_unipi")
    est, err = identify(daisy_dir, name, DecoupledSubspaceID().method)
    u, y = record(daisy_dir, name)
    peer = peer_moesp_error(u, y, RECORDS[name][2], est.n_det_)
    assert err <= peer, f"{name}: {err:.4f} > SIPPY MOESP {peer:.4f}"


@pytest.mark.parametrize("name", list(RECORDS))
def test_daisy_oe_never_worse_than_paper(daisy_dir: Path, name: str) -> None:
    """The output-error refinement starts from the paper's estimate and minimises this
    simulation error (in the 2-norm): at the same order it ends at or below it on every
    record (measured: ``bench/results/sysid.md``)."""
    paper, e_paper = identify(daisy_dir, name, "paper")
    oe, e_oe = identify(daisy_dir, name, "oe")
    assert oe.n_det_ == paper.n_det_
    assert oe.refinement_["cost_end"] <= oe.refinement_["cost_start"]
    assert e_oe <= e_paper, f"{name}: oe {e_oe:.4f} > paper {e_paper:.4f}"
    print(f"{name}: n_det={paper.n_det_} paper {e_paper:.4f} oe {e_oe:.4f}")
