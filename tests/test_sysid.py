"""Tests of facedyn.identify.sysid: recovery of known systems of the paper's class (eq. 3)."""

from __future__ import annotations

import functools
import json
import re
import warnings

import numpy as np
import pytest
from scipy import stats
from scipy.optimize import linear_sum_assignment
from sklearn.base import clone

from facedyn.errors import InsufficientDataError, InvalidSignalError, NotFittedError
from facedyn.identify import _subspace as ss
from facedyn.identify.sysid import (
    DecoupledSubspaceID,
    OrderCapWarning,
    StabilizationWarning,
    order_candidates,
    stationary_variance_ratio,
)
from facedyn.io.modelfile import FacedynModel, load_model, save_model

T_LONG = 3000
W = np.linspace(0.05, np.pi, 48)


def matched_eig_error(A_est: np.ndarray, A_true: np.ndarray) -> float:
    """Largest |difference| of eigenvalues after Hungarian matching."""
    a, b = np.linalg.eigvals(A_est), np.linalg.eigvals(A_true)
    assert a.shape == b.shape
    cost = np.abs(a[:, None] - b[None, :])
    r, c = linear_sum_assignment(cost)
    return float(cost[r, c].max())


def freq_response(A, B, C, D, w=W) -> np.ndarray:
    n = A.shape[0]
    return np.array([C @ np.linalg.solve(np.exp(1j * x) * np.eye(n) - A, B) + D for x in w])


def rel_fr_error(model: DecoupledSubspaceID, sys: dict) -> float:
    H0 = freq_response(sys["A_d"], sys["B_d"], sys["C_d"], sys["D_d"])
    H = freq_response(model.A_d_, model.B_d_, model.C_d_, model.D_d_)
    return float(np.linalg.norm(H - H0) / np.linalg.norm(H0))


def excess(model, u, y, e, initial="zero", burn=50) -> float:
    """Fresh-data one-step excess tr cov(e_hat) / tr cov(e) - 1 (lists: pooled)."""
    inn = model.innovations(u, y, initial=initial)
    if isinstance(inn, list):
        return float(
            np.concatenate(inn).var(axis=0).sum() / np.concatenate(e).var(axis=0).sum() - 1
        )
    return float(inn[burn:].var(axis=0).sum() / e[burn:].var(axis=0).sum() - 1)


@functools.lru_cache(maxsize=32)
def case(seed: int, colored: bool, T: int = T_LONG, clips: int = 1, method: str = "refined"):
    """A random system of eq. (3) (n_d = n_s = 4, m = 4, p = 10), data and the model fitted
    at the true orders."""
    rng = np.random.default_rng(seed)
    sys = ss.random_decoupled_system(rng)
    data = [ss.simulate_decoupled(sys, T, rng, colored=colored) for _ in range(clips)]
    us, ys = [d[0] for d in data], [d[1] for d in data]
    es = [d[2] for d in data]
    model = DecoupledSubspaceID(n_det=4, n_stoch=4, method=method).fit(
        us if clips > 1 else us[0], ys if clips > 1 else ys[0]
    )
    return sys, us, ys, es, model


@functools.lru_cache(maxsize=16)
def clips_case(seed: int, offsets: float, n_clips: int = 40, T: int = 75):
    """GRID-like data: ``n_clips`` clips of ``T`` samples of a 3 + 3 system of eq. (3), each
    clip shifted by a random constant of ``offsets`` times the output's standard deviation."""
    rng = np.random.default_rng(seed)
    sys = ss.random_decoupled_system(rng, n_det=3, n_stoch=3)
    data = [ss.simulate_decoupled(sys, T, rng) for _ in range(2 * n_clips)]
    shift = [offsets * rng.standard_normal(10) for _ in data]
    sd = np.concatenate([d[1] for d in data]).std(axis=0)
    us = [d[0] for d in data]
    ys = [d[1] + c * sd for d, c in zip(data, shift, strict=True)]
    es = [d[2] for d in data]
    return sys, us, ys, es, shift


# ---------------------------------------------------------------------------- recovery
@pytest.mark.parametrize("method", ["paper", "refined"])
@pytest.mark.parametrize("colored", [False, True], ids=["white-u", "coloured-u"])
def test_recovers_known_decoupled_system(seed: int, colored: bool, method: str) -> None:
    sys, (u,), (y,), (e,), model = case(seed, colored, method=method)
    # Poles: matched errors measured 0.005-0.06 at T = 3000 over seeds, up to 0.11 when
    # three poles cluster within 0.2 (coloured input; clustered eigenvalues are perturbed
    # like the square root of the matrix error). 0.15 still separates every true pole.
    assert matched_eig_error(model.A_d_, sys["A_d"]) < 0.15
    assert matched_eig_error(model.A_s_, sys["A_s"]) < 0.15
    # Deterministic transfer function on a frequency grid: relative L2 error < 15 %
    # (measured 3-9 % over seeds; a wrong B_d/D_d or pole gives > 50 %).
    assert rel_fr_error(model, sys) < 0.15
    # Innovation covariance against the sample covariance of the true innovations:
    # the estimator's extra error is O(model error) ~ a few %, tolerance 6 %.
    Re = np.cov(e.T, ddof=0)
    assert np.linalg.norm(model.innovation_cov_ - Re) / np.linalg.norm(Re) < 0.06
    # Innovations recovered: prediction-error variance within 2 % of the true one.
    assert abs(excess(model, u, y, e)) < 0.02
    assert model.refinement_["ran"] == (method == "refined")


