"""Speech features per video frame: windowed periodograms reduced by PCA to ``u(t)`` (section 3.1).

For every video frame ``t`` (time ``t / fps`` seconds, plus an audio-visual lead) a Hann-weighted
window of the speech is taken, its periodogram reduced to ``n_coeffs = 256`` coefficients, and the
coefficients of all frames projected on the first ``u_dim = 4`` principal components learned on
the *training* frames only. The result ``u(t) in R^4`` is the input of the facial dynamical
model (paper section 3.1).

Design choices (measured where a choice had to be made)
-------------------------------------------------------
- **Common analysis rate.** Audio is first resampled (polyphase, :func:`scipy.signal.resample_poly`)
  to :data:`ANALYSIS_RATE` = 16 kHz, and the 256 coefficients are linear bands of 31.25 Hz
  covering 0-8 kHz. 16/22.05/44.1/48 kHz recordings of the same speech therefore give the same
  coefficients (up to the resampler's anti-alias filter), which a band layout "up to Nyquist"
  would not; 0-8 kHz holds the formants and most fricative energy of speech. Rates below 16 kHz
  are upsampled and leave the bands above their Nyquist frequency empty (``log(eps)``).
- **Band averaging.** The window (640 samples for 40 ms) is zero-padded to an FFT of
  ``n_fft = next_pow2(max(window, 4 * n_coeffs))`` (1024) points; each coefficient is the mean
  power density of the FFT bins over its band (bins weighted by their overlap with the band), so
  every coefficient averages >= 2 bins and the layout works for any ``n_coeffs``.
- **Power scale.** ``P = |FFT(w x)|^2 / sum(w^2)``: white noise of variance ``s^2`` gives
  ``P = s^2`` in every band, independent of window length.
- **Log power (default on).** ``log(P + eps)`` with ``eps = 1e-10`` (about the power of
  16-bit quantisation noise, ``(2^-15)^2 / 12 = 7.8e-11``). Measured on GRID s1 (40 clips, 30
  train / 10 test; mouth motion = mean absolute central frame difference in the lower part of
  the Haar-detected face; ridge regression of it on ``u(t)`` with +-2 frame lags;
  ``python bench/audio.py --grid``): held-out R^2 of mouth motion 0.59 with log power versus
  0.30 with linear power, while 4 PCs keep about the same variance (0.89 vs 0.88). Linear power
  is dominated by a few loud vowel frames; the log follows the spectral shape of all of speech.
- **Silence.** All-zero audio gives ``P = 0`` (log: ``log(eps) = -23.03``) in every band, finite;
  the PCA of a constant matrix has zero variance, so ``u(t) = 0`` (to rounding) and the
  explained-variance ratios are 0 (not NaN). No warning is raised; a silent training slice
  usually means the wrong audio stream, which ``explained_variance_ratio == 0`` reveals.
- **Lead.** Mouth motion precedes the sound. ``u(t)`` is computed from the audio centred at
  ``t / fps + lead_ms / 1000``; :func:`estimate_lead` estimates ``lead_ms`` from training data
  as the lag of the peak correlation between per-frame audio RMS and a mouth-motion series.
  On GRID s1 (same mouth proxy) the per-clip estimates have median -6 ms (IQR -39..46 ms):
  with energy envelopes the lead is small, so a fixed ``lead_ms=0`` is a sane fallback.

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven by
Speech", ECCV 2004, section 3.1.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import ArrayLike, NDArray

from facedyn._atomic import atomic_path
from facedyn._params import check_params, param
from facedyn._validation import (
    as_array,
    check_finite,
    check_fitted,
    fix_signs,
    int_in_range,
    positive,
)
from facedyn._version import __version__
from facedyn.errors import (
    AudioFeatureError,
    AudioTooShortError,
    CorruptModelError,
    InvalidSignalError,
    ModelFileError,
    ModelVersionError,
    NotFittedError,
)

__all__ = [
    "ANALYSIS_RATE",
    "EPS",
    "FEATURES",
    "AudioFeatures",
    "AudioPCA",
    "AudioParams",
    "StreamingPeriodogram",
    "analysis_audio",
    "estimate_lead",
    "extract_features",
    "feature_dim",
    "frame_features",
    "frame_periodograms",
    "load_audio_features",
    "project",
]

#: Sample rate (Hz) every input is resampled to before analysis; coefficients cover 0 - 8 kHz.
ANALYSIS_RATE: int = 16000
#: Added to the power before the log (about the power of 16-bit quantisation noise).
EPS: float = 1e-10
#: Speech features per frame: the paper's periodogram, a log-mel filterbank, MFCC with deltas.
FEATURES = ("periodogram", "logmel", "mfcc")
_FORMAT_VERSION = 1


# --------------------------------------------------------------------------------------------
# parameters
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AudioParams:
    """Parameters of the speech features.

    Parameters
    ----------
    window_ms : float, default 40.0
        Length of the Hann window centred on each video frame (one frame period at 25 fps).
    n_coeffs : int, default 256
        Number of periodogram coefficients (linear bands over 0 - 8 kHz).
    log_power : bool, default True
        Use ``log(P + eps)`` instead of ``P`` (chosen by measurement, see the module docstring).
    u_dim : int, default 4
        Dimension of ``u(t)`` (principal components kept), as in the paper.
    lead_ms : float or None, default None
        Look-ahead of the speech; ``u(t)`` uses audio at ``t + lead``. ``None``:
        :func:`facedyn.synthesis.synthesizer.fit_face_model` chooses it from 0 to ``max_lead_ms``
        together
        with the horizon and ``n_det`` by leave-clips-out cross-validation of the deterministic
        simulation (:mod:`facedyn.identify.lookahead`); the stand-alone :func:`extract_features`
        estimates it from a mouth-motion series with :func:`estimate_lead` (the lag of peak
        energy correlation, which finds the immediate audio-visual lag of 0-40 ms, not the
        look-ahead that predicts best).
    max_lead_ms : float, default 400.0
        Largest look-ahead the cross-validation tries (and the +- range in which
        :func:`extract_features` estimates a lead with :func:`estimate_lead`).
    features : {"periodogram", "logmel", "mfcc"}, default "periodogram"
        What the PCA reduces to ``u(t)``: the paper's ``n_coeffs`` periodogram bands, a log-mel
        filterbank of ``n_mels`` bands, or ``n_mfcc`` cepstra of that filterbank with their
        deltas and delta-deltas (``3 n_mfcc`` coefficients); see :func:`frame_features`. The
        same window (``window_ms``, centred on each frame plus the lead) and FFT feed all
        three.
    n_mels : int, default 40
        Mel bands of ``logmel`` and ``mfcc`` (HTK mel scale, 20 Hz - 8 kHz).
    n_mfcc : int, default 13
        Cepstra ``c_0 ... c_{n_mfcc - 1}`` kept by ``mfcc``.
    """

    window_ms: float = param(40.0, ge=5, le=500)
    n_coeffs: int = param(256, ge=8, le=4096)
    log_power: bool = True
    u_dim: int = param(4, ge=1, le=64)
    lead_ms: float | None = param(None, ge=-1000, le=1000)
    max_lead_ms: float = param(400.0, ge=0, le=1000)
    features: str = param("periodogram", choices=FEATURES)
    n_mels: int = param(40, ge=4, le=128)
    n_mfcc: int = param(13, ge=1, le=64)

    def __post_init__(self) -> None:
        check_params(self, "audio", AudioFeatureError)
        if self.features == "mfcc" and not 1 <= self.n_mfcc <= self.n_mels:
            raise AudioFeatureError(
                f"n_mfcc={self.n_mfcc!r} must be in [1, n_mels={self.n_mels}]: the cepstra are "
                "the DCT of the mel bands."
            )


# --------------------------------------------------------------------------------------------
# low-level helpers
# --------------------------------------------------------------------------------------------
def _unpack_audio(audio: Any) -> tuple[NDArray[Any], float]:
    """Accept a ``facedyn.io.media.Audio`` (``.samples``, ``.rate``) or a ``(samples, rate)``
    pair."""
    if hasattr(audio, "samples") and hasattr(audio, "rate"):
        return np.asarray(audio.samples), float(audio.rate)
    if isinstance(audio, tuple | list) and len(audio) == 2:
        return np.asarray(audio[0]), float(audio[1])
    raise AudioFeatureError(
        "audio must be a facedyn.io.media.Audio or a (samples, rate) pair, got "
        f"{type(audio).__name__}; read it with facedyn.io.media.read_audio(path)."
    )


def _to_mono(samples: ArrayLike) -> NDArray[np.float64]:
    """Down-mix to mono float64.

    Accepts ``(n_samples,)``, ``(n_samples, n_channels)`` (time axis 0, the package convention)
    or ``(n_channels, n_samples)`` with at most 8 channels (PyAV's planar layout); channels are
    averaged.
    """
    x = np.asarray(samples)
    if x.ndim == 2:
        if x.shape[0] <= 8 < x.shape[1]:
            x = x.T
        x = x.astype(np.float64).mean(axis=1)
    elif x.ndim != 1:
        raise AudioFeatureError(
            f"audio samples must have shape (n_samples,) or (n_samples, n_channels), got {x.shape}."
        )
    x = x.astype(np.float64, copy=False)
    if x.size == 0:
        raise AudioFeatureError("audio has no samples; check the audio stream of the file.")
    check_finite(
        x,
        "audio samples",
        error=AudioFeatureError,
        at=("sample",),
        fix="the decoder output is corrupt - re-extract the audio",
    )
    return x


def _check_positive(**values: float) -> None:
    for name, v in values.items():
        positive(v, name, error=AudioFeatureError)


def _resample_ratio(rate: float) -> tuple[int, int]:
    """``(up, down)`` of the polyphase resampler from ``rate`` to :data:`ANALYSIS_RATE`."""
    if rate == ANALYSIS_RATE:
        return 1, 1
    ratio = Fraction(ANALYSIS_RATE) / Fraction(rate).limit_denominator(1000)
    ratio = ratio.limit_denominator(2000)
    return ratio.numerator, ratio.denominator


def _resample(x: NDArray[np.float64], rate: float) -> NDArray[np.float64]:
    """Polyphase resampling of mono audio to :data:`ANALYSIS_RATE`."""
    up, down = _resample_ratio(rate)
    if up == down:
        return x
    from scipy.signal import resample_poly

    return resample_poly(x, up, down)


def analysis_audio(samples: ArrayLike, rate: float) -> NDArray[np.float64]:
    """The mono audio at :data:`ANALYSIS_RATE` that every feature is computed from.

    ``frame_features(analysis_audio(x, rate), ANALYSIS_RATE, ...)`` equals
    ``frame_features(x, rate, ...)`` exactly; a caller that computes the features of one
    sound at many leads (the fit's look-ahead search) resamples it once this way.
    """
    _check_positive(rate=rate)
    return _resample(_to_mono(samples), rate)


def _check_duration(n_samples: int, rate: float, fps: float, n_frames: int) -> None:
    audio_s = n_samples / rate
    video_s = n_frames / fps
    if video_s - audio_s > 1.0 / fps + 1e-9:
        raise AudioTooShortError(
            f"audio lasts {audio_s:.3f} s but the video lasts {video_s:.3f} s ({n_frames} frames "
            f"at {fps:g} fps): the audio is shorter by {video_s - audio_s:.3f} s, more than one "
            f"frame period ({1.0 / fps:.3f} s). Check that the audio belongs to this video "
            "(or give the separate audio file), or analyse only the frames the audio covers "
            f"(n_frames <= {math.floor(audio_s * fps + 1e-9) + 1})."
        )


def _window_len(window_ms: float) -> int:
    n = round(window_ms * 1e-3 * ANALYSIS_RATE)
    if n < 4:
        raise AudioFeatureError(f"window_ms={window_ms!r} is too short (need >= 0.25 ms).")
    return int(n)


def _frames(x: NDArray[np.float64], centres_s: NDArray[np.float64], n_win: int) -> NDArray[Any]:
    """Windows of ``n_win`` analysis-rate samples centred at ``centres_s`` (zero-padded).

    Returns a (T, n_win) array gathered from a strided view (no loop over frames).
    """
    starts = np.rint(centres_s * ANALYSIS_RATE).astype(np.int64) - n_win // 2
    pad_left = int(max(0, -starts.min()))
    pad_right = int(max(0, starts.max() + n_win - x.size))
    xp = np.pad(x, (pad_left, pad_right)) if (pad_left or pad_right) else x
    return sliding_window_view(xp, n_win)[starts + pad_left]


@functools.lru_cache(maxsize=8)
def _band_matrix(n_fft: int, n_coeffs: int) -> NDArray[np.float64]:
    """(n_fft // 2 + 1, n_coeffs) weights averaging FFT bins into linear bands over 0 - Nyquist.

    Cached (the streaming path needs it every frame); the array is read-only.
    """
    nyq = ANALYSIS_RATE / 2.0
    df = ANALYSIS_RATE / n_fft
    k = np.arange(n_fft // 2 + 1)
    lo = np.clip((k - 0.5) * df, 0.0, nyq)
    hi = np.clip((k + 0.5) * df, 0.0, nyq)
    edges = np.linspace(0.0, nyq, n_coeffs + 1)
    overlap = np.clip(
        np.minimum(hi[:, None], edges[None, 1:]) - np.maximum(lo[:, None], edges[None, :-1]),
        0.0,
        None,
    )
    out = overlap / (nyq / n_coeffs)
    out.flags.writeable = False
    return out


def _periodograms(
    x16: NDArray[np.float64],
    fps: float,
    n_frames: int,
    window_ms: float,
    n_coeffs: int,
    log_power: bool,
    lead_ms: float,
) -> NDArray[np.float64]:
    n_win = _window_len(window_ms)
    centres = np.arange(n_frames) / fps + lead_ms * 1e-3
    return _window_power(_frames(x16, centres, n_win), n_coeffs, log_power)


def _hann(n_win: int) -> NDArray[np.float64]:
    """The periodic Hann window of ``n_win`` samples (:func:`scipy.signal.windows.hann` with
    ``sym=False``). scipy.signal is imported here, where a feature is computed, not with the
    module: the jobs that only read a model pay ~0.5 s less start-up."""
    from scipy.signal.windows import hann

    return hann(n_win, sym=False)


def _window_power(
    frames: NDArray[np.float64], n_coeffs: int, log_power: bool
) -> NDArray[np.float64]:
    """Band periodograms of analysis-rate windows, shape (T, n_win) -> (T, n_coeffs)."""
    n_win = frames.shape[1]
    n_fft = 1 << (math.ceil(math.log2(max(n_win, 4 * n_coeffs))))
    w = _hann(n_win)
    spec = np.fft.rfft(frames * w, n=n_fft, axis=1)
    power = (spec.real**2 + spec.imag**2) / np.sum(w**2)
    bands = power @ _band_matrix(n_fft, n_coeffs)
    np.maximum(bands, 0.0, out=bands)
    return np.log(bands + EPS) if log_power else bands


def _frame_rms(x16: NDArray[np.float64], centres_s: NDArray[np.float64], window_ms: float):
    n_win = _window_len(window_ms)
    w2 = _hann(n_win) ** 2
    frames = _frames(x16, centres_s, n_win)
    return np.sqrt((frames**2) @ w2 / w2.sum())


# --------------------------------------------------------------------------------------------
# public feature functions
# --------------------------------------------------------------------------------------------
def frame_periodograms(
    samples: ArrayLike,
    rate: float,
    fps: float,
    n_frames: int,
    window_ms: float = AudioParams.window_ms,
    n_coeffs: int = AudioParams.n_coeffs,
    log_power: bool = AudioParams.log_power,
    lead_ms: float = 0.0,
) -> NDArray[np.float64]:
    """Periodogram coefficients of the speech around every video frame.

    Parameters
    ----------
    samples : array_like of shape (n_samples,) or (n_samples, n_channels)
        Audio, float in [-1, 1]; several channels are averaged (down-mix).
    rate : float
        Sample rate in Hz (any; 16, 22.05, 44.1, 48 kHz give comparable coefficients).
    fps : float
        Video frame rate; frame ``t`` is at time ``t / fps`` seconds.
    n_frames : int
        Number of video frames ``T``.
    window_ms : float, default ``AudioParams.window_ms``
        Hann window length, centred on ``t / fps + lead_ms / 1000``; zero-padded at the ends.
    n_coeffs : int, default ``AudioParams.n_coeffs``
        Number of linear bands over 0 - 8 kHz (band width ``8000 / n_coeffs`` Hz).
    log_power : bool, default ``AudioParams.log_power``
        Return ``log(P + EPS)`` instead of ``P``.
    lead_ms : float, default 0.0
        Audio-visual lead: the window of frame ``t`` is taken ``lead_ms`` later.

    Returns
    -------
    P : ndarray of shape (n_frames, n_coeffs)
        Coefficient ``j`` is the mean power density of band ``[j, j + 1) * 8000 / n_coeffs`` Hz.

    Raises
    ------
    AudioTooShortError
        The audio is shorter than ``n_frames / fps`` by more than one frame period (up to one
        frame period is zero-padded).
    AudioFeatureError
        Bad shapes, NaN/Inf samples, non-positive rate/fps/window.

    Notes
    -----
    The audio is resampled to :data:`ANALYSIS_RATE`, windows are strided views
    (:func:`numpy.lib.stride_tricks.sliding_window_view`) transformed by one batched ``rfft``.
    See the module docstring for the band layout and the measured choice of ``log_power``.
    The paper (section 3.1) uses 256 periodogram coefficients per frame.
    """
    x = _to_mono(samples)
    _check_positive(rate=rate, fps=fps, window_ms=window_ms)
    n_frames = int_in_range(n_frames, "n_frames", 1, error=AudioFeatureError)
    n_coeffs = int_in_range(n_coeffs, "n_coeffs", 1, error=AudioFeatureError)
    _check_duration(x.size, rate, fps, n_frames)
    return _periodograms(
        _resample(x, rate), fps, n_frames, window_ms, n_coeffs, log_power, float(lead_ms)
    )


#: Lowest mel band edge, Hz (below it is mostly hum and breath, not speech).
MEL_FMIN: float = 20.0
#: Half-width (frames) of the regression window of the MFCC deltas.
DELTA_WIDTH: int = 2


def _hz_to_mel(f: NDArray[np.float64] | float) -> NDArray[np.float64]:
    return 2595.0 * np.log10(1.0 + np.asarray(f, dtype=np.float64) / 700.0)


def _mel_to_hz(m: NDArray[np.float64]) -> NDArray[np.float64]:
    return 700.0 * (10.0 ** (np.asarray(m, dtype=np.float64) / 2595.0) - 1.0)


@functools.lru_cache(maxsize=8)
def _mel_matrix(n_fft: int, n_mels: int) -> NDArray[np.float64]:
    """(n_fft // 2 + 1, n_mels) triangular mel filters (HTK scale, MEL_FMIN - 8 kHz).

    Each filter rises from its lower to its centre frequency and falls to its upper one, and
    is normalised to unit sum over the FFT bins, so a band is the mean power density under
    its triangle (white noise of variance ``s^2`` gives ``s^2`` in every band, as the
    periodogram bands do). Read-only and cached.
    """
    freqs = np.arange(n_fft // 2 + 1) * ANALYSIS_RATE / n_fft
    edges = _mel_to_hz(
        np.linspace(_hz_to_mel(MEL_FMIN), _hz_to_mel(ANALYSIS_RATE / 2.0), n_mels + 2)
    )
    lo, mid, hi = edges[:-2], edges[1:-1], edges[2:]
    up = (freqs[:, None] - lo[None]) / (mid - lo)[None]
    down = (hi[None] - freqs[:, None]) / (hi - mid)[None]
    w = np.clip(np.minimum(up, down), 0.0, None)
    # a band narrower than one FFT bin gets the bin nearest its centre
    empty = w.sum(axis=0) <= 0
    if np.any(empty):
        w[np.rint(mid[empty] * n_fft / ANALYSIS_RATE).astype(int), np.flatnonzero(empty)] = 1.0
    w /= w.sum(axis=0, keepdims=True)
    w.flags.writeable = False
    return w


def _deltas(c: NDArray[np.float64], width: int = DELTA_WIDTH) -> NDArray[np.float64]:
    """Regression deltas over +-``width`` frames, edges repeated (HTK's formula)."""
    pad = np.pad(c, ((width, width), (0, 0)), mode="edge")
    n = c.shape[0]
    num = sum(
        k * (pad[width + k : width + k + n] - pad[width - k : width - k + n])
        for k in range(1, width + 1)
    )
    return num / (2.0 * sum(k * k for k in range(1, width + 1)))


def _mel_features(frames: NDArray[np.float64], params: AudioParams) -> NDArray[np.float64]:
    """Log-mel bands (T, n_mels) or MFCC + deltas + delta-deltas (T, 3 n_mfcc) of windows."""
    from scipy.fft import dct

    n_win = frames.shape[1]
    n_fft = 1 << math.ceil(math.log2(max(n_win, 512)))
    w = _hann(n_win)
    spec = np.fft.rfft(frames * w, n=n_fft, axis=1)
    power = (spec.real**2 + spec.imag**2) / np.sum(w**2)
    logmel = np.log(np.maximum(power @ _mel_matrix(n_fft, int(params.n_mels)), 0.0) + EPS)
    if params.features == "logmel":
        return logmel
    c = dct(logmel, type=2, norm="ortho", axis=1)[:, : int(params.n_mfcc)]
    d = _deltas(c)
    return np.concatenate([c, d, _deltas(d)], axis=1)


def feature_dim(params: AudioParams) -> int:
    """Coefficients per frame of ``params.features`` (what the speech PCA reduces)."""
    if params.features == "logmel":
        return int(params.n_mels)
    if params.features == "mfcc":
        return 3 * int(params.n_mfcc)
    return int(params.n_coeffs)


def frame_features(
    samples: ArrayLike,
    rate: float,
    fps: float,
    n_frames: int,
    params: AudioParams = AudioParams(),
    lead_ms: float | None = None,
) -> NDArray[np.float64]:
    """The speech features of every video frame that ``params.features`` names.

    Parameters
    ----------
    samples, rate, fps, n_frames
        As in :func:`frame_periodograms`.
    params : AudioParams
        ``features`` and its parameters, ``window_ms``; ``lead_ms`` unless given here.
    lead_ms : float, optional
        Lead to use (default ``params.lead_ms``; 0 when that is None, i.e. not chosen yet).

    Returns
    -------
    ndarray of shape (n_frames, feature_dim(params))
        ``periodogram``: exactly :func:`frame_periodograms` (the paper's features).
        ``logmel``: ``log(M + EPS)`` with ``M`` the mean power density under each of
        ``n_mels`` triangular mel filters (HTK mel scale, 20 Hz - 8 kHz) of the same Hann
        window (FFT of ``max(512, next_pow2(window))`` points at 16 kHz).
        ``mfcc``: the orthonormal DCT-II of the log-mel bands, ``c_0 ... c_{n_mfcc - 1}``,
        then their deltas and delta-deltas (regression over +-2 frames, edges repeated).

    Raises
    ------
    AudioTooShortError, AudioFeatureError
        As :func:`frame_periodograms`.

    Notes
    -----
    The deltas look two frames ahead, so ``mfcc`` features cannot be streamed frame by frame
    (:class:`facedyn.synthesis.synthesizer.Synthesizer` streams the periodogram and log-mel
    features).

    References
    ----------
    S. Davis, P. Mermelstein, "Comparison of parametric representations for monosyllabic word
    recognition in continuously spoken sentences", IEEE TASSP 28(4), 1980 (MFCC). S. Young et
    al., The HTK Book (mel scale, delta regression).
    """
    lead = params.lead_ms if lead_ms is None else lead_ms
    if lead is None:  # not chosen yet (the fit chooses it): the frames' own time
        lead = 0.0
    if params.features == "periodogram":
        return frame_periodograms(
            samples,
            rate,
            fps,
            n_frames,
            params.window_ms,
            params.n_coeffs,
            params.log_power,
            float(lead),
        )
    x = _to_mono(samples)
    _check_positive(rate=rate, fps=fps, window_ms=params.window_ms)
    n_frames = int_in_range(n_frames, "n_frames", 1, error=AudioFeatureError)
    int_in_range(params.n_mels, "n_mels", 1, error=AudioFeatureError)
    _check_duration(x.size, rate, fps, n_frames)
    centres = np.arange(n_frames) / fps + float(lead) * 1e-3
    frames = _frames(_resample(x, rate), centres, _window_len(params.window_ms))
    return _mel_features(frames, params)


def estimate_lead(
    samples: ArrayLike,
    rate: float,
    fps: float,
    mouth_motion: ArrayLike,
    max_lead_ms: float = 200.0,
    *,
    start_frame: int = 0,
    window_ms: float = AudioParams.window_ms,
) -> float:
    """Audio-visual lead in ms: positive when the mouth moves before the sound.

    Parameters
    ----------
    samples : array_like of shape (n_samples,) or (n_samples, n_channels)
        Audio of the whole clip (float in [-1, 1]).
    rate : float
        Sample rate in Hz.
    fps : float
        Video frame rate.
    mouth_motion : array_like of shape (T,)
        Mouth-motion energy of frames ``start_frame ... start_frame + T - 1`` (e.g. the speed of
        the mouth points, or frame differences in the mouth region); any positive scale.
    max_lead_ms : float, default 200.0
        Search the lead in ``[-max_lead_ms, +max_lead_ms]`` (:func:`extract_features` passes
        ``AudioParams.max_lead_ms``; this stand-alone default is narrower, and a shorter
        ``mouth_motion`` suffices for it).
    start_frame : int, default 0
        Video frame of ``mouth_motion[0]`` (to estimate on a training slice of a clip).
    window_ms : float, default ``AudioParams.window_ms``
        Window of the per-frame audio RMS.

    Returns
    -------
    lead_ms : float
        ``L`` maximising the correlation of ``mouth_motion[t]`` with the audio RMS at
        ``t / fps + L``, refined below one frame by a parabola through the peak.

    Raises
    ------
    AudioFeatureError
        ``mouth_motion`` is not 1-D and finite, is constant, or is too short (fewer than
        ``2 * K + 3`` frames for ``K`` frames of lag range), or the audio is silent.
    AudioTooShortError
        The audio does not cover the frames of ``mouth_motion``.

    Notes
    -----
    The audio RMS is computed for frames ``-K ... T - 1 + K`` around the slice (the clip's own
    audio, zero outside it), so every lag correlates all ``T`` mouth frames (Pearson correlation).
    """
    m = as_array(
        mouth_motion,
        "mouth_motion",
        ("n_frames",),
        layout="(one value per frame)",
        error=AudioFeatureError,
    )
    x = _to_mono(samples)
    _check_positive(rate=rate, fps=fps, max_lead_ms=max_lead_ms, window_ms=window_ms)
    n = m.size
    k = math.floor(max_lead_ms * 1e-3 * fps + 1e-9)
    if n < 2 * k + 3:
        raise AudioFeatureError(
            f"mouth_motion has {n} frames; estimating a lead within +-{max_lead_ms:g} ms "
            f"({k} frames at {fps:g} fps) needs at least {2 * k + 3}. Give more training frames "
            "or set AudioParams(lead_ms=...) explicitly."
        )
    if np.ptp(m) <= 1e-12 * max(1.0, float(np.abs(m).max())):
        raise AudioFeatureError(
            "mouth_motion is constant, so it carries no timing; check the tracker output or set "
            "AudioParams(lead_ms=...) explicitly (--lead-ms on the command line, audio.lead_ms in "
            "the config); check that this is the right sound file or track."
        )
    _check_duration(x.size, rate, fps, int(start_frame) + n)
    frames_idx = np.arange(int(start_frame) - k, int(start_frame) + n + k)
    e = _frame_rms(_resample(x, rate), frames_idx / fps, window_ms)
    lagged = sliding_window_view(e, n)  # row j = energy at frames start + (j - k) + [0, n)
    lagged = lagged - lagged.mean(axis=1, keepdims=True)
    mc = m - m.mean()
    denom = np.linalg.norm(lagged, axis=1) * np.linalg.norm(mc)
    if not np.any(denom > 0):
        raise AudioFeatureError(
            "the audio is silent around the given frames, so no lead can be estimated; set "
            "AudioParams(lead_ms=...) explicitly (--lead-ms on the command line, audio.lead_ms in "
            "the config); check that this is the right sound file or track."
        )
    corr = np.where(denom > 0, lagged @ mc / np.where(denom > 0, denom, 1.0), -np.inf)
    j = int(np.argmax(corr))
    delta = 0.0
    if 0 < j < 2 * k:
        c0, cm, cp = corr[j], corr[j - 1], corr[j + 1]
        curv = cm - 2.0 * c0 + cp
        if curv < 0:
            delta = float(np.clip(0.5 * (cm - cp) / curv, -0.5, 0.5))
    return float((j - k + delta) * 1000.0 / fps)


# --------------------------------------------------------------------------------------------
# PCA of the periodograms
# --------------------------------------------------------------------------------------------
class AudioPCA:
    """Principal components of periodogram rows; ``u(t) = components_ ((P(t) - mean_) / scale_)``.

    Parameters
    ----------
    n_components : int, default 4
        Dimension ``k`` of ``u(t)``.
    standardize : bool, default False
        Divide each coefficient by its training standard deviation before the PCA. Off by
        default: log-power bands have comparable scales and the loud bands should dominate.

    Attributes
    ----------
    mean_ : ndarray of shape (n_features,)
    scale_ : ndarray of shape (n_features,)
        Per-coefficient scale (ones when ``standardize=False``; constant columns get 1).
    components_ : ndarray of shape (k, n_features)
        Orthonormal rows, sign fixed so the largest-magnitude loading is positive.
    explained_variance_ : ndarray of shape (k,)
    explained_variance_ratio_ : ndarray of shape (k,)
        Zeros (not NaN) when the training periodograms are constant (silent audio).
    singular_values_ : ndarray of shape (k,)
    n_components_ : int
    n_features_in_ : int

    Notes
    -----
    Fit on training frames only (the caller slices), so test frames never shape the basis.
    The paper keeps 4 components of the 256 coefficients (section 3.1).
    """

    def __init__(self, n_components: int = 4, standardize: bool = False) -> None:
        self.n_components = n_components
        self.standardize = standardize

    @staticmethod
    def _check_matrix(P: ArrayLike, what: str = "P") -> NDArray[np.float64]:
        return as_array(P, what, ("n_frames", "n_coeffs"), at=("frame", "coefficient"))

    def fit(self, P: ArrayLike, y: object = None) -> AudioPCA:
        """Learn mean, scale and principal directions from training rows ``P`` (T, n_features)."""
        X = self._check_matrix(P)
        t, d = X.shape
        hint = (
            f"[1, min(n_frames, n_coeffs)] for training periodograms of shape {X.shape}; give "
            "more training frames or fewer components"
        )
        k = int_in_range(self.n_components, "n_components", 1, min(t, d), hint=hint)
        mean = X.mean(axis=0)
        scale = np.ones(d)
        if self.standardize:
            sd = X.std(axis=0)
            scale = np.where(sd > 0, sd, 1.0)
        Xc = (X - mean) / scale
        if np.max(np.abs(Xc)) <= 1e-12 * max(1.0, float(np.max(np.abs(X)))):
            Xc = np.zeros_like(Xc)  # constant rows (silence): variance is exactly zero
        _, S, Vt = np.linalg.svd(Xc, full_matrices=False)
        Vt = Vt[:k]
        signs = fix_signs(Vt)
        total = float(np.sum(S**2))
        self.mean_ = mean
        self.scale_ = scale
        self.components_ = Vt * signs[:, None]
        self.singular_values_ = S[:k]
        self.explained_variance_ = S[:k] ** 2 / max(t - 1, 1)
        self.explained_variance_ratio_ = S[:k] ** 2 / total if total > 0 else np.zeros(k)
        self.n_components_ = k
        self.n_features_in_ = d
        return self

    def _check_fitted(self) -> None:
        check_fitted(self, "components_", "fit(P_train)")

    def transform(self, P: ArrayLike) -> NDArray[np.float64]:
        """Project rows ``P`` of shape (T, n_features) to ``u`` of shape (T, k)."""
        self._check_fitted()
        X = self._check_matrix(P)
        if X.shape[1] != self.n_features_in_:
            raise InvalidSignalError(
                f"P has {X.shape[1]} coefficients per frame but the basis was fitted on "
                f"{self.n_features_in_}; compute features with the same n_coeffs."
            )
        return ((X - self.mean_) / self.scale_) @ self.components_.T

    def inverse_transform(self, u: ArrayLike) -> NDArray[np.float64]:
        """Periodogram rows (T, n_features) reconstructed from ``u`` of shape (T, k)."""
        self._check_fitted()
        U = self._check_matrix(u, "u")
        if U.shape[1] != self.n_components_:
            raise InvalidSignalError(
                f"u must have {self.n_components_} columns, got shape {U.shape}."
            )
        return (U @ self.components_) * self.scale_ + self.mean_

    def fit_transform(self, P: ArrayLike, y: object = None) -> NDArray[np.float64]:
        """Fit on ``P`` and return its projection, shape (T, k)."""
        return self.fit(P).transform(P)


# --------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AudioFeatures:
    """Speech features of one clip.

    Attributes
    ----------
    periodogram : ndarray of shape (T, n_coeffs)
        Per-frame (log-)periodogram coefficients (bands over 0 - 8 kHz).
    u : ndarray of shape (T, k)
        PCA coordinates, the model input ``u(t)``.
    basis : AudioPCA
        Fitted on ``periodogram[train_frames[0]:train_frames[1]]`` only.
    explained_variance_ratio : ndarray of shape (k,)
    lead_ms : float
        Audio-visual lead used (audio at ``t + lead`` for frame ``t``).
    lead_estimated : bool
        True if ``lead_ms`` was estimated by :func:`estimate_lead` on the training frames.
    fps, rate : float
        Video frame rate and the audio's original sample rate (Hz).
    window_ms : float
    log_power : bool
    train_frames : tuple of (int, int)
        ``(start, stop)`` of the frames the basis (and the lead) were fitted on.
    audio_sha256 : str
        Hash of the mono float32 samples the features came from (provenance).
    """

    periodogram: NDArray[np.float64]
    u: NDArray[np.float64]
    basis: AudioPCA
    explained_variance_ratio: NDArray[np.float64]
    lead_ms: float
    lead_estimated: bool
    fps: float
    rate: float
    window_ms: float
    log_power: bool
    train_frames: tuple[int, int]
    audio_sha256: str = field(default="")

    @property
    def n_frames(self) -> int:
        """Number of video frames ``T``."""
        return int(self.periodogram.shape[0])

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write arrays to ``path`` (.npz) and parameters beside it (suffix .json), atomically."""
        path = Path(path)
        b = self.basis
        arrays = {
            "periodogram": self.periodogram,
            "u": self.u,
            "explained_variance_ratio": self.explained_variance_ratio,
            "basis_mean": b.mean_,
            "basis_scale": b.scale_,
            "basis_components": b.components_,
            "basis_explained_variance": b.explained_variance_,
            "basis_explained_variance_ratio": b.explained_variance_ratio_,
            "basis_singular_values": b.singular_values_,
        }
        meta = {
            "format": "facedyn.audio_features",
            "format_version": _FORMAT_VERSION,
            "facedyn_version": __version__,
            "lead_ms": float(self.lead_ms),
            "lead_estimated": bool(self.lead_estimated),
            "fps": float(self.fps),
            "rate": float(self.rate),
            "window_ms": float(self.window_ms),
            "log_power": bool(self.log_power),
            "n_coeffs": int(self.periodogram.shape[1]),
            "analysis_rate": ANALYSIS_RATE,
            "eps": EPS,
            "train_frames": [int(self.train_frames[0]), int(self.train_frames[1])],
            "basis_standardize": bool(b.standardize),
            "audio_sha256": self.audio_sha256,
        }
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        with atomic_path(path.with_suffix(".json")) as tmp:
            tmp.write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")


def load_audio_features(path: str | os.PathLike[str]) -> AudioFeatures:
    """Read features written by :meth:`AudioFeatures.save` (``path`` .npz + its .json sidecar).

    Raises
    ------
    ModelFileError
        ``path`` or its .json sidecar does not exist.
    ModelVersionError
        The file was written by an incompatible format version.
    CorruptModelError
        The files are unreadable, truncated or not facedyn audio features.
    """
    path = Path(path)
    side = path.with_suffix(".json")
    for p in (path, side):
        if not p.is_file():
            raise ModelFileError(
                f"audio features file {p} does not exist; rerun the audio step that writes it."
            )
    try:
        meta = json.loads(side.read_text())
        with np.load(path, allow_pickle=False) as z:
            arr = {k: z[k] for k in z.files}
    except (OSError, ValueError, json.JSONDecodeError) as exc:
        raise CorruptModelError(
            f"cannot read audio features {path} / {side} ({exc}); delete them and rerun the "
            "audio step."
        ) from exc
    if not isinstance(meta, dict) or meta.get("format") != "facedyn.audio_features":
        raise CorruptModelError(f"{side} is not a facedyn audio-features sidecar.")
    if meta.get("format_version") != _FORMAT_VERSION:
        raise ModelVersionError(
            f"{side} has format_version {meta.get('format_version')!r}, this facedyn reads "
            f"{_FORMAT_VERSION}; recompute the features with this version."
        )
    try:
        basis = AudioPCA(
            n_components=int(arr["basis_components"].shape[0]),
            standardize=bool(meta["basis_standardize"]),
        )
        basis.mean_ = arr["basis_mean"]
        basis.scale_ = arr["basis_scale"]
        basis.components_ = arr["basis_components"]
        basis.explained_variance_ = arr["basis_explained_variance"]
        basis.explained_variance_ratio_ = arr["basis_explained_variance_ratio"]
        basis.singular_values_ = arr["basis_singular_values"]
        basis.n_components_ = int(basis.components_.shape[0])
        basis.n_features_in_ = int(basis.components_.shape[1])
        return AudioFeatures(
            periodogram=arr["periodogram"],
            u=arr["u"],
            basis=basis,
            explained_variance_ratio=arr["explained_variance_ratio"],
            lead_ms=float(meta["lead_ms"]),
            lead_estimated=bool(meta["lead_estimated"]),
            fps=float(meta["fps"]),
            rate=float(meta["rate"]),
            window_ms=float(meta["window_ms"]),
            log_power=bool(meta["log_power"]),
            train_frames=(int(meta["train_frames"][0]), int(meta["train_frames"][1])),
            audio_sha256=str(meta.get("audio_sha256", "")),
        )
    except (KeyError, IndexError, TypeError, ValueError) as exc:
        raise CorruptModelError(
            f"audio features {path} are incomplete ({exc!r}); delete them and rerun the audio step."
        ) from exc


def _resolve_train(train: Any, n_frames: int) -> tuple[int, int]:
    if isinstance(train, slice):
        start, stop = train.start, train.stop
    else:
        try:
            start, stop = train
        except (TypeError, ValueError) as exc:
            raise AudioFeatureError(
                f"train={train!r} must be a (start, stop) pair or a slice of frames."
            ) from exc
    a, b, _ = slice(start, stop).indices(n_frames)
    if b - a < 2:
        raise AudioFeatureError(
            f"train={train!r} selects {max(b - a, 0)} of {n_frames} frames; the PCA basis needs "
            "at least 2 (and at least u_dim) training frames."
        )
    return a, b


def extract_features(
    audio: Any,
    fps: float,
    n_frames: int,
    params: AudioParams = AudioParams(),
    train: tuple[int, int | None] | slice = (0, None),
    mouth_motion: ArrayLike | None = None,
) -> AudioFeatures:
    """Periodograms of every frame and their PCA ``u(t)``, fitted on the training frames only.

    Parameters
    ----------
    audio : facedyn.io.media.Audio or (samples, rate)
        Speech of the clip (mono or multi-channel, float in [-1, 1]).
    fps : float
        Video frame rate.
    n_frames : int
        Number of video frames ``T``.
    params : AudioParams
        Feature parameters.
    train : (start, stop) or slice, default (0, None)
        Frames the PCA basis (and an automatic lead) are fitted on; ``None`` means the end.
    mouth_motion : array_like of shape (n_frames,), optional
        Mouth-motion energy per frame; required when ``params.lead_ms is None``. Only its
        training part is used.

    Returns
    -------
    AudioFeatures

    Raises
    ------
    AudioTooShortError
        The audio is shorter than the video by more than one frame period.
    AudioFeatureError
        ``lead_ms`` is None but no ``mouth_motion`` was given, or it has the wrong length;
        or bad parameters.

    Notes
    -----
    Paper section 3.1: 256 periodogram coefficients per frame, reduced to ``u(t) in R^4``.
    """
    samples, rate = _unpack_audio(audio)
    x = _to_mono(samples)
    _check_positive(rate=rate, fps=fps, window_ms=params.window_ms)
    n_frames = int_in_range(n_frames, "n_frames", 1, error=AudioFeatureError)
    int_in_range(params.n_coeffs, "n_coeffs", 1, error=AudioFeatureError)
    int_in_range(params.u_dim, "u_dim", 1, error=AudioFeatureError)
    a, b = _resolve_train(train, n_frames)
    _check_duration(x.size, rate, fps, n_frames)
    if params.lead_ms is None:
        if mouth_motion is None:
            raise AudioFeatureError(
                "AudioParams.lead_ms is None, which asks for an automatic lead estimate, but no "
                "mouth_motion was given; pass mouth_motion (one value per frame, e.g. mouth-point "
                "speed) or set AudioParams(lead_ms=0.0) (or another fixed value); on the command "
                "line, give --tracks TRACKS.npz or --lead-ms 0."
            )
        m = np.asarray(mouth_motion, dtype=np.float64)
        if m.shape != (n_frames,):
            raise AudioFeatureError(
                f"mouth_motion must have shape ({n_frames},) (one value per video frame), "
                f"got {m.shape}."
            )
        lead = estimate_lead(
            x, rate, fps, m[a:b], params.max_lead_ms, start_frame=a, window_ms=params.window_ms
        )
        estimated = True
    else:
        lead = float(params.lead_ms)
        estimated = False
    if params.features == "periodogram":
        P = _periodograms(
            _resample(x, rate),
            fps,
            n_frames,
            params.window_ms,
            params.n_coeffs,
            params.log_power,
            lead,
        )
    else:
        P = frame_features(x, rate, fps, n_frames, params, lead)
    basis = AudioPCA(n_components=params.u_dim).fit(P[a:b])
    return AudioFeatures(
        periodogram=P,
        u=basis.transform(P),
        basis=basis,
        explained_variance_ratio=basis.explained_variance_ratio_.copy(),
        lead_ms=lead,
        lead_estimated=estimated,
        fps=float(fps),
        rate=float(rate),
        window_ms=float(params.window_ms),
        log_power=bool(params.log_power),
        train_frames=(a, b),
        audio_sha256=hashlib.sha256(x.astype(np.float32).tobytes()).hexdigest(),
    )


def project(
    audio: Any,
    basis: AudioPCA,
    fps: float,
    n_frames: int | None = None,
    params: AudioParams = AudioParams(),
    lead_ms: float | None = None,
) -> NDArray[np.float64]:
    """``u(t)`` of novel speech through a saved basis (for synthesis from new audio).

    Parameters
    ----------
    audio : facedyn.io.media.Audio or (samples, rate)
    basis : AudioPCA
        Fitted basis, e.g. ``load_audio_features(path).basis``.
    fps : float
        Frame rate of the motion to synthesise.
    n_frames : int, optional
        Number of frames; default all frames the audio covers, ``floor(duration * fps)``.
    params : AudioParams
        Must match the parameters the basis was fitted with (window, n_coeffs, log_power).
    lead_ms : float, optional
        Lead to use; default ``params.lead_ms``. Pass the training ``features.lead_ms``.

    Returns
    -------
    u : ndarray of shape (n_frames, k)

    Raises
    ------
    AudioFeatureError
        No lead given, or the basis does not match ``params.n_coeffs``.
    NotFittedError
        ``basis`` is not fitted.
    AudioTooShortError
        ``n_frames`` asks for more than the audio covers (by over one frame).
    """
    if not hasattr(basis, "components_"):
        raise NotFittedError("project() needs a fitted AudioPCA basis; fit or load one first.")
    if basis.n_features_in_ != feature_dim(params):
        raise AudioFeatureError(
            f"the basis was fitted on {basis.n_features_in_} coefficients but the "
            f"{params.features} features of params have {feature_dim(params)}; use the "
            "AudioParams the basis was trained with."
        )
    lead = params.lead_ms if lead_ms is None else lead_ms
    if lead is None:
        raise AudioFeatureError(
            "project() needs the lead used in training: pass lead_ms=features.lead_ms "
            "(params.lead_ms is None)."
        )
    samples, rate = _unpack_audio(audio)
    x = _to_mono(samples)
    _check_positive(rate=rate, fps=fps)
    if n_frames is None:
        n_frames = max(1, math.floor(x.size / rate * fps + 1e-9))
    return basis.transform(frame_features(x, rate, fps, n_frames, params, float(lead)))


class StreamingPeriodogram:
    """Causal, frame-by-frame :func:`frame_periodograms` of an audio stream.

    Feed chunks of samples with :meth:`push`; it returns the periodograms of every frame whose
    window (plus the support of the resampling filter) has fully arrived, and :meth:`finish`
    returns the remaining frames once the stream ends. The concatenated output equals
    ``frame_periodograms(all_samples, ...)`` with ``n_frames = floor(duration * fps)`` (as
    :func:`project` uses) to rounding error, at constant cost per frame and bounded memory
    (the buffer holds about one window plus the filter support).

    Parameters
    ----------
    rate : float
        Sample rate of the stream, Hz.
    fps : float
        Video frame rate.
    window_ms, n_coeffs, log_power, lead_ms
        As in :func:`frame_periodograms`.
    params : AudioParams, optional
        With ``features="logmel"`` the stream returns log-mel bands instead (its window and
        ``n_mels``; the other arguments give the timing). ``"mfcc"`` cannot be streamed (its
        deltas look two frames ahead).

    Notes
    -----
    The batch path resamples the whole signal to :data:`ANALYSIS_RATE` with a polyphase filter
    of ``up/down``; an analysis-rate sample depends only on input samples within the filter's
    half-length. The stream resamples short segments that start on a multiple of ``down``
    input samples (so their output grid is the batch grid) and keeps only outputs further than
    the half-length from the segment's open end, which are therefore the batch values.
    """

    def __init__(
        self,
        rate: float,
        fps: float,
        window_ms: float = AudioParams.window_ms,
        n_coeffs: int = AudioParams.n_coeffs,
        log_power: bool = AudioParams.log_power,
        lead_ms: float = 0.0,
        *,
        params: AudioParams | None = None,
    ) -> None:
        _check_positive(rate=rate, fps=fps, window_ms=window_ms)
        if params is not None and params.features == "mfcc":
            raise AudioFeatureError(
                "MFCC features cannot be streamed frame by frame (their deltas need two later "
                "frames); fit the model with audio.features periodogram or logmel for live use."
            )
        self._mel = params if params is not None and params.features == "logmel" else None
        self.rate = float(rate)
        self.fps = float(fps)
        self.n_coeffs = int_in_range(n_coeffs, "n_coeffs", 1, error=AudioFeatureError)
        self.log_power = bool(log_power)
        self.lead_ms = float(lead_ms)
        self.n_win = _window_len(window_ms)
        self._up, self._down = _resample_ratio(self.rate)
        # Input samples an analysis-rate sample depends on, each side (resample_poly's
        # default Kaiser filter has half-length 10 * max(up, down) at the upsampled rate).
        self._support = (
            0
            if self._up == self._down
            else (math.ceil(10 * max(self._up, self._down) / self._up) + 2)
        )
        # resample_poly's default filter (Kaiser, beta 5), designed once instead of every frame
        m = max(self._up, self._down)
        self._fir = None
        if m > 1:
            from scipy.signal import firwin

            self._fir = firwin(20 * m + 1, 1.0 / m, window=("kaiser", 5.0))
        self._buf = np.zeros(0, dtype=np.float64)
        self._buf0 = 0  # absolute input index of self._buf[0] (a multiple of down)
        self._received = 0
        self._next = 0  # next frame to emit
        self._done = False

    @property
    def frames_emitted(self) -> int:
        """Number of frames returned so far."""
        return self._next

    def _start16(self, t: int) -> int:
        centre = np.arange(t, t + 1) / self.fps + self.lead_ms * 1e-3
        return int(np.rint(centre * ANALYSIS_RATE).astype(np.int64)[0]) - self.n_win // 2

    def _n_total(self, n_samples: int) -> int:
        return math.floor(n_samples / self.rate * self.fps + 1e-9)

    def _window_need(self, t: int) -> int:
        # input samples needed for analysis-rate samples [a16, a16 + n_win) of frame t
        return math.ceil((self._start16(t) + self.n_win) * self._down / self._up) + self._support

    def samples_needed(self, frame: int) -> int:
        """Input samples that must have arrived before :meth:`push` returns frame ``frame``.

        A frame is emitted once its window (plus the resampling filter's support) has arrived
        and the stream covers the frame's whole period (``n_frames = floor(duration * fps)``,
        as in the batch path), whichever comes later; frames still missing when the stream ends
        come from :meth:`finish`.

        Parameters
        ----------
        frame : int
            Frame index, >= 0.

        Returns
        -------
        int
            The sample count ``n``: frame ``frame`` is returned by the push that brings the
            total received to ``n`` or more (sample ``n - 1`` is the last one it waits for).
        """
        t = int_in_range(frame, "frame", 0, error=AudioFeatureError)
        # smallest n with floor(n / rate * fps + 1e-9) > t (the batch frame count)
        n = max(0, math.ceil((t + 1) * self.rate / self.fps))
        while n > 0 and self._n_total(n - 1) > t:
            n -= 1
        while self._n_total(n) <= t:
            n += 1
        return max(n, self._window_need(t))

    def _frame(self, t: int, final: bool) -> NDArray[np.float64] | None:
        a16 = self._start16(t)
        b16 = a16 + self.n_win
        up, down = self._up, self._down
        need_hi = self._window_need(t)
        if not final and need_hi > self._received:
            return None
        lo_in = max(0, math.floor(a16 * down / up) - self._support)
        lo_in -= lo_in % down
        lo_in = max(lo_in, self._buf0)
        seg = self._buf[lo_in - self._buf0 : max(lo_in, min(need_hi, self._received)) - self._buf0]
        if up == down:
            x16, off16 = seg, lo_in
        else:
            from scipy.signal import resample_poly

            x16 = resample_poly(seg, up, down, window=self._fir) if seg.size else seg
            off16 = lo_in * up // down
        # analysis-rate samples beyond the stream's end are zeros, as in the batch path
        n16_total = math.ceil(self._received * up / down) if final else None
        w = np.zeros(self.n_win, dtype=np.float64)
        i0 = max(a16, off16)
        i1 = min(b16, off16 + x16.size)
        if n16_total is not None:
            i1 = min(i1, n16_total)
        if i1 > i0:
            w[i0 - a16 : i1 - a16] = x16[i0 - off16 : i1 - off16]
        if self._mel is not None:
            return _mel_features(w[None, :], self._mel)[0]
        return _window_power(w[None, :], self.n_coeffs, self.log_power)[0]

    def _drain(self, final: bool) -> NDArray[np.float64]:
        limit = self._n_total(self._received)
        if final:
            limit = max(1, limit)
        rows = []
        while self._next < limit:
            row = self._frame(self._next, final)
            if row is None:
                break
            rows.append(row)
            self._next += 1
        # forget input no later frame needs
        keep = max(0, math.floor(self._start16(self._next) * self._down / self._up))
        keep = max(0, keep - self._support)
        keep -= keep % self._down
        if keep > self._buf0:
            self._buf = self._buf[keep - self._buf0 :]
            self._buf0 = keep
        if rows:
            return np.stack(rows)
        width = self.n_coeffs if self._mel is None else int(self._mel.n_mels)
        return np.zeros((0, width), dtype=np.float64)

    def push(self, chunk: ArrayLike) -> NDArray[np.float64]:
        """Add samples (mono or (n, channels)); return the periodograms now complete.

        Returns
        -------
        P : ndarray of shape (n_new_frames, n_coeffs)
        """
        if self._done:
            raise AudioFeatureError("push() after finish(): start a new StreamingPeriodogram.")
        x = _to_mono(chunk) if np.size(chunk) else np.zeros(0)
        self._buf = np.concatenate([self._buf, x])
        self._received += x.size
        return self._drain(final=False)

    def finish(self) -> NDArray[np.float64]:
        """End of stream: the remaining frames (windows zero-padded past the end)."""
        self._done = True
        return self._drain(final=True)
