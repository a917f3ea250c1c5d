"""The fast paths of the scoring (issue 22) against the definitions they replace: the
sort-based Wasserstein distance against scipy's, the vectorised Welch spectrum against
scipy.signal.welch on each channel's runs, the sort-based Weibull quantiles against numpy's,
the per-sample kernels against the one-motion metrics, and the cached mouth choice."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, stats

from facedyn.evaluate import metrics, protocol, scores


def test_wasserstein_equals_scipy_for_multiples_and_other_sizes(rng):
    for n, k in [(1, 1), (1, 7), (5, 1), (50, 20), (333, 3)]:
        u = rng.standard_normal(n) * 2.0
        v = rng.standard_normal(n * k) + 0.4
        v[: n * k // 3] = np.round(v[: n * k // 3])  # ties
        assert scores.wasserstein_1d(u, v) == pytest.approx(
            stats.wasserstein_distance(u, v), rel=1e-12, abs=1e-14
        )
    u, v = rng.standard_normal(40), rng.standard_normal(61)  # not a multiple: scipy's path
    assert scores.wasserstein_1d(u, v) == stats.wasserstein_distance(u, v)
    assert scores.wasserstein_1d(u, u[::-1]) == 0.0
    with pytest.raises(Exception, match="values on both sides"):
        scores.wasserstein_1d([], [1.0])


def _spectrum_by_scipy(x, valid, fps, nperseg):
    """The definition: scipy's Welch PSD of every run of at least nperseg valid frames of
    every channel and sample, weighted by its segment count."""
    S, C = x.shape[0], x.shape[2]
    total, weight = 0.0, 0
    step = nperseg - nperseg // 2
    for c in range(C):
        for a, b in scores.runs(valid[:, c]):
            if b - a < nperseg:
                continue
            _, p = signal.welch(x[:, a:b, c], fs=fps, nperseg=nperseg, noverlap=nperseg // 2)
            n_seg = 1 + (b - a - nperseg) // step
            total = total + n_seg * p.sum(axis=0)
            weight += n_seg * S
    return total / weight if weight else None


@pytest.mark.parametrize("nperseg", [8, 16, 33])
def test_spectrum_equals_scipy_welch_over_each_channels_runs(rng, nperseg):
    for _ in range(5):
        S, T, C = rng.integers(1, 5), rng.integers(nperseg, 200), rng.integers(1, 12)
        x = rng.standard_normal((S, T, C)).cumsum(axis=1)
        valid = rng.random((T, C)) > rng.uniform(0.0, 0.06)
        f, p, _ = scores.spectrum(x, valid, 25.0, nperseg)
        ref = _spectrum_by_scipy(x, valid, 25.0, nperseg)
        assert f.shape == (nperseg // 2 + 1,)
        if ref is None:
            assert np.isnan(p).all()
        else:
            np.testing.assert_allclose(p, ref, rtol=1e-11, atol=0)


def test_weibull_quantiles_are_numpys_bit_for_bit(rng):
    for S in [1, 2, 3, 19, 20, 21, 40]:
        s = rng.standard_normal((S, 30, 2)) * 7.0
        s[:, :4] = np.round(s[:, :4])
        for q in [0.0, 0.025, 0.05, 0.25, 0.5, 0.75, 0.95, 0.975, 1.0, 1 / 3]:
            got = scores._weibull_quantiles(s, [q])[0]
            assert np.array_equal(got, np.quantile(s, q, axis=0, method="weibull")), (S, q)


def test_coverages_at_two_levels_equal_one_level_at_a_time(rng):
    truth = rng.standard_normal((40, 6, 2))
    smp = rng.standard_normal((20, 40, 6, 2)) * 1.3
    mask = rng.random((40, 6)) > 0.1
    both = scores.interval_coverages(truth, smp, [0.5, 0.9], mask)
    assert both == [scores.interval_coverage(truth, smp, lv, mask) for lv in (0.5, 0.9)]
    with pytest.raises(Exception, match="level must be in"):
        scores.interval_coverages(truth, smp, [0.5, 1.0], mask)


def test_per_sample_kernels_equal_the_one_motion_metrics(rng):
    T, n_points, S = 30, 12, 6
    truth = rng.standard_normal((T, n_points, 2)).cumsum(axis=0)
    mask = rng.random((T, n_points)) > 0.15
    truth[~mask] = np.nan
    t, m = metrics._masked_truth(truth, mask)
    smp = truth[None].repeat(S, axis=0) + rng.standard_normal((S, T, n_points, 2))
    smp = np.nan_to_num(smp)
    smp[2] = smp[2, :1]  # one motion that never moves: no kurtosis
    idx = np.array([1, 4, 7])
    cases = [
        (metrics.rmse_each(t, smp, m), lambda s: metrics.rmse_px(truth, s, mask)),
        (metrics.lmd_each(t, smp, idx, m), lambda s: metrics.lmd(truth, s, idx, mask)),
        (
            metrics.lip_vertex_error_each(t, smp, idx, m),
            lambda s: metrics.lip_vertex_error(truth, s, idx, mask),
        ),
        (metrics.velocity_error_each(t, smp, m), lambda s: metrics.velocity_error(truth, s, mask)),
        (
            metrics.increment_kurtosis_each(np.where(m[:, :, None], smp, 0.0), m),
            lambda s: metrics.increment_kurtosis(s, mask),
        ),
    ]
    for batch, one in cases:
        np.testing.assert_allclose(batch, [one(s) for s in smp], rtol=1e-12, equal_nan=True)
    assert np.isnan(cases[-1][0][2]) and np.isfinite(cases[-1][0][0])


def test_batched_kurtosis_equals_scipy_on_each_samples_own_moving_coordinates(rng):
    T, n_points, S = 40, 9, 5
    mask = rng.random((T, n_points)) > 0.2
    smp = rng.laplace(size=(S, T, n_points, 2)).cumsum(axis=1) * 3.0
    smp[1, :, 2:] = smp[1, :1, 2:]  # sample 1 moves only points 0 and 1
    smp[3] = smp[3, :1]  # sample 3 never moves
    got = metrics.increment_kurtosis_each(np.where(mask[:, :, None], smp, 0.0), mask)
    sm = np.repeat(metrics.step_mask(mask), 2, axis=1)
    for k in range(S):
        d = np.diff(smp[k], axis=0).reshape(T - 1, -1)
        z = [
            (d[sm[:, c], c] - d[sm[:, c], c].mean()) / d[sm[:, c], c].std()
            for c in range(d.shape[1])
            if sm[:, c].sum() >= 2 and d[sm[:, c], c].std() > 1e-9
        ]
        want = stats.kurtosis(np.concatenate(z)) if z else np.nan
        np.testing.assert_allclose(got[k], want, rtol=1e-10, equal_nan=True, err_msg=str(k))
    assert np.isnan(got[3]) and np.all(np.isfinite(got[[0, 1, 2, 4]]))


def test_mouth_choice_follows_the_training_points(rng):
    # ten points, y growing with the index: 5..9 are the lower half (the mouth candidates)
    rest = np.stack([np.linspace(0.0, 30.0, 10), np.arange(10.0) * 4.0], axis=1)
    base = rest + 0.1 * rng.standard_normal((50, 10, 2))
    moving = base.copy()
    moving[:, 7:, 1] += 2.0 * rng.standard_normal((50, 3))  # 7, 8, 9 move most

    def training(points):
        return protocol.TrainingSet(u=None, points=[points], groups=[0])

    kept = training(moving)
    first = protocol._mouth_choice(kept, 3, None)
    assert list(first[0]) == [7, 8, 9]
    other = base.copy()
    other[:, 5:8, 1] += 2.0 * rng.standard_normal((50, 3))  # now 5, 6, 7
    second = protocol._mouth_choice(training(other), 3, None)
    assert list(second[0]) == [5, 6, 7]  # a new training set is not served the kept one
    again = protocol._mouth_choice(kept, 3, None)
    assert list(again[0]) == [7, 8, 9] and again[2] == first[2]
    first[0][:] = 0  # the caller's copy: what the set keeps does not change
    assert list(protocol._mouth_choice(kept, 3, None)[0]) == [7, 8, 9]
    two = protocol._mouth_choice(kept, 2, None)[0]  # another number: chosen, not the kept 3
    assert len(two) == 2 and set(two) <= {7, 8, 9}