def test_stochastic_spectral_factor(seed: int) -> None:
    """The innovation model's spectral factor H(z) Re^{1/2}, H = I + C_s (zI - A_s)^{-1} K_s,
    is basis-invariant and is what determines the output spectrum: recovered within 10 %
    on the frequency grid (measured 3-4 %; unweighted H errors concentrate in directions
    where e has almost no power, so the factor is weighted by the true Re^{1/2})."""
    for col in (False, True):
        sys, *_, model = case(seed, col)
        eye = np.eye(10)
        H0 = freq_response(sys["A_s"], sys["K_s"], sys["C_s"], eye)
        H = freq_response(model.A_s_, model.K_s_, model.C_s_, eye)
        L0 = np.linalg.cholesky(sys["D"] @ sys["D"].T)
        assert np.linalg.norm((H - H0) @ L0) / np.linalg.norm(H0 @ L0) < 0.1


def test_stable_and_minimum_phase(seed: int) -> None:
    for s, col in ((seed, False), (seed, True)):
        *_, model = case(s, col)
        for M in (model.A_d_, model.A_s_, model.A_s_ - model.K_s_ @ model.C_s_):
            assert np.abs(np.linalg.eigvals(M)).max() < 1.0
        assert model.corrections_ == []
        np.testing.assert_allclose(model.innovation_cov_, model.innovation_cov_.T)
        assert np.linalg.eigvalsh(model.innovation_cov_).min() > 0


def test_amari_index_of_recovered_mixing(seed: int) -> None:
    """ICA on the identified innovations recovers D up to permutation and scale."""
    from facedyn.identify.ica import DynamicICA, amari_index

    sys, (u,), (y,), _, model = case(seed, False)
    ica = DynamicICA(random_state=seed).fit(model.innovations(u, y, initial="training"))
    # ICA on the TRUE innovations gives ~0.017 at T = 3000; 0.1 is the brief's bound.
    assert amari_index(ica.mixing_, sys["D"]) < 0.1


# ---------------------------------------------------------------------------- one signal
def _whiteness_pvalue(es: list[np.ndarray], R: np.ndarray, lags: int = 10) -> float:
    """Ljung-Box of every channel with the autocorrelations pooled within the sequences
    (never across a boundary), Bonferroni over the channels."""
    es = [e / np.sqrt(np.diag(R)) for e in es]
    N = sum(e.shape[0] for e in es)
    r = np.array([sum((e[k:] * e[:-k]).sum(axis=0) for e in es) / N for k in range(1, lags + 1)])
    return float(min(1.0, r.shape[1] * stats.chi2.sf(N * (r**2).sum(axis=0), lags).min()))


def test_innovations_white_with_the_predicted_covariance_on_many_short_sequences(seed) -> None:
    """40 clips of 75 samples of a known 3 + 3 system (issue 12, item 2). The innovations ICA
    is given (initial="training": each clip from its fitted initial states and offset) have
    exactly the covariance the model states, and that covariance is the true one; on 40
    fresh clips of the same system (nuisance estimated per clip) they are white and have
    that covariance too. From zero initial states instead, the first samples of each clip
    carry the predictor's start-up transient and inflate the variance."""
    _, us, ys, es, _ = clips_case(seed, 0.0)
    model = DecoupledSubspaceID(n_det=3, n_stoch=3).fit(us[:40], ys[:40])
    train = model.innovations(us[:40], ys[:40], initial="training")
    E = np.concatenate(train)
    np.testing.assert_allclose(E.T @ E / E.shape[0], model.innovation_cov_, rtol=1e-10, atol=1e-12)
    Re = np.cov(np.concatenate(es[:40]).T, ddof=0)
    # measured 2.4 % (3.3 % for method="paper")
    assert np.linalg.norm(model.innovation_cov_ - Re) / np.linalg.norm(Re) < 0.06
    fresh = model.innovations(us[40:], ys[40:], initial="estimate")
    F = np.concatenate(fresh)
    Rf = F.T @ F / F.shape[0]
    # measured 6.1 % (paper 6.9 %) against the stated covariance
    assert np.linalg.norm(Rf - model.innovation_cov_) / np.linalg.norm(Rf) < 0.10
    # white: measured p = 0.008 (method="paper": 0.015; the true innovations: 1.0; without
    # the stochastic subsystem, n_stoch = 0: 4e-158)
    assert _whiteness_pvalue(fresh, Rf) > 1e-3
    white = DecoupledSubspaceID(n_det=3, n_stoch=0).fit(us[:40], ys[:40])
    assert _whiteness_pvalue(white.innovations(us[40:], ys[40:], initial="estimate"), Rf) < 1e-10
    zero = model.innovations(us[:40], ys[:40], initial="zero")
    ratio = np.concatenate(zero).var(axis=0).sum() / E.var(axis=0).sum()
    assert ratio > 1.05  # measured 1.12: a zero start is not the signal the model describes


def test_innovations_initial_training_needs_the_training_sequences(seed) -> None:
    _, us, ys, _, _ = clips_case(seed, 1.0)
    model = DecoupledSubspaceID(n_det=3, n_stoch=3).fit(us[:40], ys[:40])
    with pytest.raises(InvalidSignalError, match="initial='training' needs the 40 training"):
        model.innovations(us[:39], ys[:39], initial="training")
    with pytest.raises(InvalidSignalError, match="initial must be"):
        model.innovations(us[:40], ys[:40], initial="fitted")


