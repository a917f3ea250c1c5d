"""facedyn.identify._oe.oe_refine (output-error refinement of the deterministic subsystem) and
DecoupledSubspaceID(method="oe"): recovery of a known system, exact gradients, never worse
than the start, the rest-state convention, bad inputs."""

from __future__ import annotations

import numpy as np
import pytest

from facedyn.errors import InvalidSignalError
from facedyn.identify import _subspace as ss
from facedyn.identify._oe import OEResult, _Problem, oe_refine
from facedyn.identify.sysid import METHODS, DecoupledSubspaceID
from facedyn.io.modelfile import FacedynModel, load_model, save_model

N, M, P = 4, 2, 3


def _system(rng):
    A = ss.random_stable_matrix(N, rng, 0.5, 0.9)
    return (
        A,
        rng.standard_normal((N, M)),
        rng.standard_normal((P, N)),
        0.3 * rng.standard_normal((P, M)),
    )


def _data(rng, sysd, K=60, T=75, noise=0.05):
    """Sequences that start at rest for their first input, with a random offset each and
    small white output noise (centred like the caller does)."""
    A, B, C, D = sysd
    us, ys = [], []
    for _ in range(K):
        u = ss.simulate(
            0.7 * np.eye(M), np.eye(M), np.eye(M), np.zeros((M, M)), rng.standard_normal((T, M))
        )
        x0 = np.linalg.solve(np.eye(N) - A, B @ u[0])
        y = (
            ss.simulate(A, B, C, D, u, x0)
            + noise * rng.standard_normal((T, P))
            + rng.standard_normal(P)
        )
        us.append(u)
        ys.append(y)
    mu, my = np.concatenate(us).mean(0), np.concatenate(ys).mean(0)
    return [u - mu for u in us], [y - my for y in ys]


def _perturbed(rng, sysd, size=0.05):
    A, B, C, D = sysd
    Ap = ss.stabilize_matrix(A + size * rng.standard_normal(A.shape), 0.98)[0]
    return (
        Ap,
        B + 2 * size * rng.standard_normal(B.shape),
        C + 2 * size * rng.standard_normal(C.shape),
        D,
    )


def _markov(A, B, C, D, k=20):
    out, Ak = [D], np.eye(A.shape[0])
    for _ in range(k):
        out.append(C @ Ak @ B)
        Ak = A @ Ak
    return np.array(out)


def _fresh_cost(mdl, us, ys):
    """Simulation error on fresh sequences from rest, each with its offset fitted."""
    A, B, C, D = mdl
    return oe_refine(A, B, C, D, us, ys, initial="rest", max_iter=0).cost_start


@pytest.mark.parametrize("initial", ["rest", "fitted"])
def test_recovers_a_known_system_from_a_perturbed_start(rng, initial):
    sysd = _system(rng)
    us, ys = _data(rng, sysd)
    start = _perturbed(rng, sysd)
    r = oe_refine(*start, us, ys, initial=initial, max_iter=500)
    assert isinstance(r, OEResult) and r.converged, r.message
    assert r.cost_end < 0.1 * r.cost_start
    us2, ys2 = _data(rng, sysd)
    true = _fresh_cost(sysd, us2, ys2)
    assert _fresh_cost((r.A, r.B, r.C, r.D), us2, ys2) <= 1.03 * true
    assert _fresh_cost(start, us2, ys2) > 3 * true  # the start was far from it
    mk, mk_true = _markov(r.A, r.B, r.C, r.D), _markov(*sysd)
    np.testing.assert_allclose(mk, mk_true, atol=0.02 * np.abs(mk_true).max())
    lam = np.sort_complex(np.linalg.eigvals(r.A))
    np.testing.assert_allclose(lam, np.sort_complex(np.linalg.eigvals(sysd[0])), atol=0.01)


