"""Tests of facedyn.identify.shape: the shape PCA of eq. (2), s(t) = s_mean + W y(t)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import subspace_angles

from facedyn.errors import InvalidSignalError, NotFittedError
from facedyn.identify.shape import ShapePCA


def _low_rank_shapes(rng, n_frames=200, n_points=20, rank=3, noise=0.0):
    """Shapes on a known rank-`rank` affine subspace, with decreasing component scales."""
    mean = rng.uniform(50, 300, size=(n_points, 2))
    basis, _ = np.linalg.qr(rng.standard_normal((2 * n_points, rank)))
    scales = np.array([10.0, 5.0, 2.0, 1.0, 0.5][:rank])
    coeffs = rng.standard_normal((n_frames, rank)) * scales
    S = mean.reshape(-1) + coeffs @ basis.T
    S = S + noise * rng.standard_normal(S.shape)
    return S.reshape(n_frames, n_points, 2), mean, basis


def test_round_trip_exact_at_full_rank(rng):
    pts = rng.uniform(0, 360, size=(12, 5, 2))  # 12 frames of 5 points: full rank is 2l = 10
    k = min(pts.shape[0], 2 * pts.shape[1])
    model = ShapePCA(n_components=k).fit(pts)
    back = model.inverse_transform(model.transform(pts))
    np.testing.assert_allclose(back, pts, rtol=0, atol=1e-9)
    assert model.components_.shape == (k, 10)
    np.testing.assert_allclose(model.components_ @ model.components_.T, np.eye(k), atol=1e-12)


def test_recovers_known_subspace_and_mean(rng):
    pts, mean, basis = _low_rank_shapes(rng, noise=0.05)
    model = ShapePCA(n_components=3).fit(pts)
    angles = subspace_angles(model.components_.T, basis)
    assert np.max(angles) < 0.02  # radians
    np.testing.assert_allclose(model.mean_, mean, atol=1.5)  # mean of 200 frames, sd <= 10
    y = model.transform(pts)
    np.testing.assert_allclose(y.var(axis=0, ddof=1), model.explained_variance_, rtol=1e-10)
    assert np.all(np.diff(model.explained_variance_) <= 0)
    # reconstruction error is only the isotropic noise
    resid = model.inverse_transform(y) - pts
    assert np.sqrt(np.mean(resid**2)) < 0.06


def test_variance_rule_picks_right_kw(rng):
    pts, _, _ = _low_rank_shapes(rng, rank=3, noise=1e-3)
    full = ShapePCA(n_components=6).fit(pts).explained_variance_ratio_
    cum = np.cumsum(full)
    for thr in (0.5, 0.9, 0.99, 0.999999):
        expected = int(np.argmax(cum >= thr) + 1)
        model = ShapePCA(variance=thr).fit(pts)
        assert model.n_components_ == expected
        assert model.explained_variance_ratio_.sum() >= thr - 1e-9
    # 3 true directions: 0.999999 of the variance needs exactly 3 components (noise is 1e-3)
    assert ShapePCA(variance=0.999999).fit(pts).n_components_ == 3


def test_fit_uses_only_given_frames(rng):
    pts, _, _ = _low_rank_shapes(rng)
    a = ShapePCA(n_components=2).fit(pts[:100])
    modified = pts.copy()
    modified[100:] += rng.normal(0, 50, size=modified[100:].shape)
    b = ShapePCA(n_components=2).fit(modified[:100])
    np.testing.assert_array_equal(a.components_, b.components_)


@pytest.mark.parametrize(
    "bad",
    [np.zeros((10, 5)), np.zeros((10, 5, 3)), np.zeros((4, 2, 2, 1))],
    ids=["2d", "last-axis-3", "4d"],
)
def test_bad_shapes_raise(bad):
    with pytest.raises(InvalidSignalError, match=r"\(n_frames, n_points, 2\).*got shape"):
        ShapePCA().fit(bad)


def test_nan_raises_with_location(rng):
    pts = rng.normal(size=(10, 4, 2))
    pts[3, 2, 1] = np.nan
    with pytest.raises(InvalidSignalError, match=r"NaN/Inf \(first at frame 3, point 2\)"):
        ShapePCA().fit(pts)


def test_transform_checks(rng):
    pts = rng.normal(size=(10, 4, 2))
    with pytest.raises(NotFittedError, match="not fitted"):
        ShapePCA().transform(pts)
    model = ShapePCA(n_components=2).fit(pts)
    with pytest.raises(InvalidSignalError, match="fitted on 4 points"):
        model.transform(rng.normal(size=(10, 5, 2)))
    with pytest.raises(InvalidSignalError, match=r"shape \(n_frames, 2\).*\(10, 3\)"):
        model.inverse_transform(np.zeros((10, 3)))
    with pytest.raises(InvalidSignalError, match=r"n_components=9 must be an integer in \[1, 8\]"):
        ShapePCA(n_components=9).fit(pts)
    with pytest.raises(InvalidSignalError, match="constant shape"):
        ShapePCA().fit(np.ones((10, 4, 2)))
    with pytest.raises(InvalidSignalError, match=r"variance=1.5 must be in \(0, 1\]"):
        ShapePCA(variance=1.5).fit(pts)
