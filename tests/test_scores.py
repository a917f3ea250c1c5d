"""Tests of facedyn.evaluate.scores: scores of sampled motion (energy, variogram, coverage, PIT,
spectra) against closed forms and on calibrated and miscalibrated samplers."""

from __future__ import annotations

import numpy as np
import pytest

from facedyn.errors import InvalidSignalError
from facedyn.evaluate.scores import (
    checked,
    coverage_by_frame,
    coverage_counts,
    energy_score,
    interval_coverage,
    interval_coverages,
    log_spectral_distance,
    pit_deviation,
    pit_histogram,
    pit_values,
    runs,
    spectrum,
    variogram_score,
    velocity_wasserstein,
    welch_length,
)


def _normal_crps(y, mu, sd):
    from scipy.stats import norm

    z = (y - mu) / sd
    return sd * (z * (2 * norm.cdf(z) - 1) + 2 * norm.pdf(z) - 1 / np.sqrt(np.pi))


def test_energy_score_is_the_crps_in_one_dimension(rng):
    """One point whose y never differs: the energy score is the CRPS of the x coordinate,
    whose closed form for a Gaussian is known (Gneiting and Raftery 2007)."""
    T, S = 6000, 20
    y = rng.standard_normal(T) * 1.5
    truth = np.zeros((T, 1, 2))
    truth[:, 0, 0] = y
    smp = np.zeros((S, T, 1, 2))
    smp[:, :, 0, 0] = 0.3 + rng.standard_normal((S, T))
    es = energy_score(truth, smp)
    assert es.mean() == pytest.approx(_normal_crps(y, 0.3, 1.0).mean(), rel=0.02)
    # a point forecast: the Euclidean error
    np.testing.assert_allclose(energy_score(truth, smp[0]), np.abs(y - smp[0, :, 0, 0]))


def test_scoring_rules_prefer_the_true_distribution(rng):
    T, l, S = 300, 12, 20
    mu = rng.standard_normal((T, l, 2)) * 3
    truth = mu + rng.standard_normal((T, l, 2))
    es, vs = {}, {}
    for name, sd in (("true", 1.0), ("narrow", 0.3), ("wide", 3.0)):
        smp = mu + sd * rng.standard_normal((S, T, l, 2))
        es[name] = energy_score(truth, smp).mean()
        vs[name] = variogram_score(truth, smp).mean()
    es["mean"] = energy_score(truth, mu).mean()
    assert es["true"] < min(es["narrow"], es["wide"], es["mean"])
    assert vs["true"] < min(vs["narrow"], vs["wide"])
    assert np.all(variogram_score(truth, truth[None]) == 0.0)


def test_variogram_score_by_hand():
    truth = np.array([[[0.0, 0.0], [4.0, 1.0]]])  # one frame, 2 points: coordinates 0, 0, 4, 1
    smp = np.array([[[[0.0, 0.0], [1.0, 1.0]]], [[[0.0, 0.0], [9.0, 1.0]]]])
    y = np.array([0.0, 0.0, 4.0, 1.0])
    xs = [np.array([0.0, 0.0, 1.0, 1.0]), np.array([0.0, 0.0, 9.0, 1.0])]
    total = 0.0
    pairs = [(a, b) for a in range(4) for b in range(a + 1, 4)]
    for a, b in pairs:
        vx = np.mean([np.sqrt(abs(x[a] - x[b])) for x in xs])
        total += (np.sqrt(abs(y[a] - y[b])) - vx) ** 2
    assert variogram_score(truth, smp)[0] == pytest.approx(total / len(pairs))
    # point 1 unmeasured: only the pair (x0, y0) is left, and it matches
    mask = np.array([[True, False]])
    assert variogram_score(truth, smp, mask)[0] == pytest.approx(0.0)


def test_coverage_and_pit_of_calibrated_and_overconfident_samplers(rng):
    T, l, S = 400, 15, 20
    mu = rng.standard_normal((T, l, 2))
    truth = mu + rng.standard_normal((T, l, 2))
    good = mu + rng.standard_normal((S, T, l, 2))
    narrow = mu + 0.3 * rng.standard_normal((S, T, l, 2))
    assert interval_coverage(truth, good, 0.5) == pytest.approx(0.5, abs=0.02)
    assert interval_coverage(truth, good, 0.9) == pytest.approx(0.9, abs=0.02)
    assert interval_coverage(truth, mu, 0.9) == 0.0  # a point forecast covers nothing
    h_good = pit_histogram(pit_values(truth, good))
    h_narrow = pit_histogram(pit_values(truth, narrow))
    assert pit_deviation(h_good) < 0.02
    assert pit_deviation(h_narrow) > 0.3
    assert h_narrow[0] > 3 * h_narrow[5] and h_narrow[-1] > 3 * h_narrow[5]  # U shape
    np.testing.assert_array_equal(pit_values(truth, good, seed=3), pit_values(truth, good, seed=3))


