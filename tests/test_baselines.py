"""Tests of facedyn.evaluate.baselines: cross-validation folds, and each baseline recovering a
known system."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from scipy.signal import lfilter

from facedyn.errors import InvalidSignalError
from facedyn.evaluate.baselines import (
    ARXBaseline,
    LaggedRidgeBaseline,
    MeanShapeBaseline,
    N4SIDBaseline,
    NearestNeighbourBaseline,
    cv_pieces,
    sample_gaussian,
)

HAS_SIPPY = importlib.util.find_spec("sippy_unipi") is not None


def test_cv_folds_hold_out_clips_or_time_blocks():
    by_clip = cv_pieces([10] * 12, groups=[0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10], n_folds=5)
    assert [p.fold for p in by_clip[:4]] == [0, 0, 1, 2]
    assert {(p.start, p.stop) for p in by_clip} == {(0, 10)}
    blocks = cv_pieces([100], n_folds=5)
    assert [(p.start, p.stop, p.fold) for p in blocks] == [
        (0, 20, 0),
        (20, 40, 1),
        (40, 60, 2),
        (60, 80, 3),
        (80, 100, 4),
    ]


def _fir_system(rng, n_seq=12, T=120):
    """y1(t) = u(t + 2) (future context), y2 an AR(1) driven by u; small noise."""
    us, ys = [], []
    for _ in range(n_seq):
        u = rng.standard_normal((T + 4, 1))
        y1 = u[4:, 0]
        y2 = lfilter([0.5], [1, -0.8], u[2:-2, 0])
        us.append(u[2:-2])
        ys.append(np.column_stack([y1, y2]) + 0.01 * rng.standard_normal((T, 2)))
    return us, ys


def test_lagged_ridge_finds_the_future_context(rng):
    us, ys = _fir_system(rng)
    b = LaggedRidgeBaseline().fit(us, ys)
    assert b.window_ >= 2
    ut = rng.standard_normal((204, 1))
    pred = b.predict(ut[2:-2])
    np.testing.assert_allclose(pred[5:-5, 0], ut[9:199, 0], atol=0.15)
    static = LaggedRidgeBaseline(windows=(0,)).fit(us, ys)
    assert static.cv_mse_[(0, static.alpha_)] > 5 * b.cv_mse_[(b.window_, b.alpha_)]
    assert b.residual_cov_.shape == (2, 2) and np.all(np.linalg.eigvalsh(b.residual_cov_) > 0)


def test_arx_recovers_an_ar_system_and_simulates_it(rng):
    us, ys = [], []
    for _ in range(10):
        u = rng.standard_normal((150, 1))
        y = lfilter([0.0, 0.4], [1, -0.7], u[:, 0])[:, None] + 0.01 * rng.standard_normal((150, 1))
        us.append(u)
        ys.append(y)
    b = ARXBaseline().fit(us, ys)
    assert b.spectral_radius_ == pytest.approx(0.7, abs=0.05)
    ut = rng.standard_normal((300, 1))
    truth = lfilter([0.0, 0.4], [1, -0.7], ut[:, 0])
    np.testing.assert_allclose(b.predict(ut)[20:, 0], truth[20:], atol=0.05)


def test_mean_and_nearest_neighbour_and_their_residuals(rng):
    T, k = 300, 3
    u = rng.standard_normal((T, k))
    y = u @ rng.standard_normal((k, 4)) + 7.0
    m = MeanShapeBaseline().fit([u[:150], u[150:]], [y[:150], y[150:]])
    np.testing.assert_allclose(m.predict(u[:5]), np.broadcast_to(y.mean(0), (5, 4)))
    nn = NearestNeighbourBaseline().fit(u, y)
    idx = np.array([7, 0, 299, 42])
    np.testing.assert_array_equal(nn.predict(u[idx]), y[idx])
    # out-of-fold residuals: not the zero an in-sample lookup would give
    assert np.trace(nn.residual_cov_) > 0.01
    with pytest.raises(InvalidSignalError, match="frames"):
        LaggedRidgeBaseline().fit(u[:-1], y)


def test_sampled_baseline_has_the_residual_covariance(rng):
    cov = np.array([[2.0, 0.6], [0.6, 1.0]])
    s = sample_gaussian(np.zeros((5000, 2)), cov, 4, rng)
    assert s.shape == (4, 5000, 2)
    np.testing.assert_allclose(np.cov(s.reshape(-1, 2).T), cov, atol=0.1)  # 20000 draws: sd 0.03


@pytest.mark.skipif(not HAS_SIPPY, reason="sippy_unipi is a bench extra (make bench-install)")
def test_n4sid_reaches_its_order_above_the_horizon(rng):
    us, ys = _fir_system(rng, n_seq=6, T=200)
    b = N4SIDBaseline(order=6, horizon=3).fit(us, ys)
    assert b.A_.shape == (6, 6)
    assert b.info_["horizon"] == 7 and b.info_["glued"]
