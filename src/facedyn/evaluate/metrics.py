"""Metrics of synthesized motion against the tracked truth (the paper's section 6).

Every metric takes point arrays of shape ``(T, l, 2)`` in pixels (``(x, y)``, origin top-left,
time on axis 0; see :mod:`facedyn`): RMS point error, landmark distance on the mouth, lip
vertex error, velocity error, lip-aperture correlation, the audio-visual offset, the diversity
of samples and the kurtosis of point increments. A metric that is undefined (e.g. the
correlation of a constant aperture) is NaN.

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, section 6 (cross-validation, Fig. 3).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from facedyn._validation import as_array, check_finite, int_in_range, positive
from facedyn.errors import InvalidSignalError

__all__ = [
    "LIP_RADIUS",
    "AVOffset",
    "aperture_correlation",
    "aperture_frames",
    "audio_envelope",
    "av_offset",
    "diversity",
    "increment_kurtosis",
    "lip_aperture",
    "lip_points",
    "lip_vertex_error",
    "lmd",
    "mouth_points",
    "mouth_width",
    "normalized_rmse",
    "per_point_error",
    "remove_time_mean",
    "rmse_px",
    "series_correlation",
    "step_mask",
    "velocity_error",
]


# --------------------------------------------------------------------------- validation
def _points(x: ArrayLike, what: str, finite: bool = True) -> NDArray[np.float64]:
    return as_array(
        x,
        what,
        ("n_frames", "n_points", 2),
        finite=finite,
        layout="in pixels",
        fix="pass point trajectories with time on axis 0",
        at=("frame", "point"),
        nan_fix="interpolate or drop lost points before evaluating",
    )


def _mask(mask: ArrayLike | None, shape: tuple[int, int]) -> NDArray[np.bool_]:
    """The scored samples, (T, l) bool (all of them when ``mask`` is None)."""
    if mask is None:
        return np.ones(shape, bool)
    m = np.asarray(mask)
    if m.shape != shape or m.dtype != np.bool_:
        raise InvalidSignalError(
            f"mask must be a boolean array of shape {shape} (frames, points), got "
            f"{m.dtype} of shape {m.shape}; pass Tracks.valid of the scored frames."
        )
    return m


def _masked_truth(
    truth: ArrayLike, mask: ArrayLike | None
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Truth with its unscored samples set to 0 (they may be NaN) and the mask."""
    a = _points(truth, "truth", finite=False)
    if mask is None:
        return _points(a, "truth"), np.ones(a.shape[:2], bool)
    m = _mask(mask, a.shape[:2])
    if not np.all(np.isfinite(a[m])):
        raise InvalidSignalError(
            "truth contains NaN/Inf at samples the mask scores; leave unmeasured samples out "
            "of the mask (Tracks.valid)."
        )
    return np.where(m[:, :, None], a, 0.0), m