@pytest.mark.parametrize("initial", ["rest", "fitted"])
@pytest.mark.parametrize("T", [40, 450])  # the per-sample batch and the blocked long path
def test_gradient_matches_finite_differences(rng, initial, T):
    sysd = _system(rng)
    us, ys = _data(rng, sysd, K=3, T=T, noise=0.3)
    us[1], ys[1] = us[1][: T // 2], ys[1][: T // 2]  # unequal lengths: the padding mask
    prob = _Problem(us, ys, initial, True, np.ones(P), np.ones(M), 1.0)
    A, B, C, _ = _perturbed(rng, sysd, 0.1)
    Pm = B if initial == "rest" else C
    g = prob.evaluate(A, Pm)[1]
    th = np.concatenate([A.ravel(), Pm.ravel()])
    h = 1e-6 * max(1.0, np.abs(th).max())
    gn = np.empty_like(th)
    for i in range(th.size):
        e = np.zeros_like(th)
        e[i] = h
        fp, fm = (
            prob.evaluate(x[: N * N].reshape(N, N), x[N * N :].reshape(Pm.shape), grad=False)[0]
            for x in (th + e, th - e)
        )
        gn[i] = (fp - fm) / (2 * h)
    np.testing.assert_allclose(g, gn, rtol=1e-5, atol=1e-6 * np.abs(gn).max())


#: The warning oe_refine gives when it stops at max_iter (and records converged=False).
IGNORE_STOPPED_AT_MAX_ITER = (
    "ignore:oe_refine stopped at max_iter:facedyn.errors.FacedynConvergenceWarning"
)


@pytest.mark.filterwarnings(IGNORE_STOPPED_AT_MAX_ITER)  # max_iter = 1 and 3 stop it on purpose
@pytest.mark.parametrize("initial", ["rest", "fitted"])
def test_never_worse_than_the_start(rng, initial):
    sysd = _system(rng)
    us, ys = _data(rng, sysd, K=10)
    for start in (_perturbed(rng, sysd, 0.2), sysd):
        for it in (1, 3, 200):
            r = oe_refine(*start, us, ys, initial=initial, max_iter=it)
            assert r.cost_end <= r.cost_start
            again = oe_refine(r.A, r.B, r.C, r.D, us, ys, initial=initial, max_iter=0)
            np.testing.assert_allclose(again.cost_start, r.cost_end, rtol=1e-8)
    # refining the result again finds nothing better: the start comes back, said so
    r2 = oe_refine(r.A, r.B, r.C, r.D, us, ys, initial=initial, max_iter=50)
    assert r2.cost_end <= r2.cost_start
    assert r2.cost_end >= r.cost_end * (1 - 1e-6)


def test_unstable_start_is_stabilised_and_the_result_stable(rng):
    sysd = _system(rng)
    us, ys = _data(rng, sysd, K=10)
    A, B, C, D = sysd
    r = oe_refine(A * (1.1 / ss.spectral_radius(A)), B, C, D, us, ys, max_iter=100)
    assert ss.spectral_radius(r.A) < 0.999
    assert "outside radius" in r.message and r.cost_end <= r.cost_start


# noise-free data: the cost falls towards 0 (7e-13 after 50 iterations) without meeting the
# relative tolerance; the test is about the initial states, not the optimum
@pytest.mark.filterwarnings(IGNORE_STOPPED_AT_MAX_ITER)
def test_rest_reproduces_the_true_initial_state_convention(rng):
    sysd = _system(rng)
    us, ys = _data(rng, sysd, K=5, noise=0.0)
    A, B, C, D = sysd
    r = oe_refine(A, B, C, D, us, ys, initial="rest", max_iter=0)
    for u, x0 in zip(us, r.initial_states, strict=True):
        np.testing.assert_allclose(x0, np.linalg.solve(np.eye(N) - A, B @ u[0]), rtol=1e-12)
    # noise-free data from rest: the true system has zero simulation error, offsets fitted
    assert r.cost_start <= 1e-18 * sum(np.sum(y**2) for y in ys)
    r = oe_refine(*_perturbed(rng, sysd), us, ys, initial="rest", max_iter=50)
    for u, x0 in zip(us, r.initial_states, strict=True):
        np.testing.assert_allclose(x0, np.linalg.solve(np.eye(N) - r.A, r.B @ u[0]), rtol=1e-8)


@pytest.mark.parametrize(
    ("mutate", "match"),
    [
        (
            lambda us, ys: (us, [ys[0].copy() * np.nan, *ys[1:]]),
            r"ys sequence 0 of shape \(20, 3\) contains NaN/Inf \(first at sample 0,",
        ),
        (lambda us, ys: (us, [ys[0][:-1], *ys[1:]]), "samples but y has"),
        (lambda us, ys: (us, ys[:-1]), "input sequences but"),
        (
            lambda us, ys: ([u[:, :1] for u in us], ys),
            r"us sequence 0 must have shape \(T_k, 2\).*got shape \(20, 1\)",
        ),
        (lambda us, ys: (us[0], ys), "non-empty list"),
    ],
)
def test_bad_inputs_raise(rng, mutate, match):
    sysd = _system(rng)
    us, ys = _data(rng, sysd, K=3, T=20)
    us, ys = mutate(us, ys)
    with pytest.raises(InvalidSignalError, match=match):
        oe_refine(*sysd, us, ys)


def test_bad_options_raise(rng):
    sysd = _system(rng)
    us, ys = _data(rng, sysd, K=2, T=20)
    A, B, C, D = sysd
    for kw, match in (
        ({"initial": "zero"}, "initial must be"),
        ({"weights": np.ones(P + 1)}, "weights must be"),
        ({"weights": -np.ones(P)}, "weights must be"),
        ({"radius": 0.0}, "radius must be"),
        ({"max_iter": -1}, "max_iter=-1 must be an integer >= 0"),
    ):
        with pytest.raises(InvalidSignalError, match=match):
            oe_refine(A, B, C, D, us, ys, **kw)
    with pytest.raises(InvalidSignalError, match="A contains NaN"):
        oe_refine(A * np.nan, B, C, D, us, ys)
    with pytest.raises(InvalidSignalError, match="C has shape"):
        oe_refine(A, B, C.T, D, us, ys)


# --------------------------------------------------------------------------- estimator
def test_estimator_method_oe(rng, tmp_path):
    assert "oe" in METHODS
    sysd = _system(rng)
    us, ys = _data(rng, sysd, K=40, noise=0.1)
    common = {"n_det": N, "n_stoch": 0, "horizon": 5, "stabilize": True}
    paper = DecoupledSubspaceID(method="paper", **common).fit(us, ys)
    est = DecoupledSubspaceID(method="oe", det_initial="rest", **common).fit(us, ys)
    info = est.refinement_
    assert info["ran"] and info["initial"] == "rest" and info["cost_end"] <= info["cost_start"]
    # the deterministic simulation from rest on fresh clips is at least as good as paper's
    us2, ys2 = _data(rng, sysd)

    def fresh(e):
        return _fresh_cost((e.A_d_, e.B_d_, e.C_d_, e.D_d_), us2, ys2)

    assert fresh(est) <= fresh(paper)
    for u, x0 in zip(us, est.initial_states_, strict=True):  # at rest for u(0), centred
        x_rest = np.linalg.solve(np.eye(N) - est.A_d_, est.B_d_ @ (u[0] - est.u_mean_))
        np.testing.assert_allclose(x0, x_rest, rtol=1e-6, atol=1e-9)
    path = tmp_path / "m.npz"
    save_model(path, FacedynModel(components={"system": est}))
    back = load_model(path).components["system"]
    assert back.get_params() == est.get_params()
    assert back.refinement_ == est.refinement_
    np.testing.assert_array_equal(back.A_d_, est.A_d_)


def test_estimator_det_initial_validated(rng):
    sysd = _system(rng)
    us, ys = _data(rng, sysd, K=10)
    with pytest.raises(InvalidSignalError, match="det_initial must be"):
        DecoupledSubspaceID(n_det=N, n_stoch=0, method="oe", det_initial="zero").fit(us, ys)
    with pytest.raises(InvalidSignalError, match="method must be 'paper' or 'refined' or 'oe'"):
        DecoupledSubspaceID(method="pem").fit(us, ys)
