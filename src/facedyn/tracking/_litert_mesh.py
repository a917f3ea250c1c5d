"""The LiteRT engine of :mod:`facedyn.tracking.landmarks`: BlazeFace + the (attention) face mesh.

MediaPipe's face-mesh graph re-implemented in numpy and OpenCV around models run by
``ai-edge-litert`` (Google's TFLite runtime, Apache-2.0, wheels for CPython 3.10-3.14): the
short-range BlazeFace detector ``face_detection_short_range.tflite`` (128x128 input, 896 SSD
anchors), the attention mesh ``face_landmark_with_attention.tflite`` (192x192 input, 468
points with refined lips and eyes plus 10 iris points, and a face-presence score) and the
plain mesh ``face_landmark.tflite`` (468 points, with ``refine=False``). They are the files
of the ``mediapipe`` 0.10.14 wheel (Apache-2.0), extracted at install time by ``make
landmarks-litert`` into :func:`models_dir`.

The attention mesh holds three MediaPipe custom ops that LiteRT does not have
(Landmarks2TransformMatrix, TransformTensorBilinear, TransformLandmarks: the crops of the
lips and eye regions out of a feature map). :class:`SplitModel` cuts the graph at them, runs
the standard-op pieces in LiteRT and the custom ops in numpy, after MediaPipe's reference
CPU kernels (``mediapipe/util/tflite/operations``, Apache-2.0).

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
   in [0, 1]; output points mapped back through the same rotation; the refined lips, eyes and
   irises merged into the mesh as MediaPipe's LandmarksRefinementCalculator does.
4. Video mode: the next frame's region is the same construction from the mesh itself (its
   axis-aligned box, the eye corners 33 and 263 for the rotation); the detector runs again
   when the face-presence score falls below the tracking threshold.

Coordinates inside this module are continuous (pixel ``i`` spans ``[i, i + 1]``) except where
:meth:`Roi.sampling_matrix` says; the results are returned in facedyn's convention (pixel
centres at integers), as the MediaPipe engine returns them (measured: the same points as
MediaPipe's graph to ~0.02 px on single images, see bench/results/landmarks_engines.md).
"""

from __future__ import annotations

import copy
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
ATTENTION_MESH = "face_landmark_with_attention.tflite"
MODELS = (DETECTOR, MESH, ATTENTION_MESH)
N_MESH = 468
N_REFINED = 478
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
        """2x3 map from output pixel indices (size x size) to input pixel indices.

        As MediaPipe's OpenCV image-to-tensor step: the square's corners, in continuous
        coordinates, are mapped onto the output's corners (0 and ``size``) as pixel indices
        (``input_index = centre + R @ (u * side / size - side / 2)``). The models were trained
        through this map, so it is kept although it is off by half a pixel at each end.
        """
        c, s = math.cos(self.angle), math.sin(self.angle)
        a = (self.side / size) * np.array([[c, -s], [s, c]])
        t = np.array([self.cx, self.cy]) - a @ np.full(2, size / 2)
        return np.column_stack([a, t])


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


# ------------------------------------------------------------------ the attention mesh
#: Mesh vertices that the attention mesh's lips, left-eye and right-eye outputs replace, in
#: the order of those outputs (MediaPipe's tensors_to_face_landmarks_with_attention graph);
#: its two iris outputs (5 points each) become vertices 468-472 and 473-477.
REFINED_LIPS = (
    *(61, 146, 91, 181, 84, 17, 314, 405, 321, 375, 291, 185, 40, 39, 37, 0, 267, 269, 270),
    *(409, 78, 95, 88, 178, 87, 14, 317, 402, 318, 324, 308, 191, 80, 81, 82, 13, 312, 311),
    *(310, 415, 76, 77, 90, 180, 85, 16, 315, 404, 320, 307, 306, 184, 74, 73, 72, 11, 302),
    *(303, 304, 408, 62, 96, 89, 179, 86, 15, 316, 403, 319, 325, 292, 183, 42, 41, 38, 12),
    *(268, 271, 272, 407),
)
REFINED_LEFT_EYE = (
    *(33, 7, 163, 144, 145, 153, 154, 155, 133, 246, 161, 160, 159, 158, 157, 173, 130, 25),
    *(110, 24, 23, 22, 26, 112, 243, 247, 30, 29, 27, 28, 56, 190, 226, 31, 228, 229, 230),
    *(231, 232, 233, 244, 113, 225, 224, 223, 222, 221, 189, 35, 124, 46, 53, 52, 65, 143),
    *(111, 117, 118, 119, 120, 121, 128, 245, 156, 70, 63, 105, 66, 107, 55, 193),
)
REFINED_RIGHT_EYE = (
    *(263, 249, 390, 373, 374, 380, 381, 382, 362, 466, 388, 387, 386, 385, 384, 398, 359),
    *(255, 339, 254, 253, 252, 256, 341, 463, 467, 260, 259, 257, 258, 286, 414, 446, 261),
    *(448, 449, 450, 451, 452, 453, 464, 342, 445, 444, 443, 442, 441, 413, 265, 353, 276),
    *(283, 282, 295, 372, 340, 346, 347, 348, 349, 350, 357, 465, 383, 300, 293, 334, 296),
    *(336, 285, 417),
)