def test_coverage_counts_give_the_coverage_of_any_frames(rng):
    T, l, S = 60, 7, 20
    mu = rng.standard_normal((T, l, 2))
    truth = mu + rng.standard_normal((T, l, 2))
    samples = mu + rng.standard_normal((S, T, l, 2))
    mask = rng.random((T, l)) > 0.2
    mask[10] = False  # a frame with nothing scored
    inside, scored = coverage_counts(truth, samples, [0.5, 0.9], mask)
    assert inside.shape == (2, T) and scored.dtype == np.int64 and scored[10] == 0
    for k, level in enumerate((0.5, 0.9)):  # numpy's Weibull quantiles, counted by hand
        lo, hi = np.quantile(samples, [(1 - level) / 2, (1 + level) / 2], axis=0, method="weibull")
        hit = (truth >= lo) & (truth <= hi) & (hi > lo) & mask[:, :, None]
        np.testing.assert_array_equal(inside[k], hit.sum(axis=(1, 2)))
    np.testing.assert_array_equal(scored, 2 * mask.sum(axis=1))
    for a, b in ((0, T), (5, 23), (10, 11), (40, 60)):
        for k, level in enumerate((0.5, 0.9)):
            alone = interval_coverages(truth[a:b], samples[:, a:b], [level], mask[a:b])[0]
            n = int(scored[a:b].sum())
            assert (n == 0 and np.isnan(alone)) or int(inside[k, a:b].sum()) / n == alone
    for k, level in enumerate((0.5, 0.9)):
        cov, n = coverage_by_frame(truth, samples, level, mask)
        np.testing.assert_array_equal(n, scored)
        with np.errstate(invalid="ignore"):
            np.testing.assert_array_equal(
                cov, np.where(n > 0, inside[k] / np.maximum(n, 1), np.nan)
            )
    with pytest.raises(InvalidSignalError, match="level"):
        coverage_counts(truth, samples, [1.0], mask)


def test_checked_inputs_score_as_the_arrays_and_are_checked_once(rng):
    T, l, S = 30, 5, 8
    truth = rng.standard_normal((T, l, 2))
    truth[3, 1] = np.nan  # unscored, so it may be NaN
    mask = np.ones((T, l), bool)
    mask[3, 1] = False
    samples = rng.standard_normal((S, T, l, 2))
    chk = checked(truth, samples, mask)
    assert chk.truth[3, 1].tolist() == [0.0, 0.0] and chk.samples.dtype == np.float64
    np.testing.assert_array_equal(energy_score(chk, None), energy_score(truth, samples, mask))
    np.testing.assert_array_equal(
        variogram_score(chk, None, points=[0, 2]), variogram_score(truth, samples, mask, [0, 2])
    )
    np.testing.assert_array_equal(
        pit_values(chk, None, seed=4), pit_values(truth, samples, mask, 4)
    )
    assert velocity_wasserstein(chk, None) == velocity_wasserstein(truth, samples, mask)
    bad = samples.copy()
    bad[1, 2, 0, 1] = np.inf
    with pytest.raises(InvalidSignalError, match=r"samples .* contains NaN/Inf"):
        checked(truth, bad, mask)


def test_spectrum_of_white_noise_and_log_spectral_distance(rng):
    fps, T, sd = 25.0, 4000, 2.0
    x = rng.standard_normal((T, 3)) * sd
    f, p, n = spectrum(x, np.ones(T, bool), fps, 32)
    assert f[-1] == pytest.approx(fps / 2) and n > 100
    np.testing.assert_allclose(p[1:-1].mean(), 2 * sd**2 / fps, rtol=0.05)  # one-sided PSD
    assert log_spectral_distance(p, 2 * p) == pytest.approx(10 * np.log10(2))
    assert np.isnan(log_spectral_distance(p, np.zeros_like(p)))
    # runs shorter than a segment are left out; gaps split the runs
    valid = np.ones(T, bool)
    valid[::20] = False
    assert spectrum(x, valid, fps, 32)[2] == 0
    assert runs(np.array([0, 1, 1, 0, 1], bool)) == [(1, 3), (4, 5)]
    assert welch_length(25.0, 75) == 32 and welch_length(60.0, 1000) == 64


def test_velocity_wasserstein_of_scaled_increments(rng):
    """W1(N(0, 1), N(0, s^2)) = |s - 1| E|Z| = |s - 1| sqrt(2 / pi)."""
    T, l = 3000, 4
    truth = np.cumsum(rng.standard_normal((T, l, 2)), axis=0)
    smp = np.cumsum(2.0 * rng.standard_normal((3, T, l, 2)), axis=1)
    assert velocity_wasserstein(truth, smp) == pytest.approx(np.sqrt(2 / np.pi), rel=0.05)
