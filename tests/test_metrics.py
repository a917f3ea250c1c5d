"""Tests of facedyn.evaluate.metrics: metrics against the tracked truth on hand-made cases."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.signal import lfilter

from facedyn.errors import InvalidSignalError
from facedyn.evaluate.metrics import (
    aperture_correlation,
    audio_envelope,
    av_offset,
    diversity,
    increment_kurtosis,
    lip_aperture,
    lip_vertex_error,
    lmd,
    mouth_points,
    mouth_width,
    normalized_rmse,
    per_point_error,
    rmse_px,
    velocity_error,
)


def _traj(rng: np.random.Generator, T: int = 40, l: int = 12) -> np.ndarray:
    base = rng.uniform(50, 250, size=(l, 2))
    return base + np.cumsum(rng.standard_normal((T, l, 2)), axis=0)


def test_zero_error_gives_zero_and_correlation_one(rng):
    truth = _traj(rng)
    mouth = np.arange(6)
    assert rmse_px(truth, truth) == 0.0
    assert lmd(truth, truth, mouth) == 0.0
    assert lip_vertex_error(truth, truth, mouth) == 0.0
    assert velocity_error(truth, truth) == 0.0
    assert normalized_rmse(truth, truth, 10.0) == 0.0
    assert aperture_correlation(truth, truth, mouth) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_array_equal(per_point_error(truth, truth), np.zeros(truth.shape[:2]))


def test_constant_shift_gives_known_errors(rng):
    truth = _traj(rng)
    d = 2.5
    theta = 0.7
    synth = truth + d * np.array([np.cos(theta), np.sin(theta)])
    mouth = np.array([1, 3, 5, 7])
    assert rmse_px(truth, synth) == pytest.approx(d, rel=1e-12)
    assert lmd(truth, synth, mouth) == pytest.approx(d, rel=1e-12)
    assert lip_vertex_error(truth, synth, mouth) == pytest.approx(d**2, rel=1e-12)
    assert velocity_error(truth, synth) == pytest.approx(0.0, abs=1e-12)
    width = mouth_width(truth[0], mouth)
    assert normalized_rmse(truth, synth, width) == pytest.approx(d / width, rel=1e-12)
    np.testing.assert_allclose(per_point_error(truth, synth), d, rtol=1e-12)
    # a shift of the whole aperture series leaves its correlation at 1
    assert aperture_correlation(truth, synth, mouth) == pytest.approx(1.0, abs=1e-12)


def test_lve_takes_the_worst_point_and_velocity_error_sees_motion():
    truth = np.zeros((4, 3, 2))
    synth = truth.copy()
    synth[:, 0, 0] = 1.0  # point 0 off by 1 px
    synth[:, 1, 1] = 3.0  # point 1 off by 3 px
    assert lip_vertex_error(truth, synth, [0, 1, 2]) == pytest.approx(9.0)
    assert lmd(truth, synth, [0, 1, 2]) == pytest.approx(4.0 / 3.0)
    ramp = truth.copy()
    ramp[:, :, 0] = np.arange(4)[:, None] * 2.0  # moves 2 px/frame, truth does not
    assert velocity_error(truth, ramp) == pytest.approx(2.0)


def test_metric_errors_name_the_problem(rng):
    truth = _traj(rng)
    with pytest.raises(InvalidSignalError, match="synth has shape"):
        rmse_px(truth, truth[:-1])
    with pytest.raises(InvalidSignalError, match=r"shape \(n_frames, n_points, 2\)"):
        rmse_px(truth[..., 0], truth[..., 0])
    with pytest.raises(InvalidSignalError, match="outside"):
        lmd(truth, truth, [0, 99])
    bad = truth.copy()
    bad[3, 2, 0] = np.nan
    with pytest.raises(InvalidSignalError, match="NaN"):
        velocity_error(truth, bad)
    with pytest.raises(InvalidSignalError, match="zero horizontal extent"):
        mouth_width(np.array([[1.0, 2.0], [1.0, 5.0]]), [0, 1])


def test_mouth_width_and_lip_aperture_known_geometry():
    ref = np.array([[10.0, 50.0], [30.0, 45.0], [30.0, 55.0], [50.0, 50.0], [30.0, 10.0]])
    mouth = np.array([0, 1, 2, 3])
    assert mouth_width(ref, mouth) == pytest.approx(40.0)
    opening = np.array([0.0, 2.0, 6.0, 1.0])
    pts = np.repeat(ref[None], 4, axis=0)
    pts[:, 1, 1] -= opening / 2
    pts[:, 2, 1] += opening / 2
    ap = lip_aperture(pts, upper_idx=[1], lower_idx=[2])
    np.testing.assert_allclose(ap, 10.0 + opening)
    ap_q = lip_aperture(pts, mouth, q=0.0)  # max - min of y among the mouth points
    np.testing.assert_allclose(ap_q, 10.0 + opening)


def test_mouth_points_by_motion_and_by_geometry(rng):
    l = 20
    ref = np.column_stack([rng.uniform(0, 100, l), rng.uniform(0, 100, l)])
    lower = np.flatnonzero(ref[:, 1] >= np.median(ref[:, 1]))
    movers = np.sort(lower[:4])
    T = 200
    pts = np.repeat(ref[None], T, axis=0) + 0.05 * rng.standard_normal((T, l, 2))
    pts[:, movers, 1] += 5.0 * np.sin(np.arange(T) / 5.0)[:, None]
    # a rigid head translation moves every point and must not decide
    pts += 20.0 * np.sin(np.arange(T) / 17.0)[:, None, None]
    np.testing.assert_array_equal(mouth_points(ref, 4, train_points=pts), movers)
    # geometry only: nearest to (median x, 80th percentile y) among the lower half
    ref2 = np.array([[50.0, 10.0], [50.0, 85.0], [48.0, 80.0], [10.0, 90.0], [90.0, 60.0]])
    np.testing.assert_array_equal(mouth_points(ref2, 2), [1, 2])
    assert mouth_points(ref2, 50).size == 5


@pytest.mark.parametrize("k", [3, -2, 0])
def test_av_offset_recovers_a_known_lag(rng, k):
    fps = 25.0
    raw = lfilter([1.0], [1.0, -0.8], rng.standard_normal(400))
    env = raw[10:-10]
    aperture = raw[10 + k : raw.size - 10 + k]  # aperture[t] = env[t + k]: mouth leads by k
    off = av_offset(aperture, env, fps, max_lag_frames=6)
    assert off.lag_frames == k
    assert off.lag_ms == pytest.approx(k * 40.0)
    assert off.peak_correlation == pytest.approx(1.0, abs=1e-9)


def test_av_offset_errors():
    with pytest.raises(InvalidSignalError, match="constant"):
        av_offset(np.ones(50), np.arange(50.0), 25.0, 5)
    with pytest.raises(InvalidSignalError, match="frames but the envelope"):
        av_offset(np.arange(50.0), np.arange(49.0), 25.0, 5)


def test_audio_envelope_follows_loudness():
    from facedyn.io.media import Audio

    rate, fps = 8000, 25.0
    x = np.zeros(rate * 2, np.float32)
    x[rate // 2 : rate] = 0.5 * np.sign(np.sin(np.arange(rate // 2) * 0.3))
    env = audio_envelope(Audio(x, rate), fps, 50)
    assert env[:10].max() == 0.0
    np.testing.assert_allclose(env[15:22], 0.5, rtol=0.02)
    assert env[30:].max() == 0.0


def test_diversity(rng):
    one = _traj(rng)
    assert diversity(np.stack([one, one, one])) == pytest.approx(0.0, abs=1e-9)
    d = 1.5
    shift = np.zeros(2)
    shift[0] = d
    assert diversity(np.stack([one + shift, one - shift])) == pytest.approx(d)
    with pytest.raises(InvalidSignalError, match="n_samples, n_frames"):
        diversity(one)


def test_increment_kurtosis_gaussian_and_laplace(rng):
    T, l = 20001, 6
    scales = np.linspace(0.5, 5.0, l)[None, :, None]  # unequal amplitudes must not matter
    g = np.cumsum(rng.standard_normal((T, l, 2)) * scales, axis=0)
    lap = np.cumsum(rng.laplace(size=(T, l, 2)) * scales, axis=0)
    assert increment_kurtosis(g) == pytest.approx(0.0, abs=0.1)
    assert increment_kurtosis(lap) == pytest.approx(3.0, abs=0.35)
    assert math.isnan(increment_kurtosis(np.ones((10, 3, 2))))


def test_masked_samples_are_not_scored(rng):
    """Filled samples (mask False) may hold anything, even NaN: the metrics ignore them."""
    truth = _traj(rng, T=60, l=10)
    synth = truth + rng.standard_normal(truth.shape) * 0.5
    mask = rng.random(truth.shape[:2]) > 0.2
    bad = truth.copy()
    bad[~mask] = np.nan
    keep = np.where(mask[:, :, None], truth, 0.0)
    err = np.linalg.norm(truth - synth, axis=2)
    assert rmse_px(bad, synth, mask) == pytest.approx(np.sqrt(np.mean(err[mask] ** 2)))
    mouth = np.arange(5)
    assert lmd(bad, synth, mouth, mask) == pytest.approx(err[:, mouth][mask[:, mouth]].mean())
    step = mask[1:] & mask[:-1]
    dv = np.linalg.norm(np.diff(truth, axis=0) - np.diff(synth, axis=0), axis=2)
    assert velocity_error(bad, synth, mask) == pytest.approx(np.sqrt(np.mean(dv[step] ** 2)))
    assert increment_kurtosis(bad, mask) == pytest.approx(increment_kurtosis(keep, mask))
    with pytest.raises(InvalidSignalError, match="NaN/Inf"):
        rmse_px(bad, synth)
    with pytest.raises(InvalidSignalError, match="NaN/Inf at samples the mask scores"):
        rmse_px(bad, synth, np.ones(mask.shape, bool))
    with pytest.raises(InvalidSignalError, match="scores no sample"):
        rmse_px(truth, synth, np.zeros(mask.shape, bool))