def refine(out: dict[str, NDArray]) -> NDArray[np.float32]:
    """The 478 refined points (192-px crop coordinates) from the attention mesh's outputs."""
    pts = np.empty((N_REFINED, 2), np.float32)
    pts[:N_MESH] = out["output_mesh_identity"].reshape(N_MESH, 3)[:, :2]
    pts[list(REFINED_LIPS)] = out["output_lips"].reshape(-1, 2)
    pts[list(REFINED_LEFT_EYE)] = out["output_left_eye"].reshape(-1, 2)
    pts[list(REFINED_RIGHT_EYE)] = out["output_right_eye"].reshape(-1, 2)
    pts[468:473] = out["output_left_iris"].reshape(-1, 2)
    pts[473:478] = out["output_right_iris"].reshape(-1, 2)
    return pts


def _landmarks_to_transform_matrix(lm: NDArray, opt: dict) -> NDArray[np.float32]:
    """MediaPipe's custom op Landmarks2TransformMatrix (v2): the 4x4 map from an
    ``output_width x output_height`` crop to the (rotated, ``scale``-enlarged) box of a subset
    of landmarks, rotated so that the left -> right landmark vector is horizontal."""
    p = lm.reshape(-1, 3)[:, :2].astype(np.float64)
    left, right = p[opt["left_rotation_idx"]], p[opt["right_rotation_idx"]]
    r = opt["target_rotation_radians"] - math.atan2(right[1] - left[1], right[0] - left[0])
    rot = np.array([[math.cos(r), -math.sin(r)], [math.sin(r), math.cos(r)]])
    q = p[list(opt["subset_idxs"])] @ rot.T
    hi, lo = q.max(0), q.min(0)
    centre = rot.T @ ((hi + lo) / 2)
    w, h = opt["output_width"], opt["output_height"]
    sx, sy = opt["scale_x"] * (hi - lo)[0] / w, opt["scale_y"] * (hi - lo)[1] / h
    t = np.eye(4)
    t[:2, :2] = rot.T @ np.diag([sx, sy])
    t[:2, 3] = centre - rot.T @ np.diag([sx, sy]) @ np.array([w / 2, h / 2])
    return t.astype(np.float32)[None]


def _transform_tensor_bilinear(feat: NDArray, mat: NDArray, size: tuple[int, int]) -> NDArray:
    """MediaPipe's custom op TransformTensorBilinear (v2): a ``size`` (h, w) crop of a
    feature map (1, H, W, C) through a 4x4 map of pixel centres, bilinear, zero outside."""
    f = feat[0].astype(np.float64)
    hgt, wid = f.shape[:2]
    m = mat.reshape(4, 4).astype(np.float64)
    yy, xx = np.mgrid[0 : size[0], 0 : size[1]].astype(np.float64) + 0.5  # align corners
    tx = m[0, 0] * xx + m[0, 1] * yy + m[0, 3] - 0.5
    ty = m[1, 0] * xx + m[1, 1] * yy + m[1, 3] - 0.5
    out_of_bounds = (tx < 0) | (tx > wid - 1) | (ty < 0) | (ty > hgt - 1)
    x0, y0 = np.floor(tx).astype(np.intp), np.floor(ty).astype(np.intp)
    pad = np.zeros((hgt + 1, wid + 1, f.shape[2]))
    pad[:hgt, :wid] = f

    def at(y: NDArray, x: NDArray) -> NDArray:
        return pad[np.clip(y, 0, hgt), np.clip(x, 0, wid)]

    ax, ay = (tx - x0)[..., None], (ty - y0)[..., None]
    upper = (1 - ax) * at(y0, x0) + ax * at(y0, x0 + 1)
    lower = (1 - ax) * at(y0 + 1, x0) + ax * at(y0 + 1, x0 + 1)
    out = ay * lower + (1 - ay) * upper
    out[out_of_bounds] = 0.0
    return out.astype(np.float32)[None]


def _transform_landmarks(lm: NDArray, mat: NDArray) -> NDArray[np.float32]:
    """MediaPipe's custom op TransformLandmarks (v2): 2-D points (1, n, 2) through a 4x4 map."""
    m = mat.reshape(4, 4).astype(np.float64)
    p = lm[0].astype(np.float64)
    return (p @ m[:2, :2].T + m[:2, 3]).astype(np.float32)[None]


