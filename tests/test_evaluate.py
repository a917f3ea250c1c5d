"""Tests of facedyn.evaluate: metrics on hand-made cases, baselines, the split evaluation."""

from __future__ import annotations

import importlib.util
import math
from types import SimpleNamespace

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
from facedyn.evaluate.bootstrap import REPORTED, SENSE, PairedBootstrap, compare_methods, loss
from facedyn.evaluate.claims import CLAIM_COLUMNS, paper_claims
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
from facedyn.evaluate.protocol import (
    COLUMNS,
    METHODS,
    evaluate_split,
    fit_baselines,
    half_split_units,
)
from facedyn.evaluate.scores import (
    energy_score,
    interval_coverage,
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
from facedyn.evaluate.truth import compare_to_truth

HAS_SIPPY = importlib.util.find_spec("sippy_unipi") is not None


def _traj(rng: np.random.Generator, T: int = 40, l: int = 12) -> np.ndarray:
    base = rng.uniform(50, 250, size=(l, 2))
    return base + np.cumsum(rng.standard_normal((T, l, 2)), axis=0)


# ---------------------------------------------------------------------------- metrics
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


# ---------------------------------------------------------------- scores of sampled motion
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


# -------------------------------------------------------------------------- baselines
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


# ---------------------------------------------------------------------------- bootstrap
def test_paired_bootstrap_intervals_and_readings(rng):
    n = 40
    ref = rng.normal(1.0, 0.3, n)
    units = []
    for k in range(n):
        units += [
            {"unit": k, "method": "full", "energy_score": ref[k], "aperture_corr": 0.5},
            {"unit": k, "method": "same", "energy_score": ref[k], "aperture_corr": 0.5},
            {"unit": k, "method": "worse", "energy_score": ref[k] + 0.2, "aperture_corr": 0.4},
            {
                "unit": k,
                "method": "noisy",
                "energy_score": ref[k] + rng.normal(0, 0.3),
                "aperture_corr": np.nan if k == 0 else 0.5,
            },
        ]
    import pandas as pd

    t = compare_methods(pd.DataFrame(units), n_resamples=1000, seed=1).set_index(
        ["method", "metric"]
    )
    assert t.loc[("same", "energy_score"), "reading"] == "tie"
    assert t.loc[("same", "energy_score"), "diff_low"] == 0.0
    w = t.loc[("worse", "energy_score")]
    assert w["reading"] == "reference better" and w["reference_wins"] == 1.0
    assert w["diff"] == pytest.approx(0.2) and w["diff_low"] == pytest.approx(0.2)
    assert t.loc[("worse", "aperture_corr"), "reading"] == "reference better"  # higher is better
    assert t.loc[("noisy", "aperture_corr"), "units"] == n - 1
    full = t.loc[("full", "energy_score")]
    assert full["value_low"] < ref.mean() < full["value_high"] and np.isnan(full["diff"])
    again = compare_methods(pd.DataFrame(units), n_resamples=1000, seed=1)
    pd.testing.assert_frame_equal(again.set_index(["method", "metric"]), t)


def test_every_evaluation_column_is_compared_or_declared_reported():
    from facedyn.evaluate.protocol import COLUMNS

    assert set(SENSE) | set(REPORTED) == set(COLUMNS)
    assert not set(SENSE) & set(REPORTED)


def test_truth_metrics_are_judged_by_their_distance_from_the_truth(rng):
    """The AV offset has no better direction: the method that reproduces the truth's offset
    on each unit wins, whether the reference's offset is too large or too small."""
    import pandas as pd

    n = 30
    truth = rng.normal(40.0, 20.0, n)
    for shift in (+60.0, -60.0):
        units = []
        for k in range(n):
            units += [
                {"unit": k, "method": "truth", "av_offset_ms": truth[k], "av_peak_corr": 0.6},
                {"unit": k, "method": "close", "av_offset_ms": truth[k] + 5, "av_peak_corr": 0.6},
                {
                    "unit": k,
                    "method": "full",
                    "av_offset_ms": truth[k] + shift,
                    "av_peak_corr": 0.9,
                },
            ]
        t = compare_methods(pd.DataFrame(units), n_resamples=500, seed=3)
        t = t.set_index(["method", "metric"])
        close = t.loc[("close", "av_offset_ms")]
        assert close["sense"] == "truth" and close["reading"] == "reference worse"
        assert close["reference_wins"] == 0.0
        assert close["diff"] == pytest.approx(5.0 - shift)
        # a peak correlation above the truth's is not better: 0.9 against the truth's 0.6
        assert t.loc[("close", "av_peak_corr"), "reading"] == "reference worse"
    without_truth = pd.DataFrame([u for u in units if u["method"] != "truth"])
    assert "av_offset_ms" not in set(compare_methods(without_truth, n_resamples=100)["metric"])
    with pytest.raises(InvalidSignalError, match="distance from the truth"):
        loss("av_offset_ms", [1.0])


def test_bootstrap_interval_covers_the_true_mean(rng):
    hits = 0
    for _ in range(100):
        x = rng.normal(0.0, 1.0, 30)
        iv = PairedBootstrap(30, 500, seed=int(rng.integers(1 << 30))).mean(x)
        hits += iv.low < 0.0 < iv.high
    assert 85 <= hits <= 99  # nominal 95 %


# ----------------------------------------------------------------- evaluate_split
SPLIT_SEED = 20040511  # the conftest seed (module-scoped fixtures cannot use it directly)


@pytest.fixture(scope="module")
def split():
    """A FaceModel fitted on the first half of a synthetic, mostly speech-driven clip with
    Laplace innovations; its second half scored with some samples marked filled."""
    from facedyn.evaluate.protocol import EvaluateParams, TestPart, TrainingSet, half_split_units
    from facedyn.io.media import Audio
    from facedyn.speech.features import AudioParams, frame_periodograms
    from facedyn.synthesis.synthesizer import FitParams, Synthesizer, TrainingClip, fit_face_model
    from facedyn.tracking.params import Tracks

    rng = np.random.default_rng(SPLIT_SEED)
    rate, fps, T = 16000, 50.0, 800
    n = int(T / fps * rate) + 400
    gate = np.repeat(rng.random(n // 800 + 1) > 0.4, 800)[:n]
    x = (rng.standard_normal(n) * gate * 0.2).astype(np.float32)
    audio = Audio(x, rate)
    P = frame_periodograms(x, rate, fps, T)
    drive = (P.mean(axis=1) - P.mean()) / P.std()
    y1 = lfilter([1.0], [1, -0.7], drive) + lfilter([1], [1, -0.8], rng.laplace(size=T) * 0.15)
    y2 = lfilter([0.5, 0.3], [1, -0.5], drive) + rng.laplace(size=T) * 0.1
    l = 24
    mean = rng.uniform(100, 300, size=(l, 2))
    B1, B2 = rng.standard_normal((l, 2)), rng.standard_normal((l, 2))
    pts = mean + y1[:, None, None] * B1 + y2[:, None, None] * B2
    tr = Tracks(
        points=pts.astype(np.float32),
        fps=fps,
        frame_size=(400, 400),
        reference_frame=np.zeros((400, 400, 3), np.uint8),
        reference_points=pts[0].astype(float),
        point_ids=np.arange(l),
        fb_error=np.zeros(l, np.float32),
        mask_polygon=np.zeros((0, 2)),
    )
    h = T // 2
    model = fit_face_model(
        [TrainingClip(tr, audio, (0, h))],
        AudioParams(lead_ms=0.0),
        FitParams(textures=False, seed=1),
    )
    u_all = Synthesizer(model).speech_input(audio, n_frames=T)
    points = tr.points.astype(np.float64)
    train = TrainingSet(u=[u_all[:h]], points=[points[:h]], groups=[0])
    truth = points[h:].copy()
    mask = np.ones(truth.shape[:2], bool)
    mask[40:60, 3] = False  # filled samples: whatever they hold must not count
    truth[40:60, 3] = 1e6
    truth[100:110] = np.nan  # frames outside the tracked segments
    mask[100:110] = False
    part = TestPart(
        truth, mask, Audio(x[int(h / fps * rate) :], rate), half_split_units(T - h, fps, 1.0)
    )
    params = EvaluateParams(samples=20, sippy=False)
    result = evaluate_split(model, train, part, params, seed=SPLIT_SEED)
    return SimpleNamespace(
        model=model, train=train, part=part, result=result, fps=fps, h=h, params=params
    )


def test_evaluate_split_table_has_every_method_and_is_finite(split):
    tab = split.result.table
    expected = [m for m in METHODS if not m.startswith("n4sid_sippy")]
    assert list(tab["method"]) == expected
    assert "n4sid_sippy" in split.result.meta["skipped"]
    assert list(tab.columns) == ["method", *COLUMNS]
    row = tab.set_index("method")
    assert row.loc["truth", "rmse_px"] == 0.0 and row.loc["truth", "energy_score"] == 0.0
    assert row.loc["gaussian", "samples"] == 20 and row.loc["deterministic", "samples"] == 1
    assert row.loc["full", "diversity_px"] > 0 and row.loc["deterministic", "diversity_px"] == 0
    model_rows = row.loc[["deterministic", "gaussian", "full", "lagged_ridge", "arx"]]
    undefined = ["aperture_corr_landmarks", "pit_deviation"]  # no landmarks; point forecasts
    assert np.isfinite(model_rows.drop(columns=undefined).to_numpy(float)).all()
    assert np.isfinite(row.loc[["gaussian", "full"], "pit_deviation"]).all()
    # NaN only where documented (the mean shape never moves; no landmark truth here)
    for method, notes in split.result.meta["undefined"].items():
        nan_cols = [c for c in COLUMNS if np.isnan(float(row.loc[method, c]))]
        assert all(any(n.startswith(c) for n in notes) for c in nan_cols), (method, nan_cols)


def test_filled_samples_and_frames_outside_segments_are_excluded_and_counted(split):
    meta = split.result.meta
    assert meta["excluded"] == {
        "frames_outside_segments": 10,
        "filled_samples": 20,
        "samples_in_segments": 390 * 24,
    }
    row = split.result.table.set_index("method")
    assert row.loc["full", "rmse_px"] < 10  # the 1e6 of the filled samples never entered
    assert np.isnan(split.result.per_point_error["full"][100:110]).all()


def test_the_sampled_model_beats_its_mean_on_the_energy_score(split):
    """A proper score rewards the spread the point forecast lacks; RMSE does the reverse."""
    row = split.result.table.set_index("method")
    assert row.loc["full", "energy_score"] < row.loc["deterministic", "energy_score"]
    assert row.loc["deterministic", "rmse_px"] < row.loc["full", "rmse_px"]
    assert row.loc["full", "rmse_px"] < 0.5 * row.loc["mean_shape", "rmse_px"]
    assert row.loc["deterministic", "aperture_corr"] > 0.8
    assert row.loc["full", "coverage_90"] > 0.5 and row.loc["deterministic", "coverage_90"] == 0.0
    # the sampled baselines are dispersed like their residuals: better ES than their mean
    assert row.loc["lagged_ridge_sampled", "energy_score"] < row.loc["lagged_ridge", "energy_score"]


def test_units_are_the_blocks_of_the_half_split(split):
    units = split.result.units
    assert sorted(set(units["unit"])) == list(range(8))
    assert set(units.groupby("unit")["method"].count()) == {len(split.result.table)}
    first = units[units["unit"] == 0].iloc[0]
    assert (first["start"], first["stop"]) == (0, 50)
    assert half_split_units(420, 50.0, 1.0)[-1] == (350, 420)  # remainder < half a block joins
    assert half_split_units(430, 50.0, 1.0)[-1] == (400, 430)


def test_evaluation_save_is_byte_identical_and_reproducible(split, tmp_path):
    names = ("t.tsv", "m.json", "u.tsv")
    a = [tmp_path / f"a{n}" for n in names]
    b = [tmp_path / f"b{n}" for n in names]
    split.result.save(*a)
    again = evaluate_split(split.model, split.train, split.part, split.params, seed=SPLIT_SEED)
    again.save(*b)
    for x, y in zip(a, b, strict=True):
        assert x.read_bytes() == y.read_bytes(), x.name
    import json

    doc = json.loads(a[1].read_text())
    mean_row = next(r for r in doc["table"] if r["method"] == "mean_shape")
    assert mean_row["aperture_corr"] is None  # NaN -> null, documented in meta.undefined


def test_baselines_fitted_once_give_the_same_evaluation(split):
    fitted = fit_baselines(split.model, split.train, split.params)
    other = evaluate_split(
        split.model, split.train, split.part, split.params, seed=SPLIT_SEED, baselines=fitted
    )
    import pandas as pd

    pd.testing.assert_frame_equal(other.table, split.result.table)
    only = evaluate_split(
        split.model, split.train, split.part, split.params, seed=1, include_baselines=False
    )
    assert list(only.table["method"]) == ["truth", "deterministic", "gaussian", "full"]


def test_evaluate_split_bad_inputs(split):
    from facedyn.evaluate.protocol import TestPart, TrainingSet

    p = split.part
    with pytest.raises(InvalidSignalError, match="the model has"):
        evaluate_split(
            split.model,
            split.train,
            TestPart(p.points[:, :-1], p.mask[:, :-1], p.audio, p.units),
            split.params,
        )
    with pytest.raises(InvalidSignalError, match="no test sample is measured"):
        evaluate_split(
            split.model,
            split.train,
            TestPart(p.points, np.zeros_like(p.mask), p.audio, p.units),
            split.params,
        )
    with pytest.raises(InvalidSignalError, match="frames but points"):
        TrainingSet(u=[np.zeros((5, 4))], points=[np.zeros((6, 24, 2))], groups=[0])
    with pytest.raises(InvalidSignalError, match="outside"):
        TestPart(p.points, p.mask, p.audio, [(0, 10**6)])


def test_claims_are_measured_statements(split):
    units = split.result.units.assign(unit=lambda d: d["unit"].astype(str))
    summary = {"innovation_kurtosis": [2.5, 0.1], "innovation_normality_p": [1e-9, 0.4]}
    c = paper_claims(units, summary, n_resamples=500).set_index("id")
    assert list(c.columns) == list(CLAIM_COLUMNS)[1:]
    assert bool(c.loc["innovations_non_gaussian", "holds"])
    assert bool(c.loc["deterministic_follows_mouth_aperture_corr", "holds"])
    assert bool(c.loc["goal_deterministic_rmse", "holds"])
    assert bool(c.loc["goal_full_energy_below_deterministic", "holds"])
    assert "full_beats_gaussian_energy_score" in c.index
    gauss = {"innovation_kurtosis": [0.0], "innovation_normality_p": [0.5]}
    assert (
        not paper_claims(units, gauss, n_resamples=200)
        .set_index("id")
        .loc["innovations_non_gaussian", "holds"]
    )


def test_compare_to_truth_reports_poles_orders_and_kurtosis(split, rng):
    truth = SimpleNamespace(
        A_d=np.diag([0.7, 0.5]),
        A_s=np.array([[0.8]]),
        v=rng.laplace(size=(4000, 2)) / np.sqrt(2),
        fps=split.fps,
    )
    out = compare_to_truth(split.model, truth)
    det, sto = out["deterministic"], out["stochastic"]
    assert det["order_true"] == 2 and det["order_identified"] == split.model.system.n_det_
    assert len(det["matched"]) == min(2, split.model.system.n_det_)
    assert len(det["matched"]) + len(det["unmatched_true"]) == 2
    best = min(p["abs_error"] for p in det["matched"])
    assert best < 0.1  # the dominant speech-driven pole 0.7 is found
    assert sto["order_true"] == 1
    assert out["innovations"]["mean_kurtosis_true"] == pytest.approx(3.0, abs=0.6)
    assert len(out["innovations"]["kurtosis_identified"]) == split.model.ica.n_components_
    import json

    json.dumps(out)  # serialisable as is


# ------------------------------------------------------------------- stage-level helpers
def test_sweep_validation_never_uses_test_frames():
    from facedyn.pipeline.sweep import _validation_split

    clips = [SimpleNamespace(frames=(0, 75), name=k) for k in range(10)]
    fit, val = _validation_split(clips, {"kind": "clips"}, 0.2)
    assert [c.name for c, _ in val] == [4, 9] and len(fit) == 8 and fit[0].name == 0
    from facedyn.synthesis.synthesizer import TrainingClip

    half = [TrainingClip(tracks=None, audio=None, frames=(0, 250))]
    fit, val = _validation_split(half, {"kind": "half", "train_fraction": 0.5}, 0.2)
    assert fit[0].frames == (0, 200) and val[0][1] == (200, 250)


def test_summarize_writes_intervals_claims_and_html(tmp_path, rng):
    import pandas as pd

    from facedyn.pipeline.summary import summarize

    units = []
    for clip in ("c1", "c2", "c3"):
        d = tmp_path / clip
        d.mkdir()
        rows = []
        for u in range(4):
            for method, es in (("deterministic", 2.0), ("gaussian", 1.6), ("full", 1.5)):
                rows.append(
                    {
                        "unit": u,
                        "start": 25 * u,
                        "stop": 25 * u + 25,
                        "method": method,
                        "energy_score": es + rng.normal(0, 0.05),
                        "rmse_px": 1.0 + (method != "deterministic") * 0.3,
                        "aperture_corr": 0.6,
                    }
                )
        pd.DataFrame(rows).to_csv(d / "units.tsv", sep="\t", index=False)
        units.append(d / "units.tsv")
    model = tmp_path / "model.json"
    model.write_text('{"innovation_kurtosis": [4.0], "innovation_normality_p": [1e-6]}')
    out, claims, html = tmp_path / "m.tsv", tmp_path / "c.tsv", tmp_path / "m.html"
    summarize([], out, units=units, model_json=model, claims=claims, html=html, n_resamples=300)
    t = pd.read_csv(out, sep="\t").set_index(["method", "metric"])
    row = t.loc[("gaussian", "energy_score")]
    assert row["test_clips"] == 3 and row["units"] == 12
    assert row["reading"] == "reference better"  # full (1.5) beats gaussian (1.6)
    c = pd.read_csv(claims, sep="\t").set_index("id")
    assert bool(c.loc["full_beats_gaussian_energy_score", "holds"])
    assert "reference" in html.read_text() or "full wins" in html.read_text()


def test_frames_after_the_end_of_the_sound_are_not_scored():
    from facedyn.evaluate.split import audio_frames
    from facedyn.io.media import Audio

    # the kitchen video: 20.039 s of sound under 502 frames at 25 fps (20.08 s)
    sound = Audio(np.zeros(int(20.039 * 44100), np.float32), 44100)
    assert audio_frames(sound, 25.0, 502) == 501
    assert audio_frames(sound, 25.0, 400) == 400
    exact = Audio(np.zeros(44100 * 2, np.float32), 44100)
    assert audio_frames(exact, 25.0, 51) == 51  # up to one frame period short is accepted


def test_sweep_summary_chooses_on_validation_and_reports_features(tmp_path):
    import json

    from facedyn.pipeline.sweep import sweep_summary

    points = []
    for k, (feat, u, val, test) in enumerate(
        [("periodogram", 4, 3.0, 2.0), ("mfcc", 4, 2.5, 2.9), ("mfcc", 16, 2.7, 1.0)]
    ):
        p = tmp_path / f"p{k}.json"
        p.write_text(
            json.dumps(
                {
                    "n_det": None,
                    "n_stoch": None,
                    "u_dim": u,
                    "features": feat,
                    "val_deterministic_rmse_px": val,
                    "test_deterministic_rmse_px": test,
                    "val_full_energy_score": 1.0,
                }
            )
        )
        points.append(p)
    model = tmp_path / "model.json"
    model.write_text('{"n_det": 3, "n_stoch": 15}')
    chosen = tmp_path / "chosen.json"
    sweep_summary(points, model, tmp_path / "s.tsv", tmp_path / "h.png", chosen=chosen)
    doc = json.loads(chosen.read_text())
    # the lowest validation score wins, not the lowest test score; automatic orders stay so
    assert doc["settings"] == {"features": "mfcc", "u_dim": 4, "n_det": None, "n_stoch": None}
    assert doc["deterministic"]["criterion"] == "deterministic_rmse_px"
    assert doc["stochastic"]["criterion"] == "full_energy_score"
    assert doc["best_per_features"]["periodogram"]["val_deterministic_rmse_px"] == 3.0
    assert doc["grid"] == {
        "features": ["mfcc", "periodogram"],
        "u_dim": [4, 16],
        "n_det": [None],
        "n_stoch": [None],
    }
    assert doc["automatic_orders"] == {"n_det": 3, "n_stoch": 15}
    assert (tmp_path / "h.png").stat().st_size > 0
    # from the sweep (model.from_sweep): no main model to report, the choice is marked
    sweep_summary(points, None, tmp_path / "s.tsv", tmp_path / "h.png", chosen=chosen)
    assert json.loads(chosen.read_text())["automatic_orders"] is None


def test_sweep_summary_reports_points_that_could_not_be_fitted(tmp_path):
    """A sweep whose every point failed (too few frames) is reported, not a crash."""
    import json

    from facedyn.pipeline.sweep import sweep_summary

    err = "DynamicICA needs at least 100 innovation samples for 10 channels, got T=80"
    points = []
    for k, nd in enumerate((2, 8)):
        p = tmp_path / f"p{k}.json"
        p.write_text(
            json.dumps({"n_det": nd, "n_stoch": 4, "u_dim": 4, "features": "mfcc", "error": err})
        )
        points.append(p)
    model = tmp_path / "model.json"
    model.write_text('{"n_det": 2, "n_stoch": 4}')
    chosen = tmp_path / "chosen.json"
    sweep_summary(points, model, tmp_path / "s.tsv", tmp_path / "h.png", chosen=chosen)
    doc = json.loads(chosen.read_text())
    assert doc["chosen"] is None and doc["settings"] is None
    assert doc["failed_points"] == 2 and doc["errors"] == {err: 2}
    assert (tmp_path / "h.png").stat().st_size > 0


def test_observed_start_protocol_scores_both_protocols_on_the_same_frames(split):
    from facedyn.evaluate.protocol import evaluate_observed

    obs = evaluate_observed(
        split.model,
        split.train,
        split.part,
        split.params,
        seed=SPLIT_SEED,
        baselines=fit_baselines(split.model, split.train, split.params),
    )
    n0 = round(0.2 * split.fps)
    assert obs.meta["n_observed"] == n0 and obs.meta["scored_from"] == n0
    tab = obs.table.set_index(["protocol", "method"])
    assert list(obs.table.columns) == ["protocol", "method", *COLUMNS]
    assert set(obs.table["protocol"]) == {"cold", "observed"}
    for m in ("deterministic", "full", "mean_shape", "arx"):
        assert np.isfinite(tab.loc[("observed", m), "rmse_px"])
    # a baseline's observed version is its prediction plus a constant: same motion scores
    for m in ("mean_shape", "lagged_ridge"):
        for c in ("rmse_motion_px", "energy_score_motion", "velocity_error_px"):
            assert tab.loc[("observed", m), c] == pytest.approx(tab.loc[("cold", m), c])
    # the cold rows are the cold start scored on the frames after the window
    det = split.result.synth["deterministic"][n0:]
    truth = split.part.points[n0:]
    m = split.part.mask[n0:] & np.isfinite(truth).all(axis=2)
    assert tab.loc[("cold", "deterministic"), "rmse_px"] == pytest.approx(
        rmse_px(np.where(m[:, :, None], np.nan_to_num(truth), 0.0), det, m)
    )
