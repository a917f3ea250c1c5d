"""Tests of facedyn.synthesis.observe: the observed-start filter on a known system."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from facedyn.errors import InvalidSignalError
from facedyn.synthesis.observe import estimate_start, masked_shape_coordinates, observed_start_y


def _system(rng, n=2, ns=2, m=2, p=4, r=0.01):
    def stable(k, rho):
        Q, _ = np.linalg.qr(rng.standard_normal((k, k)))
        return Q @ np.diag(rng.uniform(0.3, rho, k)) @ Q.T

    return SimpleNamespace(
        A_d_=stable(n, 0.9),
        B_d_=rng.standard_normal((n, m)),
        C_d_=rng.standard_normal((p, n)),
        D_d_=rng.standard_normal((p, m)) * 0.5,
        A_s_=stable(ns, 0.8),
        K_s_=rng.standard_normal((ns, p)) * 0.3,
        C_s_=rng.standard_normal((p, ns)),
        innovation_cov_=r * np.eye(p),
        u_mean_=rng.standard_normal(m),
        y_mean_=rng.uniform(50, 100, p),
        offsets_=[rng.standard_normal(p) * 3.0 for _ in range(6)],
    )


def _simulate(sys, u, xd, xs, c, e):
    uc = u - sys.u_mean_
    y = np.empty((u.shape[0], sys.C_d_.shape[0]))
    for t in range(u.shape[0]):
        y[t] = sys.y_mean_ + c + sys.C_d_ @ xd + sys.D_d_ @ uc[t] + sys.C_s_ @ xs + e[t]
        xd = sys.A_d_ @ xd + sys.B_d_ @ uc[t]
        xs = sys.A_s_ @ xs + sys.K_s_ @ e[t]
    return y


def test_recovers_a_known_offset_and_initial_state(rng):
    sys = _system(rng)
    T, n0, p = 120, 40, 4
    u = sys.u_mean_ + rng.standard_normal((T, 2))
    sys.innovation_cov_ = 0.25 * np.eye(p)
    # a start the model finds plausible: states of the size of their stationary spread
    xd0, xs0, c = np.array([1.5, -2.0]), np.array([0.4, -0.3]), np.array([4.0, -3.0, 2.0, 1.0])
    e = rng.standard_normal((T, p)) * 0.5
    y = _simulate(sys, u, xd0, xs0, c, e)
    est = estimate_start(sys, u, y[:n0])
    z = np.concatenate([est.xd0, est.offset, est.xs0])
    sd = np.sqrt(np.diag(est.covariance))
    assert np.all(np.abs(z - np.concatenate([xd0, c, xs0])) < 4 * sd)  # within the posterior
    np.testing.assert_allclose(est.offset, c, atol=0.3)
    np.testing.assert_allclose(est.xd0, xd0, atol=0.5)
    np.testing.assert_allclose(est.xs0, xs0, atol=0.5)
    # the filter's innovations approach the true ones once the start is known
    assert np.abs(est.innovations[10:] - e[10:n0]).mean() < 0.3 * np.abs(e).mean()
    # continuing from the filtered state with the true innovations gives the clip back
    # (up to the estimate's error, whose state part decays)
    back = observed_start_y(sys, u, est, e[n0:])
    assert np.abs(back[n0:] - y[n0:]).mean() < 0.2
    np.testing.assert_allclose(back[n0 + 15 :], y[n0 + 15 :], atol=0.3)
    # the deterministic continuation is the conditional mean: its error is the noise's part
    det = observed_start_y(sys, u, est)
    clean = _simulate(sys, u, xd0, xs0, c, np.zeros_like(e))
    cold = _simulate(sys, u, np.zeros(2), np.zeros(2), np.zeros(p), np.zeros_like(e))
    assert np.abs(det[n0:] - y[n0:]).mean() < 0.5 * np.abs(cold[n0:] - y[n0:]).mean()
    assert np.abs(det[n0:] - clean[n0:]).mean() < 0.3


def test_unobserved_frames_are_predicted_and_errors_are_named(rng):
    sys = _system(rng)
    T, n0 = 60, 30
    u = sys.u_mean_ + rng.standard_normal((T, 2))
    c = np.array([2.0, -1.0, 0.5, 3.0])
    e = rng.standard_normal((T, 4)) * 0.1  # innovation_cov_ 0.01 I
    y = _simulate(sys, u, np.zeros(2), np.zeros(2), c, e)[:n0]
    y[10:15] = np.nan
    est = estimate_start(sys, u, y)
    assert np.isnan(est.innovations[10:15]).all()
    np.testing.assert_allclose(est.offset, c, atol=0.15)
    with pytest.raises(InvalidSignalError, match="no observed frame"):
        estimate_start(sys, u, np.full((5, 4), np.nan))
    with pytest.raises(InvalidSignalError, match="y_observed must have shape"):
        estimate_start(sys, u, np.zeros((5, 3)))


def test_masked_shape_coordinates_ignore_the_unmeasured_points(rng):
    l, kw, T = 10, 3, 8
    Q, _ = np.linalg.qr(rng.standard_normal((2 * l, kw)))
    shape = SimpleNamespace(components_=Q.T, mean_=rng.standard_normal((l, 2)))
    y = rng.standard_normal((T, kw))
    pts = (shape.mean_.reshape(-1) + y @ Q.T).reshape(T, l, 2)
    mask = rng.random((T, l)) > 0.2
    mask[0] = False  # nothing measured: undefined
    pts[~mask] = 1e6
    got = masked_shape_coordinates(shape, pts, mask)
    assert np.isnan(got[0]).all()
    np.testing.assert_allclose(got[1:], y[1:], atol=1e-9)