class SplitModel:
    """A TFLite model with MediaPipe custom ops, run as LiteRT pieces + numpy custom ops.

    The graph is cut at its custom ops (Landmarks2TransformMatrix, TransformTensorBilinear,
    TransformLandmarks): each run of standard ops between them becomes a model of its own
    (same tensors and weights, rebuilt with the flatbuffers schema that ships in
    ai-edge-litert) and the custom ops run in numpy, as in MediaPipe's reference kernels.

    Parameters
    ----------
    path : path-like
        The .tflite file.
    num_threads : int, default 1
    """

    _CUSTOM = ("Landmarks2TransformMatrix", "TransformTensorBilinear", "TransformLandmarks")

    def __init__(self, path: Path, num_threads: int = 1) -> None:
        from ai_edge_litert import schema_py_generated as schema
        from flatbuffers import flexbuffers

        model = schema.ModelT.InitFromObj(schema.Model.GetRootAsModel(Path(path).read_bytes(), 0))
        g = model.subgraphs[0]
        ops = g.operators
        custom = [model.operatorCodes[o.opcodeIndex].customCode for o in ops]
        custom = [None if c is None else c.decode() for c in custom]
        unknown = {c for c in custom if c is not None} - set(self._CUSTOM)
        if unknown:
            raise ValueError(f"{path} has custom ops this engine does not implement: {unknown}")
        ins = [[int(t) for t in o.inputs if t >= 0] for o in ops]
        outs = [[int(t) for t in o.outputs] for o in ops]
        data = [model.buffers[t.buffer].data for t in g.tensors]
        const = {i for i, d in enumerate(data) if d is not None and len(d)}
        # ops on constants only (the weights' DEQUANTIZE) are copied into each piece using them
        derived, producer, used_by = set(const), {}, {}
        for i in range(len(ops)):
            producer.update((t, i) for t in outs[i])
            for t in ins[i]:
                used_by.setdefault(t, set()).add(i)
            if custom[i] is None and all(t in derived for t in ins[i]):
                derived.update(outs[i])
        graph_out = {int(t) for t in g.outputs}
        ready = {int(t) for t in g.inputs} | derived
        todo = [i for i in range(len(ops)) if not set(outs[i]) <= derived]
        self._steps: list[tuple[str, Any]] = []
        while todo:
            piece: list[int] = []
            grew = True
            while grew:  # every standard op whose inputs are ready, until none is left
                grew = False
                for i in todo:
                    if custom[i] is None and i not in piece and all(t in ready for t in ins[i]):
                        piece.append(i)
                        ready.update(outs[i])
                        grew = True
            if piece:
                made = {t for i in piece for t in outs[i]}
                p_in = sorted({t for i in piece for t in ins[i]} - made - derived)
                p_out = sorted(
                    t for t in made if t in graph_out or used_by.get(t, set()) - set(piece)
                )
                keep, stack = set(piece), [t for i in piece for t in ins[i] if t in derived]
                while stack:
                    t = stack.pop()
                    if t not in const and producer[t] not in keep:
                        keep.add(producer[t])
                        stack += ins[producer[t]]
                piece_ops = [ops[i] for i in sorted(keep)]
                self._steps.append(
                    ("lite", self._build(model, piece_ops, p_in, p_out, num_threads))
                )
            customs = [i for i in todo if custom[i] is not None and all(t in ready for t in ins[i])]
            for i in customs:
                if model.operatorCodes[ops[i].opcodeIndex].version != 2:
                    raise ValueError(f"{path}: {custom[i]} is not version 2")
                opts = ops[i].customOptions
                opt = None if opts is None else flexbuffers.Loads(bytes(bytearray(opts)))
                self._steps.append(("custom", (custom[i], ins[i], outs[i], opt)))
                ready.update(outs[i])
            if not piece and not customs:  # pragma: no cover - a malformed graph
                raise ValueError(f"{path}: the graph cannot be ordered")
            done = set(piece) | set(customs)
            todo = [i for i in todo if i not in done]
        self._input = int(g.inputs[0])
        self._outputs = {g.tensors[t].name.decode(): int(t) for t in g.outputs}

    @staticmethod
    def _build(
        model: Any, piece_ops: list, p_in: list[int], p_out: list[int], num_threads: int
    ) -> tuple[Any, list[tuple[int, int]], list[tuple[int, int]]]:
        """An interpreter for some of the model's operators: (interpreter, inputs, outputs)."""
        import flatbuffers
        from ai_edge_litert.interpreter import Interpreter

        g = model.subgraphs[0]
        sg = copy.copy(g)
        sg.operators = piece_ops
        sg.inputs, sg.outputs = np.array(p_in, np.int32), np.array(p_out, np.int32)
        m = copy.copy(model)
        m.subgraphs, m.signatureDefs = [sg], None
        b = flatbuffers.Builder(0)
        b.Finish(m.Pack(b), file_identifier=b"TFL3")
        it = Interpreter(model_content=bytes(b.Output()), num_threads=num_threads)
        it.allocate_tensors()
        index = {d["name"]: d["index"] for d in it.get_input_details()}
        index.update({d["name"]: d["index"] for d in it.get_output_details()})

        def pairs(ts: list[int]) -> list[tuple[int, int]]:
            return [(t, index[g.tensors[t].name.decode()]) for t in ts]

        return it, pairs(p_in), pairs(p_out)

    def __call__(self, x: NDArray[np.float32]) -> dict[str, NDArray]:
        """The model's outputs by tensor name for one input tensor."""
        v: dict[int, NDArray] = {self._input: x}
        for kind, step in self._steps:
            if kind == "lite":
                it, p_in, p_out = step
                for t, k in p_in:
                    it.set_tensor(k, v[t])
                it.invoke()
                for t, k in p_out:
                    v[t] = it.get_tensor(k).copy()
                continue
            name, t_in, t_out, opt = step
            if name == "Landmarks2TransformMatrix":
                v[t_out[0]] = _landmarks_to_transform_matrix(v[t_in[0]], opt)
            elif name == "TransformTensorBilinear":
                size = (opt["output_height"], opt["output_width"])
                v[t_out[0]] = _transform_tensor_bilinear(v[t_in[0]], v[t_in[1]], size)
            else:
                v[t_out[0]] = _transform_landmarks(v[t_in[0]], v[t_in[1]])
        return {name: v[t] for name, t in self._outputs.items()}