def _pair(
    truth: ArrayLike, synth: ArrayLike, mask: ArrayLike | None = None
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Truth (unscored samples 0), synthesis (finite) and the mask of scored samples."""
    t, m = _masked_truth(truth, mask)
    s = _points(synth, "synth")
    if t.shape != s.shape:
        raise InvalidSignalError(
            f"truth has shape {t.shape} but synth has shape {s.shape}; synthesize exactly the "
            "frames and points of the truth (n_frames=..., the model's point set)."
        )
    return t, s, m


def _no_samples(what: str) -> InvalidSignalError:
    return InvalidSignalError(
        f"{what}: the mask scores no sample (every sample is filled or outside the tracked "
        "segments); there is nothing to compare."
    )


def step_mask(mask: ArrayLike) -> NDArray[np.bool_]:
    """Samples whose increment ``p[t] - p[t - 1]`` is measured at both ends, (T - 1, l) bool.

    Frames outside the tracked segments are unscored, so an increment never spans a cut.
    """
    m = np.asarray(mask, bool)
    return m[1:] & m[:-1]


def _index(idx: ArrayLike, n_points: int, what: str = "mouth_idx") -> NDArray[np.intp]:
    i = np.asarray(idx)
    if i.ndim != 1 or i.size == 0 or not np.issubdtype(i.dtype, np.integer):
        raise InvalidSignalError(
            f"{what} must be a non-empty 1-D array of point indices, got {i!r}; "
            "use mouth_points(...) to choose them."
        )
    if i.min() < -n_points or i.max() >= n_points:
        raise InvalidSignalError(
            f"{what} has indices outside 0..{n_points - 1} (the points per frame); "
            "choose them on the same point set."
        )
    return i.astype(np.intp)


# ------------------------------------------------------------------------------ metrics
def per_point_error(truth: ArrayLike, synth: ArrayLike) -> NDArray[np.float64]:
    """Euclidean error of every point in every frame, px.

    Parameters
    ----------
    truth, synth : array_like of shape (T, l, 2)

    Returns
    -------
    ndarray of shape (T, l)
        ``||truth[t, i] - synth[t, i]||``, the quantity of the paper's Fig. 3 (right).
    """
    t, s, _ = _pair(truth, synth)
    return np.linalg.norm(t - s, axis=2)


def rmse_px(truth: ArrayLike, synth: ArrayLike, mask: ArrayLike | None = None) -> float:
    """Root-mean-square point position error over frames and points, px.

    Parameters
    ----------
    truth, synth : array_like of shape (T, l, 2)
        ``truth`` may be NaN where ``mask`` is False.
    mask : array_like of bool, shape (T, l), optional
        Samples to score (the measured ones, ``Tracks.valid`` inside the segments); default all.

    Returns
    -------
    float
        ``sqrt(mean_{(t, i) in mask} ||truth[t, i] - synth[t, i]||^2)``. A constant shift by a
        vector of length ``d`` gives exactly ``d``.

    Notes
    -----
    The error measure of the paper's cross-validation (section 6, Fig. 3).
    """
    t, s, m = _pair(truth, synth, mask)
    return float(rmse_each(t, s[None], m)[0])


def remove_time_mean(points: ArrayLike, mask: ArrayLike | None = None) -> NDArray[np.float64]:
    """Each coordinate of each point minus its own time mean over the scored samples, px.

    Parameters
    ----------
    points : array_like of shape (T, l, 2) or (S, T, l, 2)
        A motion (the truth, unscored samples may hold anything finite) or ``S`` samples of
        one; each sample is centred on its own mean.
    mask : array_like of bool, shape (T, l), optional
        Samples over which the mean is taken (default all); a point with no scored sample
        is left as it is (it is never scored).

    Returns
    -------
    ndarray of the shape of ``points``
        The motion about its mean shape: what the speech can explain. The RMSE of two
        centred motions (``rmse_motion_px``) is blind to a constant offset of the whole clip,
        which a model of speech cannot know.
    """
    p = np.asarray(points, dtype=np.float64)
    one = p.ndim == 3
    if one:
        p = p[None]
    if p.ndim != 4 or p.shape[3] != 2:
        raise InvalidSignalError(
            f"points must have shape (n_frames, n_points, 2) or (n_samples, n_frames, "
            f"n_points, 2), got {np.shape(points)}."
        )
    m = _mask(mask, p.shape[1:3])
    w = m[None, :, :, None].astype(np.float64)
    n = w.sum(axis=1, keepdims=True)
    mean = np.where(
        n > 0, np.sum(np.where(w > 0, p, 0.0), axis=1, keepdims=True) / np.maximum(n, 1), 0.0
    )
    out = p - mean
    return out[0] if one else out


def mouth_width(points_ref: ArrayLike, mouth_idx: ArrayLike) -> float:
    """Width of the mouth: horizontal extent ``max x - min x`` of the mouth points, px.

    Parameters
    ----------
    points_ref : array_like of shape (l, 2) or (T, l, 2)
        Reference shape (a sequence is averaged over time first).
    mouth_idx : array_like of int
        Indices of the mouth points (:func:`mouth_points`).

    Returns
    -------
    float

    Raises
    ------
    InvalidSignalError
        The mouth points have no horizontal extent (the normalisation would divide by 0).
    """
    p = np.asarray(points_ref, dtype=np.float64)
    if p.ndim == 3:
        p = _points(p, "points_ref").mean(axis=0)
    p = _points(p[None], "points_ref")[0]
    idx = _index(mouth_idx, p.shape[0])
    w = float(np.ptp(p[idx, 0]))
    if not w > 0:
        raise InvalidSignalError(
            "the mouth points have zero horizontal extent, so the mouth width is 0; choose "
            "more mouth points (mouth_points(..., n=...))."
        )
    return w


def normalized_rmse(truth: ArrayLike, synth: ArrayLike, width: float) -> float:
    """RMSE divided by the mouth width (:func:`rmse_px` / :func:`mouth_width`), unitless.

    Makes errors comparable across speakers and image sizes (as in landmark-based talking-face
    evaluation, where distances are normalised by a face or mouth size).
    """
    width = positive(width, "width", hint="the mouth width in pixels")
    return rmse_px(truth, synth) / width


def mouth_points(
    reference_points: ArrayLike, n: int = 8, train_points: ArrayLike | None = None
) -> NDArray[np.intp]:
    """Indices of the ``n`` points that define the mouth region, from the point set alone.

    Parameters
    ----------
    reference_points : array_like of shape (l, 2)
        The point set on a reference (or mean) frame.
    n : int, default 8
        Number of mouth points (clipped to ``l``).
    train_points : array_like of shape (T, l, 2), optional
        Training trajectories. When given, motion decides (see Notes).

    Returns
    -------
    ndarray of int, shape (min(n, l),)
        Sorted point indices.

    Notes
    -----
    The candidates are the points in the lower half of the cloud (``y >= median y``; y grows
    downwards). With ``train_points`` the mouth is the ``n`` candidates that move most during
    speech: score = ``IQR(x_i - cx)^2 + IQR(y_i - cy)^2`` over the training frames, with
    ``(cx, cy)`` the per-frame centroid of the cloud (removes head translation) and the
    inter-quartile range (ignores a few frames of tracking glitches). Without training
    trajectories, the ``n`` candidates nearest to ``(median x, 80th percentile of y)``, the
    centre of the lower face. Ties are broken by the lower index. If fewer than ``n`` points
    lie in the lower half, all points are candidates.
    """
    ref = _points(np.asarray(reference_points, dtype=np.float64)[None], "reference_points")[0]
    n = min(int_in_range(n, "n", 1), ref.shape[0])
    cand = np.flatnonzero(ref[:, 1] >= np.median(ref[:, 1]))
    if cand.size < n:
        cand = np.arange(ref.shape[0])
    if train_points is not None:
        tp = _points(train_points, "train_points")
        if tp.shape[1] != ref.shape[0]:
            raise InvalidSignalError(
                f"train_points has {tp.shape[1]} points but reference_points has "
                f"{ref.shape[0]}; give both on the same point set."
            )
        rel = tp - tp.mean(axis=1, keepdims=True)
        iqr = np.subtract(*np.percentile(rel, [75, 25], axis=0))  # (l, 2)
        score = -np.sum(iqr**2, axis=1)[cand]
    else:
        target = np.array([np.median(ref[:, 0]), np.percentile(ref[:, 1], 80)])
        score = np.linalg.norm(ref[cand] - target, axis=1)
    order = np.lexsort((cand, score))
    return np.sort(cand[order[:n]]).astype(np.intp)


def lmd(
    truth: ArrayLike, synth: ArrayLike, mouth_idx: ArrayLike, mask: ArrayLike | None = None
) -> float:
    """Landmark distance of the mouth (LMD), px.

    Returns
    -------
    float
        ``mean_{t, i in mouth} ||truth[t, i] - synth[t, i]||`` (mean Euclidean distance) over
        the scored samples (``mask``, default all).

    References
    ----------
    L. Chen, Z. Li, R. K. Maddox, Z. Duan, C. Xu, "Lip movements generation at a glance",
    ECCV 2018.
    """
    t, s, m = _pair(truth, synth, mask)
    return float(lmd_each(t, s[None], _index(mouth_idx, t.shape[1]), m)[0])


def lip_vertex_error(
    truth: ArrayLike, synth: ArrayLike, mouth_idx: ArrayLike, mask: ArrayLike | None = None
) -> float:
    """Lip vertex error (LVE), px^2.

    Returns
    -------
    float
        ``mean_t max_{i in mouth} ||truth[t, i] - synth[t, i]||^2``: the worst squared lip
        error of each frame, averaged over frames (over the scored mouth samples of the frames
        that have any, with ``mask``).

    References
    ----------
    A. Richard, M. Zollhoefer, Y. Wen, F. de la Torre, Y. Sheikh, "MeshTalk: 3D face animation
    from speech using cross-modality disentanglement", ICCV 2021; Y. Fan et al.,
    "FaceFormer: speech-driven 3D facial animation with transformers", CVPR 2022.
    """
    t, s, m = _pair(truth, synth, mask)
    return float(lip_vertex_error_each(t, s[None], _index(mouth_idx, t.shape[1]), m)[0])


def velocity_error(truth: ArrayLike, synth: ArrayLike, mask: ArrayLike | None = None) -> float:
    """RMS error of the frame-to-frame velocities, px/frame.

    Returns
    -------
    float
        ``sqrt(mean_{t >= 1, i} ||dtruth[t, i] - dsynth[t, i]||^2)`` with
        ``dp[t] = p[t] - p[t - 1]``, over the increments measured at both ends
        (:func:`step_mask`). Zero for any constant offset; needs ``T >= 2``.
    """
    t, s, m = _pair(truth, synth, mask)
    return float(velocity_error_each(t, s[None], m)[0])


def lip_aperture(
    points: ArrayLike,
    mouth_idx: ArrayLike | None = None,
    *,
    upper_idx: ArrayLike | None = None,
    lower_idx: ArrayLike | None = None,
    q: float = 10.0,
) -> NDArray[np.float64]:
    """Vertical mouth opening per frame, px.

    Parameters
    ----------
    points : array_like of shape (T, l, 2)
    mouth_idx : array_like of int, optional
        Mouth points; the aperture is the ``(100 - q)``-th minus the ``q``-th percentile of
        their y coordinates in each frame (default 90th - 10th).
    upper_idx, lower_idx : array_like of int, optional
        Upper- and lower-lip points; when both are given the aperture is
        ``mean y(lower) - mean y(upper)`` (y grows downwards) and ``mouth_idx`` is ignored.
    q : float, default 10.0
        Percentile in ``[0, 50)``.

    Returns
    -------
    ndarray of shape (T,)
    """
    p = _points(points, "points")
    if upper_idx is not None and lower_idx is not None:
        up, lo = (
            _index(upper_idx, p.shape[1], "upper_idx"),
            _index(lower_idx, p.shape[1], "lower_idx"),
        )
        return p[:, lo, 1].mean(axis=1) - p[:, up, 1].mean(axis=1)
    if mouth_idx is None:
        raise InvalidSignalError("give mouth_idx, or both upper_idx and lower_idx.")
    if not 0.0 <= q < 50.0:
        raise InvalidSignalError(f"q must be in [0, 50), got {q!r}.")
    idx = _index(mouth_idx, p.shape[1])
    yy = p[:, idx, 1]
    return np.percentile(yy, 100.0 - q, axis=1) - np.percentile(yy, q, axis=1)


def _pearson(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    """Pearson correlation; NaN when either series is constant (to rounding)."""
    out = []
    for x in (a, b):
        xc = x - x.mean()
        scale = max(1.0, float(np.abs(x).max(initial=0.0)))
        if float(np.sqrt(np.mean(xc**2))) <= 1e-9 * scale:
            return math.nan
        out.append(xc)
    ac, bc = out
    return float(np.clip(ac @ bc / (np.linalg.norm(ac) * np.linalg.norm(bc)), -1.0, 1.0))


#: Points within this many mouth widths of a lip landmark are lip points (:func:`lip_points`).
LIP_RADIUS = 0.2
_UPPER_LIP = (49, 50, 51, 52, 53, 61, 62, 63)
_LOWER_LIP = (55, 56, 57, 58, 59, 65, 66, 67)


def lip_points(
    reference_points: ArrayLike, reference_landmarks: ArrayLike, radius: float = LIP_RADIUS
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Points on the upper and on the lower lip, by the 68 landmarks of the reference frame.

    Parameters
    ----------
    reference_points : array_like of shape (l, 2)
        The point set on the reference frame.
    reference_landmarks : array_like of shape (68, 2)
        The landmarks of the same frame (iBUG 300-W order, :mod:`facedyn.tracking.landmarks`).
    radius : float, default 0.2
        In mouth widths (landmark corner 48 to corner 54).

    Returns
    -------
    upper_idx, lower_idx : ndarray of int
        Points whose nearest lip landmark (48-67) is on the upper lip (49-53, 61-63),
        respectively the lower lip (55-59, 65-67), and lies within ``radius`` mouth widths.
        With them :func:`lip_aperture` measures the opening (mean y of the lower lip minus the
        upper's), which follows the landmark detector's inner-lip opening (on GRID s1 test
        clips r = 0.83-0.96) where the spread of the most-moving points does not.

    Raises
    ------
    InvalidSignalError
        Fewer than two points on either lip (the point set does not cover the mouth).
    """
    ref = _points(np.asarray(reference_points, dtype=np.float64)[None], "reference_points")[0]
    lm = as_array(reference_landmarks, "reference_landmarks", (68, 2), layout="of (x, y) points")
    lips = np.arange(48, 68)
    width = float(np.linalg.norm(lm[54] - lm[48]))
    d = np.linalg.norm(ref[:, None] - lm[lips][None], axis=2)
    nearest, dist = lips[np.argmin(d, axis=1)], d.min(axis=1)
    close = dist < float(radius) * width
    upper = np.flatnonzero(close & np.isin(nearest, _UPPER_LIP))
    lower = np.flatnonzero(close & np.isin(nearest, _LOWER_LIP))
    if upper.size < 2 or lower.size < 2:
        raise InvalidSignalError(
            f"only {upper.size} upper-lip and {lower.size} lower-lip points lie within "
            f"{radius:g} mouth widths of the lip landmarks; the point set does not cover the "
            "mouth (check the tracking mask)."
        )
    return upper.astype(np.intp), lower.astype(np.intp)


def aperture_frames(mask: ArrayLike, mouth_idx: ArrayLike) -> NDArray[np.bool_]:
    """Frames (T,) whose mouth points are all measured: the truth's aperture is defined there."""
    m = np.asarray(mask, bool)
    return m[:, _index(mouth_idx, m.shape[1])].all(axis=1)


def aperture_correlation(
    truth: ArrayLike, synth: ArrayLike, mouth_idx: ArrayLike, mask: ArrayLike | None = None
) -> float:
    """Pearson correlation of the lip-aperture series of truth and synthesis.

    Returns
    -------
    float
        ``corr(lip_aperture(truth), lip_aperture(synth))`` in ``[-1, 1]`` over the frames whose
        mouth points are all measured (:func:`aperture_frames`); NaN when either aperture is
        constant (the correlation is undefined, e.g. for the mean shape) or fewer than 3 frames
        qualify.
    """
    t, s, m = _pair(truth, synth, mask)
    f = aperture_frames(m, mouth_idx)
    if f.sum() < 3:
        return math.nan
    return _pearson(lip_aperture(t[f], mouth_idx), lip_aperture(s[f], mouth_idx))


def series_correlation(a: ArrayLike, b: ArrayLike) -> float:
    """Pearson correlation of two series over the frames where both are finite (NaN if < 3)."""
    x, y = np.asarray(a, np.float64).reshape(-1), np.asarray(b, np.float64).reshape(-1)
    if x.shape != y.shape:
        raise InvalidSignalError(f"the series have {x.size} and {y.size} frames; give both.")
    ok = np.isfinite(x) & np.isfinite(y)
    return _pearson(x[ok], y[ok]) if ok.sum() >= 3 else math.nan


def audio_envelope(
    audio: Any, fps: float, n_frames: int, window_ms: float = 40.0
) -> NDArray[np.float64]:
    """RMS of the speech in a Hann window centred on every video frame time ``t / fps``.

    Parameters
    ----------
    audio : facedyn.io.media.Audio
        Mono float audio (``samples``, ``rate``).
    fps : float
    n_frames : int
    window_ms : float, default 40.0

    Returns
    -------
    ndarray of shape (n_frames,)
        Windows reaching outside the audio are zero-padded.
    """
    x = np.asarray(audio.samples, dtype=np.float64).reshape(-1)
    rate = float(audio.rate)
    n_win = max(4, round(window_ms * 1e-3 * rate))
    w2 = np.hanning(n_win + 2)[1:-1] ** 2
    starts = np.rint(np.arange(int(n_frames)) / fps * rate).astype(np.int64) - n_win // 2
    pad_l = int(max(0, -starts.min()))
    pad_r = int(max(0, starts.max() + n_win - x.size))
    xp = np.pad(x, (pad_l, pad_r))
    frames = np.lib.stride_tricks.sliding_window_view(xp, n_win)[starts + pad_l]
    return np.sqrt((frames**2) @ w2 / w2.sum())


@dataclass(frozen=True)
class AVOffset:
    """Audio-visual offset of a mouth-opening series (:func:`av_offset`).

    Attributes
    ----------
    lag_frames : int
        Lag of the peak; positive means the mouth leads the sound.
    lag_ms : float
        ``lag_frames * 1000 / fps``.
    peak_correlation : float
        Pearson correlation at the peak.
    """

    lag_frames: int
    lag_ms: float
    peak_correlation: float


def av_offset(
    aperture: ArrayLike, audio_envelope: ArrayLike, fps: float, max_lag_frames: int = 10
) -> AVOffset:
    """Lag of the peak cross-correlation between mouth opening and the audio envelope.

    Parameters
    ----------
    aperture : array_like of shape (T,)
        Mouth opening per frame (:func:`lip_aperture`).
    audio_envelope : array_like of shape (T,)
        Audio envelope per frame (:func:`audio_envelope`).
    fps : float
    max_lag_frames : int, default 10
        Lags ``-K ... K`` are searched; needs ``T >= K + 3``.

    Returns
    -------
    AVOffset
        ``lag_frames = argmax_k corr(aperture[t], envelope[t + k])`` over the overlapping frames
        (Pearson correlation per lag). ``k > 0``: the mouth opens ``k`` frames before the sound
        (the sign convention of :func:`facedyn.speech.features.estimate_lead`).

    Raises
    ------
    InvalidSignalError
        Different lengths, too short, or a constant series (no timing information).

    Notes
    -----
    The offset that SyncNet-style measures report (Chung and Zisserman, "Out of time:
    automated lip sync in the wild", ACCV 2016 workshops), here with a direct energy envelope
    instead of a learned embedding.
    """
    a = np.asarray(aperture, dtype=np.float64).reshape(-1)
    e = np.asarray(audio_envelope, dtype=np.float64).reshape(-1)
    k = int(max_lag_frames)
    if a.size != e.size:
        raise InvalidSignalError(
            f"aperture has {a.size} frames but the envelope has {e.size}; compute both on the "
            "same frames."
        )
    if k < 0 or a.size < k + 3:
        raise InvalidSignalError(
            f"{a.size} frames are too few for lags up to +-{k} frames (need >= {k + 3})."
        )
    check_finite(a, "aperture", at=("frame",))
    check_finite(e, "audio_envelope", at=("frame",))
    best_c, best_k = -math.inf, 0
    scale_a = max(1.0, float(np.abs(a).max(initial=0.0)))
    scale_e = max(1.0, float(np.abs(e).max(initial=0.0)))
    for lag in range(-k, k + 1):
        x = a[max(0, -lag) : a.size - max(0, lag)]
        y = e[max(0, lag) : e.size - max(0, -lag)]
        xc, yc = x - x.mean(), y - y.mean()
        nx, ny = float(np.sqrt(xc @ xc)), float(np.sqrt(yc @ yc))
        # constant (to rounding) on this overlap: the correlation is undefined
        if nx <= 1e-9 * scale_a * math.sqrt(x.size) or ny <= 1e-9 * scale_e * math.sqrt(y.size):
            continue
        c = float(np.clip(xc @ yc / (nx * ny), -1.0, 1.0))
        if c > best_c:
            best_c, best_k = c, lag
    if best_c == -math.inf:
        raise InvalidSignalError(
            "the aperture or the audio envelope is constant, so no offset can be measured."
        )
    return AVOffset(best_k, best_k * 1000.0 / float(fps), float(best_c))


def diversity(samples: ArrayLike) -> float:
    """Spread of several synthesized motions for the same speech, px.

    Parameters
    ----------
    samples : array_like of shape (S, T, l, 2)

    Returns
    -------
    float
        ``mean_t sqrt(mean_{s, i} ||p_s[t, i] - pbar[t, i]||^2)`` with ``pbar`` the mean over
        the ``S`` samples: the RMS distance from the sample mean, averaged over frames. 0 for
        identical samples (and for ``S = 1``).
    """
    s = as_array(samples, "samples", ("n_samples", "n_frames", "n_points", 2))
    d = s - s.mean(axis=0, keepdims=True)
    return float(np.mean(np.sqrt(np.mean(_squared_norm(d), axis=(0, 2)))))


def increment_kurtosis(points: ArrayLike, mask: ArrayLike | None = None) -> float:
    """Excess kurtosis of the motion increments, pooled over points and coordinates.

    Parameters
    ----------
    points : array_like of shape (T, l, 2)
    mask : array_like of bool, shape (T, l), optional
        Scored samples; only increments measured at both ends count (:func:`step_mask`).

    Returns
    -------
    float
        Excess kurtosis (0 for Gaussian, 3 for Laplace) of ``p[t] - p[t - 1]``; each
        coordinate's increments are centred and scaled to unit variance before pooling, so
        different amplitudes per point do not add a scale-mixture kurtosis. Coordinates that
        never move are left out; NaN if none moves (e.g. the mean shape).

    Notes
    -----
    The paper's argument for ICA innovations (section 4.2) is that facial motion is not
    Gaussian; this compares the heavy tails of the synthesized and the true motion.
    """
    p, m = _masked_truth(points, mask)
    return float(increment_kurtosis_each(p[None], m)[0])


# ----------------------------------------------------------------- one value per sample
def _squared_norm(d: NDArray) -> NDArray[np.float64]:
    """``||d||^2`` over the last axis of length 2 (x, y): exactly ``np.sum(d**2, axis=-1)``
    (numpy reduces a length-2 axis as ``x^2 + y^2`` too), without the reduction machinery
    over a 2-long axis that took most of the time of the per-sample metrics."""
    x, y = d[..., 0], d[..., 1]
    return x * x + y * y


# The metrics above for S motions at once, for the scoring of sampled methods: ``t`` is the
# truth with its unscored samples 0 (T, l, 2), ``s`` the motions (S, T, l, 2), finite, ``m``
# the mask (T, l) and ``idx`` checked point indices; the callers check them (the functions
# above, or facedyn.evaluate.protocol once per method). Each returns shape (S,), the value
# the metric gives each motion alone.
def rmse_each(t: NDArray, s: NDArray, m: NDArray) -> NDArray[np.float64]:
    """:func:`rmse_px` of each of ``S`` motions."""
    if not m.any():
        raise _no_samples("rmse_px")
    return np.sqrt(np.mean(_squared_norm(t - s)[:, m], axis=1))


def lmd_each(t: NDArray, s: NDArray, idx: NDArray, m: NDArray) -> NDArray[np.float64]:
    """:func:`lmd` of each of ``S`` motions."""
    mm = m[:, idx]
    if not mm.any():
        raise _no_samples("lmd")
    return np.mean(np.sqrt(_squared_norm(t[:, idx] - s[:, :, idx]))[:, mm], axis=1)


def lip_vertex_error_each(t: NDArray, s: NDArray, idx: NDArray, m: NDArray) -> NDArray:
    """:func:`lip_vertex_error` of each of ``S`` motions."""
    mm = m[:, idx]
    rows = mm.any(axis=1)
    if not rows.any():
        raise _no_samples("lip_vertex_error")
    err = np.where(mm, _squared_norm(t[:, idx] - s[:, :, idx]), -np.inf)
    return np.mean(np.max(err[:, rows], axis=2), axis=1)


def velocity_error_each(t: NDArray, s: NDArray, m: NDArray) -> NDArray[np.float64]:
    """:func:`velocity_error` of each of ``S`` motions."""
    if t.shape[0] < 2:
        raise InvalidSignalError("velocity_error needs at least 2 frames.")
    sm = step_mask(m)
    if not sm.any():
        raise _no_samples("velocity_error")
    d = np.diff(t, axis=0) - np.diff(s, axis=1)
    return np.sqrt(np.mean(_squared_norm(d)[:, sm], axis=1))


def increment_kurtosis_each(p: NDArray, m: NDArray) -> NDArray[np.float64]:
    """:func:`increment_kurtosis` of each of ``S`` motions ``p`` (S, T, l, 2), unscored
    samples 0."""
    S, T = p.shape[:2]
    if T < 3:
        raise InvalidSignalError("increment_kurtosis needs at least 3 frames.")
    sm = np.repeat(step_mask(m), 2, axis=1)  # (T - 1, 2 l) per coordinate
    d = np.diff(p, axis=1).reshape(S, T - 1, -1)
    d *= sm
    n = sm.sum(axis=0)
    d -= d.sum(axis=1)[:, None] / np.maximum(n, 1)
    d *= sm  # each coordinate's scored increments, centred; 0 elsewhere
    d2 = d * d
    s2 = d2.sum(axis=1)  # (S, 2 l)
    sd = np.sqrt(s2 / np.maximum(n, 1))
    scale = np.maximum(1.0, np.abs(p).reshape(S, -1).max(axis=1))
    keep = (sd > 1e-9 * scale[:, None]) & (n >= 2)
    # Each sample pools its own moving coordinates, each scaled by its sd: the pooled raw
    # moments are sums over coordinates of the per-coordinate power sums (one pass each),
    # then central moments about the pooled mean (which is 0 up to rounding).
    inv = np.where(keep, 1.0 / np.where(keep, sd, 1.0), 0.0)
    s1 = d.sum(axis=1)
    s3 = (d2 * d).sum(axis=1)
    d2 *= d2
    s4 = d2.sum(axis=1)
    cnt = np.maximum((keep * n).sum(axis=1), 1)
    z1, z2, z3, z4 = ((s * inv**k).sum(axis=1) / cnt for k, s in enumerate((s1, s2, s3, s4), 1))
    m2 = z2 - z1**2
    m4 = z4 - 4 * z1 * z3 + 6 * z1**2 * z2 - 3 * z1**4
    with np.errstate(invalid="ignore", divide="ignore"):
        out = m4 / m2**2 - 3.0  # stats.kurtosis(fisher, bias), pooled
    out[~keep.any(axis=1)] = math.nan
    return out
