"""The tracker's parameters (:class:`TrackingParams`), the face-scaled defaults they resolve to,
and its output (:class:`Tracks`, saved as ``.npz``).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from facedyn._atomic import atomic_path
from facedyn._params import Bounds, check_params, param
from facedyn.errors import (
    ConfigError,
    TrackingError,
)

__all__ = [
    "TrackingParams",
    "Tracks",
    "load_tracks",
    "resolve_params",
]


_FORMAT_VERSION = 2


#: Face-size scaling of the automatic parameters: (fraction of the face box side, lower
#: bound, upper bound). Chosen on the synthetic demo face (220 px box) and GRID (142 px)
#: training clips; the same rule applies to every recording.
_AUTO_WIN = (0.085, 9, 41)


_AUTO_REFINE_WIN = (0.045, 7, 41)


_AUTO_BLOCK = (0.03, 3, 9)


_AUTO_FB = (0.004, 0.5, 3.0)


_AUTO_SHIFT = (0.009, 1.0, 4.0)


@dataclass(frozen=True)
class TrackingParams:
    """Parameters of point detection and tracking.

    ``None`` means "from the size of the detected face" (see :func:`resolve_params`).

    Parameters
    ----------
    max_points : int, default 200
        Points detected on the reference frame (the paper uses about 200).
    min_points : int, default 50
        Fewest *usable* points (filled in at most ``max_fill_fraction`` of their samples) a
        tracked clip must have, else TooFewPointsError: a face model needs them. Points that
        fail on single frames never stop the run.
    quality_level : float or None
        Shi-Tomasi quality level. None: the strongest of 0.01, 0.003, 0.001 that yields
        ``max_points`` corners (then the spacing is reduced).
    min_distance : float or None
        Shi-Tomasi spacing in px. None: from the mask area and ``max_points``.
    block_size : int or None
        Shi-Tomasi neighbourhood in px. None: 3 % of the face box side (3-9 px).
    win_size : int or None
        LK window side in px of the frame-to-frame step and the registration. None: 8.5 % of
        the face box side (9-41 px, odd).
    refine_win_size : int or None
        LK window side in px of the drift correction against the templates (it starts at the
        chained estimate, so a small window suffices, and a small window follows the
        non-rigid motion of the lips more closely). None: 4.5 % of the face box side (7-41 px).
    max_level : int, default 3
        Pyramid levels of the frame-to-frame step and of the registration.
    fb_threshold : float or None
        Largest forward-backward error in px of a measured sample. None: 0.4 % of the face box
        side (0.5-3 px).
    ncc_threshold : float, default 0.6
        Smallest normalised cross-correlation of a point's patch with its template patch for
        the sample to count as measured (the appearance check).
    mask : {"auto", "polygon", "image"}, default "auto"
        Where to detect: the lower face found automatically (facial landmarks when a landmark
        detector is installed and ``landmarks`` allows it, else the lower part of OpenCV's
        Haar face box), ``polygon``, or ``mask_image``.
    landmarks : {"auto", "on", "off"}, default "auto"
        Use the facial-landmark detector (:mod:`facedyn.tracking.landmarks`) for the mask, for
        registration and as the prior of filled points: when installed ("auto"), always
        ("on": an error names the install command when it is missing), or never.
    face_fraction : tuple of 4 floats, default (0.55, 1.05, 0.15, 0.85)
        Top, bottom, left, right of the Haar mask as fractions of the face box height/width.
    polygon : tuple of (x, y) pairs or None
        Mask outline in px for ``mask="polygon"``.
    mask_image : str or None
        Path of a mask image (nonzero = inside) the size of the frame for ``mask="image"``.
    stabilize : {"similarity", "none"}, default "similarity"
        Remove the per-frame global similarity (head motion) from the points; the similarity
        is fitted to the measured points, weighted towards the points that move least with
        respect to it (the rigid part of the face), and stored.
    refine_every : int, default 1
        Refine against the templates every this many frames (1 = every frame).
    refine_levels : int, default 0
        Pyramid levels of the refinement (it starts at the chained estimate).
    refine_max_shift : float or None
        A refinement that moves a point farther than this (px) from the chained estimate is
        disputed: kept only if its template NCC is higher there by 0.03 (and the move stays
        within half the window); a lost dispute makes the sample filled. None: 0.9 % of the
        face box side (1-4 px).
    max_fill_fraction : float, default 0.5
        A point filled in more than this fraction of its samples is not usable: identification
        drops it (with a message), and it does not count towards ``min_points``.
    cut_fraction : float, default 0.5
        When fewer than this fraction of the points are measured in a frame, the point set is
        registered again into that frame (a jump cut or zoom step); if that fails too, the
        segment ends there (the face turned away or left) and the face is searched for again.
    min_segment : int, default 2
        Segments shorter than this many frames are discarded.
    """

    max_points: int = param(200, ge=3, le=2000)
    min_points: int = param(50, ge=3, le=2000)
    quality_level: float | None = param(None, gt=0, lt=1)
    min_distance: float | None = param(None, ge=1, le=100)
    block_size: int | None = param(None, ge=3, le=31)
    win_size: int | None = param(None, ge=3, le=101)
    refine_win_size: int | None = param(None, ge=3, le=101)
    max_level: int = param(3, ge=0, le=6)
    fb_threshold: float | None = param(None, gt=0, le=20)
    ncc_threshold: float = param(0.6, ge=0, le=1)
    mask: str = param("auto", choices=("auto", "polygon", "image"))
    landmarks: str = param("auto", choices=("auto", "on", "off"))
    face_fraction: tuple[float, float, float, float] = param(
        (0.55, 1.05, 0.15, 0.85), item=Bounds(ge=-1, le=2)
    )
    polygon: tuple[tuple[float, float], ...] | None = param(None, min_len=3)
    mask_image: str | None = None
    stabilize: str = param("similarity", choices=("none", "similarity"))
    refine_every: int = param(1, ge=1, le=10**9)
    refine_levels: int = param(0, ge=0, le=6)
    refine_max_shift: float | None = param(None, gt=0, le=50)
    max_fill_fraction: float = param(0.5, ge=0, le=1)
    cut_fraction: float = param(0.5, ge=0, le=1)
    min_segment: int = param(2, ge=1)

    def __post_init__(self) -> None:
        check_params(self, "tracking")

        def bad(key: str, value: Any, want: str) -> ConfigError:
            return ConfigError(
                f"tracking parameter {key}={value!r} is invalid: {want}; fix it in the "
                f"'tracking' section of the config."
            )

        if self.min_points > self.max_points:
            raise bad(
                "min_points", self.min_points, f"must not exceed max_points={self.max_points}"
            )
        top, bottom, left, right = self.face_fraction
        if not (top < bottom and left < right):
            raise bad("face_fraction", self.face_fraction, "need top < bottom and left < right")
        if self.mask == "polygon" and self.polygon is None:
            raise bad("polygon", self.polygon, "mask: polygon needs at least 3 (x, y) vertices")
        if self.mask == "image" and not self.mask_image:
            raise bad("mask_image", self.mask_image, "mask: image needs a mask_image path")


@dataclass(frozen=True)
class Tracks:
    """Registered trajectories of one clip, in the dataset's point identities.

    Frame ``t`` is frame ``t`` of the video (frames outside every segment are NaN), so the
    sound track stays in sync.

    Attributes
    ----------
    points : ndarray of shape (n_frames, n_points, 2), float32
        ``(x, y)`` px per frame, measured or filled (see ``valid``), NaN outside ``segments``.
        With ``stabilize="similarity"`` the per-frame similarity is removed (the points are in
        reference-frame coordinates).
    fps : float
        Frame rate of the clip.
    frame_size : tuple of int
        ``(width, height)`` of the clip's frames.
    reference_frame : ndarray of shape (H, W, 3), uint8
        The dataset's reference frame: the image the points were detected on.
    reference_points : ndarray of shape (n_points, 2)
        Positions of the points on ``reference_frame``.
    point_ids : ndarray of shape (n_points,), int
        Identity of each point in the dataset's reference point set.
    fb_error : ndarray of shape (n_points,), float32
        Largest forward-backward error (px) of each point over its measured samples.
    mask_polygon : ndarray of shape (n_vertices, 2)
        Outline (px, on ``reference_frame``) of the detection mask.
    stabilization : ndarray of shape (n_frames, 2, 3) or None
        Per-frame similarity ``S_t`` that was removed: raw points of frame ``t`` are
        ``S_t[:, :2] @ p + S_t[:, 2]`` for each stabilised point ``p`` (NaN outside segments).
        None when not stabilised.
    landmarks : ndarray of shape (n_frames, n_landmarks, 2) or None
        Facial landmarks per frame in frame pixels (NaN where none was found); None when no
        landmark detector was used.
    reference_landmarks : ndarray of shape (n_landmarks, 2) or None
        The landmarks of ``reference_frame``.
    stats : dict
        JSON-able statistics: points detected, resolved parameters, segments and cuts, filled
        fraction overall and per point, failures per reason, timing.
    valid : ndarray of shape (n_frames, n_points), bool
        True where the sample was measured (passed every check), False where it was filled
        from its mesh neighbours or lies outside every segment. Default: where finite.
    segments : ndarray of shape (n_segments, 2), int
        ``[start, stop)`` frame ranges in which the face is tracked. Default: the whole clip.
    """

    points: NDArray[np.float32]
    fps: float
    frame_size: tuple[int, int]
    reference_frame: NDArray[np.uint8]
    reference_points: NDArray[np.float64]
    point_ids: NDArray[np.int64]
    fb_error: NDArray[np.float32]
    mask_polygon: NDArray[np.float64]
    stabilization: NDArray[np.float64] | None = None
    landmarks: NDArray[np.float32] | None = None
    reference_landmarks: NDArray[np.float64] | None = None
    stats: dict = field(default_factory=dict)
    valid: NDArray[np.bool_] | None = None
    segments: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        # tracks built by hand (tests, a model's point set): every sample measured, one segment
        t = np.asarray(self.points).shape[0]
        if self.valid is None:
            object.__setattr__(self, "valid", np.isfinite(np.asarray(self.points)).all(axis=2))
        if self.segments is None:
            object.__setattr__(self, "segments", np.array([[0, t]], np.int64))

    @property
    def n_points(self) -> int:
        """Number of points ``l``."""
        return int(self.points.shape[1])

    @property
    def n_frames(self) -> int:
        """Number of frames of the clip."""
        return int(self.points.shape[0])

    @property
    def in_segment(self) -> NDArray[np.bool_]:
        """Boolean (n_frames,): frames inside a segment."""
        inside = np.zeros(self.n_frames, bool)
        for a, b in np.asarray(self.segments, np.int64).reshape(-1, 2):
            inside[a:b] = True
        return inside

    @property
    def fill_fraction(self) -> NDArray[np.float64]:
        """Fraction (n_points,) of each point's in-segment samples that were filled."""
        inside = self.in_segment
        n = int(inside.sum())
        if n == 0:
            return np.ones(self.n_points)
        return 1.0 - self.valid[inside].sum(axis=0) / n

    def usable(self, max_fill_fraction: float | None = None) -> NDArray[np.bool_]:
        """Points filled in at most ``max_fill_fraction`` (default: the tracking parameter)."""
        if max_fill_fraction is None:
            default = TrackingParams.max_fill_fraction
            max_fill_fraction = float(
                self.stats.get("params", {}).get("max_fill_fraction", default)
            )
        return self.fill_fraction <= max_fill_fraction

    def raw_points(self) -> NDArray[np.float64]:
        """Points in frame pixels, shape (n_frames, n_points, 2) (stabilisation put back)."""
        if self.stabilization is None:
            return self.points.astype(np.float64)
        s = self.stabilization
        return np.einsum("tij,tlj->tli", s[:, :, :2], self.points) + s[:, None, :, 2]

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the tracks to ``path`` (.npz) and the stats beside it (.json), atomically."""
        path = Path(path)
        stats_json = json.dumps(self.stats, indent=2, sort_keys=True)
        arrays: dict[str, Any] = {
            "format_version": np.int64(_FORMAT_VERSION),
            "points": self.points,
            "valid": self.valid,
            "segments": np.asarray(self.segments, np.int64).reshape(-1, 2),
            "fps": np.float64(self.fps),
            "frame_size": np.asarray(self.frame_size, np.int64),
            "reference_frame": self.reference_frame,
            "reference_points": self.reference_points,
            "point_ids": self.point_ids,
            "fb_error": self.fb_error,
            "mask_polygon": self.mask_polygon,
            "stats_json": np.asarray(stats_json),
        }
        for key in ("stabilization", "landmarks", "reference_landmarks"):
            if getattr(self, key) is not None:
                arrays[key] = getattr(self, key)
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        with atomic_path(path.with_suffix(".json")) as tmp:
            tmp.write_text(stats_json + "\n")


def load_tracks(path: str | os.PathLike[str]) -> Tracks:
    """Read tracks written by :meth:`Tracks.save`.

    Raises
    ------
    TrackingError
        The file is missing, not an npz, not a facedyn tracks file, or of another format
        version (the message says to track again).
    """
    path = Path(path)
    if not path.is_file():
        raise TrackingError(
            f"tracks file {path} does not exist; run `facedyn track VIDEO --out {path}` first."
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise TrackingError(
            f"{path} is not a readable .npz tracks file ({exc}); delete it and track again."
        ) from exc
    missing = {"points", "fps", "reference_points", "point_ids", "stats_json"} - set(data)
    if missing:
        raise TrackingError(
            f"{path} is not a facedyn tracks file (missing {sorted(missing)}); track again."
        )
    if int(data.get("format_version", 0)) != _FORMAT_VERSION:
        raise TrackingError(
            f"{path} has tracks format version {int(data.get('format_version', 0))}, this "
            f"facedyn reads version {_FORMAT_VERSION}; track the clip again."
        )
    try:
        w, h = (int(v) for v in data["frame_size"])
        points = data["points"].astype(np.float32)
        valid = data["valid"].astype(bool)
        segments = data["segments"].astype(np.int64).reshape(-1, 2)
        if valid.shape != points.shape[:2] or points.ndim != 3 or points.shape[2] != 2:
            raise ValueError(f"points {points.shape} and valid {valid.shape} do not match")
        return Tracks(
            points=points,
            valid=valid,
            segments=segments,
            fps=float(data["fps"]),
            frame_size=(w, h),
            reference_frame=data["reference_frame"],
            reference_points=data["reference_points"],
            point_ids=data["point_ids"].astype(np.int64),
            fb_error=data["fb_error"].astype(np.float32),
            mask_polygon=data["mask_polygon"],
            stabilization=data.get("stabilization"),
            landmarks=data.get("landmarks"),
            reference_landmarks=data.get("reference_landmarks"),
            stats=json.loads(str(data["stats_json"])),
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise TrackingError(f"{path} is an incomplete tracks file ({exc}); track again.") from exc


def _auto(frac_lo_hi: tuple[float, float, float], size: float) -> float:
    frac, lo, hi = frac_lo_hi
    return float(np.clip(frac * size, lo, hi))


def _odd(v: float) -> int:
    k = round(v)
    return k if k % 2 else k + 1


def resolve_params(params: TrackingParams, size: float) -> dict[str, float]:
    """The automatic parameters for a face whose box side is ``size`` px.

    Returns a dict with ``face_size``, ``win_size``, ``refine_win_size``, ``block_size``,
    ``fb_threshold`` and ``refine_max_shift``: the explicit values of ``params`` where given,
    else the face-size rule of each (a fraction of the face box side within bounds in px, the
    ``_AUTO_*`` constants above; :class:`TrackingParams` gives the numbers).
    """
    return {
        "face_size": float(size),
        "win_size": int(params.win_size or _odd(_auto(_AUTO_WIN, size))),
        "refine_win_size": int(params.refine_win_size or _odd(_auto(_AUTO_REFINE_WIN, size))),
        "block_size": int(params.block_size or _odd(_auto(_AUTO_BLOCK, size))),
        "fb_threshold": float(params.fb_threshold or _auto(_AUTO_FB, size)),
        "refine_max_shift": float(params.refine_max_shift or _auto(_AUTO_SHIFT, size)),
    }
