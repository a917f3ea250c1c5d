"""The face in a frame and the lower-face mask the points are detected in (paper section 3.1)."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from facedyn.errors import (
    ConfigError,
    NoFaceFoundError,
    TrackingError,
)
from facedyn.tracking.params import TrackingParams

__all__ = [
    "face_size",
    "lower_face_mask",
]


_HAAR = "haarcascade_frontalface_default.xml"


#: The face size of the automatic parameters is the side of the Haar face box. With landmarks
#: it is this many times the brow-to-chin height (Haar side / height on the demo face and 8
#: GRID training clips: 1.21-1.38, median 1.31).
_LANDMARK_SIZE = 1.3


#: The landmark mask: from halfway between the eyes and the nose tip down to the jaw line,
#: widened by this many inter-ocular distances (facedyn.tracking.landmarks.lower_face_polygon).
_MASK_TOP = 0.5


_MASK_MARGIN = 0.0


#: No points within this many face sizes of the inner lip contour.
_MOUTH_BAND = 0.02


#: A face larger than _WORK_FACE px (face-box side) is tracked in frames scaled down so that it
#: is _WORK_FACE px: the automatic parameters were chosen on faces of 142-220 px and stop
#: scaling between 300 and 480 px (their upper bounds), and a close-up, upscaled or 4K face
#: has no texture at their scale (measured: a 963 px face, 35.8 % of samples filled at full
#: size, 3.8 % at 320 px). Points, landmarks and the reference are returned in full-frame px.
_WORK_FACE = 360.0


# --------------------------------------------------------------------------- faces, masks
def _gray(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] != 3):
        raise TrackingError(
            f"expected a uint8 RGB image of shape (H, W, 3), got dtype {img.dtype} shape "
            f"{img.shape}; convert frames with facedyn.io.media.iter_frames."
        )
    return img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)


def _polygon_mask(polygon: NDArray[np.float64], shape: tuple[int, int]) -> NDArray[np.bool_]:
    mask = np.zeros(shape, np.uint8)
    cv2.fillPoly(mask, [np.round(polygon).astype(np.int32).reshape(-1, 1, 2)], 1)
    return mask.astype(bool)


def _work_scale(face_size: float) -> float:
    """Scale of the frames the tracker works on for a face of ``face_size`` px (<= 1)."""
    return min(1.0, _WORK_FACE / face_size) if face_size > 0 else 1.0


def _rescale(frame: NDArray[np.uint8], scale: float) -> NDArray[np.uint8]:
    if scale == 1.0:
        return frame
    h, w = frame.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return cv2.resize(frame, size, interpolation=cv2.INTER_AREA)


def _points_box(
    pts: NDArray[np.float32], margin: float = 0.25
) -> tuple[float, float, float, float]:
    """Box (x, y, w, h) around points, widened by ``margin`` of its size on each side."""
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    size = np.maximum(hi - lo, 1.0)
    lo, size = lo - margin * size, size * (1 + 2 * margin)
    return float(lo[0]), float(lo[1]), float(size[0]), float(size[1])


_CASCADE: list[cv2.CascadeClassifier] = []


def _haar_face(gray: NDArray[np.uint8]) -> tuple[float, float, float, float] | None:
    """Largest Haar frontal face (x, y, w, h) in px, or None (large frames are searched at
    640 px on their longer side, which is plenty for a face that fills an eighth of it)."""
    if not _CASCADE:
        _CASCADE.append(cv2.CascadeClassifier(os.path.join(cv2.data.haarcascades, _HAAR)))
    h, w = gray.shape
    scale = min(1.0, 640.0 / max(h, w))
    small = gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale)
    side = max(24, min(small.shape) // 8)
    faces = _CASCADE[0].detectMultiScale(
        cv2.equalizeHist(small), scaleFactor=1.1, minNeighbors=5, minSize=(side, side)
    )
    if len(faces) == 0:
        return None
    x, y, fw, fh = (float(v) / scale for v in max(faces, key=lambda f: int(f[2]) * int(f[3])))
    return x, y, fw, fh


def _landmark_backend(params: TrackingParams):
    """The landmark module when ``params.landmarks`` asks for it and it is installed."""
    if params.landmarks == "off":
        return None
    try:
        from facedyn.tracking import landmarks
    except ImportError:  # pragma: no cover - the module ships with facedyn
        landmarks = None
    if landmarks is not None and landmarks.available():
        return landmarks
    if params.landmarks == "on":
        from facedyn.errors import ConfigError as _CE

        hint = landmarks.install_hint() if landmarks is not None else "pip install facedyn"
        raise _CE(
            f"tracking.landmarks is 'on' but no facial-landmark detector is installed; "
            f"install it ({hint}) or set landmarks: auto."
        )
    return None


@dataclass(frozen=True)
class _Face:
    """A face found on one frame: its box, its size and (optionally) its landmarks."""

    box: tuple[float, float, float, float]
    size: float
    landmarks: NDArray[np.float64] | None = None
    lower_face: NDArray[np.float64] | None = None
    inner_mouth: NDArray[np.float64] | None = None
    anchors: NDArray[np.float64] | None = None


def _find_face(
    image: NDArray[np.uint8], params: TrackingParams, backend, tracker=None
) -> _Face | None:
    """The largest face on ``image``: landmarks when ``backend`` (through ``tracker``, the
    backend's video-mode :class:`~facedyn.tracking.landmarks.LandmarkTracker`, when given), else the
    Haar cascade. The face size is in Haar-box units either way (see _LANDMARK_SIZE)."""
    if backend is not None:
        rgb = image if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2RGB)
        lm = tracker.update(rgb) if tracker is not None else backend.detect_landmarks(rgb)
        if lm is None:
            return None
        return _Face(
            box=tuple(float(v) for v in lm.box),
            size=_LANDMARK_SIZE * float(backend.face_size(lm).height),
            landmarks=np.asarray(lm.points, np.float64),
            lower_face=np.asarray(
                backend.lower_face_polygon(lm, top=_MASK_TOP, margin=_MASK_MARGIN), np.float64
            ),
            inner_mouth=np.asarray(lm.group("inner_lip"), np.float64),
            # the dense face mesh (478 vertices) when the backend has one: its map follows
            # the cheeks under a head turn, where the 68 points' jaw line slides
            anchors=np.asarray(lm.mesh if lm.mesh is not None else lm.points, np.float64),
        )
    box = _haar_face(_gray(image))
    if box is None:
        return None
    return _Face(box=box, size=float(max(box[2], box[3])))


def face_size(image: NDArray[np.uint8], params: TrackingParams = TrackingParams()) -> float:
    """Side in px of the face box found on ``image`` (the scale of the automatic parameters).

    Raises
    ------
    NoFaceFoundError
        No face was found.
    """
    face = _find_face(image, params, _landmark_backend(params))
    if face is None:
        h, w = _gray(image).shape
        raise NoFaceFoundError(f"no face found on the {w}x{h} image.")
    return face.size


def _mask_from_face(
    face: _Face | None, shape: tuple[int, int], params: TrackingParams
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    h, w = shape
    if params.mask == "auto":
        if face is None:
            raise NoFaceFoundError(
                f"no face found on the {w}x{h} reference frame; give the mask yourself: set "
                f"`mask: polygon` with `polygon: [[x, y], ...]` (lower-face outline in px) or "
                f"`mask: image` with `mask_image: PATH` in the tracking config."
            )
        if face.lower_face is not None:
            polygon = face.lower_face
        else:
            x, y, fw, fh = face.box
            top, bottom, left, right = params.face_fraction
            x0, x1 = np.clip([x + left * fw, x + right * fw], 0, w - 1)
            y0, y1 = np.clip([y + top * fh, y + bottom * fh], 0, h - 1)
            polygon = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], np.float64)
        mask = _polygon_mask(polygon, (h, w))
        if face.inner_mouth is not None and face.inner_mouth.shape[0] >= 3:
            # the inside of an open mouth (teeth, tongue) is not face surface, and the line
            # where the lips meet is an occluding edge that splits in two as they part (a
            # point there follows an edge, not the skin): no points within _MOUTH_BAND face
            # sizes of the inner lip contour
            inner = _polygon_mask(face.inner_mouth, (h, w)).astype(np.uint8)
            cv2.polylines(inner, [np.round(face.inner_mouth).astype(np.int32)], True, 1, 1)
            r = round(_MOUTH_BAND * face.size)
            if r > 0:
                disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
                inner = cv2.dilate(inner, disk)
            mask &= ~inner.astype(bool)
    elif params.mask == "polygon":
        polygon = np.asarray(params.polygon, np.float64).reshape(-1, 2)
        mask = _polygon_mask(polygon, (h, w))
    else:
        src = Path(str(params.mask_image))
        img = cv2.imread(str(src), cv2.IMREAD_GRAYSCALE) if src.is_file() else None
        if img is None:
            raise ConfigError(
                f"mask_image {src} does not exist or is not an image; give a PNG the size of "
                f"the frame ({w}x{h}) that is nonzero on the lower face."
            )
        if img.shape != (h, w):
            raise ConfigError(
                f"mask_image {src} is {img.shape[1]}x{img.shape[0]} but the frame is {w}x{h}; "
                f"draw the mask on the reference frame itself."
            )
        mask = img > 0
        contours, _ = cv2.findContours(
            mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE
        )
        polygon = (
            max(contours, key=cv2.contourArea).reshape(-1, 2).astype(np.float64)
            if contours
            else np.zeros((0, 2))
        )
    if not mask.any():
        raise ConfigError(
            f"the tracking mask ({params.mask}) covers no pixel of the {w}x{h} reference frame; "
            f"check the polygon / mask_image coordinates (x, y px, origin top-left)."
        )
    return mask, polygon


def lower_face_mask(
    image: NDArray[np.uint8], params: TrackingParams = TrackingParams()
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Mask of the lower face on ``image``.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3), uint8
        RGB frame (a 2-D gray image is accepted too).
    params : TrackingParams
        ``mask`` chooses the source: ``"auto"`` outlines the lower face from the facial
        landmarks (nose to chin, jaw line; the inside of an open mouth excluded) when a
        landmark detector is used, else keeps the part ``face_fraction`` of the largest box of
        OpenCV's Haar frontal-face cascade; ``"polygon"`` uses ``polygon``; ``"image"`` reads
        ``mask_image`` (nonzero = inside).

    Returns
    -------
    mask : ndarray of shape (H, W), bool
    polygon : ndarray of shape (n_vertices, 2)
        Outline of the mask (x, y px).

    Raises
    ------
    NoFaceFoundError
        ``mask="auto"`` and no face was found (the message suggests ``mask: polygon``).
    ConfigError
        The mask image is missing, unreadable, of the wrong size, or empty; or the polygon
        covers no pixel.
    """
    gray = _gray(image)
    face = None
    if params.mask == "auto":
        rgb = image if np.asarray(image).ndim == 3 else cv2.cvtColor(gray, cv2.COLOR_GRAY2RGB)
        face = _find_face(rgb, params, _landmark_backend(params))
    return _mask_from_face(face, gray.shape, params)
