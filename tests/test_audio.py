"""Tests of facedyn.speech.features: per-frame periodograms, their PCA u(t), the audio-visual
lead."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from facedyn.errors import (
    AudioFeatureError,
    AudioTooShortError,
    ModelFileError,
    ModelVersionError,
    NotFittedError,
)
from facedyn.speech import features as A
from facedyn.speech.features import (
    AudioFeatures,
    AudioParams,
    AudioPCA,
    estimate_lead,
    extract_features,
    frame_periodograms,
    load_audio_features,
    project,
)

FPS = 25.0
BAND_HZ = 8000.0 / 256  # 31.25 Hz per coefficient


class _Audio:
    """Stand-in for facedyn.io.media.Audio (samples, rate)."""

    def __init__(self, samples, rate):
        self.samples = samples
        self.rate = rate


def _harmonic(rate: int, dur: float = 3.0) -> np.ndarray:
    """Deterministic speech-like signal below 7 kHz with slow AM and 0.2 s fades (float32)."""
    t = np.arange(int(dur * rate)) / rate
    f = np.array([150, 300, 450, 700, 1100, 1800, 2500, 3300, 4200, 5100, 6000, 6900])
    amp = np.array([0.2, 0.15, 0.1, 0.1, 0.08, 0.06, 0.05, 0.04, 0.03, 0.02, 0.02, 0.01])
    ph = np.linspace(0, 5, f.size)
    env = 0.6 + 0.4 * np.sin(2 * np.pi * 3 * t[:, None] + ph)
    fade = np.clip(np.minimum(t, dur - t) / 0.2, 0, 1) ** 2
    return (fade * (env * amp * np.sin(2 * np.pi * f * t[:, None] + ph)).sum(1)).astype(np.float32)


def _bursty(rng, rate=16000, n_frames=150, fps=FPS):
    """Noise modulated by random syllable-like bursts; returns (audio, envelope at frame times)."""
    dur = n_frames / fps
    t = np.arange(int(dur * rate)) / rate
    env = np.zeros_like(t)
    for c in rng.uniform(0.1, dur - 0.1, size=int(dur * 4)):
        env += rng.uniform(0.3, 1.0) * np.exp(-0.5 * ((t - c) / rng.uniform(0.02, 0.06)) ** 2)
    x = (0.3 * env * rng.standard_normal(t.size) + 1e-4 * rng.standard_normal(t.size)).astype(
        np.float32
    )
    return x, env


@pytest.mark.parametrize("rate", [16000, 22050, 44100, 48000])
def test_tone_burst_lands_in_right_frame_and_coefficient(rng, rate):
    n_frames = 75
    t = np.arange(int(n_frames / FPS * rate)) / rate
    x = 1e-3 * rng.standard_normal(t.size)
    j_true, t0 = 96, 1.2  # band 96 (3000-3031 Hz); burst of 40 ms centred at 1.2 s = frame 30
    f0 = (j_true + 0.5) * BAND_HZ
    burst = np.abs(t - t0) < 0.02
    x[burst] += 0.5 * np.sin(2 * np.pi * f0 * t[burst])
    P = frame_periodograms(x.astype(np.float32), rate, FPS, n_frames)
    assert P.shape == (n_frames, 256)
    frame, coeff = np.unravel_index(np.argmax(P), P.shape)
    assert abs(frame - round(t0 * FPS)) <= 1
    assert coeff == j_true
    # energy is concentrated around the burst's frame: 3 frames away it is back near the floor
    assert P[30, j_true] - P[34, j_true] > 5.0


def test_white_noise_has_flat_unit_variance_spectrum(rng):
    x = (0.1 * rng.standard_normal(16000 * 20)).astype(np.float32)
    P = frame_periodograms(x, 16000, FPS, 500, log_power=False)
    level = P[2:-2].mean(axis=0)  # skip edge frames (half zero-padded)
    # P = variance in every band (each band: ~500 frames x 2 bins, sd of the mean about 5%)
    np.testing.assert_allclose(level[2:-2], 0.01, rtol=0.2)
    assert abs(level.mean() / 0.01 - 1) < 0.02


def test_lead_shifts_the_analysis_window(rng):
    x, _ = _bursty(rng)
    P0 = frame_periodograms(x, 16000, FPS, 150, lead_ms=0.0)
    P3 = frame_periodograms(x, 16000, FPS, 150, lead_ms=120.0)  # 3 frames later
    np.testing.assert_allclose(P3[:-3], P0[3:], rtol=0, atol=1e-9)


def test_pca_never_sees_test_frames(rng):
    x, _ = _bursty(rng)
    n_train = 100  # frames 0..99 read audio up to 99/25 + 0.02 = 3.98 s
    y = x.copy()
    cut = int(4.0 * 16000)
    y[cut:] = (0.5 * rng.standard_normal(y.size - cut)).astype(np.float32)
    params = AudioParams(lead_ms=0.0)
    fx = extract_features((x, 16000), FPS, 150, params, train=(0, n_train))
    fy = extract_features(_Audio(y, 16000), FPS, 150, params, train=(0, n_train))
    np.testing.assert_array_equal(fx.basis.components_, fy.basis.components_)
    np.testing.assert_array_equal(fx.basis.mean_, fy.basis.mean_)
    np.testing.assert_array_equal(fx.u[:n_train], fy.u[:n_train])
    assert not np.allclose(fx.u[n_train:], fy.u[n_train:])
    assert fx.train_frames == (0, n_train)
    # and the basis is the PCA of exactly the training rows
    ref = AudioPCA(4).fit(fx.periodogram[:n_train])
    np.testing.assert_allclose(fx.basis.components_, ref.components_, atol=1e-12)


def test_audio_too_short_names_both_durations():
    x = np.zeros(int(2.5 * 16000), dtype=np.float32)
    with pytest.raises(AudioTooShortError, match=r"audio lasts 2\.500 s.*video lasts 3\.000 s"):
        frame_periodograms(x, 16000, FPS, 75)
    with pytest.raises(AudioTooShortError, match="more than one frame period"):
        extract_features((x, 16000), FPS, 75, AudioParams(lead_ms=0.0))


def test_audio_short_by_less_than_a_frame_is_zero_padded(rng):
    x = (0.1 * rng.standard_normal(3 * 16000)).astype(np.float32)
    short = x[: -int(0.03 * 16000)]  # 30 ms short, < 40 ms frame period
    padded = np.concatenate([short, np.zeros(16000, dtype=np.float32)])
    P_short = frame_periodograms(short, 16000, FPS, 75)
    P_pad = frame_periodograms(padded, 16000, FPS, 75)
    np.testing.assert_allclose(P_short, P_pad, rtol=0, atol=1e-12)


def test_stereo_equals_mono_downmix(rng):
    left = (0.2 * rng.standard_normal(3 * 44100)).astype(np.float32)
    right = (0.2 * rng.standard_normal(3 * 44100)).astype(np.float32)
    mono = ((left.astype(np.float64) + right) / 2).astype(np.float64)
    P_mono = frame_periodograms(mono, 44100, FPS, 75)
    P_st = frame_periodograms(np.stack([left, right], axis=1), 44100, FPS, 75)
    P_planar = frame_periodograms(np.stack([left, right], axis=0), 44100, FPS, 75)
    np.testing.assert_allclose(P_st, P_mono, rtol=0, atol=1e-9)
    np.testing.assert_allclose(P_planar, P_mono, rtol=0, atol=1e-9)


@pytest.mark.parametrize(("rate", "u_tol"), [(48000, 0.01), (44100, 0.02), (22050, 0.06)])
def test_sample_rates_give_comparable_features(rate, u_tol):
    """Same analytic signal sampled at 16 kHz and at `rate`.

    Tolerances (measured: 0.031 and 0.0006 / 0.005 / 0.040): in every band within 50 dB of the
    strongest, log powers agree within 0.05 (0.2 dB); u(t) through one basis within u_tol of
    max|u|. Bands > 50 dB down hold only resampler noise and may differ more.
    """
    x16, xr = _harmonic(16000), _harmonic(rate)
    P16 = frame_periodograms(x16, 16000, FPS, 75)
    Pr = frame_periodograms(xr, rate, FPS, 75)
    strong = P16 > P16.max() - np.log(1e5)
    assert strong.mean() > 0.1
    assert np.max(np.abs(Pr - P16)[strong]) < 0.05
    f16 = extract_features((x16, 16000), FPS, 75, AudioParams(lead_ms=0.0))
    ur = project((xr, rate), f16.basis, FPS, 75, lead_ms=0.0)
    assert np.max(np.abs(ur - f16.u)) / np.max(np.abs(f16.u)) < u_tol


@pytest.mark.parametrize("shift", [3, -3, 0])
def test_estimate_lead_recovers_known_shift(rng, shift):
    n = 150
    x, env = _bursty(rng, n_frames=n)
    t_frames = np.arange(n) / FPS
    # mouth motion at frame t follows the sound envelope at frame t + shift (mouth leads)
    mouth = np.interp(t_frames + shift / FPS, np.arange(env.size) / 16000, env, left=0, right=0)
    mouth = np.sqrt(mouth) + 0.02 * rng.standard_normal(n)
    lead = estimate_lead(x, 16000, FPS, mouth, max_lead_ms=200.0)
    assert abs(lead - shift * 1000 / FPS) <= 1000 / FPS  # within one frame
    assert abs(lead - shift * 1000 / FPS) <= 20.0  # in practice within half a frame


def test_extract_features_estimates_lead_on_training_slice(rng):
    n = 150
    x, env = _bursty(rng, n_frames=n)
    t_frames = np.arange(n) / FPS
    mouth = np.interp(t_frames + 0.12, np.arange(env.size) / 16000, env)
    mouth[100:] = rng.permutation(mouth[100:])  # test part scrambled: must not matter
    f = extract_features(
        (x, 16000), FPS, n, AudioParams(lead_ms=None), train=(10, 100), mouth_motion=mouth
    )
    assert f.lead_estimated
    assert abs(f.lead_ms - 120.0) <= 20.0
    direct = estimate_lead(x, 16000, FPS, mouth[10:100], start_frame=10)
    assert f.lead_ms == direct
    np.testing.assert_allclose(
        f.periodogram, frame_periodograms(x, 16000, FPS, n, lead_ms=f.lead_ms), atol=1e-12
    )


def test_lead_none_without_mouth_motion_raises(rng):
    x, _ = _bursty(rng)
    with pytest.raises(AudioFeatureError, match=r"no mouth_motion was given.*lead_ms=0\.0"):
        extract_features((x, 16000), FPS, 150, AudioParams(lead_ms=None))
    with pytest.raises(AudioFeatureError, match=r"shape \(150,\)"):
        extract_features((x, 16000), FPS, 150, AudioParams(lead_ms=None), mouth_motion=np.ones(10))
    with pytest.raises(AudioFeatureError, match="constant"):
        estimate_lead(x, 16000, FPS, np.ones(150))
    with pytest.raises(AudioFeatureError, match="needs at least 13"):
        estimate_lead(x, 16000, FPS, np.arange(10.0))


def test_silent_audio_gives_finite_zero_features():
    x = np.zeros(3 * 16000, dtype=np.float32)
    f = extract_features((x, 16000), FPS, 75, AudioParams(lead_ms=0.0))
    assert np.all(np.isfinite(f.periodogram)) and np.all(np.isfinite(f.u))
    np.testing.assert_allclose(f.periodogram, np.log(A.EPS))
    np.testing.assert_allclose(f.u, 0.0, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(f.explained_variance_ratio, 0.0)
    lin = frame_periodograms(x, 16000, FPS, 75, log_power=False)
    np.testing.assert_array_equal(lin, 0.0)


def test_save_load_round_trip_and_project(tmp_path, rng):
    x, _ = _bursty(rng, rate=44100)
    f = extract_features((x, 44100), FPS, 150, AudioParams(lead_ms=40.0), train=(0, 120))
    path = tmp_path / "sub" / "audio.npz"
    f.save(path)
    meta = json.loads(path.with_suffix(".json").read_text())
    assert meta["lead_ms"] == 40.0 and meta["train_frames"] == [0, 120]
    g = load_audio_features(path)
    assert isinstance(g, AudioFeatures)
    np.testing.assert_array_equal(g.u, f.u)
    np.testing.assert_array_equal(g.periodogram, f.periodogram)
    np.testing.assert_array_equal(g.basis.components_, f.basis.components_)
    assert (g.lead_ms, g.lead_estimated, g.train_frames, g.rate) == (40.0, False, (0, 120), 44100)
    assert g.audio_sha256 == f.audio_sha256 and len(g.audio_sha256) == 64
    # novel-speech path through the saved basis reproduces u on the same audio
    u = project(_Audio(x, 44100), g.basis, FPS, 150, lead_ms=g.lead_ms)
    np.testing.assert_allclose(u, f.u, rtol=0, atol=1e-10)
    assert list(tmp_path.glob("sub/.*tmp*")) == []  # no temporary files left


def test_load_errors(tmp_path, rng):
    with pytest.raises(ModelFileError, match="does not exist"):
        load_audio_features(tmp_path / "missing.npz")
    x, _ = _bursty(rng)
    f = extract_features((x, 16000), FPS, 150, AudioParams(lead_ms=0.0))
    path = tmp_path / "a.npz"
    f.save(path)
    side = path.with_suffix(".json")
    meta = json.loads(side.read_text())
    meta["format_version"] = 99
    side.write_text(json.dumps(meta))
    with pytest.raises(ModelVersionError, match="format_version 99"):
        load_audio_features(path)


def test_project_checks(rng):
    x, _ = _bursty(rng)
    with pytest.raises(NotFittedError):
        project((x, 16000), AudioPCA(), FPS)
    basis = AudioPCA(4).fit(frame_periodograms(x, 16000, FPS, 150))
    with pytest.raises(AudioFeatureError, match=r"lead_ms=features\.lead_ms"):
        project((x, 16000), basis, FPS, params=AudioParams(lead_ms=None))
    with pytest.raises(AudioFeatureError, match="fitted on 256 coefficients"):
        project((x, 16000), basis, FPS, params=AudioParams(n_coeffs=128), lead_ms=0.0)
    u = project((x, 16000), basis, FPS, lead_ms=0.0)
    assert u.shape == (150, 4)  # default n_frames = floor(6 s * 25 fps)


def test_audio_pca_full_rank_round_trip_and_standardize(rng):
    P = rng.normal(size=(30, 8)) * np.arange(1, 9)
    pca = AudioPCA(8).fit(P)
    np.testing.assert_allclose(pca.inverse_transform(pca.transform(P)), P, atol=1e-10)
    np.testing.assert_allclose(pca.explained_variance_ratio_.sum(), 1.0)
    std = AudioPCA(8, standardize=True).fit(P)
    np.testing.assert_allclose(std.scale_, P.std(axis=0))
    np.testing.assert_allclose(std.inverse_transform(std.transform(P)), P, atol=1e-10)
    with pytest.raises(A.InvalidSignalError, match=r"n_components=9.*\[1, 8\]"):
        AudioPCA(9).fit(P)


def test_plot_audio_features_is_reproducible(tmp_path, rng):
    from facedyn.figures.speech import plot_audio_features

    x, _ = _bursty(rng)
    f = extract_features((x, 16000), FPS, 150, AudioParams(lead_ms=0.0), train=(0, 100))
    a, b = tmp_path / "a.svg", tmp_path / "b.svg"
    plot_audio_features(f, x, 16000, a)
    plot_audio_features(f, x, 16000, b)
    assert a.stat().st_size > 10_000
    assert a.read_bytes() == b.read_bytes()
    text = a.read_text()
    assert "time (s)" in text and "frequency (kHz)" in text


@pytest.mark.parametrize("rate", [16000, 22050, 44100, 48000])
@pytest.mark.parametrize("lead_ms", [0.0, 35.0, -20.0])
def test_streaming_periodogram_equals_batch(rate, lead_ms, rng):
    """Random chunk sizes, any rate and lead: the stream reproduces the batch features."""
    from facedyn.speech.features import StreamingPeriodogram

    x = 0.1 * rng.standard_normal(int(rate * 1.53))
    fps = 60.0
    n = math.floor(x.size / rate * fps + 1e-9)
    batch = frame_periodograms(x, rate, fps, n, lead_ms=lead_ms)
    stream = StreamingPeriodogram(rate, fps, lead_ms=lead_ms)
    parts, i = [], 0
    while i < x.size:
        k = int(rng.integers(1, 2500))
        parts.append(stream.push(x[i : i + k]))
        i += k
    parts.append(stream.finish())
    out = np.concatenate(parts)
    assert out.shape == batch.shape
    np.testing.assert_allclose(out, batch, rtol=0, atol=1e-9)
    # bounded memory: the buffer never holds much more than a window plus the filter support
    assert stream._buf.size < 0.1 * rate


# ------------------------------------------------------ speech features beyond the paper's
def test_periodogram_features_are_exactly_the_paper_path(rng):
    x = rng.standard_normal(16000 * 2).astype(np.float32) * 0.1
    p = AudioParams(features="periodogram", lead_ms=20.0)
    np.testing.assert_array_equal(
        A.frame_features(x, 16000, FPS, 40, p), frame_periodograms(x, 16000, FPS, 40, lead_ms=20.0)
    )
    assert A.feature_dim(p) == 256


def test_logmel_of_white_noise_is_its_variance(rng):
    """A mel band is the mean power density under its triangle: white noise of variance s^2
    gives log(s^2) in every band (as the periodogram bands do)."""
    s2 = 0.04
    x = rng.standard_normal(16000 * 20) * math.sqrt(s2)
    L = A.frame_features(x, 16000, FPS, 400, AudioParams(features="logmel", n_mels=24))
    assert L.shape == (400, 24)
    np.testing.assert_allclose(np.exp(L).mean(axis=0), s2, rtol=0.15)


def test_logmel_puts_a_tone_in_the_band_of_its_frequency():
    rate, f0 = 16000, 1000.0
    x = np.sin(2 * np.pi * f0 * np.arange(rate * 2) / rate)
    L = A.frame_features(x, rate, FPS, 40, AudioParams(features="logmel", n_mels=40))
    mel = 2595 * np.log10(1 + np.array([20.0, 1000.0, 8000.0]) / 700)
    centre = (mel[1] - mel[0]) / (mel[2] - mel[0]) * 41  # position of 1 kHz among 40 bands
    assert abs(int(np.argmax(L[20])) + 1 - centre) <= 1.0


def test_mfcc_has_cepstra_deltas_and_delta_deltas(rng):
    p = AudioParams(features="mfcc", n_mels=30, n_mfcc=10)
    x = rng.standard_normal(16000 * 3) * 0.1
    F = A.frame_features(x, 16000, FPS, 60, p)
    assert F.shape == (60, 30) and A.feature_dim(p) == 30
    # the deltas are the regression slope of the cepstra over +-2 frames (edges repeated)
    c = F[:, :10]
    k = np.arange(-2, 3)
    inner = np.stack([(c[t - 2 : t + 3] * k[:, None]).sum(0) / 10.0 for t in range(2, 58)])
    np.testing.assert_allclose(F[2:58, 10:20], inner, atol=1e-10)
    np.testing.assert_allclose(A._deltas(np.arange(20.0)[:, None])[2:-2], 1.0)


def test_feature_options_are_checked():
    with pytest.raises(AudioFeatureError, match="unknown"):
        AudioParams(features="plp")
    with pytest.raises(AudioFeatureError, match="n_mfcc"):
        AudioParams(features="mfcc", n_mels=10, n_mfcc=20)


def test_a_basis_of_other_features_is_refused_by_project(rng):
    x = rng.standard_normal(16000 * 2) * 0.1
    p = AudioParams(features="mfcc", lead_ms=0.0)
    basis = AudioPCA(4).fit(A.frame_features(x, 16000, FPS, 40, p))
    u = project((x, 16000), basis, FPS, 40, p)
    assert u.shape == (40, 4)
    with pytest.raises(AudioFeatureError, match="periodogram features of params have 256"):
        project((x, 16000), basis, FPS, 40, AudioParams())


@pytest.mark.parametrize("rate", [16000, 44100])
def test_streaming_logmel_equals_batch_and_mfcc_cannot_stream(rate, rng):
    p = AudioParams(features="logmel", n_mels=32)
    x = rng.standard_normal(rate * 2) * 0.1
    s = A.StreamingPeriodogram(rate, FPS, params=p)
    out = np.concatenate([s.push(x[i : i + 777]) for i in range(0, x.size, 777)] + [s.finish()])
    np.testing.assert_allclose(out, A.frame_features(x, rate, FPS, out.shape[0], p), atol=1e-8)
    with pytest.raises(AudioFeatureError, match="cannot be streamed"):
        A.StreamingPeriodogram(rate, FPS, params=AudioParams(features="mfcc"))


@pytest.mark.parametrize("features", ["periodogram", "logmel", "mfcc"])
@pytest.mark.parametrize("rate", [16000, 22050, 44100, 50000])
def test_features_from_the_analysis_audio_are_exactly_the_features(features, rate, rng):
    """The fit resamples each sound once (analysis_audio) for all the leads it tries: the
    features must be bit-identical to those of the sound at its own rate, stereo included."""
    from facedyn.speech.features import ANALYSIS_RATE, AudioParams, analysis_audio, frame_features

    x = (rng.standard_normal((int(2.1 * rate), 2)) * 0.1).astype(np.float32)
    params = AudioParams(features=features)
    x16 = analysis_audio(x, rate)
    assert x16.ndim == 1 and abs(x16.size / ANALYSIS_RATE - x.shape[0] / rate) < 1e-3
    for lead in (0.0, 40.0, 280.0):
        want = frame_features(x, rate, 25.0, 50, params, lead)
        got = frame_features(x16, ANALYSIS_RATE, 25.0, 50, params, lead)
        np.testing.assert_array_equal(got, want)