# ---------------------------------------------------------------------------- offsets
def test_per_clip_offsets_leave_orders_and_poles_unchanged(seed) -> None:
    """Issue 12, item 3: adding a constant to each clip changes nothing the model
    identifies (the within-clip Hankel covariances and the per-clip offset of the least
    squares are exactly invariant to it), automatic orders included; without the offsets
    the same constants become stochastic dynamics."""
    _, us, ys0, _, _ = clips_case(seed, 0.0)
    _, _, ys1, _, shift = clips_case(seed, 3.0)
    a = DecoupledSubspaceID(method="paper").fit(us[:40], ys0[:40])
    b = DecoupledSubspaceID(method="paper").fit(us[:40], ys1[:40])
    with warnings.catch_warnings():  # the constants become poles at 1 (and may hit the cap)
        warnings.simplefilter("ignore", StabilizationWarning)
        warnings.simplefilter("ignore", OrderCapWarning)
        plain = DecoupledSubspaceID(method="paper", offsets=False).fit(us[:40], ys1[:40])
    assert (a.n_det_, a.n_stoch_) == (b.n_det_, b.n_stoch_) == (3, 3)
    for M in ("A_d_", "A_s_"):
        np.testing.assert_allclose(
            np.sort_complex(np.linalg.eigvals(getattr(b, M))),
            np.sort_complex(np.linalg.eigvals(getattr(a, M))),
            atol=1e-7,
        )
    np.testing.assert_allclose(b.innovation_cov_, a.innovation_cov_, rtol=1e-7)
    # the offsets move by exactly the constants that were added (relative to their mean)
    sd = np.concatenate(ys0[:80]).std(axis=0)
    true = np.array([c * sd for c in shift[:40]])
    true -= true.mean(axis=0)
    est = np.array(b.offsets_) - np.array(a.offsets_)
    np.testing.assert_allclose(est, true, atol=1e-8 * np.abs(true).max())
    # without offsets the constants become stochastic dynamics with poles at 1 (measured
    # n_stoch = 14 here, eight poles at radius >= 0.998)
    assert plain.n_stoch_ > 3
    assert np.abs(np.linalg.eigvals(plain.A_s_)).max() > 0.99


def test_single_sequence_offset_is_the_intercept(seed) -> None:
    """Noise-free data with an offset: the least-squares offset and initial state make the
    simulation reproduce y exactly (the sample mean would carry the transient's mean)."""
    rng = np.random.default_rng(seed)
    sys = ss.random_decoupled_system(rng, n_det=3, m=2, p=3)
    u = rng.standard_normal((800, 2))
    x0 = rng.standard_normal(3)
    y = ss.simulate(sys["A_d"], sys["B_d"], sys["C_d"], sys["D_d"], u, x0)
    model = DecoupledSubspaceID(n_det=3, n_stoch=0, horizon=6, center=False).fit(u, y)
    ye = model.simulate_deterministic(u, x0=model.initial_states_[0])
    np.testing.assert_allclose(ye, y, atol=1e-8 * np.abs(y).max())
    assert matched_eig_error(model.A_d_, sys["A_d"]) < 1e-8
    shifted = DecoupledSubspaceID(n_det=3, n_stoch=0, horizon=6).fit(u, y + 5.0)
    ye = shifted.simulate_deterministic(u, x0=shifted.initial_states_[0])
    np.testing.assert_allclose(ye, y + 5.0, atol=1e-7 * np.abs(y).max())
    np.testing.assert_allclose(shifted.offsets_[0], 0.0, atol=1e-12)


# ---------------------------------------------------------------------------- orders
def test_automatic_orders_right_in_most_seeds(seed: int) -> None:
    """One record of T = 3000: the default criterion is BIC on the prediction errors
    (measured both orders right in 9/10 of these seeds, the other (4, 6))."""
    right = 0
    for k in range(10):
        rng = np.random.default_rng(seed + 100 + k)
        sys = ss.random_decoupled_system(rng)
        u, y, _, _ = ss.simulate_decoupled(sys, T_LONG, rng, colored=bool(k % 2))
        model = DecoupledSubspaceID(method="paper").fit(u, y)
        assert model.order_selection_["criterion"] == "bic"
        right += (model.n_det_, model.n_stoch_) == (4, 4)
    assert right >= 8


def test_cross_validated_orders_on_many_clips(seed: int) -> None:
    """40 clips: leave-clips-out cross-validation (5 folds), the one-standard-error rule."""
    _, us, ys, _, _ = clips_case(seed, 1.0)
    model = DecoupledSubspaceID(method="paper").fit(us[:40], ys[:40])
    sel = model.order_selection_
    assert sel["criterion"] == "cv" and sel["cv_units"] == "sequences"
    assert (model.n_det_, model.n_stoch_) == (3, 3)
    for key in ("n_det", "n_stoch"):
        assert not sel[key]["at_cap"] and len(sel[key]["fold_best"]) == 5
        assert len(sel[key]["scores"]) == len(order_candidates(sel[key]["max"]))
    # a stable model required: unstable candidates are not scored, and it is all JSON
    stable = DecoupledSubspaceID(method="paper", stabilize=True).fit(us[:40], ys[:40])
    json.dumps(stable.order_selection_, allow_nan=False)


