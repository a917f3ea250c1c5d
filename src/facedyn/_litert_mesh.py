"""The LiteRT engine of :mod:`facedyn.landmarks`: BlazeFace + the 468-point face mesh.

MediaPipe's face-mesh graph re-implemented in numpy and OpenCV around two models run by
``ai-edge-litert`` (Google's TFLite runtime, Apache-2.0, wheels for CPython 3.10-3.14): the
short-range BlazeFace detector ``face_detection_short_range.tflite`` (128x128 input, 896 SSD
anchors) and the plain face mesh ``face_landmark.tflite`` (192x192 input, 468 points and a
face-presence score). Both are the files of the ``mediapipe`` 0.10.14 wheel (Apache-2.0),
extracted at install time by ``make landmarks-litert`` into :func:`models_dir`. The attention
mesh (``face_landmark_with_attention.tflite``) needs MediaPipe's custom op
``Landmarks2TransformMatrix``, which LiteRT cannot resolve, so this engine has no refined lips
or irises.

The graph's steps, with the options of MediaPipe 0.10.14's ``face_detection_short_range`` and
``face_landmark_front_cpu`` graphs:

1. Detector input: the whole image letterboxed (aspect kept, zero border) to 128x128, values in
   [-1, 1]. Anchors: SSD, 4 layers of strides 8, 16, 16, 16, one aspect ratio plus the
   interpolated scale, fixed size (2 anchors per cell on the 16x16 grid, 6 on the 8x8 grid).
   Boxes and 6 keypoints decoded as offsets / 128 from the anchor centres, scores by a sigmoid
   of the clipped logit, then weighted non-maximum suppression (IoU > 0.3 merged, weights =
   scores).
2. Region of a detection: its box centre, a square 1.5 times its longer side, rotated so the
   eye keypoints (0, 1) lie on a horizontal line.
3. Mesh input: that rotated square resampled to 192x192 (bilinear, border replicated), values
   in [0, 1]; output points mapped back through the same rotation.
4. Video mode: the next frame's region is the same construction from the mesh itself (its
   axis-aligned box, the eye corners 33 and 263 for the rotation); the detector runs again
   when the face-presence score falls below the tracking threshold.

Coordinates inside this module are continuous (pixel ``i`` spans ``[i, i + 1]``); the
results are returned in facedyn's convention (pixel centres at integers), as the MediaPipe
engine returns them.
"""

from __future__ import annotations

import importlib.util
import math
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

DETECTOR = "face_detection_short_range.tflite"
MESH = "face_landmark.tflite"
MODELS = (DETECTOR, MESH)
N_MESH = 468
_DET_SIZE = 128
_MESH_SIZE = 192
_NMS_IOU = 0.3
_ROI_SCALE = 1.5
_EYES_MESH = (33, 263)  # outer eye corners (image left, image right)


def models_dir() -> Path:
    """Folder the model files are read from: ``<sys.prefix>/share/facedyn/models``.

    ``make landmarks-litert`` (and ``make install`` on CPython >= 3.13) extracts them there
    from the mediapipe 0.10.14 wheel, checked against its SHA-256.
    """
    return Path(sys.prefix) / "share" / "facedyn" / "models"


def missing() -> str | None:
    """What is missing for this engine (None when it can run)."""
    if importlib.util.find_spec("ai_edge_litert") is None:
        return "the ai-edge-litert runtime is not installed"
    absent = [m for m in MODELS if not (models_dir() / m).is_file()]
    if absent:
        return f"{models_dir()} has no {absent[0]}"
    return None


# ------------------------------------------------------------------------------ anchors
def ssd_anchors(
    size: int = _DET_SIZE, strides: tuple[int, ...] = (8, 16, 16, 16)
) -> NDArray[np.float64]:
    """Anchor centres of BlazeFace short range, ndarray of shape (896, 2), normalised (x, y).

    MediaPipe's ``SsdAnchorsCalculator`` with ``fixed_anchor_size``: consecutive layers of the
    same stride share one grid, each contributing 2 anchors per cell (aspect ratio 1 and the
    interpolated scale), ordered by row, column, anchor.
    """
    out = []
    layer = 0
    while layer < len(strides):
        stride, n = strides[layer], 0
        while layer < len(strides) and strides[layer] == stride:
            n += 2
            layer += 1
        cells = math.ceil(size / stride)
        y, x = np.mgrid[0:cells, 0:cells]
        centres = np.column_stack([(x.ravel() + 0.5) / cells, (y.ravel() + 0.5) / cells])
        out.append(np.repeat(centres, n, axis=0))
    return np.concatenate(out)


_ANCHORS = ssd_anchors()


def _sigmoid(x: NDArray) -> NDArray:
    return 1.0 / (1.0 + np.exp(-np.clip(x, -100.0, 100.0)))