# ------------------------------------------------------------------------------ models
class FaceMesh:
    """The detector and a mesh model loaded in LiteRT interpreters (not thread-safe).

    Parameters
    ----------
    attention : bool, default True
        Run the attention mesh (478 points: the 468 with refined lips and eyes, plus the
        irises) through :class:`SplitModel`, else the plain mesh (468 points).
    num_threads : int, default 1
        Threads of each interpreter.
    """

    def __init__(self, attention: bool = True, num_threads: int = 1) -> None:
        from ai_edge_litert.interpreter import Interpreter

        self.attention = attention
        self._det = Interpreter(model_path=str(models_dir() / DETECTOR), num_threads=num_threads)
        self._det.allocate_tensors()
        self._det_in = self._det.get_input_details()[0]["index"]
        outs = {d["name"]: d["index"] for d in self._det.get_output_details()}
        self._det_out = (outs["regressors"], outs["classificators"])
        if attention:
            self._split = SplitModel(models_dir() / ATTENTION_MESH, num_threads)
            return
        self._mesh = Interpreter(model_path=str(models_dir() / MESH), num_threads=num_threads)
        self._mesh.allocate_tensors()
        self._mesh_in = self._mesh.get_input_details()[0]["index"]
        by_size = {int(np.prod(d["shape"])): d["index"] for d in self._mesh.get_output_details()}
        self._mesh_out = (by_size[3 * N_MESH], by_size[1])

    def detect(
        self, rgb: NDArray[np.uint8], min_score: float
    ) -> list[tuple[NDArray[np.float64], float, NDArray[np.float64]]]:
        """BlazeFace detections: (box (x0, y0, x1, y1), score, 6 keypoints), continuous px."""
        h, w = rgb.shape[:2]
        scale = _DET_SIZE / max(h, w)
        pad = (np.array([_DET_SIZE, _DET_SIZE]) - np.array([w, h]) * scale) / 2
        # tensor index u -> input index (u - pad) / scale, as Roi.sampling_matrix (MediaPipe)
        m = np.array([[1 / scale, 0.0, -pad[0] / scale], [0.0, 1 / scale, -pad[1] / scale]])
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
        """The mesh points (facedyn pixels) in a region, and the face-presence score."""
        x = cv2.warpAffine(
            rgb,
            roi.sampling_matrix(_MESH_SIZE),
            (_MESH_SIZE, _MESH_SIZE),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_REPLICATE,
        )
        x = x.astype(np.float32)[None] / np.float32(255.0)
        if self.attention:
            out = self._split(x)
            pts = refine(out)
            flag = out["conv_faceflag"]
        else:
            self._mesh.set_tensor(self._mesh_in, x)
            self._mesh.invoke()
            pts = self._mesh.get_tensor(self._mesh_out[0]).reshape(N_MESH, 3)[:, :2]
            flag = self._mesh.get_tensor(self._mesh_out[1])
        score = float(_sigmoid(flag.astype(np.float64)).item())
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
