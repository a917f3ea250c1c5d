"""Registered tracking of about 200 salient lower-face points through real recordings.

Paper sections 3.1 and 5: about 200 salient points of the lower face are detected with the
Shi-Tomasi criterion in the first frame and tracked with pyramidal Lucas-Kanade; their
positions over time are the shape signal ``s(t)`` that the shape model
(:mod:`facedyn.identify.shape`,
eq. 2) reduces. That is the paper's point source, and it stays the point source here.

What is added so that real recordings give full, registered trajectories:

- **A mesh, not a list.** The points are the vertices of a Delaunay mesh. A vertex whose
  measurement fails a check (LK status, forward-backward error, appearance against its
  template patch, leaving the image) is not deleted: for that frame its position is predicted
  from the measured vertices of its mesh neighbourhood (a local affine map of the 1-ring,
  regularised towards the frame's global motion or the facial-landmark map), and it is tried
  again on every later frame, taken back as measured when its template matches again.
  ``Tracks.valid`` says which samples were measured; ``Tracks.fill_fraction`` how often each
  point was filled.
- **No drift.** Every point is refined in each frame against its template patch in the first
  frame of its segment (LK from that frame, initialised at the chained estimate).
- **Defaults that scale with the face.** The LK window, the corner spacing and strength,
  the forward-backward threshold and the shift tolerance are set from the size of the
  detected face (``None`` in :class:`TrackingParams` means "from the face"), so a face 100 px
  tall and one 340 px tall both get about ``max_points`` points. A face larger than 360 px
  (a close-up, a phone's portrait video, 4K) is tracked in frames scaled down to that size
  (``stats["work_scale"]``; the resolved parameters are in those px) and returned in
  full-frame px.
- **Segments.** Tracking starts at the first frame where a face is found (grey or
  undecodable leading frames are skipped; frame indices stay those of the video, so the sound
  stays in sync). When most points fail at once (a jump cut or a zoom step), the reference
  point set is registered again into that frame and a new segment starts; when that fails
  (the face turned away or left), the segment ends and the face is searched for again.
  Frames outside every segment are NaN. ``Tracks.segments`` lists them; identification treats
  each as its own sequence.
- **One point set per speaker.** Points are detected once, on the reference frame; every
  other clip (and every segment after a cut) gets the same points by registration: a global
  similarity (phase correlation, LK, RANSAC), or the piecewise-affine map between the two
  frames' facial landmarks when a landmark detector is installed, then LK in the registered
  frame. Points that do not register are filled, not dropped, so every clip has the whole set.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from facedyn._progress import Progress, get_logger
from facedyn.errors import (
    EmptyMediaError,
    NoFaceFoundError,
    TooFewPointsError,
    TrackingError,
)
from facedyn.tracking import _lk, _mesh
from facedyn.tracking.face import (
    _Face,
    _find_face,
    _gray,
    _landmark_backend,
    _mask_from_face,
    _points_box,
    _rescale,
    _work_scale,
)
from facedyn.tracking.params import TrackingParams, Tracks, resolve_params
from facedyn.tracking.register import _register, _similarity_prior, _stabilize

_logger = get_logger("track")

__all__ = [
    "detect_points",
    "track",
]


#: A disputed refinement (moved more than ``refine_max_shift``) is kept only if its template
#: NCC beats the chained estimate's by _NCC_MARGIN, is at least the appearance threshold and
#: the move stays within half the LK window (farther, LK has diverged).
_NCC_MARGIN = 0.03


#: A filled point is taken back only if its template matches this much better than the
#: threshold a measured point must keep (hysteresis: no flicker between measured and filled).
_REVALIDATE_MARGIN = 0.1


#: ... or when the chain from its predicted position agrees with its neighbours this many
#: frames in a row.
_REVALIDATE_STREAK = 3


#: A measured point whose anchor template keeps disagreeing with its chain gets the current
#: frame as its recent template every this many frames.
_RENEW_AFTER = 5


#: A segment starts by registration when this fraction of the reference points match and the
#: face alignment has at least this ECC correlation.
_START_FRACTION = 0.1


_START_ALIGNMENT = 0.5


#: Forward-backward tolerance added per px of displacement in the frame-to-frame step.
_FB_PER_PX = 0.03


#: A segment ends when fewer than this fraction of ``cut_fraction`` of the points are
#: measured and the point set cannot be registered again.
_LOST_FRACTION = 0.4


#: A jump cut: the mean absolute difference of consecutive 64 px thumbnails exceeds both
#: _CUT_RATIO times its median over the last _CUT_HISTORY frames and _CUT_FLOOR grey levels
#: (2 % of the range: a change of the whole picture, not of a moving mouth or hand); one cut
#: at most per _CUT_HISTORY // 3 frames.
_CUT_RATIO = 6.0


_CUT_HISTORY = 15


_CUT_FLOOR = 5.0


#: With landmarks, a measured point farther than _DRIFT_LIMIT face sizes from its landmark-map
#: position is a drift (checked every _DRIFT_EVERY frames at least).
_DRIFT_LIMIT = 0.06


_DRIFT_EVERY = 5


#: A frame's landmarks are not used when the measured points lie farther than this many face
#: sizes (median) from their landmark-map positions (the detector lost or misfit the face).
_LANDMARK_TRUST = 0.05


#: The landmark map is trusted at points this many face sizes inside the hull of the
#: landmarks (the face mesh), not at its edge.
_MAP_INSET = 0.03


#: Shi-Tomasi quality levels tried, strongest first, before the corner spacing is reduced.
_QUALITY_STEPS = (0.01, 0.003, 0.001)


#: The corner spacing starts at sqrt(mask area / (_SPACING_PACKING * max_points)) and shrinks
#: by _SPACING_STEP until max_points are found or the spacing reaches _SPACING_MIN px.
_SPACING_PACKING = 1.6


_SPACING_STEP = 0.85


_SPACING_MIN = 2.0


#: Frames that carry no trustworthy face are left untracked (outside every segment):
#: - *blank*: the 64 px thumbnail has a standard deviation below _BLANK_STD grey levels (a
#:   black, grey or single-colour frame; the real recordings measured have 37 or more);
#: - *garbage*: in the face's region, more than _GREY_MAX of the 16x16 blocks (the codec's
#:   macroblock grid) are decoder grey fill -- luma within _GREY_TOL of 128, standard
#:   deviation below _GREY_STD, chroma within _GREY_CHROMA of neutral -- or the luma steps
#:   at the block boundaries are more than _BLOCKY_MAX times the mean step (blocks pasted
#:   into a picture they do not belong to). Measured on 13 real recordings (10 GRID clips,
#:   the 3 talking videos, every 3rd frame): grey fill 0 of the blocks of every frame,
#:   boundary ratio 1.10-1.71; an open-GOP start with 97 % of its blocks decoded: 3.5 % grey
#:   fill, ratio 2.7. Where the region has no colour at all (black-and-white video) only
#:   exact fill counts (128 +- 2, deviation below 0.5), so grey skin is not taken for fill;
#: - *frozen*: the picture repeats (mean absolute difference to the frame before below
#:   _FROZEN_DIFF grey levels) for _FROZEN_RUN frames or more: every repeat from there is
#:   untracked (a single repeated frame, as frame-rate conversion makes, is kept). An encoder
#:   refines a repeated picture over its first few repeats (by 0.13 to 0.03 grey levels), so
#:   a frozen stretch is recognised within about 4 frames. Of 4157 consecutive frame pairs of
#:   43 real recordings, 1 differs by less than 0.1; of the demo clip's 599 (a slow face
#:   without camera noise), 2 by less than 0.05, never two in a row.
_BLANK_STD = 4.0


_GREY_TOL = 12.0


_GREY_STD = 3.0


_GREY_CHROMA = 3.0


_GREY_MAX = 0.03


_BLOCKY_MAX = 3.0


_MB = 16


_FROZEN_DIFF = 0.05


_FROZEN_RUN = 3


#: Without a dataset reference, a point set that was tracked for less than _RESTART_SECONDS
#: and then refuses to register into a face found on _RESTART_REFUSALS frames in a row was a
#: false start: it is detected again on the face that is there.
_RESTART_SECONDS = 1.0


_RESTART_REFUSALS = 3


def _block_means(image: NDArray, rows: int, cols: int) -> NDArray[np.float64]:
    """Means of the _MB x _MB blocks of ``image`` (``rows`` x ``cols`` of them, float32 data
    of integers): exact, as the block sums stay below 2**24 and the area resize divides them by
    256."""
    return cv2.resize(image, (cols, rows), interpolation=cv2.INTER_AREA).astype(np.float64)


def _region_garbage(
    image: NDArray[np.uint8], box: tuple[float, float, float, float], margin: float = 0.1
) -> bool:
    """Whether the face region ``box`` (x, y, w, h; widened by ``margin``) of ``image`` is
    decoder garbage: grey fill or pasted blocks (see _GREY_MAX and _BLOCKY_MAX).

    Run on every tracked frame, so it is computed with OpenCV's vectorised kernels on integer
    data: the block means and variances are exact, and so are the luma step sums.
    """
    h, w = image.shape[:2]
    x, y, bw, bh = box
    x0 = max(0, int((x - margin * bw) // _MB) * _MB)
    y0 = max(0, int((y - margin * bh) // _MB) * _MB)
    x1 = min(w // _MB * _MB, math.ceil((x + (1 + margin) * bw) / _MB) * _MB)
    y1 = min(h // _MB * _MB, math.ceil((y + (1 + margin) * bh) / _MB) * _MB)
    if x1 - x0 < 2 * _MB or y1 - y0 < 2 * _MB:
        return False
    crop = image[y0:y1, x0:x1]
    rows, cols = (y1 - y0) // _MB, (x1 - x0) // _MB
    yuv = cv2.cvtColor(crop, cv2.COLOR_RGB2YUV) if crop.ndim == 3 else None
    luma = cv2.extractChannel(yuv, 0) if yuv is not None else np.ascontiguousarray(crop)
    lf = luma.astype(np.float32)
    mean = _block_means(lf, rows, cols)
    var = _block_means(lf * lf, rows, cols) - mean * mean
    # a fill block is grey and flat by the loose test (colour pictures) or the strict one
    # (black-and-white); the strict one implies the loose one, so with fewer than two loose
    # candidates there is no fill whatever the chroma says, and the chroma is not computed
    loose = (np.abs(mean - 128.0) < _GREY_TOL) & (var < _GREY_STD * _GREY_STD)
    if int(loose.sum()) >= 2:
        if yuv is not None:
            # |Y - 128|, |U - 128|, |V - 128| (exact in uint8); the chroma's block means
            dev = cv2.absdiff(yuv, (128.0, 128.0, 128.0, 0.0))
            chroma = _block_means(dev.astype(np.float32), rows, cols)[:, :, 1:]
            neutral = (chroma < _GREY_CHROMA).all(axis=2)
        else:
            neutral = np.ones((rows, cols), bool)
        # in a picture with colour, grey fill is decoder garbage; in a black-and-white one
        # only exact fill is (grey skin must not count)
        tol, flat = (_GREY_TOL, _GREY_STD) if not neutral.all() else (2.0, 0.5)
        fill = neutral & (np.abs(mean - 128.0) < tol) & (var < flat * flat)
        if fill.sum() >= 2 and fill.mean() > _GREY_MAX:
            return True
    # mean absolute luma step between neighbouring pixels, overall and across block edges
    ch, cw = luma.shape
    l1 = cv2.NORM_L1
    step = 0.5 * (
        cv2.norm(luma[:, 1:], luma[:, :-1], l1) / (ch * (cw - 1))
        + cv2.norm(luma[1:], luma[:-1], l1) / ((ch - 1) * cw)
    )
    edge = 0.5 * (
        cv2.norm(luma[:, _MB::_MB], luma[:, _MB - 1 : -1 : _MB], l1) / (ch * (cols - 1))
        + cv2.norm(luma[_MB::_MB], luma[_MB - 1 : -1 : _MB], l1) / ((rows - 1) * cw)
    )
    return bool(step > 0.5 and edge > _BLOCKY_MAX * step)


def detect_points(
    image: NDArray[np.uint8],
    mask: NDArray[np.bool_],
    params: TrackingParams = TrackingParams(),
    block_size: int | None = None,
) -> NDArray[np.float32]:
    """Shi-Tomasi corners of ``image`` inside ``mask``, strongest first.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
    mask : ndarray of shape (H, W), bool
    params : TrackingParams
        ``max_points``, ``quality_level``, ``min_distance``, ``block_size``. Where they are
        None, the corners are searched from strong and sparse to weak and dense until
        ``max_points`` are found: the spacing starts where about 1.6 ``max_points`` corners
        would fill the mask and shrinks by 15 % down to 2 px; at each spacing the
        neighbourhood shrinks from ``block_size`` to 3 px, and at each of those the quality
        level goes 0.01, 0.003, 0.001.
    block_size : int or None
        Overrides ``params.block_size`` (the face-size rule of :func:`resolve_params`).

    Returns
    -------
    ndarray of shape (n_points, 2), float32
        ``(x, y)`` px, at most ``max_points`` rows (possibly zero).

    Notes
    -----
    Corners are points whose structure tensor has a large smallest eigenvalue, the points LK
    can track (Shi and Tomasi 1994); the paper tracks about 200 of them (section 5).

    References
    ----------
    J. Shi, C. Tomasi, "Good features to track", CVPR 1994.
    """
    gray = _gray(image)
    if mask.shape != gray.shape:
        raise TrackingError(
            f"mask shape {mask.shape} does not match the image {gray.shape}; compute it with "
            f"lower_face_mask on the same image."
        )
    block = int(block_size or params.block_size or 7)
    m8 = mask.astype(np.uint8)

    def corners(q: float, d: float, b: int) -> NDArray[np.float32]:
        c = cv2.goodFeaturesToTrack(
            gray,
            maxCorners=int(params.max_points),
            qualityLevel=float(q),
            minDistance=float(d),
            mask=m8,
            blockSize=b,
        )
        return np.zeros((0, 2), np.float32) if c is None else c.reshape(-1, 2).astype(np.float32)

    qualities = (params.quality_level,) if params.quality_level else _QUALITY_STEPS
    if params.min_distance:
        spacings = [float(params.min_distance)]
    else:
        d = max(_SPACING_MIN, math.sqrt(float(mask.sum()) / (_SPACING_PACKING * params.max_points)))
        spacings = []
        while d > _SPACING_MIN:
            spacings.append(d)
            d *= _SPACING_STEP
        spacings.append(_SPACING_MIN)
    blocks = [block] if params.block_size else list(range(block, 2, -2))
    best = np.zeros((0, 2), np.float32)
    for d in spacings:
        for b in blocks:
            for q in qualities:
                pts = corners(q, d, b)
                if pts.shape[0] > best.shape[0]:
                    best = pts
                if pts.shape[0] >= params.max_points:
                    return pts
    return best


# --------------------------------------------------------------------------- registration
def _frames(
    video: str | os.PathLike[str] | Iterable[NDArray[np.uint8]], fps: float | None
) -> tuple[Iterator[NDArray[np.uint8]], float, str, int | None, int | None]:
    """The frames, their rate, the source's name, the count (None: unknown), and for a
    variable-rate video read on a constant-rate grid the frames it stores, None otherwise.
    On such a grid a frame yielded twice in a row as the same array is a stored frame shown
    again (:func:`facedyn.io.media.iter_frames`)."""
    if isinstance(video, str | os.PathLike):
        from facedyn.io import media

        info = media.probe_video(video)
        rate = float(info.fps if fps is None else fps)
        if info.decoded_frames is not None:
            _logger.info(
                "facedyn: %s has a variable frame rate: its %d stored frames are read as %d "
                "frames at %.6g fps, each the stored frame shown nearest its time",
                os.fspath(video),
                info.decoded_frames,
                info.n_frames,
                info.fps,
            )
        if info.interlaced:
            _logger.info(
                "facedyn: %s is interlaced: its frames are deinterlaced (FFmpeg's bwdif, one "
                "frame per frame)",
                os.fspath(video),
            )
        frames = iter(media.iter_frames(video))
        return frames, rate, os.fspath(video), int(info.n_frames), info.decoded_frames
    n = len(video) if hasattr(video, "__len__") else None
    return iter(video), float(25.0 if fps is None else fps), "<frames>", n, None


# --------------------------------------------------------------------------- tracking
class _Segment:
    """State of one tracked segment: templates, previous frame, current estimate.

    Every point has two templates. Its *anchor* is its patch in the segment's first frame and
    never changes: it is what corrects drift, and what brings a point back after an
    appearance change that goes away again (a mouth that opens and closes). Its *recent*
    template is renewed when the anchor has disagreed with a consistent chain for a while
    (the appearance changed for good: a head turn, the light; after Matthews, Ishikawa and
    Baker 2004), and it is the second template a filled point can be matched to.
    """

    def __init__(
        self,
        start: int,
        gray: NDArray[np.uint8],
        pts: NDArray[np.float64],
        measured: NDArray[np.bool_],
        half: int,
    ) -> None:
        n = pts.shape[0]
        self.start = start
        self.anchor_frame = start
        self.half = half
        self.anchor = gray
        self.anchor_pts = pts.astype(np.float32)
        self.anchor_patches = _lk.patches(gray, self.anchor_pts, half)
        self.keys: dict[int, NDArray[np.uint8]] = {start: gray}
        self.key_of = np.full(n, start, np.int64)
        self.key_pts = self.anchor_pts.copy()
        self.key_patches = self.anchor_patches.copy()
        self.prev_gray = gray
        self.prev_pts = pts.astype(np.float32)
        self.prev_valid = measured.copy()
        # the previous frame's patches as _lk.moments (the frame-to-frame NCC reuses them)
        self.prev_moments = _lk.moments(self.anchor_patches)
        self.disagree = np.zeros(n, np.int64)
        self.streak = np.zeros(n, np.int64)
        self.lmk_map = None
        self.map_ok: NDArray[np.bool_] | None = None
        self.n = 1

    def renew(self, t: int, gray: NDArray[np.uint8], idx, pts) -> None:
        """Make frame ``t`` the recent template of points ``idx`` (at positions ``pts``)."""
        if idx.size == 0:
            return
        self.keys[t] = gray
        self.key_of[idx] = t
        self.key_pts[idx] = pts
        self.key_patches[idx] = _lk.patches(gray, pts, self.half)
        used = set(np.unique(self.key_of).tolist()) | {self.anchor_frame}
        for k in [k for k in self.keys if k not in used]:
            del self.keys[k]

    def match(self, gray, idx, init, win: int, levels: int, recent: bool = False):
        """LK of points ``idx`` from their anchor (or recent) templates into ``gray``."""
        if not recent:
            return _lk.lk(self.anchor, gray, self.anchor_pts[idx], init, win, levels, 8.0)
        out = np.asarray(init, np.float32).copy()
        ok = np.zeros(idx.size, bool)
        for k in np.unique(self.key_of[idx]):
            sel = np.flatnonzero(self.key_of[idx] == k)
            got, st = _lk.lk(
                self.keys[int(k)], gray, self.key_pts[idx[sel]], out[sel], win, levels, 8.0
            )
            out[sel], ok[sel] = got, st
        return out, ok

    def match_back(self, gray, idx, pts, win: int, levels: int, recent: bool = False):
        """LK of points ``idx`` from ``gray`` back into their templates (the FB check)."""
        if not recent:
            return _lk.lk(gray, self.anchor, pts, self.anchor_pts[idx], win, levels, 4.0)
        out = self.key_pts[idx].copy()
        ok = np.zeros(idx.size, bool)
        for k in np.unique(self.key_of[idx]):
            sel = np.flatnonzero(self.key_of[idx] == k)
            got, st = _lk.lk(gray, self.keys[int(k)], pts[sel], out[sel], win, levels, 4.0)
            out[sel], ok[sel] = got, st
        return out, ok


class _Tracker:
    """Frame-by-frame engine of :func:`track` (see its Notes)."""

    def __init__(
        self, params: TrackingParams, reference: Tracks | None, source: str, fps: float = 25.0
    ) -> None:
        self.p = params
        self.source = source
        self.backend = _landmark_backend(params) if params.mask == "auto" else None
        if params.mask != "auto" and params.landmarks == "on":
            self.backend = _landmark_backend(params)
        self.lm_tracker = self.backend.LandmarkTracker() if self.backend is not None else None
        self._faces: dict[int, _Face | None] = {}
        self.reference = reference
        self.ref_gray: NDArray[np.uint8] | None = None
        self.ref_frame: NDArray[np.uint8] | None = None
        self.ref_pts: NDArray[np.float32] | None = None
        self.ref_lmk: NDArray[np.float64] | None = None
        self.ids: NDArray[np.int64] | None = None
        self.polygon = np.zeros((0, 2))
        self.rp: dict[str, float] = {}
        self.hoods: list[list[NDArray[np.intp]]] = []
        self.seg: _Segment | None = None
        self.segments: list[list[int]] = []
        self.pos: list[NDArray[np.float32] | None] = []
        self.val: list[NDArray[np.bool_] | None] = []
        self.lmk: list[NDArray[np.float64] | None] = []  # 68 landmarks per frame (output)
        self.anc: list[NDArray[np.float64] | None] = []  # map anchors per frame (face mesh)
        self.fails = {"status": 0, "fb": 0, "appearance": 0, "drift": 0, "landmarks_distrusted": 0}
        self.events: list[dict[str, Any]] = []
        self.revalidated = 0
        self.fallbacks = 0
        self.thumb: NDArray[np.float32] | None = None
        self.next_try, self.misses = 0, 0
        self.best_detect: tuple[int, int, float] | None = None
        self.frames_since_jump = 10**9
        self.diffs: list[float] = []
        self.renewed = 0
        self.fb_max: NDArray[np.float32] | None = None
        self.shape: tuple[int, int] | None = None
        # frames without a trustworthy face (see _BLANK_STD ...): counts by reason, the run
        # of exact repeats ending at the current frame, and whether the last frame was one
        self.untrusted = {"blank": 0, "garbage": 0, "frozen": 0}
        self.prev_gray: NDArray[np.uint8] | None = None
        self.repeats = 0
        self.last_untrusted = -2  # the last frame without a trustworthy face
        self.last_why = "blank"  # and why it had none
        self.repeated = 0  # frames that showed the stored picture before them again
        self.restarts = 0
        self.refused = 0  # registrations refused in a row on frames with a face
        self.fps = float(fps)
        self.scale = 1.0  # the frames are tracked scaled by this (see _WORK_FACE)
        self.full_shape: tuple[int, int] | None = None
        self.ref_frame_full: NDArray[np.uint8] | None = None
        if reference is not None:
            self._adopt_reference(reference)

    # ------------------------------------------------------------------ reference
    def _adopt_reference(self, ref: Tracks) -> None:
        # the reference is stored in full-frame px; its face size in its working px
        ref_scale = float(ref.stats.get("work_scale", 1.0))
        size = float(ref.stats.get("resolved", {}).get("face_size", 0.0)) / ref_scale or float(
            np.ptp(np.asarray(ref.reference_points), axis=0).max() * 1.6
        )
        s = _work_scale(size) if self.p.mask == "auto" else 1.0
        self.scale = s
        self.ref_frame_full = np.ascontiguousarray(ref.reference_frame)
        self.ref_frame = np.ascontiguousarray(_rescale(self.ref_frame_full, s))
        self.ref_gray = _gray(self.ref_frame)
        self.ref_pts = (np.asarray(ref.reference_points, np.float64) * s).astype(np.float32)
        self.ids = np.asarray(ref.point_ids, np.int64)
        self.polygon = np.asarray(ref.mask_polygon, np.float64) * s
        self.ref_lmk = (
            None
            if ref.reference_landmarks is None
            else np.asarray(ref.reference_landmarks, np.float64) * s
        )
        size *= s
        self.ref_size = size
        self.rp = resolve_params(self.p, size)
        self.hoods = _mesh.neighbourhoods(self.ref_pts)
        self.fb_max = np.zeros(self.ref_pts.shape[0], np.float32)
        self.n_detected = int(self.ref_pts.shape[0])

    def _face(self, t: int, frame: NDArray[np.uint8]) -> _Face | None:
        """The face of frame ``t`` (found once per frame)."""
        if t not in self._faces:
            self._faces = {t: _find_face(frame, self.p, self.backend, self.lm_tracker)}
        return self._faces[t]

    def _establish(
        self, t: int, frame: NDArray[np.uint8], gray: NDArray[np.uint8], full: NDArray[np.uint8]
    ) -> bool:
        """Detect the point set on ``frame`` if a face (or the given mask) is there
        (``full``: the frame at full size, kept as the reference frame)."""
        face = None
        if self.p.mask == "auto" or self.backend is not None:
            face = self._face(t, frame)
            if face is None and self.p.mask == "auto":
                return False
            if face is not None and self.p.mask == "auto" and self.scale == 1.0:
                s = _work_scale(face.size)
                if s < 1.0:
                    # a large face: from here on the frames are scaled down (_WORK_FACE)
                    self.scale = s
                    self._faces = {}
                    if self.lm_tracker is not None:
                        self.lm_tracker.reset()
                    frame = _rescale(full, s)
                    gray = _gray(frame)
                    self.shape = gray.shape
                    face = self._face(t, frame)
                    if face is None:
                        return False
        mask, polygon = _mask_from_face(face, gray.shape, self.p)
        if face is not None:
            region = face.box
        else:
            ys, xs = np.nonzero(mask)
            region = (
                (float(xs.min()), float(ys.min()), float(np.ptp(xs) + 1), float(np.ptp(ys) + 1))
                if xs.size
                else None
            )
        if region is not None and _region_garbage(frame, region):
            # a "face" in decoder garbage is not believed: no point set is built on it
            self._untrusted_frame(t, "garbage")
            return False
        size = face.size if face is not None else float(np.sqrt(mask.sum()) * 1.6)
        rp = resolve_params(self.p, size)
        pts = detect_points(gray, mask, self.p, block_size=int(rp["block_size"]))
        self.n_detected = int(pts.shape[0])
        if pts.shape[0] < self.p.min_points:
            # a grey or blurred frame (or a face without texture): try the next frames
            if self.best_detect is None or pts.shape[0] > self.best_detect[0]:
                self.best_detect = (int(pts.shape[0]), int(t), float(size))
            return False
        self.ref_frame = np.ascontiguousarray(frame)
        self.ref_frame_full = np.ascontiguousarray(full)
        self.ref_gray = gray
        self.ref_pts = pts.astype(np.float32)
        self.ref_lmk = None if face is None else face.anchors
        self.ids = np.arange(pts.shape[0], dtype=np.int64)
        self.polygon = polygon
        self.ref_size = size
        self.rp = rp
        self.hoods = _mesh.neighbourhoods(self.ref_pts)
        self.fb_max = np.zeros(pts.shape[0], np.float32)
        measured = np.ones(pts.shape[0], bool)
        self._start_segment(t, gray, pts.astype(np.float64), measured, "detected")
        self.lmk[-1] = None if face is None else face.landmarks
        self.anc[-1] = self.ref_lmk
        return True

    def _start_segment(self, t, gray, pts, measured, how: str, info=None) -> None:
        if self.seg is not None:
            self._end_segment(t, how)
        self.seg = _Segment(t, gray, pts, measured, int(self.rp["win_size"]) // 2)
        self.pos[t] = pts.astype(np.float32)
        self.val[t] = measured.copy()
        ev = {"frame": int(t), "event": how, "measured": int(measured.sum())}
        if info:
            ev["registration"] = info
        self.events.append(ev)

    def _end_segment(self, t: int, why: str) -> None:
        seg = self.seg
        assert seg is not None
        self.segments.append([seg.start, int(t)])
        self.seg = None
        if why not in ("cut", "end"):
            self.events.append({"frame": int(t), "event": why})

    def _registration(self, t, frame, gray):
        """Candidate registration of the reference point set into this frame, or None."""
        face = None
        if self.backend is not None or self.p.mask == "auto":
            face = self._face(t, frame)
            if face is None:
                return None
        assert self.ref_gray is not None and self.ref_pts is not None
        if _region_garbage(frame, face.box if face is not None else _points_box(self.ref_pts)):
            self._untrusted_frame(t, "garbage")
            return None
        rp = dict(self.rp)
        if face is not None:
            rp = resolve_params(self.p, face.size)
        pts, measured, fb, info = _register(
            self.ref_gray,
            self.ref_pts,
            self.ref_lmk,
            gray,
            face,
            self.hoods,
            rp,
            self.p,
            self.backend,
        )
        return pts, measured, fb, info, rp, face

    def _commit_registration(self, t, gray, cand, how: str) -> None:
        pts, measured, fb, info, rp, face = cand
        self.rp = rp
        self.lmk[t] = None if face is None else face.landmarks
        self.anc[t] = None if face is None else face.anchors
        self.fb_max = np.maximum(self.fb_max, np.where(measured, fb, 0))
        self._start_segment(t, gray, pts, measured, how, info)

    def _try_register(self, t, frame, gray, how: str) -> bool:
        """Start a segment at frame ``t`` by registering the reference point set into it.

        Between recordings the expression differs (a smile in the reference frame, a
        neutral face here), so fewer points match than between frames: a segment starts when
        at least _START_FRACTION of the points are matched and the face alignment is
        plausible (ECC correlation at least _START_ALIGNMENT). The points that did not match
        start at their neighbours' prediction, which is also their template position, so they
        are consistent within the clip; ``events`` records how many matched the reference.
        """
        cand = self._registration(t, frame, gray)
        if cand is None or cand[1].mean() < _START_FRACTION:
            return False
        if cand[3].get("alignment_score", 1.0) < _START_ALIGNMENT:
            return False
        self._commit_registration(t, gray, cand, how)
        return True

    def _is_jump(self, gray: NDArray[np.uint8]) -> bool:
        """A jump cut or zoom step: a spike of the thumbnail difference to the last frame."""
        h, w = gray.shape
        f = 64.0 / max(h, w)
        thumb = cv2.resize(
            gray, (max(1, round(w * f)), max(1, round(h * f))), interpolation=cv2.INTER_AREA
        )
        thumb = thumb.astype(np.float32)
        jump = False
        if self.thumb is not None:
            d = float(np.mean(np.abs(thumb - self.thumb)))
            if len(self.diffs) >= 5 and self.frames_since_jump > _CUT_HISTORY // 3:
                jump = d > max(_CUT_FLOOR, _CUT_RATIO * float(np.median(self.diffs)))
            self.frames_since_jump = 0 if jump else self.frames_since_jump + 1
            self.diffs.append(d)
            del self.diffs[:-_CUT_HISTORY]
        self.thumb = thumb
        return jump

    # ------------------------------------------------------------------ frames
    def _untrusted_frame(self, t: int, why: str, first: int | None = None) -> None:
        """Frame ``t`` (and back to ``first``) carries no trustworthy face: the segment, if
        any, ends before it, and the frame stays untracked."""
        first = t if first is None else first
        self.untrusted[why] += t - first + 1
        self.last_why = why
        if self.seg is not None:
            self._end_segment(max(first, self.seg.start), why)
        elif self.last_untrusted != first - 1:
            self.events.append({"frame": int(first), "event": why})
        self.last_untrusted = t

    def _picture_untrusted(self, t: int, gray: NDArray[np.uint8]) -> bool:
        """Whole-picture checks of frame ``t``: blank, or frozen (see _FROZEN_RUN)."""
        prev, self.prev_gray = self.prev_gray, gray
        assert self.thumb is not None
        if float(self.thumb.std()) < _BLANK_STD:
            self.repeats = 0
            self._untrusted_frame(t, "blank")
            return True
        same = (
            prev is not None
            and prev.shape == gray.shape
            and cv2.norm(prev, gray, cv2.NORM_L1) / gray.size < _FROZEN_DIFF
        )
        self.repeats = self.repeats + 1 if same else 0
        if self.repeats + 1 >= _FROZEN_RUN:
            # the earlier repeats of this run were tracked: they leave the segment too
            first = t if self.repeats + 1 > _FROZEN_RUN else t - self.repeats + 1
            self._untrusted_frame(t, "frozen", first)
            return True
        return False

    def _restart_point_set(self) -> None:
        """Forget a point set detected in this clip that no kept segment uses (a false start:
        the 'face' it was detected on was not the face that followed)."""
        self.ref_pts = None
        self.segments = []
        self.seg = None
        self.restarts += 1
        self.refused = 0
        if self.lm_tracker is not None:
            self.lm_tracker.reset()

    def repeat(self, t: int) -> None:
        """Frame ``t`` is frame ``t - 1``'s stored picture shown again (a variable-rate video
        read on a constant-rate grid, after a frame the recorder dropped): the same points
        and state, and no evidence of a frozen picture or of a cut."""
        for seq in (self.pos, self.val, self.lmk, self.anc):
            seq.append(seq[-1])
        self.repeated += 1
        if self.last_untrusted == t - 1:
            self.untrusted[self.last_why] += 1
            self.last_untrusted = t

    def feed(self, t: int, frame: NDArray[np.uint8]) -> None:
        full = frame
        size = tuple(np.shape(frame)[:2])  # (H, W); the frame is checked by _gray below
        if self.full_shape is None:
            self.full_shape = size
        elif size != self.full_shape:
            h, w = self.full_shape
            raise TrackingError(
                f"frame {t} of {self.source} is {size[1]}x{size[0]}, the first "
                f"was {w}x{h}; the clip changes size: re-encode it at one size."
            )
        frame = _rescale(frame, self.scale)
        gray = _gray(frame)
        self.shape = gray.shape
        self.pos.append(None)
        self.val.append(None)
        self.lmk.append(None)
        self.anc.append(None)
        jump = self._is_jump(gray)
        counted = sum(self.untrusted.values())
        if self._picture_untrusted(t, gray):
            return
        if self.last_untrusted == t - 1:
            # the picture may be back: look for the face at once, with a fresh landmark tracker
            self.next_try, self.misses = t, 0
            if self.lm_tracker is not None:
                self.lm_tracker.reset()
        if self.ref_pts is None:
            self._establish(t, frame, gray, full)
            return
        if self.seg is None:
            # searching: every frame at first, then with a growing pause (at most 8 frames)
            if t < self.next_try:
                return
            first = not self.segments and not self.events
            if self._try_register(t, frame, gray, "registered" if first else "reacquired"):
                self.misses = self.refused = 0
                return
            if sum(self.untrusted.values()) > counted:
                return  # garbage where the face is: not a miss, try again next frame
            # a face is here: found on this frame, or (a mask given, no face detection) a
            # trusted picture
            here = self._faces.get(t) is not None or (
                self.p.mask != "auto" and self.backend is None
            )
            self.refused = self.refused + 1 if here else 0
            if (
                self.reference is None
                and self.refused >= _RESTART_REFUSALS
                and sum(b - a for a, b in self.segments) < _RESTART_SECONDS * self.fps
            ):
                # a face is here, the clip's own point set keeps failing to register into
                # it, and less than _RESTART_SECONDS was tracked with that set: the set was
                # a false start (detected on something that was not this face). It is
                # replaced by one detected on this face; what it tracked is dropped.
                self._restart_point_set()
                self.events.append({"frame": int(t), "event": "restarted"})
                self.scale, self._faces = 1.0, {}
                gray = _gray(full)
                self.shape = gray.shape
                self._establish(t, full, gray, full)
                return
            self.misses += 1
            self.next_try = t + min(8, 2 ** max(0, self.misses - 4))
            return
        if _region_garbage(frame, _points_box(self.seg.prev_pts)):
            self._untrusted_frame(t, "garbage")
            return
        self._step(t, frame, gray, jump)

    def _prior(self, tmpl: NDArray[np.float32], cur: NDArray[np.float32], ok: NDArray[np.bool_]):
        """Global similarity template -> current from the measured points (or identity)."""
        thr = max(1.0, 2.0 * self.rp["fb_threshold"])
        sim = _similarity_prior(tmpl[ok].astype(np.float64), cur[ok].astype(np.float64), thr)
        if sim is None:
            sim = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
        return sim

    def _step(self, t: int, frame: NDArray[np.uint8], gray: NDArray[np.uint8], jump: bool) -> None:
        seg = self.seg
        assert seg is not None
        if jump and self.lm_tracker is not None:
            self.lm_tracker.reset()  # a new shot: detect the face again
        p, rp = self.p, self.rp
        win, half = int(rp["win_size"]), int(rp["win_size"]) // 2
        rwin = int(rp["refine_win_size"])
        tol = float(rp["refine_max_shift"])
        n = seg.prev_pts.shape[0]
        prev_ok = seg.prev_valid
        # 1. chain: pyramidal LK from the previous frame, forward-backward and appearance checked
        fwd, ok_f = _lk.lk(seg.prev_gray, gray, seg.prev_pts, seg.prev_pts, win, p.max_level)
        back, ok_b = _lk.lk(gray, seg.prev_gray, fwd, seg.prev_pts, win, 0)
        status = ok_f & ok_b & _lk.inside(fwd, gray.shape)
        fb = np.where(status, np.linalg.norm(back - seg.prev_pts, axis=1), np.inf)
        # the forward-backward error of a correct match grows with the displacement (motion
        # blur, interpolation): the threshold grows by _FB_PER_PX px per px moved
        fb_thr = rp["fb_threshold"] + _FB_PER_PX * np.linalg.norm(fwd - seg.prev_pts, axis=1)
        # appearance: the patch here against the previous frame's (taken at the chained
        # estimate there: one patch extraction per frame)
        here_m = _lk.moments(_lk.patch_rows(gray, fwd, half))
        ncc_ff = _lk.ncc_moments(seg.prev_moments, here_m)
        chain_ok = status & (fb <= fb_thr) & (ncc_ff >= p.ncc_threshold)
        self.fails["status"] += int((prev_ok & ~status).sum())
        self.fails["fb"] += int((prev_ok & status & (fb > fb_thr)).sum())
        self.fails["appearance"] += int(
            (prev_ok & status & (fb <= fb_thr) & (ncc_ff < p.ncc_threshold)).sum()
        )
        accept = prev_ok & chain_ok
        cur = fwd.copy()

        # prior motion of this frame (for the re-validation and the fill): the landmarks are
        # only looked for on frames where some point needs a prior
        checked: dict[str, _Face | None] = {}

        def face_now() -> _Face | None:
            # the frame's landmarks, trusted only when the measured points agree with their
            # map overall (median distance within _LANDMARK_TRUST face sizes): a detector
            # that lost the face must not move the points
            if self.backend is None:
                return None
            if "face" not in checked:
                face = self._face(t, frame)
                self.lmk[t] = None if face is None else face.landmarks
                self.anc[t] = None if face is None else face.anchors
                if face is not None and self.anc[seg.anchor_frame] is not None and accept.any():
                    idx = np.flatnonzero(accept)
                    pos, _ = self._prior_positions(seg, sim(), face, idx)
                    spread = float(np.median(np.linalg.norm(cur[idx] - pos, axis=1)))
                    if spread > _LANDMARK_TRUST * rp["face_size"]:
                        self.fails["landmarks_distrusted"] += 1
                        face = None
                checked["face"] = face
            return checked["face"]

        # the frame's global similarity from the chained points, fitted (RANSAC) only on the
        # frames that need a prior
        chained = accept.copy()
        fitted: list[NDArray[np.float64]] = []

        def sim() -> NDArray[np.float64]:
            if not fitted:
                fitted.append(self._prior(seg.anchor_pts, fwd, chained))
            return fitted[0]

        # 2. drift correction: LK of each measured point's anchor template from the chained
        #    estimate, kept when close to the chain or clearly better matching
        idx = np.flatnonzero(accept)
        if idx.size and seg.n % p.refine_every == 0:
            refined, ok_r = seg.match(gray, idx, fwd[idx], rwin, p.refine_levels)
            shift = np.linalg.norm(refined - fwd[idx], axis=1)
            take = ok_r & (shift <= tol)
            disputed = np.flatnonzero(ok_r & ~take & (shift <= half))
            if disputed.size:
                tp = seg.anchor_patches[idx[disputed]]
                n_ref = _lk.ncc(tp, _lk.patches(gray, refined[disputed], half))
                n_fwd = _lk.ncc(tp, _lk.patches(gray, fwd[idx[disputed]], half))
                take[disputed[(n_ref > n_fwd + _NCC_MARGIN) & (n_ref >= p.ncc_threshold)]] = True
            cur[idx[take]] = refined[take]
            seg.disagree[idx[take]] = 0
            # where the anchor disagrees, the chain is kept (the appearance changed: a head
            # turn, the light); after a while the current frame becomes the recent template
            kept = idx[~take]
            if kept.size:
                # a wider search for the anchor (the small window reaches only a few px):
                # taken when the anchor template clearly matches better there
                far, ok_w = seg.match(gray, kept, fwd[kept], win, 2)
                tp = seg.anchor_patches[kept]
                n_far = _lk.ncc(tp, _lk.patches(gray, far, half))
                n_fwd = _lk.ncc(tp, _lk.patches(gray, fwd[kept], half))
                back = ok_w & (n_far > n_fwd + _NCC_MARGIN) & (n_far >= p.ncc_threshold)
                cur[kept[back]] = far[back]
                seg.disagree[kept[back]] = 0
                kept = kept[~back]
            self.fallbacks += int(kept.size)
            seg.disagree[kept] += 1
            stale = kept[seg.disagree[kept] % _RENEW_AFTER == 0]
            seg.renew(t, gray, stale, cur[stale])
            self.renewed += int(stale.size)
        # 2b. drift check against the facial landmarks (every _DRIFT_EVERY frames, and on
        #     every frame that needs a prior anyway): a measured point farther than
        #     _DRIFT_LIMIT face sizes from where the landmark map puts it has locked on to
        #     something else; it is filled and must be taken back like any filled point
        if self.backend is not None and self.anc[seg.anchor_frame] is not None:
            if seg.n % _DRIFT_EVERY == 0 or not prev_ok.all() or not accept.all():
                face = face_now()
                if face is not None:
                    every = np.arange(n)
                    prior_all, _ = self._prior_positions(seg, sim(), face, every)
                    off = np.linalg.norm(cur - prior_all, axis=1)
                    # only where the map is reliable: inside the face mesh, away from its
                    # edge (the jaw line, where the mesh's own contour slides)
                    drift = accept & (off > _DRIFT_LIMIT * rp["face_size"]) & self._map_ok(seg)
                    accept[drift] = False
                    self.fails["drift"] += int(drift.sum())
        # 3. re-validation of the points that were filled, from their position predicted by
        #    their measured neighbours: LK of the point's anchor (else its recent) template
        #    converges within half a window, forward-backward consistent and matching (NCC
        #    with a margin); or the chain agrees with the prediction a few frames in a row
        cand = np.flatnonzero(~prev_ok)
        if cand.size:
            pred = self._predict(seg, sim(), face_now(), cand, cur, accept).astype(np.float32)
            cur[cand] = pred
            back_in = np.zeros(cand.size, bool)
            for recent in (False, True):
                todo = np.flatnonzero(~back_in)
                if todo.size == 0 or (
                    recent and not np.any(seg.key_of[cand[todo]] != seg.anchor_frame)
                ):
                    break
                c = cand[todo]
                got, ok1 = seg.match(gray, c, pred[todo], rwin, p.refine_levels + 1, recent)
                bk, ok2 = seg.match_back(gray, c, got, rwin, p.refine_levels + 1, recent)
                src = seg.key_pts[c] if recent else seg.anchor_pts[c]
                patches = seg.key_patches[c] if recent else seg.anchor_patches[c]
                fb_c = np.linalg.norm(bk - src, axis=1)
                ncc_c = _lk.ncc(patches, _lk.patches(gray, got, half))
                good = (
                    ok1
                    & ok2
                    & (np.linalg.norm(got - pred[todo], axis=1) <= half)
                    & (fb_c <= rp["fb_threshold"])
                    & (ncc_c >= min(1.0, p.ncc_threshold + _REVALIDATE_MARGIN))
                    & _lk.inside(got, gray.shape)
                )
                cur[c[good]] = got[good]
                back_in[todo[good]] = True
            agree = chain_ok[cand] & (np.linalg.norm(fwd[cand] - pred, axis=1) <= tol)
            seg.streak[cand] = np.where(agree, seg.streak[cand] + 1, 0)
            by_chain = ~back_in & (seg.streak[cand] >= _REVALIDATE_STREAK)
            cur[cand[by_chain]] = fwd[cand[by_chain]]
            back_in |= by_chain
            accept[cand[back_in]] = True
            seg.streak[cand[back_in]] = 0
            self.revalidated += int(back_in.sum())
        # 4. a jump cut, a zoom step, or the face lost: register again or end the segment
        split = False
        if accept.sum() < p.cut_fraction * n or jump:
            cand_reg = self._registration(t, frame, gray)
            if cand_reg is not None and cand_reg[1].sum() >= max(p.cut_fraction * n, accept.sum()):
                self._commit_registration(t, gray, cand_reg, "cut" if jump else "reregistered")
                return
            if accept.sum() < _LOST_FRACTION * p.cut_fraction * n:
                self._end_segment(t, "lost")
                return
            # registration did not do better: the chain followed; after a jump the
            # segment is split here (identification treats the parts as separate sequences)
            split = jump
        # 5. fill the rest from their measured mesh neighbours
        filled = np.flatnonzero(~accept)
        if filled.size:
            sim2 = self._prior(seg.anchor_pts, cur, accept)
            fill = self._predict(seg, sim2, face_now(), filled, cur, accept)
            # a filled point keeps following the texture it sits on when the chain agrees
            cur[filled] = fill.astype(np.float32)
        fbv = np.where(accept & np.isfinite(fb), fb, 0.0).astype(np.float32)
        self.fb_max = np.maximum(self.fb_max, fbv)
        self.pos[t] = cur.astype(np.float32)
        self.val[t] = accept
        seg.prev_gray, seg.prev_pts, seg.prev_valid = gray, cur.astype(np.float32), accept
        # the next frame compares with the patches at this frame's estimates: where the
        # estimate is not the chained one (refined, re-validated, filled), take them again
        moved = np.flatnonzero(np.abs(cur - fwd).max(axis=1) > 0.05)
        if moved.size:
            again = _lk.moments(_lk.patch_rows(gray, cur[moved], half))
            for part, new in zip(here_m, again, strict=True):
                part[moved] = new
        seg.prev_moments = here_m
        seg.n += 1
        if split:
            self.segments.append([seg.start, int(t)])
            seg.start = int(t)
            self.events.append({"frame": int(t), "event": "cut", "measured": int(accept.sum())})

    def _predict(self, seg: _Segment, sim, face: _Face | None, idx, cur, measured):
        """Positions of the points ``idx`` predicted from the measured points ``measured``.

        With the frame's landmarks, inside the face mesh: the landmark map corrected by the
        measured neighbours' residuals to it (it follows the lips apart); elsewhere a local
        affine map of the measured neighbours, regularised towards the frame's similarity.
        """
        lm_ok = face is not None and face.anchors is not None
        if lm_ok and self.anc[seg.anchor_frame] is not None:
            every = np.arange(seg.anchor_pts.shape[0])
            prior, _jac = self._prior_positions(seg, sim, face, every)
            by_map = _mesh.predict_by_residual(
                idx, seg.anchor_pts, cur, measured, self.hoods, prior
            )
            ok = self._map_ok(seg)[idx]
            if ok.all():
                return by_map
            # near the edge of the face mesh the map is not trusted: the neighbours predict
            sp, sj = self._prior_positions(seg, sim, None, idx)
            by_nb = _mesh.predict_from_neighbours(
                idx, seg.anchor_pts, cur, measured, self.hoods, sp, sj
            )
            return np.where(ok[:, None], by_map, by_nb)
        prior, jac = self._prior_positions(seg, sim, face, idx)
        return _mesh.predict_from_neighbours(
            idx, seg.anchor_pts, cur, measured, self.hoods, prior, jac
        )

    def _map_ok(self, seg: _Segment) -> NDArray[np.bool_]:
        """Points at least _MAP_INSET face sizes inside the hull of the anchor frame's
        landmarks (face mesh), where the landmark map is trusted (cached per segment)."""
        if seg.map_ok is None:
            hull = cv2.convexHull(self.anc[seg.anchor_frame].astype(np.float32))
            inset = _MAP_INSET * self.rp["face_size"]
            seg.map_ok = np.array(
                [
                    cv2.pointPolygonTest(hull, (float(x), float(y)), True) >= inset
                    for x, y in seg.anchor_pts
                ]
            )
        return seg.map_ok

    def _prior_positions(self, seg: _Segment, sim, face: _Face | None, idx):
        """Prior positions (k, 2) and Jacobians (k, 2, 2) of the points ``idx`` in this frame:
        the piecewise-affine map of the landmarks from the anchor frame (when both frames have
        landmarks), else the frame's global similarity."""
        tmpl_lmk = self.anc[seg.anchor_frame]
        if face is not None and face.anchors is not None and tmpl_lmk is not None:
            if seg.lmk_map is None:
                # the anchor's triangulation and each point's triangle are fixed per segment
                m0 = self.backend.piecewise_affine_map(tmpl_lmk, tmpl_lmk)
                tri = m0.triangle_of(seg.anchor_pts.astype(np.float64))
                src = np.concatenate(
                    [tmpl_lmk[m0.triangles], np.ones((len(m0.triangles), 3, 1))], axis=2
                )
                seg.lmk_map = (m0.triangles, tri, np.linalg.inv(src))
            triangles, tri, inv_src = seg.lmk_map
            aff = np.einsum("kij,kjd->kdi", inv_src, face.anchors[triangles])  # (k, 2, 3)
            a = aff[tri[idx]]
            pos = np.einsum("mij,mj->mi", a[:, :, :2], seg.anchor_pts[idx]) + a[:, :, 2]
            return pos, a[:, :, :2]
        pos = _lk.apply(sim, seg.anchor_pts[idx])
        return pos, np.broadcast_to(np.asarray(sim)[:, :2], (len(idx), 2, 2))

    def finish(self, n_frames: int) -> None:
        if self.lm_tracker is not None:
            self.lm_tracker.close()
        if self.seg is not None:
            self._end_segment(n_frames, "end")
        self.segments = [s for s in self.segments if s[1] - s[0] >= self.p.min_segment]