def weighted_nms(
    boxes: NDArray[np.float64], scores: NDArray[np.float64], keypoints: NDArray[np.float64]
) -> list[tuple[NDArray[np.float64], float, NDArray[np.float64]]]:
    """MediaPipe's weighted non-maximum suppression.

    Parameters
    ----------
    boxes : ndarray of shape (n, 4)
        ``(x0, y0, x1, y1)``.
    scores : ndarray of shape (n,)
    keypoints : ndarray of shape (n, k, 2)

    Returns
    -------
    list of (box, score, keypoints)
        Best first: each the score-weighted mean of the boxes (and keypoints) whose IoU with
        the best remaining box exceeds 0.3, with that best box's score.
    """
    order = list(np.argsort(-scores, kind="stable"))
    area = np.prod(np.maximum(boxes[:, 2:] - boxes[:, :2], 0.0), axis=1)
    out = []
    while order:
        top = order[0]
        rest = np.array(order)
        lo = np.maximum(boxes[rest, :2], boxes[top, :2])
        hi = np.minimum(boxes[rest, 2:], boxes[top, 2:])
        inter = np.prod(np.maximum(hi - lo, 0.0), axis=1)
        iou = inter / np.maximum(area[rest] + area[top] - inter, 1e-12)
        merge = rest[iou > _NMS_IOU]
        if merge.size == 0:
            merge = np.array([top])
        w = scores[merge] / scores[merge].sum()
        box = np.tensordot(w, boxes[merge], axes=1)
        kp = np.tensordot(w, keypoints[merge], axes=1)
        out.append((box, float(scores[top]), kp))
        order = [int(i) for i in rest[iou <= _NMS_IOU] if i != top]
    return out


# ------------------------------------------------------------------------------ regions
@dataclass(frozen=True)
class Roi:
    """A rotated square in continuous image coordinates: centre, side (px), angle (rad)."""

    cx: float
    cy: float
    side: float
    angle: float

    def to_image(self, n: NDArray[np.float64]) -> NDArray[np.float64]:
        """Points normalised to the square ([0, 1]^2, unrotated) -> continuous image px."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        d = (np.asarray(n, float) - 0.5) * self.side
        return np.column_stack(
            [self.cx + c * d[:, 0] - s * d[:, 1], self.cy + s * d[:, 0] + c * d[:, 1]]
        )

    def sampling_matrix(self, size: int) -> NDArray[np.float64]:
        """2x3 map from output pixel indices (size x size) to input pixel indices."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        k = self.side / size
        # input_index = centre + R @ ((u + 0.5) * k - side / 2) - 0.5
        a = k * np.array([[c, -s], [s, c]])
        t = np.array([self.cx, self.cy]) + a @ np.array([0.5, 0.5]) - a @ np.full(2, size / 2)
        return np.column_stack([a, t - 0.5])


def _angle(start: NDArray, end: NDArray) -> float:
    """Rotation that brings the vector start -> end onto the +x axis (MediaPipe's sign)."""
    a = -math.atan2(-(float(end[1]) - float(start[1])), float(end[0]) - float(start[0]))
    return (a + math.pi) % (2 * math.pi) - math.pi


def roi_from_box(box: NDArray, start: NDArray, end: NDArray) -> Roi:
    """Square of 1.5 times the longer side of an axis-aligned box, rotated by the eye line."""
    w, h = box[2] - box[0], box[3] - box[1]
    return Roi(
        float(box[0] + w / 2),
        float(box[1] + h / 2),
        float(_ROI_SCALE * max(w, h)),
        _angle(start, end),
    )


def roi_from_mesh(mesh: NDArray[np.float64]) -> Roi:
    """Next frame's region from a mesh in facedyn pixels (MediaPipe's landmarks-to-ROI)."""
    p = mesh + 0.5
    box = np.concatenate([p.min(0), p.max(0)])
    return roi_from_box(box, p[_EYES_MESH[0]], p[_EYES_MESH[1]])


