"""Fitting the face model and synthesizing motion: round trips, streaming = batch, modes."""

from __future__ import annotations

import copy
import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.signal import dlsim, lfilter

from facedyn.errors import (
    AudioFeatureError,
    AudioTooShortError,
    CorruptModelError,
    FacedynError,
)
from facedyn.identify.ica import DynamicICA
from facedyn.io.media import Audio
from facedyn.speech.features import AudioParams, frame_periodograms
from facedyn.synthesis.synthesizer import (
    FaceModel,
    FitParams,
    Synthesizer,
    TrainingClip,
    fit_face_model,
    load_face_model,
    start_distribution,
)
from facedyn.tracking.params import Tracks

FPS = 60.0


def _speech(rng: np.random.Generator, seconds: float, rate: int) -> np.ndarray:
    """Noise syllables at ~5 Hz with pauses: enough spectral variation to drive a model."""
    n = int(seconds * rate)
    syl = rate // 5
    on = np.repeat(rng.random(n // syl + 1) > 0.35, syl)[:n]
    tone = np.sin(
        2 * np.pi * np.cumsum(np.repeat(rng.uniform(150, 900, n // syl + 1), syl)[:n]) / rate
    )
    return (0.15 * (rng.standard_normal(n) + 2 * tone) * on).astype(np.float32)


def _dataset(rng: np.random.Generator, T: int = 1200, rate: int = 16000, l: int = 24):
    """Points driven through known filters by the audio energy, plus Laplace noise."""
    x = _speech(rng, T / FPS + 0.1, rate)
    P = frame_periodograms(x, rate, FPS, T)
    drive = (P.mean(axis=1) - P.mean(axis=1).mean()) / P.mean(axis=1).std()
    y1 = lfilter([0.4], [1, -0.8], drive) + lfilter([1], [1, -0.9], 0.2 * rng.laplace(size=T))
    y2 = lfilter([0.3, 0.2], [1, -0.5], drive) + 0.2 * rng.laplace(size=T)
    mean = rng.uniform(100, 300, size=(l, 2))
    b1, b2 = rng.standard_normal((l, 2)), rng.standard_normal((l, 2))
    pts = mean + y1[:, None, None] * b1 + y2[:, None, None] * b2
    tracks = Tracks(
        points=pts.astype(np.float32),
        fps=FPS,
        frame_size=(400, 400),
        reference_frame=np.zeros((400, 400, 3), np.uint8),
        reference_points=pts[0].astype(np.float64),
        point_ids=np.arange(l) * 3,
        fb_error=np.zeros(l, np.float32),
        mask_polygon=np.zeros((0, 2)),
    )
    return tracks, Audio(x, rate)


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(7)
    tracks, audio = _dataset(rng)
    T = tracks.points.shape[0]
    model = fit_face_model(
        [TrainingClip(tracks, audio, (0, T // 2))],
        AudioParams(lead_ms=0.0),
        FitParams(textures=False, seed=1),
    )
    test_audio = Audio(audio.samples[int(T / 2 / FPS * audio.rate) :], audio.rate)
    return model, tracks, audio, test_audio


def test_model_explains_the_training_motion(fitted):
    model, tracks, audio, _ = fitted
    assert isinstance(model, FaceModel)
    assert model.n_points == tracks.points.shape[1]
    np.testing.assert_array_equal(model.point_ids, tracks.point_ids)
    assert model.shape.n_components_ == 2  # two generating directions, 95 % variance
    assert model.system.n_det_ >= 1
    assert model.triangles.shape[1] == 3 and model.triangles.max() < model.n_points
    # the speech-driven response alone reproduces most of the motion, on the half it was
    # fitted on and on the held-out half (R^2 against each half's mean shape)
    T = tracks.points.shape[0]
    det = Synthesizer(model, mode="deterministic").synthesize(audio, n_frames=T).points[0]
    truth = tracks.points.astype(np.float64)
    for part in (slice(0, T // 2), slice(T // 2, T)):
        residual = ((truth[part] - det[part]) ** 2).sum()
        assert 1 - residual / ((truth[part] - truth[part].mean(axis=0)) ** 2).sum() > 0.75
    # the innovations are heavy-tailed like the Laplace noise in them: at 600 frames a
    # Gaussian's excess kurtosis would be 0 +- 0.2
    assert np.all(model.ica.kurtosis_ > 1.0)


def test_deterministic_synthesis_is_the_identified_system_simulated(fitted):
    """Eq. (3) with e = 0, from the rest state of the first input, then eq. (2): the same
    motion as scipy's simulation of the identified (A_d, B_d, C_d, D_d) on the same u."""
    model, _, _, test_audio = fitted
    s = model.system
    det = Synthesizer(model, mode="deterministic").synthesize(test_audio)
    u = Synthesizer(model).speech_input(test_audio)
    np.testing.assert_array_equal(det.u, u)
    uc = u - s.u_mean_
    x0 = np.linalg.solve(np.eye(s.n_det_) - s.A_d_, s.B_d_ @ uc[0])
    _, y, _ = dlsim((s.A_d_, s.B_d_, s.C_d_, s.D_d_, 1.0 / FPS), uc, x0=x0)
    np.testing.assert_allclose(det.y[0], y + s.y_mean_, rtol=0, atol=1e-9)
    W, mean = model.shape.components_.T, model.shape.mean_  # eq. (2): s = s_mean + W y
    points = mean + ((y + s.y_mean_) @ W.T).reshape(-1, model.n_points, 2)
    np.testing.assert_allclose(det.points[0], points, rtol=0, atol=1e-9)


def test_save_load_gives_identical_trajectories(fitted, tmp_path):
    model, _, _, test_audio = fitted
    path = tmp_path / "model.npz"
    model.save(path)
    again = load_face_model(path)
    a = Synthesizer(model, seed=5).synthesize(test_audio, n_samples=2)
    b = Synthesizer(again, seed=5).synthesize(test_audio, n_samples=2)
    np.testing.assert_array_equal(a.points, b.points)
    c = Synthesizer(again, seed=6).synthesize(test_audio)
    assert not np.allclose(c.points[0], a.points[0])


@pytest.mark.parametrize("mode", ["full", "gaussian", "deterministic"])
def test_streaming_equals_batch(fitted, mode, rng):
    model, _, _, test_audio = fitted
    batch = Synthesizer(model, mode=mode, seed=11).synthesize(test_audio)
    stream = Synthesizer(model, mode=mode, seed=11)
    stream.start(test_audio.rate)
    parts, i, x = [], 0, test_audio.samples
    while i < x.size:
        k = int(rng.integers(50, 3000))
        parts.append(stream.step(x[i : i + k]))
        i += k
    parts.append(stream.finish())
    out = np.concatenate(parts)
    assert out.shape == batch.points[0].shape
    np.testing.assert_allclose(out, batch.points[0], rtol=0, atol=1e-9)


def test_samples_are_independent_and_reproducible(fitted):
    model, _, _, test_audio = fitted
    s = Synthesizer(model, seed=3).synthesize(test_audio, n_samples=3)
    assert s.points.shape[0] == 3
    assert not np.allclose(s.points[0], s.points[1])
    # sample i of a batch is the same stream as Synthesizer(sample=i) in streaming
    one = Synthesizer(model, seed=3, sample=2)
    one.start(test_audio.rate)
    out = np.concatenate([one.step(test_audio.samples), one.finish()])
    np.testing.assert_allclose(out, s.points[2], atol=1e-9)


def test_deterministic_mode_is_the_conditional_mean(fitted):
    model, _, _, test_audio = fitted
    det = Synthesizer(model, mode="deterministic").synthesize(test_audio)
    full = Synthesizer(model, mode="full", seed=0).synthesize(test_audio, n_samples=40)
    # the mean of many full samples approaches the deterministic response
    gap = np.abs(full.points.mean(axis=0) - det.points[0]).mean()
    spread = full.points.std(axis=0).mean()
    assert gap < 0.35 * spread
    y_det = model.system.simulate_deterministic(det.u)
    np.testing.assert_allclose(det.y[0], y_det, atol=1e-9)


def test_rates_16k_and_48k_give_the_same_motion(fitted):
    from scipy.signal import resample_poly

    model, _, _, test_audio = fitted
    x48 = resample_poly(test_audio.samples.astype(np.float64), 3, 1).astype(np.float32)
    a = Synthesizer(model, mode="deterministic").synthesize(test_audio)
    b = Synthesizer(model, mode="deterministic").synthesize(Audio(x48, 48000))
    n = min(a.points.shape[1], b.points.shape[1])
    err = np.abs(a.points[0, :n] - b.points[0, :n]).mean()
    motion = a.points[0].std(axis=0).mean()
    assert err < 0.05 * motion


def test_silence_gives_bounded_idle_motion(fitted):
    model, tracks, _, _ = fitted
    silence = Audio(np.zeros(16000 * 30, np.float32), 16000)
    out = Synthesizer(model, seed=1).synthesize(silence).points[0]
    assert np.isfinite(out).all()
    # no freezing: the stochastic part keeps moving
    assert out[-600:].std(axis=0).mean() > 0.01
    # no drift: the last 10 s stay as close to the mean shape as the first 10 s (stable model)
    dev = np.linalg.norm(out - model.shape.mean_, axis=2).mean(axis=1)
    assert dev[-600:].mean() < 2 * dev[600:1200].mean() + 1e-6
    assert dev.max() < 10 * np.linalg.norm(tracks.points - model.shape.mean_, axis=2).mean()


def test_bad_inputs(fitted, tmp_path):
    model, _, _, _ = fitted
    with pytest.raises(FacedynError, match="mode must be one of"):
        Synthesizer(model, mode="loud")
    with pytest.raises(AudioTooShortError, match="shorter than one video frame"):
        Synthesizer(model).synthesize(Audio(np.zeros(100, np.float32), 16000))
    with pytest.raises(AudioFeatureError, match="NaN"):
        s = Synthesizer(model)
        s.start(16000)
        s.step(np.array([np.nan]))
    s = Synthesizer(model)
    with pytest.raises(FacedynError, match="start"):
        s.step(np.zeros(10))
    bad = tmp_path / "model.npz"
    bad.write_bytes(b"not a model at all")
    with pytest.raises(CorruptModelError, match=str(bad)):
        load_face_model(bad)


# --- calibrated samples ----------------------------------------------------------------------
def _known_start(model, seed):
    """The fitted model with a known stochastic subsystem, known clip offsets (lengths so
    long that they carry no estimation noise) and known Laplace innovations."""
    rng = np.random.default_rng(seed)
    system = copy.deepcopy(model.system)
    system.A_s_ = np.array([[0.9, 0.2], [0.0, -0.6]])
    system.K_s_ = np.array([[0.8, 0.1], [-0.3, 0.5]])
    system.C_s_ = np.array([[1.0, 0.5], [-0.4, 1.0]])
    a, b = np.array([1.5, -0.5]), np.array([0.3, 1.0])
    system.offsets_ = [a, -a, b, -b]  # covariance (2 a a^T + 2 b b^T) / 3
    system.sequence_lengths_ = [10**12] * 4
    D = np.array([[0.6, 0.2], [-0.1, 0.4]])
    ica = DynamicICA(random_state=seed).fit(rng.laplace(size=(20_000, 2)) @ D.T)
    offset_cov = (2 * np.outer(a, a) + 2 * np.outer(b, b)) / 3
    # stationary state covariance by its series, sum_j A^j K Re K^T (A^j)^T
    Re = ica.covariance_
    P, Aj = np.zeros((2, 2)), np.eye(2)
    for _ in range(500):
        P += Aj @ system.K_s_ @ Re @ system.K_s_.T @ Aj.T
        Aj = system.A_s_ @ Aj
    expected = offset_cov + system.C_s_ @ P @ system.C_s_.T + Re
    return dataclasses.replace(model, system=system, ica=ica), expected, Re


@pytest.mark.parametrize("mode", ["full", "gaussian"])
def test_calibrated_spread_is_offsets_plus_stationary_state(fitted, seed, mode):
    """y(0) of many samples spreads as offset cov + C_s P C_s^T + Re, and stays so (the
    start is stationary); uncalibrated, y(0) spreads only as Re."""
    model, expected, Re = _known_start(fitted[0], seed)
    u = np.tile(model.system.u_mean_, (10, 1))
    synth = Synthesizer(model, mode=mode, seed=seed)
    y = synth.synthesize_input(u, n_samples=2000).y  # (n, T, p); variance s.e. ~3 %
    np.testing.assert_allclose(np.cov(y[:, 0].T), expected, rtol=0.12, atol=0.03)
    np.testing.assert_allclose(np.cov(y[:, -1].T), expected, rtol=0.12, atol=0.03)
    np.testing.assert_allclose(synth.start_.output_cov(model.system), expected, rtol=0.02)
    old = Synthesizer(model, mode=mode, seed=seed, calibrated=False)
    y0 = old.synthesize_input(u[:1], n_samples=2000).y[:, 0]
    np.testing.assert_allclose(np.cov(y0.T), Re, rtol=0.12, atol=0.03)
    assert np.trace(expected) > 3 * np.trace(Re)  # so the two checks can tell them apart


def test_offset_spread_less_its_estimation_noise(seed):
    """Fitted offsets are true offsets plus the mean of the stochastic output over the
    sequence: start_distribution takes out S(0)/T and recovers the true spread."""
    rng = np.random.default_rng(seed)
    A = np.array([[0.7, 0.0], [0.2, -0.5]])
    K = np.array([[0.5, 0.2], [0.0, 0.6]])
    C = np.eye(2)
    Re = np.array([[1.0, 0.3], [0.3, 0.5]])
    n_seq, T = 600, 200
    true = rng.multivariate_normal(np.zeros(2), np.diag([0.04, 0.01]), size=n_seq)
    L = np.linalg.cholesky(Re)
    x, total = np.zeros((n_seq, 2)), np.zeros((n_seq, 2))  # all sequences side by side
    for t in range(T + 100):
        e = rng.standard_normal((n_seq, 2)) @ L.T
        if t >= 100:  # after a burn-in: stationary
            total += x @ C.T + e
        x = x @ A.T + e @ K.T
    fo = true + total / T
    fo -= fo.mean(axis=0)
    system = SimpleNamespace(
        A_s_=A,
        K_s_=K,
        C_s_=C,
        C_d_=np.zeros((2, 1)),
        innovation_cov_=Re,
        offsets_=list(fo),
        sequence_lengths_=[T] * n_seq,
    )
    ica = SimpleNamespace(mixing_=L, covariance_=Re, mean_=np.zeros(2))
    st = start_distribution(system, ica, "full")
    noise = np.cov((fo - (true - true.mean(axis=0))).T)
    np.testing.assert_allclose(st.offset_noise_cov, noise, rtol=0.15, atol=0.001)
    np.testing.assert_allclose(st.offset_cov, np.cov(true.T), rtol=0.25, atol=0.004)
    assert np.trace(st.offset_noise_cov) > 0.5 * np.trace(np.cov(true.T))  # it matters


def _old_samples(model, mode, seed, u, n):
    """The samples as they were before calibration: x_s = 0, the typical clip's offset (the
    deterministic state at rest for the first input, as the model's det_initial says)."""
    from facedyn.identify.sysid import rest_state

    s, out = model.system, []
    for i in range(n):
        rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(i + 1)[i])
        if mode == "full":
            e = model.ica.sample_innovations(u.shape[0], rng)
        else:
            e = model.ica.gaussian_sample_innovations(u.shape[0], rng)
        xd, xs = rest_state(s.A_d_, s.B_d_, u[0] - s.u_mean_), np.zeros(s.A_s_.shape[0])
        y = np.empty((u.shape[0], s.C_d_.shape[0]))
        for t in range(u.shape[0]):
            uc = u[t] - s.u_mean_
            y[t] = s.C_d_ @ xd + s.D_d_ @ uc + s.C_s_ @ xs + e[t] + s.y_mean_
            xd = s.A_d_ @ xd + s.B_d_ @ uc
            xs = s.A_s_ @ xs + s.K_s_ @ e[t]
        out.append(y)
    return np.stack(out)


@pytest.mark.parametrize("mode", ["full", "gaussian"])
def test_uncalibrated_reproduces_the_old_samples(fitted, mode):
    model, _, _, test_audio = fitted
    old = Synthesizer(model, mode=mode, seed=4, calibrated=False).synthesize(test_audio, 3)
    np.testing.assert_array_equal(old.y, _old_samples(model, mode, 4, old.u, 3))
    new = Synthesizer(model, mode=mode, seed=4).synthesize(test_audio, 3)
    assert not np.allclose(new.y, old.y)
    det = Synthesizer(model, mode="deterministic").synthesize(test_audio)
    det_old = Synthesizer(model, mode="deterministic", calibrated=False).synthesize(test_audio)
    np.testing.assert_array_equal(det.y, det_old.y)


@pytest.mark.parametrize("mode", ["full", "gaussian"])
def test_calibrated_seeds_batch_and_streams_agree(fitted, mode):
    model, _, _, test_audio = fitted
    a = Synthesizer(model, mode=mode, seed=8).synthesize(test_audio, n_samples=3)
    b = Synthesizer(model, mode=mode, seed=8).synthesize(test_audio, n_samples=3)
    np.testing.assert_array_equal(a.points, b.points)
    c = Synthesizer(model, mode=mode, seed=9).synthesize(test_audio, n_samples=3)
    assert not np.allclose(a.points[0], c.points[0])
    # a batch of N is N separate runs: sample i streamed with Synthesizer(sample=i)
    for i in range(3):
        one = Synthesizer(model, mode=mode, seed=8, sample=i)
        one.start(test_audio.rate)
        out = np.concatenate([one.step(test_audio.samples), one.finish()])
        np.testing.assert_allclose(out, a.points[i], rtol=0, atol=1e-9)
    # and the first samples of a longer batch are the shorter batch
    d = Synthesizer(model, mode=mode, seed=8).synthesize(test_audio, n_samples=5)
    np.testing.assert_array_equal(d.points[:3], a.points)


def test_calibrated_start_errors(fitted):
    model = fitted[0]
    system = copy.deepcopy(model.system)
    system.A_s_ = np.eye(system.A_s_.shape[0]) if system.A_s_.size else np.eye(1)
    if system.K_s_.shape[0] != system.A_s_.shape[0]:
        system.K_s_ = np.ones((1, system.C_d_.shape[0]))
        system.C_s_ = np.ones((system.C_d_.shape[0], 1))
    unstable = dataclasses.replace(model, system=system)
    with pytest.raises(FacedynError, match="calibrated=False"):
        Synthesizer(unstable)
    Synthesizer(unstable, calibrated=False)
    Synthesizer(unstable, mode="deterministic")
    with pytest.raises(FacedynError, match="sampled modes"):
        start_distribution(model.system, model.ica, "deterministic")
    with pytest.raises(FacedynError, match=r"shape \(T, "):
        Synthesizer(model).synthesize_input(np.zeros((5, 99)))


# --- robust innovations in fit_face_model ------------------------------------------------------
def test_innovation_exclusions_are_counted(tmp_path):
    """Filled frames, start frames and glitches stay out of the ICA, counted once each."""
    rng = np.random.default_rng(7)
    tracks, audio = _dataset(rng, T=1200)
    n_train = 600
    valid = np.ones(tracks.points.shape[:2], bool)
    filled_frames = np.array([3, 40, 41, 200, 333, 500])  # frame 3 is also a start frame
    valid[filled_frames, 5] = False
    glitch_frames = np.array([120, 260, 410])
    pts = tracks.points.copy()
    pts[glitch_frames] += 25.0 * tracks.points[:n_train].std(axis=0)  # a tracker jump
    tracks = dataclasses.replace(tracks, points=pts, valid=valid)
    clip = TrainingClip(tracks, audio, (0, n_train))
    params = FitParams(textures=False, seed=1, innovation_start_frames=8)
    model = fit_face_model([clip], AudioParams(lead_ms=0.0), params)
    counts = model.metadata["innovations"]
    assert counts["total"] == n_train and counts["start_frames"] == 8
    assert counts["excluded_filled"] == filled_frames.size
    assert counts["excluded_start"] == 8 - 1  # frame 3 counted as filled
    assert counts["threshold"] == 7.0 and counts["fallback"] is False
    keep = model.ica.sample_mask_
    assert not keep[filled_frames].any() and not keep[:8].any()
    assert not keep[glitch_frames].any()
    # the glitches (and the predictor's response to them next frame), little else
    assert 3 <= counts["excluded_outliers"] <= 12
    assert (
        counts["kept"]
        == int(keep.sum())
        == n_train
        - (counts["excluded_filled"] + counts["excluded_start"] + counts["excluded_outliers"])
    )
    assert np.max(np.abs(model.ica.kurtosis_)) < 10
    path = tmp_path / "model.npz"
    model.save(path)
    assert load_face_model(path).metadata["innovations"] == counts
    # everything kept: the ICA of all innovations, as before the rule
    loose = FitParams(
        textures=False,
        seed=1,
        innovation_start_frames=0,
        innovation_max_filled=1.0,
        innovation_outlier_threshold=None,
    )
    every = fit_face_model([clip], AudioParams(lead_ms=0.0), loose)
    c = every.metadata["innovations"]
    assert c["kept"] == n_train and c["excluded_outliers"] == c["excluded_filled"] == 0
    assert every.ica.sample_mask_.all()
    assert np.max(np.abs(every.ica.kurtosis_)) > 20  # the glitches rule the densities