def track(
    video: str | os.PathLike[str] | Iterable[NDArray[np.uint8]],
    params: TrackingParams = TrackingParams(),
    reference: Tracks | None = None,
    progress: bool = False,
    *,
    fps: float | None = None,
) -> Tracks:
    """Track the lower-face point set through a clip, registered and without drift.

    Parameters
    ----------
    video : path or iterable of ndarray of shape (H, W, 3), uint8
        A video file (read with :func:`facedyn.io.media.iter_frames`) or RGB frames.
    params : TrackingParams
    reference : Tracks or None
        Tracks of the dataset's reference clip. None: this clip is the reference; points are
        detected on its first frame with a face. Otherwise the reference points are
        registered into this clip and keep their ``point_ids``.
    progress : bool, default False
        Show a progress bar (frames done of the total, rate, ETA) on a terminal, or log one
        line at the end where none is looking.
    fps : float or None
        Frame rate; defaults to the file's rate, or 25 for frames given as arrays.

    Returns
    -------
    Tracks
        Every point of the set in every frame of every segment, measured or filled.

    Raises
    ------
    NoFaceFoundError
        No frame of the clip shows a face that could be tracked (or registered).
    TooFewPointsError
        Fewer than ``min_points`` points were detected, or fewer than ``min_points`` points are
        usable (filled in at most ``max_fill_fraction`` of their samples); the message says
        how many, why they failed, and what to change.
    EmptyMediaError
        The clip has no frames.

    Notes
    -----
    Frame ``t`` of a segment: (1) chained pyramidal LK from frame ``t-1``, with the backward
    step: the forward-backward error must stay below ``fb_threshold``; (2) LK of each point's
    template (the segment's first frame) into frame ``t``, initialised at the chained
    estimate: it ties every frame to the same template, so the error does not accumulate. A
    refinement that moves more than ``refine_max_shift`` is kept only when the template's
    normalised cross-correlation (NCC) is clearly higher there; (3) the appearance check: the
    NCC of the point's patch with its template patch must reach ``ncc_threshold``; (4) every
    point that was filled in frame ``t-1`` is tried again: LK of its template from its
    predicted position, accepted when the forward-backward error, the NCC (with a margin) and
    the distance to the prediction agree; (5) every point that is not measured is predicted
    from its measured Delaunay neighbours (a local affine map, regularised towards the
    frame's global similarity or the landmark map;
    :func:`facedyn.tracking._mesh.predict_from_neighbours`).
    When fewer than ``cut_fraction`` of the points are measured, the set is registered again
    (:func:`_register`) into the frame: a new segment starts there, or the segment ends.
    The positions are the shape signal ``s(t)`` of the paper (section 3.1), reduced by eq. (2)
    in :mod:`facedyn.identify.shape`.

    References
    ----------
    P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion
    Driven by Speech", ECCV 2004, sections 3.1 and 5.
    J.-Y. Bouguet, "Pyramidal implementation of the Lucas Kanade feature tracker", Intel, 2000.
    Z. Kalal, K. Mikolajczyk, J. Matas, "Forward-backward error", ICPR 2010.
    """
    t_start = time.perf_counter()
    frames, rate, source, total, stored = _frames(video, fps)
    eng = _Tracker(params, reference, source, rate)
    t = -1
    last = None
    with Progress(total, f"track {Path(source).name}", unit="frame", enabled=progress) as bar:
        for t, frame in enumerate(frames):
            if stored is not None and frame is last:
                eng.repeat(t)
            else:
                eng.feed(t, np.ascontiguousarray(frame))
                last = frame
            bar.update()
    n_frames = t + 1
    if n_frames == 0:
        raise EmptyMediaError(f"{source} has no video frames to track; check the file.")
    eng.finish(n_frames)
    elapsed = time.perf_counter() - t_start
    if eng.ref_pts is None and eng.best_detect is not None:
        count, frame, size = eng.best_detect
        raise TooFewPointsError(
            f"at most {count} points were detected in the {params.mask} mask of a frame of "
            f"{source} (frame {frame}; min_points={params.min_points}, face {size:.0f} px); "
            f"the lower face has too little texture or the mask is too small: enlarge the "
            f"mask, give quality_level / min_distance yourself, or lower min_points."
        )
    if eng.ref_pts is None:
        bad = {k: v for k, v in eng.untrusted.items() if v}
        why = ""
        if bad:
            counts = ", ".join(f"{v} {k}" for k, v in bad.items())
            why = (
                f" ({sum(bad.values())} of them carry no trustworthy picture: {counts}; "
                f"frames that are blank, decoder garbage or frozen are never tracked)"
            )
        raise NoFaceFoundError(
            f"no face was found in any of the {n_frames} frames of {source}{why}; check that "
            f"the video shows a frontal face, or give the mask yourself (`mask: polygon` with "
            f"`polygon: [[x, y], ...]` or `mask: image`) in the tracking config."
        )
    if not eng.segments:
        raise NoFaceFoundError(
            f"the point set could not be registered into any frame of {source} ({n_frames} "
            f"frames): fewer than {params.cut_fraction:.0%} of the points matched the reference "
            f"frame. The clip shows another face or camera setting: track it with its own "
            f"reference (without --reference), or lower tracking.cut_fraction."
        )
    return _assemble(eng, n_frames, rate, elapsed, params, source, stored)


