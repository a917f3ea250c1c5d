"""Scores of sampled motion: proper scoring rules, calibration and motion statistics.

RMSE cannot tell a good sampler from a bad one: the conditional mean minimises it, and a
calibrated sampler's error lies above the mean's by construction. The measures here judge a
*distribution* of motions (``S`` samples for the same speech) against the one true motion:

- proper scoring rules, minimised in expectation by the true predictive distribution:
  the energy score (:func:`energy_score`, the multivariate CRPS) over all points of a frame and
  the variogram score (:func:`variogram_score`), which also sees the dependence between points;
- calibration: coverage of central predictive intervals (:func:`interval_coverage`) and the
  probability integral transform (:func:`pit_values`, :func:`pit_histogram`);
- motion statistics against the truth: log-spectral distances of the lip-aperture and of the
  point-velocity spectra (:func:`log_spectral_distance`), the Wasserstein-1 distance of the
  velocity distributions (:func:`velocity_wasserstein`).

A deterministic method is the special case ``S = 1`` and is scored by the same rules (its
energy score is the Euclidean error of the frame). Every function takes the truth as
``(T, l, 2)`` pixels, possibly NaN where ``mask`` is False, the samples as ``(S, T, l, 2)``
(finite), and ``mask`` ``(T, l)`` bool: the samples that were measured (``Tracks.valid``
inside the tracked segments). Unscored samples take no part in any score.

References
----------
T. Gneiting, A. E. Raftery, "Strictly proper scoring rules, prediction, and estimation", JASA
102(477), 2007 (energy score, CRPS). M. Scheuerer, T. M. Hamill, "Variogram-based proper
scoring rules for probabilistic forecasts of multivariate quantities", Monthly Weather Review
143, 2015. T. Gneiting, F. Balabdaoui, A. E. Raftery, "Probabilistic forecasts, calibration and
sharpness", JRSS B 69(2), 2007 (PIT, coverage). A. H. Gray, J. D. Markel, "Distance measures
for speech processing", IEEE TASSP 24(5), 1976 (log-spectral distance).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import fft as sp_fft

from facedyn._validation import check_finite, int_in_range
from facedyn.errors import InvalidSignalError
from facedyn.evaluate.metrics import _masked_truth, step_mask

__all__ = [
    "PIT_BINS",
    "Checked",
    "checked",
    "coverage_by_frame",
    "coverage_counts",
    "energy_score",
    "frame_coverage",
    "interval_coverage",
    "interval_coverages",
    "log_spectral_distance",
    "pit_by_frame",
    "pit_deviation",
    "pit_histogram",
    "pit_parts",
    "pit_values",
    "pooled_coverage",
    "runs",
    "spectrum",
    "variogram_score",
    "velocity_wasserstein",
    "wasserstein_1d",
    "welch_length",
]

#: Bins of the PIT histograms (figure and :func:`pit_deviation`).
PIT_BINS = 10


class Checked(NamedTuple):
    """The truth (its unscored samples 0), the samples (S, T, l, 2) float64 and finite, and
    the bool mask (T, l), as every function here checks them. Given as ``truth`` (with
    ``samples`` and ``mask`` None), a function takes them as they are: a caller that scores
    the same arrays many times checks them once (:func:`checked`)."""

    truth: NDArray[np.float64]
    samples: NDArray[np.float64]
    mask: NDArray[np.bool_]


def checked(truth: ArrayLike, samples: ArrayLike, mask: ArrayLike | None = None) -> Checked:
    """The inputs of the scores, checked once (:class:`Checked`)."""
    return Checked(*_inputs(truth, samples, mask))


def _inputs(
    truth: ArrayLike | Checked, samples: ArrayLike | None, mask: ArrayLike | None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    if isinstance(truth, Checked):
        return truth.truth, truth.samples, truth.mask
    t, m = _masked_truth(truth, mask)
    s = np.asarray(samples, dtype=np.float64)
    if s.ndim == 3:
        s = s[None]
    if s.ndim != 4 or s.shape[1:] != t.shape or s.shape[0] < 1:
        raise InvalidSignalError(
            f"samples must have shape (n_samples, {', '.join(map(str, t.shape))}) like the "
            f"truth (n_frames, n_points, 2), got {s.shape}."
        )
    check_finite(s, "samples", at=("sample", "frame", "point"), fix="synthesize finite motion")
    return t, s, m


# ------------------------------------------------------------------------ scoring rules
def energy_score(
    truth: ArrayLike, samples: ArrayLike, mask: ArrayLike | None = None
) -> NDArray[np.float64]:
    """Energy score of every frame: the multivariate CRPS over all scored points, px.

    Parameters
    ----------
    truth : array_like of shape (T, l, 2)
    samples : array_like of shape (S, T, l, 2) or (T, l, 2)
        ``S`` motions drawn for the same speech (one array: a point forecast, ``S = 1``).
    mask : array_like of bool, shape (T, l), optional

    Returns
    -------
    ndarray of shape (T,)
        ``ES_t = mean_i ||x_i - y|| - 1 / (2 S (S - 1)) sum_{i != j} ||x_i - x_j||`` over the
        ``2 l_t`` coordinates scored in frame ``t`` (the unbiased "fair" estimator of
        ``E||X - y|| - E||X - X'|| / 2``); for ``S = 1`` the Euclidean error ``||x - y||``.
        NaN for a frame without a scored sample. Lower is better.
    """
    t, s, m = _inputs(truth, samples, mask)
    S, T = s.shape[:2]
    w = np.repeat(m, 2, axis=1).astype(np.float64)  # (T, 2l)
    x = s.reshape(S, T, -1) * w
    y = t.reshape(T, -1) * w
    term1 = np.sqrt(np.sum((x - y) ** 2, axis=2)).mean(axis=0)
    if S > 1:
        sq = np.einsum("itd,itd->ti", x, x)
        gram = np.einsum("itd,jtd->tij", x, x)
        d2 = np.clip(sq[:, :, None] + sq[:, None, :] - 2.0 * gram, 0.0, None)
        term2 = np.sqrt(d2).sum(axis=(1, 2)) / (2.0 * S * (S - 1))
    else:
        term2 = np.zeros(T)
    out = term1 - term2
    out[~m.any(axis=1)] = np.nan
    return out


def variogram_score(
    truth: ArrayLike,
    samples: ArrayLike,
    mask: ArrayLike | None = None,
    points: ArrayLike | None = None,
    p: float = 0.5,
) -> NDArray[np.float64]:
    """Variogram score of order ``p`` of every frame, px^(2p).

    Parameters
    ----------
    truth, samples, mask
        As in :func:`energy_score`.
    points : array_like of int, optional
        Points whose coordinates enter the score (default all).
    p : float, default 0.5
        Order (Scheuerer and Hamill recommend 0.5).

    Returns
    -------
    ndarray of shape (T,)
        ``VS_t = mean_{a < b} (|y_a - y_b|^p - mean_i |x_{i,a} - x_{i,b}|^p)^2`` over the
        pairs of scored coordinates ``a, b`` of frame ``t`` (uniform weights; the mean instead
        of the sum so that frames with different numbers of scored samples compare). It
        rewards samples whose differences between points (how the lips move together) have
        the true distribution. NaN for a frame with fewer than two scored coordinates.
    """
    t, s, m = _inputs(truth, samples, mask)
    if points is not None:
        idx = np.asarray(points, dtype=np.intp)
        t, s, m = t[:, idx], s[:, :, idx], m[:, idx]
    S, T = s.shape[:2]
    x = s.reshape(S, T, -1)
    y = t.reshape(T, -1)
    w = np.repeat(m, 2, axis=1)
    d = x.shape[2]
    i, j = np.triu_indices(d, k=1)

    def power(v: NDArray[np.float64]) -> NDArray[np.float64]:
        v = np.abs(v, out=v)  # v is a new array of differences
        return np.sqrt(v, out=v) if p == 0.5 else v**p

    out = np.full(T, np.nan)
    chunk = max(1, int(2_000_000 // max(1, S * i.size)))
    for a in range(0, T, chunk):
        b = min(T, a + chunk)
        vy = power(y[a:b, i] - y[a:b, j])  # (n, pairs)
        # the mean over the samples, one sample at a time: the sum in the order of
        # mean(axis=0) (the same bits), on arrays S times smaller (twice as fast)
        vx = power(x[0, a:b][:, i] - x[0, a:b][:, j])
        for k in range(1, S):
            vx += power(x[k, a:b][:, i] - x[k, a:b][:, j])
        vx /= S
        pw = w[a:b, i] & w[a:b, j]
        n = pw.sum(axis=1)
        total = np.sum(np.where(pw, (vy - vx) ** 2, 0.0), axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[a:b] = np.where(n > 0, total / n, np.nan)
    return out


# --------------------------------------------------------------------------- calibration
def interval_coverage(
    truth: ArrayLike, samples: ArrayLike, level: float, mask: ArrayLike | None = None
) -> float:
    """Fraction of the scored coordinates inside their central ``level`` predictive interval.

    Parameters
    ----------
    truth, samples, mask
        As in :func:`energy_score`.
    level : float in (0, 1)
        E.g. 0.5 or 0.9.

    Returns
    -------
    float
        The interval of each coordinate of each frame runs from the ``(1 - level) / 2`` to the
        ``(1 + level) / 2`` quantile of the ``S`` samples, as the order statistic of rank
        ``q (S + 1)`` (interpolated; the Weibull plotting position), so that a calibrated
        sampler covers ``level`` whatever ``S`` (the usual ``q (S - 1)`` position would give
        0.81 instead of 0.9 with 20 samples). A point forecast (``S = 1``) has an empty
        interval and covers nothing (0).
    """
    return interval_coverages(truth, samples, [level], mask)[0]


def interval_coverages(
    truth: ArrayLike, samples: ArrayLike, levels: ArrayLike, mask: ArrayLike | None = None
) -> list[float]:
    """:func:`interval_coverage` at several levels, from one pass over the samples (the
    counts of :func:`coverage_counts`, pooled over the frames)."""
    inside, scored = coverage_counts(truth, samples, levels, mask)
    return pooled_coverage(inside, scored)


def pooled_coverage(inside: NDArray[np.int64], scored: NDArray[np.int64]) -> list[float]:
    """The coverage at each level of the frames of :func:`coverage_counts`' ``inside`` and
    ``scored`` (or of a slice of them): all their scored coordinates pooled; NaN for none."""
    n = int(scored.sum())
    return [int(c) / n if n else math.nan for c in inside.sum(axis=1)]


def frame_coverage(inside: NDArray[np.int64], scored: NDArray[np.int64]) -> NDArray[np.float64]:
    """The coverage of each frame from one level's row of :func:`coverage_counts`' ``inside``
    and ``scored``; NaN for a frame without a scored sample."""
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(scored > 0, inside / np.maximum(scored, 1), np.nan)


def coverage_counts(
    truth: ArrayLike, samples: ArrayLike, levels: ArrayLike, mask: ArrayLike | None = None
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The integer counts behind :func:`interval_coverages` and :func:`coverage_by_frame`,
    frame by frame, from one sort of the samples.

    Returns
    -------
    inside : ndarray of int, shape (n_levels, T)
        Scored coordinates of frame ``t`` inside their central interval at each level.
    scored : ndarray of int, shape (T,)
        Scored coordinates of each frame (``2 x`` scored points).

    The coverage of any set of frames is ``inside[:, frames].sum(1) / scored[frames].sum()``,
    the same number :func:`interval_coverages` gives for those frames alone (every count is
    an integer, and each frame's interval depends on that frame's samples only).
    """
    lv = [float(x) for x in np.atleast_1d(np.asarray(levels, dtype=np.float64))]
    for level in lv:
        if not 0.0 < level < 1.0:
            raise InvalidSignalError(f"level must be in (0, 1), got {level!r}.")
    t, s, m = _inputs(truth, samples, mask)
    q = [x for level in lv for x in ((1.0 - level) / 2.0, 1.0 - (1.0 - level) / 2.0)]
    bounds = _weibull_quantiles(s, q)
    inside = np.empty((len(lv), t.shape[0]), np.int64)
    for k in range(len(lv)):
        lo, hi = bounds[2 * k], bounds[2 * k + 1]
        inside[k] = (((t >= lo) & (t <= hi) & (hi > lo)) & m[:, :, None]).sum(axis=(1, 2))
    return inside, 2 * m.sum(axis=1).astype(np.int64)


def _weibull_quantiles(s: NDArray[np.float64], q: list[float]) -> list[NDArray[np.float64]]:
    """``np.quantile(s, q, axis=0, method="weibull")`` from one sort of the samples axis
    (the same arithmetic: virtual index ``S q + q - 1``, clipped to the first and last
    order statistics, and numpy's two-sided linear interpolation), several times faster
    than numpy's partition of a non-contiguous axis."""
    n = s.shape[0]
    srt = np.sort(s, axis=0)
    out = []
    for qq in q:
        h = n * qq + (0.0 + qq * 1.0) - 1.0
        if h < 0:
            out.append(srt[0])
        elif h >= n - 1:
            out.append(srt[-1])
        else:
            k = math.floor(h)
            g = h - k
            a, b = srt[k], srt[k + 1]
            d = b - a
            out.append(b - d * (1.0 - g) if g >= 0.5 else a + d * g)
    return out


def coverage_by_frame(
    truth: ArrayLike, samples: ArrayLike, level: float, mask: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Coverage of the central ``level`` interval frame by frame (frame index ``t``).

    Parameters
    ----------
    truth, samples, mask
        As in :func:`energy_score`.
    level : float in (0, 1)

    Returns
    -------
    coverage : ndarray of shape (T,)
        Fraction of the scored coordinates of frame ``t`` inside their interval (the rule of
        :func:`interval_coverage`); NaN for a frame without a scored sample.
    scored : ndarray of int, shape (T,)
        Scored coordinates of each frame (``2 x`` scored points): pooled over clips, frame
        ``t``'s coverage is ``sum_k coverage_k[t] scored_k[t] / sum_k scored_k[t]``, and the
        mean over frames weighted by ``scored`` is :func:`interval_coverage`.

    Notes
    -----
    A sampler that is calibrated on average can still be too sure early in a clip (it knows
    nothing of the clip's own mean shape and state yet) and too loose later; this shows it.
    """
    inside, scored = coverage_counts(truth, samples, [level], mask)
    return frame_coverage(inside[0], scored), scored


def pit_by_frame(
    truth: ArrayLike,
    samples: ArrayLike,
    mask: ArrayLike | None = None,
    parts: int = 3,
    seed: int = 0,
    bins: int = PIT_BINS,
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """PIT histograms of consecutive parts of the frames (e.g. thirds of a clip).

    Parameters
    ----------
    truth, samples, mask
        As in :func:`energy_score`.
    parts : int, default 3
        Equal parts of the ``T`` frames (``edges = round(linspace(0, T, parts + 1))``).
    seed : int, default 0
        As in :func:`pit_values` (the same draws: the parts' counts add up to the histogram
        of the whole).
    bins : int, default PIT_BINS

    Returns
    -------
    counts : ndarray of int, shape (parts, bins)
    edges : ndarray of int, shape (parts + 1,)
        Frame ``[edges[k], edges[k + 1])`` make part ``k``.
    """
    parts = int_in_range(parts, "parts", 1)
    chk = checked(truth, samples, mask)
    return pit_parts(pit_values(chk, None, seed=seed), chk.mask, parts, bins)


def pit_parts(
    v: NDArray[np.float64], m: NDArray[np.bool_], parts: int, bins: int = PIT_BINS
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """:func:`pit_by_frame` from the values :func:`pit_values` gave for the mask ``m``."""
    T = m.shape[0]
    edges = np.round(np.linspace(0, T, parts + 1)).astype(np.int64)
    w = np.repeat(m[:, :, None], 2, axis=2)
    frame = np.nonzero(w)[0]  # the frame of each value, in the order of pit_values
    part = np.clip(np.searchsorted(edges, frame, side="right") - 1, 0, int(parts) - 1)
    counts = np.stack([pit_histogram(v[part == k], bins) for k in range(int(parts))])
    return counts, edges


def pit_values(
    truth: ArrayLike,
    samples: ArrayLike,
    mask: ArrayLike | None = None,
    seed: int = 0,
) -> NDArray[np.float64]:
    """Randomised probability integral transform of every scored coordinate.

    Returns
    -------
    ndarray of shape (n_scored * 2,)
        ``(r + V) / (S + 1)`` with ``r`` the number of samples below the truth plus a uniform
        draw among the ties (``{0, ..., S}``) and ``V ~ U(0, 1)``, so a calibrated sampler
        gives uniform values on ``[0, 1]``. A U shape means too narrow (under-dispersed), a
        hump too wide, a slope a bias. Draws come from ``default_rng(seed)``.
    """
    t, s, m = _inputs(truth, samples, mask)
    S = s.shape[0]
    w = np.repeat(m[:, :, None], 2, axis=2)
    yv, xv = t[w], s[:, w]  # (n,), (S, n)
    below = (xv < yv).sum(axis=0)
    ties = (xv == yv).sum(axis=0)
    rng = np.random.default_rng(seed)
    r = below + np.floor(rng.random(yv.size) * (ties + 1))
    return (r + rng.random(yv.size)) / (S + 1.0)


def pit_histogram(values: ArrayLike, bins: int = PIT_BINS) -> NDArray[np.int64]:
    """Counts of PIT values in ``bins`` equal bins of [0, 1], shape (bins,)."""
    v = np.asarray(values, dtype=np.float64).reshape(-1)
    counts, _ = np.histogram(np.clip(v, 0.0, 1.0), bins=bins, range=(0.0, 1.0))
    return counts.astype(np.int64)


def pit_deviation(counts: ArrayLike) -> float:
    """Total-variation distance of a PIT histogram from the uniform one, in [0, 1).

    ``0.5 sum_k |c_k / n - 1 / K|``; 0 for a calibrated sampler (up to sampling noise), near
    1 - 2 / K for a point forecast (every value in the two end bins). NaN for no values.
    """
    c = np.asarray(counts, dtype=np.float64).reshape(-1)
    n = c.sum()
    return float(0.5 * np.abs(c / n - 1.0 / c.size).sum()) if n > 0 else math.nan


# ---------------------------------------------------------------------------- spectra
def runs(valid: ArrayLike) -> list[tuple[int, int]]:
    """``[start, stop)`` ranges of consecutive True values of a (T,) boolean series."""
    v = np.concatenate([[False], np.asarray(valid, bool).reshape(-1), [False]])
    edges = np.flatnonzero(np.diff(v.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def welch_length(fps: float, n_frames: int) -> int:
    """Segment length of the Welch spectra: the power of 2 nearest to 1.28 s of frames, at
    most the largest power of 2 that fits in ``n_frames``, at least 8."""
    target = 2 ** round(math.log2(max(8.0, 1.28 * float(fps))))
    fit = 2 ** math.floor(math.log2(max(8, int(n_frames))))
    return int(max(8, min(target, fit)))


def spectrum(
    series: ArrayLike, valid: ArrayLike, fps: float, nperseg: int
) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """Welch power spectral density of series over their valid runs, averaged over channels.

    Parameters
    ----------
    series : array_like of shape (T,) or (T, c) or (S, T, c)
        One or more channels (and samples) on the same frames.
    valid : array_like of bool, shape (T,) or (T, c)
        Where each channel is measured; each channel's runs of at least ``nperseg`` frames
        enter (Hann segments of ``nperseg``, half overlap, mean removed per segment).
    fps : float
    nperseg : int

    Returns
    -------
    freqs : ndarray of shape (nperseg // 2 + 1,), Hz
    psd : ndarray of the same shape
        Mean over channels (and samples) of the segment-weighted PSD, (unit)^2 / Hz.
    n_segments : int
        Welch segments per channel and sample that entered (0: none; the PSD is then NaN).
    """
    x = np.asarray(series, dtype=np.float64)
    if x.ndim == 1:
        x = x[None, :, None]
    elif x.ndim == 2:
        x = x[None]
    S, T, C = x.shape
    v = np.asarray(valid, bool)
    v = np.broadcast_to(v[:, None] if v.ndim == 1 else v, (T, C))
    freqs = np.fft.rfftfreq(nperseg, d=1.0 / fps)
    starts, cols = _welch_segments(v, nperseg)
    if starts.size == 0:
        return freqs, np.full(freqs.size, np.nan), 0
    # every segment's periodogram, as scipy.signal.welch makes them (Hann window, mean
    # removed per segment, one-sided density), summed over segments, channels and samples:
    # the mean of welch over each channel's runs weighted by their segment counts
    from scipy import signal  # here, not with the module: the figure jobs score nothing

    win = signal.get_window("hann", nperseg)
    scale = 1.0 / (float(fps) * float(np.sum(win * win)))
    total = np.zeros(freqs.size)
    lags = np.arange(nperseg)
    chunk = max(1, 2_000_000 // (S * nperseg))
    for i in range(0, starts.size, chunk):
        seg = x[:, starts[i : i + chunk, None] + lags, cols[i : i + chunk, None]]
        seg = seg - seg.mean(axis=2, keepdims=True)
        f = sp_fft.rfft(seg * win, axis=2)
        total += np.sum(f.real**2 + f.imag**2, axis=(0, 1))
    total *= scale
    total[1 : None if nperseg % 2 else -1] *= 2.0
    return freqs, total / (S * starts.size), int(starts.size // C)


def _welch_segments(valid: NDArray[np.bool_], nperseg: int) -> tuple[NDArray, NDArray]:
    """Start frame and channel of every Welch segment (``nperseg`` frames, half overlap) of
    every run of at least ``nperseg`` valid frames of every channel of ``valid`` (T, C)."""
    edge = np.diff(np.pad(valid.T.astype(np.int8), ((0, 0), (1, 1))), axis=1)
    col, a = np.nonzero(edge == 1)  # run starts, by channel then frame
    b = np.nonzero(edge == -1)[1]  # and their ends, in the same order
    step = nperseg - nperseg // 2
    long = b - a >= nperseg
    col, a, n_seg = col[long], a[long], (b[long] - a[long] - nperseg) // step + 1
    first = np.repeat(np.cumsum(n_seg) - n_seg, n_seg)
    starts = np.repeat(a, n_seg) + step * (np.arange(int(n_seg.sum())) - first)
    return starts.astype(np.intp), np.repeat(col, n_seg).astype(np.intp)


def log_spectral_distance(psd_truth: ArrayLike, psd_synth: ArrayLike) -> float:
    """Root-mean-square difference of two power spectra in decibels, over the non-zero bins.

    ``sqrt(mean_f (10 log10(P_synth(f) / P_truth(f)))^2)`` for ``f > 0`` (the mean is removed,
    so the DC bin carries nothing). NaN when either spectrum is undefined or zero somewhere
    (e.g. a method whose series never moves).
    """
    a = np.asarray(psd_truth, dtype=np.float64)[1:]
    b = np.asarray(psd_synth, dtype=np.float64)[1:]
    if a.size == 0 or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        return math.nan
    scale = max(float(a.max()), float(b.max()), 1e-300)
    if a.min() <= 1e-12 * scale or b.min() <= 1e-12 * scale:
        return math.nan
    return float(np.sqrt(np.mean((10.0 * np.log10(b / a)) ** 2)))


def velocity_wasserstein(truth: ArrayLike, samples: ArrayLike, mask: ArrayLike | None = None):
    """Wasserstein-1 distance of the velocity distributions of truth and samples, px/frame.

    The velocities are the frame-to-frame increments of every coordinate of every point
    measured at both ends (:func:`facedyn.evaluate.metrics.step_mask`), pooled over points, the two
    coordinates and (for the samples) the samples, on the same increments as the truth.
    Returns NaN when no increment is scored.
    """
    t, s, m = _inputs(truth, samples, mask)
    if t.shape[0] < 2:
        return math.nan
    sm = np.repeat(step_mask(m)[:, :, None], 2, axis=2)
    if not sm.any():
        return math.nan
    vt = np.diff(t, axis=0)[sm]
    vs = np.diff(s, axis=1)[:, sm].reshape(-1)
    return wasserstein_1d(vt, vs)


def wasserstein_1d(u: ArrayLike, v: ArrayLike) -> float:
    """Wasserstein-1 distance of two empirical distributions (equal weights per value).

    When ``v`` has ``k`` times as many values as ``u`` (``k`` samples pooled on the truth's
    increments), the quantile function of ``u`` is constant over each run of ``k``
    consecutive quantiles of ``v``, so the distance is exactly ``mean_j |v_(j) - u_(j // k)|``
    over the sorted values: two sorts and one pass. Other sizes go to
    :func:`scipy.stats.wasserstein_distance` (the same number, by merging the two CDFs).
    """
    a = np.asarray(u, dtype=np.float64).reshape(-1)
    b = np.asarray(v, dtype=np.float64).reshape(-1)
    if a.size == 0 or b.size == 0:
        raise InvalidSignalError("the Wasserstein distance needs values on both sides.")
    if b.size % a.size:
        from scipy import stats

        return float(stats.wasserstein_distance(a, b))
    k = b.size // a.size
    return float(np.mean(np.abs(np.sort(b).reshape(a.size, k) - np.sort(a)[:, None])))