def test_white_noise_gives_order_zero(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for T in (300, 3000):
        u, y = rng.standard_normal((T, 4)), rng.standard_normal((T, 10))
        model = DecoupledSubspaceID(method="paper").fit(u, y)
        assert (model.n_det_, model.n_stoch_) == (0, 0)


def test_order_at_the_cap_is_flagged_and_warned(seed: int) -> None:
    """A 4 + 4 system with max_order=2: the criterion still improves at 2, so 2 is a bound,
    reported as such (warning and at_cap flag), never as a count."""
    _, (u,), (y,), _, _ = case(seed, False)
    with pytest.warns(OrderCapWarning) as record:
        model = DecoupledSubspaceID(max_order=2, method="paper").fit(u, y)
    msgs = [str(w.message) for w in record]
    assert any(re.search(r"n_det = 2 is the largest order allowed.*lower bound", m) for m in msgs)
    assert any("n_stoch = 2 is the largest order allowed" in m for m in msgs)
    assert model.order_selection_["n_det"]["at_cap"]
    assert model.order_selection_["n_stoch"]["at_cap"]
    assert model.corrections_ == []  # a cap is not a correction


def test_automatic_horizon_from_the_data_length() -> None:
    """s = the largest horizon <= the cap with windows >= 4 s (m + p)."""
    assert ss.auto_horizon([300], 4, 10, 10, 4.0) == 5  # 291 windows >= 4 * 5 * 14 = 280
    assert ss.auto_horizon([3000], 4, 10, 10, 4.0) == 10
    assert ss.auto_horizon([75] * 30, 4, 12, 10, 4.0) == 10
    assert ss.auto_horizon([75] * 30, 4, 12, 5, 4.0) == 5  # the time-span cap
    assert ss.auto_horizon([40], 4, 10, 10, 4.0) == 2
    rng = np.random.default_rng(0)
    u, y = rng.standard_normal((300, 4)), rng.standard_normal((300, 10))
    assert DecoupledSubspaceID(n_det=1, n_stoch=1).fit(u, y).horizon_ == 5


def test_one_se_rule_prefers_the_smaller_order() -> None:
    """Order 2 is best, order 1 worse by 0.1 % on average but by +-2 % per sequence: within
    one standard error (0.63 %), so 1 is chosen; order 0 is far worse."""
    rng = np.random.default_rng(1)
    base = 1.0 + 0.05 * rng.standard_normal(10)
    z = rng.standard_normal(10)
    d = 0.001 + 0.02 * (z - z.mean()) / z.std()
    per = np.array([2.0 * base, base + d, base])
    dof = np.full_like(per, 100.0)
    n, best, score = ss.one_se_order(per * dof, dof)
    assert (n, best) == (1, 2)
    np.testing.assert_allclose(score, per.mean(axis=1))
    # a difference beyond one standard error is not ignored
    per[1] = base + 0.05
    assert ss.one_se_order(per * dof, dof)[0] == 2


# ---------------------------------------------------------------------------- methods
def test_refinement_on_joint_class_lowers_prediction_error(seed: int) -> None:
    """Short records (T = 300) of the joint class: method="refined" at least halves the
    one-step excess of method="paper" on fresh data and keeps the model stable and minimum
    phase."""
    ex = {"paper": [], "refined": []}
    for k in range(3):
        rng = np.random.default_rng(seed + 50 + k)
        s = ss.random_joint_system(rng)
        u, y, _, _ = ss.simulate_joint(s, 300, rng)
        u2, y2, e2, _ = ss.simulate_joint(s, 3000, rng)
        for method in ex:
            model = DecoupledSubspaceID(n_det=6, n_stoch=6, method=method).fit(u, y)
            assert model.refine_steps_ == (0 if method == "paper" else model.refine_steps_)
            ex[method].append(excess(model, u2, y2, e2, burn=100))
            for M in (model.A_s_ - model.K_s_ @ model.C_s_,):
                assert np.abs(np.linalg.eigvals(M)).max() < 0.999
            assert np.linalg.eigvalsh(model.innovation_cov_).min() > 0
        assert model.refine_steps_ >= 1
    assert np.median(ex["refined"]) < 0.5 * np.median(ex["paper"])


def test_refinement_skipped_beyond_budget(seed: int, monkeypatch) -> None:
    """Beyond the Jacobian budget the refinement is skipped, and says so."""
    import facedyn.identify.sysid as sysid_mod

    *_, plain = case(seed, False, method="paper")
    _, (u,), (y,), _, _ = case(seed, False)
    monkeypatch.setattr(sysid_mod, "_PEM_MAX_ENTRIES", 1000)
    model = DecoupledSubspaceID(n_det=4, n_stoch=4).fit(u, y)
    assert model.refine_steps_ == 0 and not model.refinement_["ran"]
    assert "exceeds" in model.refinement_["reason"]
    np.testing.assert_allclose(model.B_d_, plain.B_d_)
    np.testing.assert_allclose(model.K_s_, plain.K_s_)


def test_pem_jacobian_matches_finite_differences(rng) -> None:
    """Every column of the refinement's Jacobian J = -de/dtheta (all seven matrices and the
    nuisance: both initial states and the offset) against central differences."""
    n, ns, m, p, T = 2, 3, 2, 3, 60
    sys = ss.random_decoupled_system(rng, n_det=n, n_stoch=ns, m=m, p=p)
    th = {"A_d": sys["A_d"], "B_d": sys["B_d"], "C_d": sys["C_d"], "D_d": sys["D_d"]}
    th |= {"A_s": sys["A_s"], "K_s": sys["K_s"], "C_s": sys["C_s"]}
    u = rng.standard_normal((T, m))
    y = rng.standard_normal((T, p))
    keys = ss._PEM_KEYS
    sizes = np.cumsum([0] + [th[k].size for k in keys])

    def innov(t):
        d = {
            k: t[a:b].reshape(th[k].shape)
            for k, a, b in zip(keys, sizes[:-1], sizes[1:], strict=True)
        }
        return ss.decoupled_innovations(d, u, y, t[sizes[-1] :])[0]

    for z0 in (rng.standard_normal(n + ns), rng.standard_normal(n + p + ns)):
        e, J = ss.pem_jacobian(th, u, y, z0)
        theta = np.concatenate([th[k].ravel() for k in keys] + [z0])
        h = 1e-6
        for i in range(theta.size):
            dt = np.zeros_like(theta)
            dt[i] = h
            fd = -(innov(theta + dt) - innov(theta - dt)) / (2 * h)
            np.testing.assert_allclose(J[:, :, i], fd, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(e, innov(theta), atol=1e-12)


def test_fit_nuisance_is_the_least_squares_solution(rng) -> None:
    """e is affine in the nuisance: one solve gives the minimiser (gradient zero), and a
    free mask leaves the other entries alone."""
    sys = ss.random_decoupled_system(rng, n_det=2, n_stoch=2, m=2, p=3)
    th = {k: sys[k] for k in ss._PEM_KEYS}
    u, y = rng.standard_normal((200, 2)), rng.standard_normal((200, 3))
    z = ss.fit_nuisance(th, u, y, np.zeros(7), np.ones(7, bool))
    O = ss.nuisance_response(th, 200, True).reshape(-1, 7)
    e = ss.decoupled_innovations(th, u, y, z)[0].reshape(-1)
    np.testing.assert_allclose(O.T @ e, 0.0, atol=1e-9)
    free = np.zeros(7, bool)
    free[5:] = True
    z2 = ss.fit_nuisance(th, u, y, np.ones(7), free)
    np.testing.assert_array_equal(z2[:5], 1.0)


# ---------------------------------------------------------------------------- api
def test_fixed_orders_override(seed: int) -> None:
    _, (u,), (y,), _, _ = case(seed, False)
    model = DecoupledSubspaceID(n_det=3, n_stoch=2, method="paper").fit(u, y)
    assert model.A_d_.shape == (3, 3) and model.B_d_.shape == (3, 4)
    assert model.C_d_.shape == (10, 3) and model.D_d_.shape == (10, 4)
    assert model.A_s_.shape == (2, 2) and model.K_s_.shape == (2, 10)
    assert model.C_s_.shape == (10, 2)
    assert model.order_selection_ == {"criterion": "fixed"}
    zero = DecoupledSubspaceID(n_det=4, n_stoch=0, method="paper").fit(u, y)
    # without a stochastic model the innovations are y minus the deterministic simulation
    np.testing.assert_allclose(
        zero.innovations(u, y), y - zero.simulate_deterministic(u), rtol=1e-10, atol=1e-10
    )


def test_predict_and_innovations_round_trip(seed: int) -> None:
    _, (u,), (y,), _, model = case(seed, False)
    np.testing.assert_allclose(model.predict(u, y) + model.innovations(u, y), y, atol=1e-10)
    sc = model.score(u, y)
    inn = model.innovations(u, y)
    np.testing.assert_allclose(sc, 1 - inn.var(axis=0).sum() / y.var(axis=0).sum())
    assert 0.5 < sc < 1.0


def test_sklearn_contract(seed: int) -> None:
    est = DecoupledSubspaceID(n_det=2, horizon=8, stabilize=False)
    assert est.get_params()["n_det"] == 2 and est.get_params()["horizon"] == 8
    c = clone(est)
    assert c.get_params() == est.get_params() and not hasattr(c, "A_d_")
    _, (u,), (y,), _, _ = case(seed, False)
    assert est.fit(u, y) is est


def test_save_load_round_trip_keeps_every_attribute(seed, tmp_path) -> None:
    _, us, ys, _, _ = clips_case(seed, 1.0)
    model = DecoupledSubspaceID(n_det=3, n_stoch=3).fit(us[:40], ys[:40])
    save_model(tmp_path / "m.npz", FacedynModel(components={"system": model}))
    back = load_model(tmp_path / "m.npz").components["system"]
    for k in vars(model):
        if k.endswith("_"):
            assert k in vars(back), k
    np.testing.assert_array_equal(back.offsets_[7], model.offsets_[7])
    assert back.order_selection_ == model.order_selection_
    for a, b in zip(
        model.innovations(us[:40], ys[:40], initial="training"),
        back.innovations(us[:40], ys[:40], initial="training"),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)


# ---------------------------------------------------------------------------- sample width
def test_stochastic_variance_ratio_is_one_for_a_model_of_its_data(seed: int) -> None:
    """A model fitted at the true orders samples as wide as its data: the stochastic
    subsystem's stationary variance over the fitted stochastic component's mean square is 1,
    on a long record and on a 250-sample one (measured 0.999-1.000 and 0.997-1.006 over six
    seeds; 2.76 on the kitchen video, whose A_s has a root of 0.9988)."""
    *_, model = case(seed, False)
    assert abs(model.stochastic_variance_ratio_ - 1.0) < 0.02
    rng = np.random.default_rng(100 + seed)
    sys = ss.random_decoupled_system(np.random.default_rng(seed))
    u, y, *_ = ss.simulate_decoupled(sys, 250, rng)
    short = DecoupledSubspaceID(n_det=4, n_stoch=4).fit(u, y)
    assert abs(short.stochastic_variance_ratio_ - 1.0) < 0.05


def test_stationary_variance_ratio_against_its_definition(rng) -> None:
    """The true subsystem against a long simulation of its own output: 1 within sampling
    error; the same data against a slower A_s (a root of 0.999): far above 1; an unstable A_s
    has no stationary variance (inf); no states: the innovations' variance alone; no data or
    no variance: nan."""
    sys = ss.random_decoupled_system(rng)
    p, T = sys["C_s"].shape[0], 40_000
    e = rng.laplace(scale=1 / np.sqrt(2), size=(T + 500, p)) @ sys["D"].T
    ys = ss.simulate(sys["A_s"], sys["K_s"], sys["C_s"], np.eye(p), e)[500:]
    Re = sys["D"] @ sys["D"].T
    A, K, C = sys["A_s"], sys["K_s"], sys["C_s"]
    assert abs(stationary_variance_ratio(A, K, C, Re, ys) - 1.0) < 0.05
    w, V = np.linalg.eig(A)
    slow = np.real(V @ np.diag(w * 0.999 / np.abs(w).max()) @ np.linalg.inv(V))
    assert stationary_variance_ratio(slow, K, C, Re, ys) > 2.0
    assert stationary_variance_ratio(1.01 * A / np.abs(w).max(), K, C, Re, ys) == np.inf
    none = np.zeros((0, 0)), np.zeros((0, p)), np.zeros((p, 0))
    v = e[:1000]
    want = np.trace(Re) / np.mean(np.sum(v**2, axis=1))
    assert stationary_variance_ratio(*none, Re, v) == pytest.approx(want)
    assert np.isnan(stationary_variance_ratio(A, K, C, Re, np.zeros((0, p))))
    assert np.isnan(stationary_variance_ratio(A, K, C, Re, np.zeros((5, p))))


# ---------------------------------------------------------------------------- corrections
def test_unstable_estimate_is_corrected_or_kept_and_warned(seed: int) -> None:
    rng = np.random.default_rng(seed)
    A = np.array([[1.03, 0.0], [0.0, 0.5]])
    B = np.array([[1.0], [1.0]])
    C = np.array([[1.0, 1.0], [0.5, -1.0]])
    u = rng.standard_normal((300, 1))
    y = ss.simulate(A, B, C, np.zeros((2, 1)), u) + 0.01 * rng.standard_normal((300, 2))
    with pytest.warns(StabilizationWarning, match="A_d had eigenvalue"):
        model = DecoupledSubspaceID(n_det=2, n_stoch=0, horizon=5, stabilize=True).fit(u, y)
    assert any("A_d" in c and "0.999" in c for c in model.corrections_)
    assert np.abs(np.linalg.eigvals(model.A_d_)).max() <= 0.999 + 1e-9
    with pytest.warns(StabilizationWarning):
        raw = DecoupledSubspaceID(n_det=2, n_stoch=0, horizon=5, stabilize=False).fit(u, y)
    assert np.abs(np.linalg.eigvals(raw.A_d_)).max() > 1.0
    assert "left as estimated" in raw.corrections_[0]
    # "auto" (the default): the record demonstrates the instability (growth 1.03^300 ~ 7e3
    # and a far better fit than the stabilised model), so it is kept, and said so
    with pytest.warns(StabilizationWarning, match="simulates the training outputs better"):
        auto = DecoupledSubspaceID(n_det=2, n_stoch=0, horizon=5).fit(u, y)
    np.testing.assert_allclose(np.abs(np.linalg.eigvals(auto.A_d_)).max(), 1.03, atol=1e-3)


def test_stabilize_matrix_keeps_stable_part() -> None:
    A = np.array([[1.2, 1.0], [0.0, 0.4]])
    A2, moved = ss.stabilize_matrix(A)
    np.testing.assert_allclose(sorted(np.abs(np.linalg.eigvals(A2))), [0.4, 0.999])
    assert moved == [1.2 + 0j]


def test_non_minimum_phase_gain_is_corrected() -> None:
    A = np.array([[0.5]])
    C = np.array([[1.0]])
    Ks = np.array([[3.0]])  # A - K C = -2.5
    K2, how = DecoupledSubspaceID._min_phase_gain(
        A, C, Ks, np.array([[9.0]]), np.array([[3.0]]), np.array([[1.0]])
    )
    assert abs(A - K2 @ C).max() < 1.0 and how


# ---------------------------------------------------------------------------- bad input
@pytest.fixture
def small(rng):
    u = rng.standard_normal((400, 2))
    y = rng.standard_normal((400, 3))
    return u, y


def test_nan_and_inf_raise(small) -> None:
    u, y = small
    y = y.copy()
    y[17, 1] = np.nan
    with pytest.raises(
        InvalidSignalError,
        match=r"y sequence 0 of shape \(400, 3\) contains NaN/Inf \(first at sample 17, channel 1",
    ):
        DecoupledSubspaceID().fit(u, y)
    u = u.copy()
    u[3, 0] = np.inf
    with pytest.raises(
        InvalidSignalError,
        match=r"u sequence 0 of shape \(400, 2\) contains NaN/Inf \(first at sample 3,",
    ):
        DecoupledSubspaceID().fit(u, small[1])


def test_constant_signal_raises(small) -> None:
    u, y = small
    y = y.copy()
    y[:, 2] = 4.0
    with pytest.raises(InvalidSignalError, match=r"y channel\(s\) \[2\] are constant"):
        DecoupledSubspaceID().fit(u, y)


def test_mismatched_lengths_and_shapes_raise(small) -> None:
    u, y = small
    with pytest.raises(InvalidSignalError, match="u has 399 samples but y has 400"):
        DecoupledSubspaceID().fit(u[:-1], y)
    with pytest.raises(InvalidSignalError, match="1 input sequences but 2 output"):
        DecoupledSubspaceID().fit([u], [y, y])
    with pytest.raises(InvalidSignalError, match="different numbers of channels"):
        DecoupledSubspaceID().fit([u, u[:, :1]], [y, y])
    with pytest.raises(
        InvalidSignalError,
        match=r"u sequence 0 must have shape \(T, channels\).*got shape \(5, 2, 2\); give a non",
    ):
        DecoupledSubspaceID().fit(np.zeros((5, 2, 2)), y)


def test_too_short_raises_with_minimum_and_orders(small) -> None:
    u, y = small
    with pytest.raises(InsufficientDataError, match=r"at least T = 90 samples") as exc:
        DecoupledSubspaceID(horizon=10).fit(u[:60], y[:60])
    # the advice names a smaller horizon that fits these samples, and it does fit
    h = int(re.search(r"With horizon=(\d+)", str(exc.value)).group(1))
    assert h < 10
    DecoupledSubspaceID(horizon=h, n_det=1, n_stoch=1).fit(u[:60], y[:60])
    with pytest.raises(InsufficientDataError, match="No order can be identified"):
        DecoupledSubspaceID().fit(u[:5], y[:5])
    with pytest.raises(InsufficientDataError, match="n_stoch=40 exceeds the largest order"):
        DecoupledSubspaceID(horizon=10, n_stoch=40).fit(u, y)


def test_bad_parameters_raise(small) -> None:
    u, y = small
    bad = [
        (dict(horizon=0), "horizon=0 must be an integer >= 1"),
        (dict(instruments="xyz"), "instruments must be"),
        (dict(refine_steps=-1), "refine_steps=-1 must be an integer >= 0"),
        (dict(order_criterion="floor"), "order_criterion must be one of"),
        (dict(method="pem"), "method must be 'paper' or 'refined'"),
        (dict(stabilize="yes"), "stabilize must be True, False or 'auto'"),
        (dict(cv_folds=1), "cv_folds=1 must be an integer >= 2"),
        (dict(max_horizon=1), "max_horizon=1 must be an integer >= 2"),
        (dict(output_weights="pixels"), "output_weights must be"),
    ]
    for kw, msg in bad:
        with pytest.raises(InvalidSignalError, match=msg):
            DecoupledSubspaceID(**kw).fit(u, y)


def test_not_fitted_raises(small) -> None:
    u, y = small
    with pytest.raises(NotFittedError, match="call fit"):
        DecoupledSubspaceID().innovations(u, y)
    with pytest.raises(NotFittedError):
        DecoupledSubspaceID().simulate_deterministic(u)


def test_wrong_channels_after_fit(small) -> None:
    u, y = small
    model = DecoupledSubspaceID(n_det=1, n_stoch=1, horizon=4).fit(u, y)
    with pytest.raises(InvalidSignalError, match="u has 3 channels but the model was fitted"):
        model.simulate_deterministic(np.ones((10, 3)))
    with pytest.raises(InvalidSignalError, match="y has 2 channels but the model has 3"):
        model.innovations(u, y[:, :2])


# ---------------------------------------------------------------------------- numerics
def test_hankel_gram_is_exact(rng) -> None:
    seqs = [rng.standard_normal((t, 3)) for t in (25, 7, 40)]
    G, N = ss.hankel_gram(seqs, 6)
    ref = np.zeros_like(G)
    n = 0
    for z in seqs:
        for t in range(z.shape[0] - 5):
            w = z[t : t + 6].reshape(-1)
            ref += np.outer(w, w)
            n += 1
    np.testing.assert_allclose(G, ref, atol=1e-12)
    assert N == n == 57


@pytest.mark.parametrize("demean", [False, True])
@pytest.mark.parametrize("window", [1, 2, 6])
def test_hankel_gram_of_many_sequences_is_the_explicit_product(rng, demean, window) -> None:
    # sequences shorter than the window (no window), exactly one window long, and longer
    seqs = [rng.standard_normal((t, 2)) + rng.standard_normal(2) for t in (4, 6, 9, 30, 5, 17)]
    G, N = ss.hankel_gram(seqs, window, demean=demean)
    ref, n = np.zeros_like(G), 0
    for z in seqs:
        if z.shape[0] < window:
            continue
        W = np.array([z[t : t + window].reshape(-1) for t in range(z.shape[0] - window + 1)])
        if demean:
            W -= W.mean(axis=0)
        ref += W.T @ W
        n += W.shape[0]
    np.testing.assert_allclose(G, ref, atol=1e-11)
    assert N == n
    G0, N0 = ss.hankel_gram([z[:3] for z in seqs], 6, demean=demean)  # no window anywhere
    assert N0 == 0 and G0.shape == (12, 12) and not G0.any()


def test_empty_sequences_simulate_to_empty_outputs(rng) -> None:
    # an empty sequence anywhere in the batch: no output rows, the others unchanged
    A = ss.random_stable_matrix(3, rng, 0.5, 0.9)
    B, C, D = rng.standard_normal((3, 2)), rng.standard_normal((4, 3)), rng.standard_normal((4, 2))
    u = rng.standard_normal((70, 2))
    alone = ss.simulate(A, B, C, D, u)
    for us in (
        [u, np.zeros((0, 2))],
        [np.zeros((0, 2)), u],
        [np.zeros((0, 2)), u, np.zeros((0, 2))],
    ):
        ys = ss.simulate_many(A, B, C, D, us)
        assert [y.shape for y in ys] == [(x.shape[0], 4) for x in us]
        np.testing.assert_allclose(next(y for y in ys if len(y)), alone, atol=1e-12)
    zs = ss.input_sensitivity_many(A, C, [u, np.zeros((0, 2))])
    np.testing.assert_allclose(zs[0], ss.input_sensitivity(A, C, u), atol=1e-12)
    assert zs[1].shape[0] == 0


def test_simulate_matches_recursion(rng) -> None:
    A = ss.random_stable_matrix(5, rng, 0.5, 0.99)
    B, C, D = rng.standard_normal((5, 3)), rng.standard_normal((4, 5)), rng.standard_normal((4, 3))
    u, x0 = rng.standard_normal((300, 3)), rng.standard_normal(5)
    x, ref = x0.copy(), np.zeros((300, 4))
    for t in range(300):
        ref[t] = C @ x + D @ u[t]
        x = A @ x + B @ u[t]
    np.testing.assert_allclose(ss.simulate(A, B, C, D, u, x0), ref, atol=1e-10)


@pytest.mark.parametrize("lengths", [(300, 200), (50000,)], ids=["dense", "normal-eq"])
def test_fit_bd_x0_recovers_b_d_and_initial_states(rng, lengths) -> None:
    A = ss.random_stable_matrix(3, rng, 0.5, 0.95)
    B, C, D = rng.standard_normal((3, 2)), rng.standard_normal((4, 3)), rng.standard_normal((4, 2))
    us = [rng.standard_normal((t, 2)) for t in lengths]
    x0 = [rng.standard_normal(3) for _ in us]
    cs = [rng.standard_normal(4) for _ in us]
    ys = [ss.simulate(A, B, C, D, u, x) + c for u, x, c in zip(us, x0, cs, strict=True)]
    B2, D2, x02, cs2 = ss.fit_bd_x0(A, C, us, ys, offsets=True)
    np.testing.assert_allclose(B2, B, atol=1e-8)
    np.testing.assert_allclose(D2, D, atol=1e-8)
    for a, b in zip(x0 + cs, x02 + cs2, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-7)


def test_within_hankel_gram_removes_each_sequence_mean_window(rng) -> None:
    seqs = [rng.standard_normal((t, 3)) + 5 * rng.standard_normal(3) for t in (25, 7, 40)]
    G, _ = ss.hankel_gram(seqs, 6, demean=True)
    ref = np.zeros_like(G)
    for z in seqs:
        if z.shape[0] < 6:
            continue
        Wd = np.array([z[t : t + 6].reshape(-1) for t in range(z.shape[0] - 5)])
        Wd -= Wd.mean(axis=0)
        ref += Wd.T @ Wd
    np.testing.assert_allclose(G, ref, atol=1e-10)
    G2, _ = ss.hankel_gram([z + 3.0 for z in seqs], 6, demean=True)
    np.testing.assert_allclose(G2, G, atol=1e-9)


def test_batched_simulation_equals_one_sequence_at_a_time(rng) -> None:
    A = ss.random_stable_matrix(4, rng, 0.5, 0.99)
    B, C, D = rng.standard_normal((4, 2)), rng.standard_normal((3, 4)), rng.standard_normal((3, 2))
    us = [rng.standard_normal((t, 2)) for t in (75, 3, 200, 64)]
    x0s = [rng.standard_normal(4) for _ in us]
    many = ss.simulate_many(A, B, C, D, us, x0s)
    for u, x0, y in zip(us, x0s, many, strict=True):
        x, ref = x0.copy(), np.zeros((u.shape[0], 3))
        for t in range(u.shape[0]):
            ref[t] = C @ x + D @ u[t]
            x = A @ x + B @ u[t]
        np.testing.assert_allclose(y, ref, atol=1e-10)
    Z = ss.input_sensitivity_many(A, C, us)
    for u, z in zip(us, Z, strict=True):
        np.testing.assert_allclose(z, ss.input_sensitivity(A, C, u), atol=1e-12)


@pytest.mark.parametrize("offsets", [False, True])
def test_rest_fit_through_the_modes_equals_the_explicit_regressors(
    rng, monkeypatch, offsets
) -> None:
    """fit_bd_rest's fast path (the mode filters of all sequences at once, padded) gives the
    least squares of the explicit input sensitivities, and recovers a system at rest."""
    from facedyn.identify.sysid import fit_bd_rest, rest_state

    A = ss.random_stable_matrix(4, rng, 0.3, 0.9)
    B, C, D = rng.standard_normal((4, 2)), rng.standard_normal((3, 4)), rng.standard_normal((3, 2))
    us = [rng.standard_normal((t, 2)) for t in (120, 75, 31, 2)]
    cs = [rng.standard_normal(3) if offsets else np.zeros(3) for _ in us]
    ys = [
        ss.simulate(A, B, C, D, u, rest_state(A, B, u[0])) + c for u, c in zip(us, cs, strict=True)
    ]
    fast = fit_bd_rest(A, C, us, ys, offsets=offsets)
    np.testing.assert_allclose(fast[0], B, atol=1e-8)
    np.testing.assert_allclose(fast[1], D, atol=1e-8)
    for a, b in zip(fast[3], cs, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-8)
    noisy = [y + 0.3 * rng.standard_normal(y.shape) for y in ys]
    fast = fit_bd_rest(A, C, us, noisy, offsets=offsets)
    monkeypatch.setattr(ss, "_modal", lambda A, max_cond=1e6: None)
    slow = fit_bd_rest(A, C, us, noisy, offsets=offsets)
    flat = [(*r[:2], *r[2], *r[3]) for r in (fast, slow)]
    for a, b in zip(*flat, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)


def test_modal_normal_equations_equal_the_explicit_ones(rng, monkeypatch) -> None:
    """The fast path of fit_bd_x0 (mode filters, never forming Z) gives the same least
    squares as the explicit regressors, for several sequences with offsets."""
    A = ss.random_stable_matrix(5, rng, 0.3, 0.95)
    B, C, D = rng.standard_normal((5, 3)), rng.standard_normal((4, 5)), rng.standard_normal((4, 3))
    us = [rng.standard_normal((t, 3)) for t in (5000, 800, 90)]
    ys = [
        ss.simulate(A, B, C, D, u, rng.standard_normal(5)) + rng.standard_normal((u.shape[0], 4))
        for u in us
    ]
    fast = ss.fit_bd_x0(A, C, us, ys, offsets=True)
    monkeypatch.setattr(ss, "_modal", lambda A, max_cond=1e6: None)
    slow = ss.fit_bd_x0(A, C, us, ys, offsets=True)
    for a, b in zip(fast[:2], slow[:2], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)
    for a, b in zip(fast[2] + fast[3], slow[2] + slow[3], strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-7, atol=1e-9)