def _assemble(
    eng: _Tracker,
    n_frames: int,
    rate: float,
    elapsed: float,
    params: TrackingParams,
    source,
    stored: int | None = None,
) -> Tracks:
    l = eng.ref_pts.shape[0]
    back = 1.0 / eng.scale  # working px -> full-frame px
    points = np.full((n_frames, l, 2), np.nan, np.float32)
    valid = np.zeros((n_frames, l), bool)
    inside = np.zeros(n_frames, bool)
    for a, b in eng.segments:
        inside[a:b] = True
    for t in np.flatnonzero(inside):
        points[t] = eng.pos[t] * back
        valid[t] = eng.val[t]
    lmk = None
    if eng.backend is not None:
        n_lm = next((x.shape[0] for x in eng.lmk if x is not None), 0)
        if n_lm:
            lmk = np.full((n_frames, n_lm, 2), np.nan, np.float32)
            for t, x in enumerate(eng.lmk):
                if x is not None:
                    lmk[t] = x * back
    ref_pts = eng.ref_pts.astype(np.float64) * back
    stabilization = None
    if params.stabilize == "similarity":
        stabilization = _stabilize(ref_pts, points, valid, inside)
        for t in np.flatnonzero(inside):
            points[t] = _lk.apply(_lk.invert(stabilization[t]), points[t])
    h, w = eng.full_shape
    tr = Tracks(
        points=points,
        valid=valid,
        segments=np.asarray(eng.segments, np.int64).reshape(-1, 2),
        fps=rate,
        frame_size=(int(w), int(h)),
        reference_frame=eng.ref_frame_full,
        reference_points=ref_pts,
        point_ids=eng.ids,
        fb_error=(eng.fb_max * back).astype(np.float32),
        mask_polygon=eng.polygon * back,
        stabilization=stabilization,
        landmarks=lmk,
        reference_landmarks=None if eng.ref_lmk is None else eng.ref_lmk * back,
    )
    fill = tr.fill_fraction
    usable = fill <= params.max_fill_fraction
    n_in = int(inside.sum())
    stats: dict[str, Any] = {
        "source": source,
        "params": dataclasses.asdict(params),
        "resolved": {k: float(v) for k, v in eng.rp.items()},
        "work_scale": float(eng.scale),
        "landmarks": None if eng.backend is None else eng.backend.engine(),
        "n_frames": int(n_frames),
        "n_detected": int(eng.n_detected),
        "n_points": int(l),
        "n_usable": int(usable.sum()),
        "segments": [list(map(int, s)) for s in eng.segments],
        "frames_tracked": n_in,
        "untracked_frames": int(n_frames - n_in),
        "untrusted_frames": dict(eng.untrusted),
        "point_set_restarts": int(eng.restarts),
        "first_frame": int(eng.segments[0][0]),
        "events": eng.events,
        "filled_fraction": float(1.0 - valid[inside].mean()) if n_in else 1.0,
        "fill_fraction_per_point": [round(float(v), 4) for v in fill],
        "failures": dict(eng.fails),
        "revalidated": int(eng.revalidated),
        "refine_fallbacks": int(eng.fallbacks),
        "templates_renewed": int(eng.renewed),
        "fb_error_median": float(np.median(tr.fb_error)),
        "fb_error_p95": float(np.percentile(tr.fb_error, 95)),
        "seconds": elapsed,
        "fps_processing": n_frames / elapsed if elapsed > 0 else None,
    }
    if stored is not None:
        # a variable-rate video: the frames it stores, and the grid's frames that show the
        # stored frame of the frame before again (after frames the recorder dropped)
        stats["stored_frames"] = int(stored)
        stats["repeated_frames"] = int(eng.repeated)
    tr = dataclasses.replace(tr, stats=stats)
    if usable.sum() < params.min_points:
        worst = max(eng.fails, key=eng.fails.get)
        raise TooFewPointsError(
            f"only {int(usable.sum())} of {l} points of {source} are usable (measured in at "
            f"least {1 - params.max_fill_fraction:.0%} of their {n_in} tracked frames; "
            f"min_points={params.min_points}); the commonest failure was '{worst}' "
            f"({eng.fails[worst]} samples). If the face is small or blurred, give a larger "
            f"win_size; if the video is noisy, a larger fb_threshold or a lower ncc_threshold; "
            f"or lower min_points."
        )
    return tr