# ------------------------------------------------------------------------------ models
class FaceMesh:
    """The two models loaded in LiteRT interpreters (not thread-safe).

    Parameters
    ----------
    num_threads : int, default 1
        Threads of each interpreter.
    """

    def __init__(self, num_threads: int = 1) -> None:
        from ai_edge_litert.interpreter import Interpreter

        def load(name: str) -> tuple[Any, int, list[int]]:
            it = Interpreter(model_path=str(models_dir() / name), num_threads=num_threads)
            it.allocate_tensors()
            outs = {d["name"]: d["index"] for d in it.get_output_details()}
            return it, it.get_input_details()[0]["index"], list(outs.values())

        self._det, self._det_in, _ = load(DETECTOR)
        outs = {d["name"]: d["index"] for d in self._det.get_output_details()}
        self._det_out = (outs["regressors"], outs["classificators"])
        self._mesh, self._mesh_in, _ = load(MESH)
        by_size = {int(np.prod(d["shape"])): d["index"] for d in self._mesh.get_output_details()}
        self._mesh_out = (by_size[3 * N_MESH], by_size[1])

    def detect(
        self, rgb: NDArray[np.uint8], min_score: float
    ) -> list[tuple[NDArray[np.float64], float, NDArray[np.float64]]]:
        """BlazeFace detections: (box (x0, y0, x1, y1), score, 6 keypoints), continuous px."""
        h, w = rgb.shape[:2]
        scale = _DET_SIZE / max(h, w)
        pad = (np.array([_DET_SIZE, _DET_SIZE]) - np.array([w, h]) * scale) / 2
        # tensor index u -> input index: (u + 0.5 - pad) / scale - 0.5
        m = np.array(
            [
                [1 / scale, 0.0, (0.5 - pad[0]) / scale - 0.5],
                [0.0, 1 / scale, (0.5 - pad[1]) / scale - 0.5],
            ]
        )
        x = cv2.warpAffine(
            rgb,
            m,
            (_DET_SIZE, _DET_SIZE),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=(0, 0, 0),
        )
        x = x.astype(np.float32)[None] / np.float32(127.5) - np.float32(1.0)
        self._det.set_tensor(self._det_in, x)
        self._det.invoke()
        raw = self._det.get_tensor(self._det_out[0])[0].astype(np.float64)
        scores = _sigmoid(self._det.get_tensor(self._det_out[1])[0, :, 0].astype(np.float64))
        keep = scores >= min_score
        if not keep.any():
            return []
        raw, scores, anchors = raw[keep], scores[keep], _ANCHORS[keep]
        centre = raw[:, :2] / _DET_SIZE + anchors
        half = raw[:, 2:4] / _DET_SIZE / 2
        kp = raw[:, 4:16].reshape(-1, 6, 2) / _DET_SIZE + anchors[:, None, :]

        def to_image(t: NDArray) -> NDArray:  # normalised tensor -> continuous image px
            return (t * _DET_SIZE - pad) / scale

        boxes = np.concatenate([to_image(centre - half), to_image(centre + half)], axis=1)
        return [(b, s, k) for b, s, k in weighted_nms(boxes, scores, to_image(kp))]

    def mesh(self, rgb: NDArray[np.uint8], roi: Roi) -> tuple[NDArray[np.float64], float]:
        """The 468 mesh points (facedyn pixels) in a region, and the face-presence score."""
        x = cv2.warpAffine(
            rgb,
            roi.sampling_matrix(_MESH_SIZE),
            (_MESH_SIZE, _MESH_SIZE),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        self._mesh.set_tensor(self._mesh_in, x.astype(np.float32)[None] / np.float32(255.0))
        self._mesh.invoke()
        pts = self._mesh.get_tensor(self._mesh_out[0]).reshape(N_MESH, 3)[:, :2]
        score = float(_sigmoid(self._mesh.get_tensor(self._mesh_out[1]).astype(np.float64)).item())
        return roi.to_image(pts.astype(np.float64) / _MESH_SIZE) - 0.5, score

    def faces(
        self, rgb: NDArray[np.uint8], min_detection: float, min_presence: float, max_faces: int
    ) -> tuple[list[NDArray[np.float64]], list[tuple[NDArray[np.float64], float]]]:
        """Detect, then fit the mesh of each detection (static mode).

        Returns
        -------
        meshes : list of ndarray of shape (468, 2)
            Meshes whose face-presence score reaches ``min_presence``.
        detections : list of (box (x0, y0, x1, y1), score)
            In facedyn pixels, up to ``max_faces``.
        """
        dets = self.detect(rgb, min_detection)[:max_faces]
        meshes = []
        for box, _, kp in dets:
            mesh, presence = self.mesh(rgb, roi_from_box(box, kp[0], kp[1]))
            if presence >= min_presence:
                meshes.append(mesh)
        return meshes, [(box - 0.5, score) for box, score, _ in dets]


class VideoMesh:
    """MediaPipe's video mode on one face: the region carried from the previous mesh.

    Parameters
    ----------
    model : FaceMesh
    min_detection, min_presence : float
        Detector score threshold; face-presence score below which the face is detected again.
    """

    def __init__(self, model: FaceMesh, min_detection: float, min_presence: float) -> None:
        self.model = model
        self.min_detection = min_detection
        self.min_presence = min_presence
        self._roi: Roi | None = None

    def process(
        self, rgb: NDArray[np.uint8]
    ) -> tuple[list[NDArray[np.float64]], list[tuple[NDArray[np.float64], float]]]:
        """(meshes, detections) of the next frame, as :meth:`FaceMesh.faces`.

        ``detections`` is empty on a frame where the face was tracked without the detector.
        """
        if self._roi is not None:
            mesh, presence = self.model.mesh(rgb, self._roi)
            if presence >= self.min_presence:
                self._roi = roi_from_mesh(mesh)
                return [mesh], []
            self._roi = None
        meshes, dets = self.model.faces(rgb, self.min_detection, self.min_presence, 1)
        if meshes:
            self._roi = roi_from_mesh(meshes[0])
        return meshes, dets

    def close(self) -> None:
        """Forget the face (the next frame runs the detector)."""
        self._roi = None
