"""Facial landmarks: 68 points per face that anchor and check the point tracker.

The detector is the face mesh of Google's MediaPipe 0.10.14 (BlazeFace short-range face
detector + the attention face-mesh model, 478 points with refined lips, eyes and irises),
chosen over dlib's 68-point shape predictor by measurement (``bench/landmarks.py``, table in
``bench/results/landmarks.md``): on open mouths the mesh follows the inner lip edge where
dlib's inner-lip points sit on the teeth, on closed mouths it gives an opening near 0 where
dlib gives ~0.1 of the inter-ocular distance, and it is sub-pixel. The model files
(``face_landmark_with_attention.tflite``, ``face_detection_short_range.tflite``) ship inside
the ``mediapipe`` 0.10.14 wheel on PyPI; later releases ship none. Nothing is downloaded at run
time.

**Optional, two engines.** The same API runs on either of two engines, chosen by
:func:`engine_name` (``LandmarkParams.engine``, or the environment variable
``FACEDYN_LANDMARKS_ENGINE`` when that is ``"auto"``); :func:`engine` names the one that runs:

- ``"mediapipe"`` (``"mediapipe-0.10.14-attention-mesh"``, or ``-face-mesh`` with
  ``refine=False``): MediaPipe's own graph. 0.10.14 has wheels only for CPython 3.8-3.12,
  needs ``protobuf<5``, and declares requirements facedyn does not need (jax, jaxlib,
  sounddevice, and opencv-contrib-python, which would clash with the headless OpenCV facedyn
  uses). So it is the extra ``facedyn[landmarks]``, installed without those by ``make
  landmarks-install`` from ``requirements-landmarks.lock`` (``make install`` brings it on
  CPython <= 3.12).
- ``"litert"`` (``"litert-attention-mesh"``, or ``-face-mesh`` with ``refine=False``;
  :mod:`facedyn.tracking._litert_mesh`): the same BlazeFace and face-mesh models run by Google's
  ``ai-edge-litert`` runtime (Apache-2.0; wheels for CPython 3.10-3.14), with MediaPipe's
  anchors, box decoding, weighted non-maximum suppression, region tracking and the attention
  mesh's three custom ops written here in numpy. ``make landmarks-litert`` (and ``make
  install`` on CPython >= 3.13) installs the runtime from
  ``requirements-landmarks-litert.lock`` and extracts the three model files from the mediapipe
  0.10.14 wheel (fetched at install time, checked against its SHA-256) into
  ``<sys.prefix>/share/facedyn/models`` (:func:`facedyn.tracking._litert_mesh.models_dir`), where
  they
  are found without configuration. Its points and lip openings against the MediaPipe engine
  are in ``bench/results/landmarks_engines.md``.

``"auto"`` takes mediapipe when it is installed with its models, else litert when the runtime
and the model files are there. MediaPipe (its wheel's LICENSE covers the model files),
ai-edge-litert and flatbuffers are all Apache-2.0 (compatible with facedyn's MIT); the
numpy custom ops follow MediaPipe's Apache-2.0 reference kernels. :func:`available` says
whether an engine is installed; the rest of facedyn works without one, and the geometry here
(:func:`lower_face_polygon`, :func:`face_size`, the lip openings and
:func:`piecewise_affine_map`) needs only numpy and scipy and works on any 68-point set.

Points are ``(x, y)`` in pixels, origin at the top-left corner, pixel centres at integer
coordinates (OpenCV's convention, as in facedyn.tracking), in the 68-point order of iBUG 300-W
(the mesh vertices chosen for each are :data:`MESH_TO_68`):

====================  =========  ===========================================
group                 indices    what
====================  =========  ===========================================
``jaw``               0-16       face contour, image left to image right
``right_brow``        17-21      the subject's right brow (image left)
``left_brow``         22-26      the subject's left brow (image right)
``nose``              27-35      ridge 27-30 (30 = tip), nostril base 31-35
``right_eye``         36-41      the subject's right eye (image left)
``left_eye``          42-47      the subject's left eye (image right)
``outer_lip``         48-59      corner 48, upper lip 49-53, corner 54, lower 55-59
``inner_lip``         60-67      corner 60, upper 61-63, corner 64, lower 65-67
====================  =========  ===========================================

References
----------
Y. Kartynnik, A. Ablavatski, I. Grishchenko, M. Grundmann, "Real-time facial surface geometry
from monocular video on mobile GPUs", CVPR Workshops 2019 (the face mesh). I. Grishchenko et
al., "Attention mesh: high-fidelity face mesh prediction in real-time", CVPR Workshops 2020
(the refined lips and eyes). V. Bazarevsky et al., "BlazeFace: sub-millisecond neural face
detection on mobile GPUs", CVPR Workshops 2019. C. Sagonas et al., "300 Faces in-the-Wild
Challenge", ICCV Workshops 2013 (the 68-point layout).
"""

from __future__ import annotations

import contextlib
import functools
import importlib.metadata
import importlib.util
import os
import re
import sys
import tempfile
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from facedyn._validation import as_array
from facedyn.errors import LandmarkBackendMissingError, LandmarkInputError
from facedyn.render import warp as _warp
from facedyn.render.warp import PiecewiseAffineMap
from facedyn.tracking import _litert_mesh

__all__ = [
    "ENGINES",
    "ENGINE_ENV",
    "GROUPS",
    "INSTALL_HINT",
    "LITERT_INSTALL_HINT",
    "MESH_TO_68",
    "N_LANDMARKS",
    "FaceSize",
    "LandmarkParams",
    "LandmarkTracker",
    "Landmarks",
    "PiecewiseAffineMap",
    "available",
    "detect_landmarks",
    "engine",
    "engine_name",
    "face_size",
    "inner_lip_opening",
    "install_hint",
    "lower_face_polygon",
    "outer_lip_opening",
    "piecewise_affine_map",
    "track_landmarks",
]

N_LANDMARKS = 68
N_MESH = 478

#: Named index groups of the 68-point (iBUG 300-W) layout; see the module docstring.
GROUPS: Mapping[str, tuple[int, ...]] = MappingProxyType(
    {
        "jaw": tuple(range(0, 17)),
        "right_brow": tuple(range(17, 22)),
        "left_brow": tuple(range(22, 27)),
        "nose": tuple(range(27, 36)),
        "right_eye": tuple(range(36, 42)),
        "left_eye": tuple(range(42, 48)),
        "outer_lip": tuple(range(48, 60)),
        "inner_lip": tuple(range(60, 68)),
    }
)
#: Face-mesh vertex of each of the 68 points, from the mesh's own contours
#: (``mediapipe.python.solutions.face_mesh_connections``): the face oval sampled evenly from
#: the ear (127) to the chin (152) and on to the other ear (356); brows along their upper
#: edge; the nose ridge from the bridge (168) to the tip (1) and the nostril base; eye corners
#: and the vertices at 1/3 and 2/3 of each lid; lip corners and the vertices the 68-point
#: layout puts on each lip, on the outer (FACEMESH_LIPS 61..291) and inner (78..308) contours.
MESH_TO_68: NDArray[np.intp] = np.concatenate(
    [
        [127, 234, 132, 58, 136, 150, 149, 148, 152, 377, 378, 379, 365, 288, 361, 454, 356],
        [70, 63, 105, 66, 107, 336, 296, 334, 293, 300],  # brows
        [168, 197, 5, 1, 98, 97, 2, 326, 327],  # nose ridge, tip (1), nostril base
        [33, 160, 158, 133, 153, 144, 362, 385, 387, 263, 373, 380],  # eyes
        [61, 40, 37, 0, 267, 270, 291, 321, 314, 17, 84, 91],  # outer lip
        [78, 81, 13, 311, 308, 402, 14, 178],  # inner lip
    ]
).astype(np.intp)
MESH_TO_68.setflags(write=False)
NOSE_TIP = 30
CHIN = 8
# Upper / lower partners, paired left to right (61-67, 62-66, 63-65 and 50-58, 51-57, 52-56).
_INNER_PAIRS = (np.array([61, 62, 63]), np.array([67, 66, 65]))
_OUTER_PAIRS = (np.array([50, 51, 52]), np.array([58, 57, 56]))

_MODELS = (
    "modules/face_landmark/face_landmark_with_attention.tflite",
    "modules/face_landmark/face_landmark.tflite",
    "modules/face_detection/face_detection_short_range.tflite",
)
INSTALL_HINT = (
    "install the optional landmark detector with `make landmarks-install` (on CPython <= 3.12 "
    "mediapipe 0.10.14, the last release whose wheel holds the face-mesh models, pinned in "
    "requirements-landmarks.lock and installed without its unneeded requirements; on CPython "
    ">= 3.13 the litert engine, as `make landmarks-litert`)"
)
LITERT_INSTALL_HINT = (
    "install it with `make landmarks-litert` (ai-edge-litert pinned in "
    "requirements-landmarks-litert.lock, and the model files extracted from the mediapipe "
    "0.10.14 wheel into <sys.prefix>/share/facedyn/models)"
)
#: Engines :attr:`LandmarkParams.engine` can force ("auto" picks the first installed).
ENGINES = ("mediapipe", "litert")
#: Environment variable that forces an engine when ``LandmarkParams.engine`` is "auto".
ENGINE_ENV = "FACEDYN_LANDMARKS_ENGINE"
# The one warning MediaPipe 0.10.14 raises on every frame with protobuf 4.25 (its own use of a
# deprecated protobuf call); silenced around its calls only.
_MP_WARNING = r"SymbolDatabase\.GetPrototype\(\) is deprecated"
# What the engines' native libraries (TensorFlow Lite, absl logging) print on the process's
# stderr when a graph or an interpreter opens: TFLite's "INFO: Created TensorFlow Lite XNNPACK
# delegate for CPU.", absl's "WARNING: All log messages before absl::InitializeLog() is
# called are written to STDERR" and its info and warning lines ("W0000 00:00:1798049417.194319
# 5496 inference_feedback_manager.cc:114] Feedback manager requires ..."). No environment
# variable reaches them (GLOG_minloglevel and TF_CPP_MIN_LOG_LEVEL are read by neither
# library), so stderr is filtered around those calls (_native_log_filtered). Their error and
# fatal lines (``E``/``F``, "ERROR:") are passed on.
_NATIVE_NOISE = re.compile(
    rb"^(INFO: |WARNING: All log messages before absl::InitializeLog\(\)"
    rb"|[IW]\d{4} \d\d:\d\d:[\d.]+ +\d+ [\w.+-]+:\d+\] )"
)
# A face the detector finds only in a window (smaller than ~1/7 of the longer image side) is
# followed in a window of _CROP times its box until its box reaches _LARGE of that side.
_LARGE = 0.2
_CROP = 3.0


# ------------------------------------------------------------------------------ results
_FIX_68 = "give the 68 finite (x, y) points of one face"


@dataclass(frozen=True)
class Landmarks:
    """The 68 landmarks of one face in one image.

    Attributes
    ----------
    points : ndarray of shape (68, 2), float64
        ``(x, y)`` in pixels, origin top-left, in the order of :data:`GROUPS`.
    box : tuple of 4 floats
        ``(x, y, width, height)`` in pixels: the bounding box of the face mesh (of ``points``
        when there is no mesh).
    score : float or None
        Score in [0, 1] of the face detection this fit descends from (BlazeFace): this frame's
        when ``detected``, else that of the detection that started the track. None when not
        known (landmarks made by hand).
    detected : bool
        Whether the face detector ran on this frame (``False``: the face was tracked from the
        previous frame's landmarks, see :class:`LandmarkTracker`).
    mesh : ndarray of shape (n_mesh, 2), float64, or None
        All face-mesh vertices in pixels (478 with ``refine=True``, 468 without, with either
        engine); ``points`` is ``mesh[MESH_TO_68]``. Dense anchors for
        :func:`piecewise_affine_map`.
    """

    points: NDArray[np.float64]
    box: tuple[float, float, float, float] | None = None
    score: float | None = None
    detected: bool = True
    mesh: NDArray[np.float64] | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        p = np.array(self.points, dtype=np.float64)
        as_array(p, "Landmarks.points", (N_LANDMARKS, 2), error=LandmarkInputError, fix=_FIX_68)
        p.setflags(write=False)
        object.__setattr__(self, "points", p)
        if self.mesh is not None:
            m = np.array(self.mesh, dtype=np.float64)
            if m.ndim != 2 or m.shape[1] != 2 or len(m) <= MESH_TO_68.max():
                raise LandmarkInputError(
                    f"Landmarks.mesh must have shape (n_mesh >= {MESH_TO_68.max() + 1}, 2), got "
                    f"{m.shape}."
                )
            m.setflags(write=False)
            object.__setattr__(self, "mesh", m)
        if self.box is None:
            src = p if self.mesh is None else self.mesh
            lo, hi = src.min(0), src.max(0)
            object.__setattr__(self, "box", (lo[0], lo[1], hi[0] - lo[0], hi[1] - lo[1]))
        object.__setattr__(self, "box", tuple(float(v) for v in self.box))
        if self.score is not None:
            object.__setattr__(self, "score", float(self.score))

    @property
    def groups(self) -> Mapping[str, tuple[int, ...]]:
        """Named index groups (:data:`GROUPS`)."""
        return GROUPS

    def group(self, name: str) -> NDArray[np.float64]:
        """Points of one named group, ndarray of shape (n_group, 2).

        Raises
        ------
        LandmarkInputError
            ``name`` is not one of :data:`GROUPS`.
        """
        if name not in GROUPS:
            raise LandmarkInputError(
                f"unknown landmark group {name!r}; use one of {', '.join(GROUPS)}."
            )
        return self.points[list(GROUPS[name])]


@dataclass(frozen=True)
class FaceSize:
    """Size of a face in pixels.

    Attributes
    ----------
    interocular : float
        Distance between the centres of the two eyes (mean of each eye's six points).
    height : float
        Distance from the middle of the brows (mean of points 17-26) to the chin (point 8).
    width : float
        Distance between the ends of the jaw line (points 0 and 16).
    """

    interocular: float
    height: float
    width: float


@dataclass(frozen=True)
class LandmarkParams:
    """Parameters of the face detector and the face mesh.

    Parameters
    ----------
    refine : bool, default True
        Use the attention mesh (478 points, refined lips and eyes). Measured on the demo clip
        (bench/landmarks.py): inner-lip opening against the true opening r = 0.97-0.98 with a
        gain of 0.87-1.12 px/px, against r = 0.91-0.96 and a gain of 0.56-0.58 without it.
    min_detection_confidence : float, default 0.5
        Smallest BlazeFace score that counts as a face.
    min_tracking_confidence : float, default 0.5
        In :class:`LandmarkTracker`, the mesh model's face-presence score below which the face
        is detected again instead of tracked from the previous frame.
    max_faces : int, default 4
        Faces :func:`detect_landmarks` fits before it keeps the largest.
    engine : {"auto", "mediapipe", "litert"}, default "auto"
        The engine (module docstring). "auto": the one named by the environment variable
        ``FACEDYN_LANDMARKS_ENGINE`` when it is set, else mediapipe when installed, else
        litert. A forced engine that is not installed raises
        :class:`~facedyn.errors.LandmarkBackendMissingError` on use. Both engines run the
        same models (``refine`` chooses the mesh for both).
    """

    refine: bool = True
    min_detection_confidence: float = 0.5
    min_tracking_confidence: float = 0.5
    max_faces: int = 4
    engine: str = "auto"

    def __post_init__(self) -> None:
        checks = [
            ("refine", isinstance(self.refine, bool), "a bool"),
            ("min_detection_confidence", 0.0 <= self.min_detection_confidence <= 1.0, "in [0, 1]"),
            ("min_tracking_confidence", 0.0 <= self.min_tracking_confidence <= 1.0, "in [0, 1]"),
            ("max_faces", isinstance(self.max_faces, int) and self.max_faces >= 1, "an int >= 1"),
            ("engine", self.engine in ("auto", *ENGINES), f"one of {('auto', *ENGINES)}"),
        ]
        for key, ok, want in checks:
            if not ok:
                raise LandmarkInputError(
                    f"LandmarkParams.{key} must be {want}, got {getattr(self, key)!r}."
                )


# ------------------------------------------------------------------------------ backend
@contextlib.contextmanager
def _native_log_filtered() -> Iterator[None]:
    """Drop the engines' native log lines (_NATIVE_NOISE) written to stderr meanwhile.

    The process's stderr (file descriptor 2, where C++ code writes) goes to a temporary file
    for the duration; afterwards it is restored and every other line written meanwhile
    (Python's own writes to ``sys.stderr`` included, flushed first) is passed on in order.
    Exceptions propagate unchanged. Used around the calls that open a graph or an
    interpreter only: those are where the libraries log.
    """
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no usable stderr: nothing to filter
        yield
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield
        finally:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            kept = b"".join(
                line
                for line in tmp.read().splitlines(keepends=True)
                if not _NATIVE_NOISE.match(line)
            )
            if kept:
                os.write(2, kept)


def _mediapipe_root() -> Path | None:
    """Folder of the installed mediapipe package, found without importing it (~1 s)."""
    spec = importlib.util.find_spec("mediapipe")
    if spec is None or not spec.submodule_search_locations:
        return None
    return Path(next(iter(spec.submodule_search_locations)))


def _mediapipe_ready() -> bool:
    root = _mediapipe_root()
    return root is not None and all((root / m).is_file() for m in _MODELS)


def _wanted(params: LandmarkParams) -> str:
    """The engine asked for: ``params.engine``, else the environment variable, else "auto"."""
    if params.engine != "auto":
        return params.engine
    env = os.environ.get(ENGINE_ENV, "").strip().lower()
    if env in ("", "auto"):
        return "auto"
    if env not in ENGINES:
        raise LandmarkInputError(
            f"{ENGINE_ENV}={env!r} names no landmark engine; set it to one of "
            f"{', '.join(('auto', *ENGINES))} or unset it."
        )
    return env


def engine_name(params: LandmarkParams = LandmarkParams()) -> str | None:
    """Which engine ``params`` select: "mediapipe", "litert", or None when it is not installed.

    Parameters
    ----------
    params : LandmarkParams, optional
        ``engine="auto"`` (the default) follows ``FACEDYN_LANDMARKS_ENGINE`` when set, else
        takes mediapipe when installed with its models, else litert when ai-edge-litert and
        the model files are installed.

    Returns
    -------
    str or None

    Raises
    ------
    LandmarkInputError
        ``FACEDYN_LANDMARKS_ENGINE`` names no engine.
    """
    want = _wanted(params)
    if want in ("auto", "mediapipe") and _mediapipe_ready():
        return "mediapipe"
    if want in ("auto", "litert") and _litert_mesh.missing() is None:
        return "litert"
    return None


def engine(params: LandmarkParams = LandmarkParams()) -> str | None:
    """Name of the backend that runs with ``params`` (for a record of which one ran).

    Returns
    -------
    str or None
        ``"mediapipe-<version>-attention-mesh"`` or ``"litert-attention-mesh"``
        (``-face-mesh`` for both with ``refine=False``), or None when the selected engine is
        not installed.
    """
    name = engine_name(params)
    if name == "litert":
        return f"litert-{'attention' if params.refine else 'face'}-mesh"
    if name == "mediapipe":
        try:
            version = importlib.metadata.version("mediapipe")
        except importlib.metadata.PackageNotFoundError:  # pragma: no cover - a bare copy
            version = "unknown"
        return f"mediapipe-{version}-{'attention' if params.refine else 'face'}-mesh"
    return None


def available(params: LandmarkParams = LandmarkParams()) -> bool:
    """Whether a landmark engine is installed (the one ``params`` select, see :func:`engine`).

    Returns
    -------
    bool
        False also when a mediapipe release without the model files is installed and litert
        is not.
    """
    return engine_name(params) is not None


def install_hint(params: LandmarkParams = LandmarkParams()) -> str:
    """How to install the engine ``params`` select (a phrase for an error message)."""
    return LITERT_INSTALL_HINT if _wanted(params) == "litert" else INSTALL_HINT


def _resolve(params: LandmarkParams) -> str:
    """The engine to run; raises when a forced litert cannot (mediapipe raises in _solution)."""
    want = _wanted(params)
    if want == "auto":
        return engine_name(params) or "mediapipe"
    if want == "litert" and (why := _litert_mesh.missing()) is not None:
        raise LandmarkBackendMissingError(
            f"the litert landmark engine was asked for but {why}; {LITERT_INSTALL_HINT}."
        )
    return want


@functools.cache
def _litert_model(refine: bool) -> _litert_mesh.FaceMesh:
    """The litert engine's interpreters, loaded once per mesh model (one thread each)."""
    try:
        with _native_log_filtered():
            return _litert_mesh.FaceMesh(attention=refine, num_threads=1)
    except (ImportError, ValueError, RuntimeError) as e:
        raise LandmarkBackendMissingError(
            f"the litert landmark engine cannot load its runtime or models ({e}); "
            f"{LITERT_INSTALL_HINT}."
        ) from e


@functools.cache
def _solution() -> tuple[Any, str]:
    """(mediapipe's SolutionBase, the face-mesh graph), imported once."""
    root = _mediapipe_root()
    if root is None:
        raise LandmarkBackendMissingError(
            f"facial landmarks need mediapipe, which is not installed; {INSTALL_HINT}."
        )
    missing = [m for m in _MODELS if not (root / m).is_file()]
    if missing:
        raise LandmarkBackendMissingError(
            f"the installed mediapipe ({root}) has no {missing[0]}: only mediapipe 0.10.14 and "
            f"earlier ship the face-mesh models; {INSTALL_HINT}."
        )
    if not (root / _FACE_MESH_GRAPH).is_file():
        raise LandmarkBackendMissingError(
            f"the installed mediapipe ({root}) has no {_FACE_MESH_GRAPH}; {INSTALL_HINT}."
        )
    try:
        _defer_mediapipe_top_level()
        from mediapipe.python.solution_base import SolutionBase

        for name in _FACE_MESH_OPTIONS:  # the option types the graph's calculators read
            importlib.import_module(f"mediapipe.calculators.{name}_calculator_pb2")
    except ImportError as e:
        raise LandmarkBackendMissingError(
            f"mediapipe is installed but cannot be imported ({e}); {INSTALL_HINT}."
        ) from e
    return SolutionBase, f"mediapipe/{_FACE_MESH_GRAPH}"


#: The face-mesh graph of mediapipe 0.10.14, inside the package (its solutions.face_mesh
#: module's ``_BINARYPB_FILE_PATH``), and the calculator option modules that module imports.
_FACE_MESH_GRAPH = "modules/face_landmark/face_landmark_front_cpu.binarypb"
_FACE_MESH_OPTIONS = tuple(
    f"{group}.{name}"
    for group, names in {
        "core": ("constant_side_packet", "gate", "split_vector"),
        "tensor": (
            "image_to_tensor",
            "inference",
            "tensors_to_classification",
            "tensors_to_detections",
            "tensors_to_landmarks",
        ),
        "tflite": ("ssd_anchors",),
        "util": (
            "association",
            "detections_to_rects",
            "landmarks_refinement",
            "logic",
            "non_max_suppression",
            "rect_transformation",
            "thresholding",
        ),
    }.items()
    for name in names
)


def _defer_mediapipe_top_level() -> None:
    """Import mediapipe's package without running its ``__init__`` until a name of it is used.

    mediapipe/__init__.py imports every solution and the drawing utilities, which import
    matplotlib.pyplot: 0.75 s of the 1.2 s that importing the face mesh took, in every process
    that tracks. The face mesh needs only ``mediapipe.python`` and protobuf modules. So the
    package is registered as a module whose ``__init__`` runs on the first attribute it lacks
    (``mediapipe.solutions``, ``mediapipe.__version__``): code that uses mediapipe's top level
    afterwards gets all of it. Nothing is done when mediapipe is imported already.
    """
    if "mediapipe" in sys.modules:
        return
    spec = importlib.util.find_spec("mediapipe")
    if spec is None or spec.loader is None or not spec.submodule_search_locations:
        return  # the import that follows raises the error
    package = importlib.util.module_from_spec(spec)

    def __getattr__(name: str) -> Any:
        del package.__dict__["__getattr__"]
        spec.loader.exec_module(package)
        return getattr(package, name)

    package.__getattr__ = __getattr__
    sys.modules["mediapipe"] = package


_Found = tuple[list[NDArray[np.float64]], list[tuple[NDArray[np.float64], float]]]


def _graph(params: LandmarkParams, static: bool) -> Any:
    """A face-mesh graph: ``static`` detects on every image, else tracks between frames."""
    base, path = _solution()
    prefix = "facedetectionshortrangecpu__facedetectionshortrange__facedetection__"
    return base(
        binary_graph_path=path,
        side_inputs={
            "num_faces": params.max_faces if static else 1,
            "with_attention": params.refine,
            "use_prev_landmarks": not static,
        },
        calculator_params={
            prefix + "TensorsToDetectionsCalculator.min_score_thresh": (
                params.min_detection_confidence
            ),
            "facelandmarkcpu__ThresholdingCalculator.threshold": params.min_tracking_confidence,
        },
        outputs=["multi_face_landmarks", "face_detections"],
    )


class _Graph:
    """A MediaPipe face-mesh graph, built on its first image: building it and running that
    image (when its calculators open on the graph's own threads, load the models and log)
    happen in one stretch with the native log filtered."""

    def __init__(self, params: LandmarkParams, static: bool) -> None:
        self._params, self._static = params, static
        self._graph: Any = None

    def process(self, rgb: NDArray[np.uint8]) -> _Found:
        if self._graph is not None:
            return _run(self._graph, rgb)
        with _native_log_filtered():
            graph = _graph(self._params, self._static)
            found = _run(graph, rgb)
        self._graph = graph
        return found

    def close(self) -> None:
        if self._graph is not None:
            self._graph.close()
            self._graph = None


@functools.cache
def _static_graph(params: LandmarkParams) -> _Graph:
    return _Graph(params, static=True)


def _static_runner(params: LandmarkParams) -> Callable[[NDArray[np.uint8]], _Found]:
    """Meshes and detections of one image with the selected engine (detector every call)."""
    if _resolve(params) == "litert":
        return functools.partial(
            _litert_model(params.refine).faces,
            min_detection=params.min_detection_confidence,
            min_presence=params.min_tracking_confidence,
            max_faces=params.max_faces,
        )
    return _static_graph(params).process


def _video_runner(params: LandmarkParams) -> _Graph | _litert_mesh.VideoMesh:
    if _resolve(params) == "litert":
        return _litert_mesh.VideoMesh(
            _litert_model(params.refine),
            params.min_detection_confidence,
            params.min_tracking_confidence,
        )
    # MediaPipe's video graph has the interface of _litert_mesh.VideoMesh
    return _Graph(params, static=False)


def _rgb(image: ArrayLike) -> NDArray[np.uint8]:
    a = np.asarray(image)
    if a.dtype != np.uint8 or not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3)):
        raise LandmarkInputError(
            f"expected a uint8 RGB image of shape (height, width, 3) (or a gray one of shape "
            f"(height, width)), got dtype {a.dtype} and shape {a.shape}; read frames with "
            f"facedyn.io.media.iter_frames."
        )
    if min(a.shape[:2]) < 16:
        raise LandmarkInputError(f"image of shape {a.shape} is too small to hold a face.")
    if a.ndim == 2:
        a = np.repeat(a[..., None], 3, axis=2)
    return np.ascontiguousarray(a)


def _run(graph: Any, rgb: NDArray[np.uint8]) -> _Found:
    """Face meshes (px) and detections ((x0, y0, x1, y1) px, score) of one image."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_MP_WARNING, category=UserWarning)
        r = graph.process({"image": rgb})
    h, w = rgb.shape[:2]
    # Normalised coordinates span the image edge to edge: pixel centres at (i + 0.5) / size.
    scale, shift = np.array([w, h], float), 0.5
    meshes = [
        np.array([(q.x, q.y) for q in f.landmark], dtype=np.float64) * scale - shift
        for f in (r.multi_face_landmarks or ())
    ]
    dets = []
    for d in r.face_detections or ():
        b = d.location_data.relative_bounding_box
        lo = np.array([b.xmin, b.ymin]) * scale - shift
        dets.append((np.concatenate([lo, lo + np.array([b.width, b.height]) * scale]), d.score[0]))
    return meshes, dets


def _landmarks(mesh: NDArray, dets: list[tuple[NDArray, float]], score: float | None) -> Landmarks:
    """Landmarks of one mesh; the score of the detection nearest to it when there are any."""
    if dets:
        c = 0.5 * (mesh.min(0) + mesh.max(0))
        dist = [float(np.hypot(*(0.5 * (b[:2] + b[2:]) - c))) for b, _ in dets]
        score = float(dets[int(np.argmin(dist))][1])
    return Landmarks(mesh[MESH_TO_68], score=score, detected=bool(dets), mesh=mesh)


def detect_landmarks(
    image_rgb: ArrayLike, params: LandmarkParams = LandmarkParams()
) -> Landmarks | None:
    """Detect the largest face in an image and fit its landmarks.

    Parameters
    ----------
    image_rgb : ndarray of shape (height, width, 3), uint8
        RGB image (a gray ``(height, width)`` image is accepted too).
    params : LandmarkParams, optional

    Returns
    -------
    Landmarks or None
        The face with the largest mesh box among up to ``max_faces`` (``detected=True``),
        or None when no face is found.

    Raises
    ------
    LandmarkBackendMissingError
        The selected engine (:func:`engine_name`) is not installed (the message gives the
        install command).
    LandmarkInputError
        The image is not a uint8 RGB or gray array, or is smaller than 16 px.

    Notes
    -----
    BlazeFace (short range) sees the image at 128x128 and misses faces whose mesh is less
    than about 1/7 of the longer image side (measured on the astronaut photo: found at 74 px
    of 512, missed at 69 px). When the whole image gives no face, the search is repeated in
    3x3 overlapping windows of half its height and width, which halves that limit.

    The graph (mediapipe) or the interpreters (litert) are built once and reused; they are not
    thread-safe (facedyn runs parallel work in separate processes).
    """
    return _detect(_rgb(image_rgb), params)[0]


def _windows(shape: tuple[int, ...]) -> list[tuple[int, int, int, int]]:
    """3x3 overlapping windows ``(x0, y0, x1, y1)`` of half the image's height and width."""
    h, w = shape[:2]
    hh, hw = -(-h // 2), -(-w // 2)
    return [(x, y, x + hw, y + hh) for y in (0, h // 4, h - hh) for x in (0, w // 4, w - hw)]


def _around(box: tuple[float, ...], shape: tuple[int, ...]) -> tuple[int, int, int, int]:
    """Square window of ``_CROP`` times the box side around a face box, inside the image."""
    h, w = shape[:2]
    x, y, bw, bh = box
    side = max(32.0, _CROP * max(bw, bh))
    cx, cy = x + bw / 2, y + bh / 2
    x0, y0 = int(max(0, cx - side / 2)), int(max(0, cy - side / 2))
    return x0, y0, int(min(w, cx + side / 2)), int(min(h, cy + side / 2))


def _detect(
    rgb: NDArray[np.uint8],
    params: LandmarkParams,
    windows: list[tuple[int, int, int, int]] | None = None,
) -> tuple[Landmarks | None, bool]:
    """Largest face in the whole image, else in the windows (default: :func:`_windows`).

    Also returns whether it was found in a window only (the detector misses it in the whole
    image: it is small).
    """
    run = _static_runner(params)
    h, w = rgb.shape[:2]
    groups = ([(0, 0, w, h)], _windows(rgb.shape)) if windows is None else (windows,)
    for k, group in enumerate(groups):
        found = []
        for x0, y0, x1, y1 in group:
            if min(x1 - x0, y1 - y0) < 16:
                continue
            meshes, dets = run(np.ascontiguousarray(rgb[y0:y1, x0:x1]))
            off = np.array([x0, y0], float)
            dets = [(b + np.tile(off, 2), sc) for b, sc in dets]
            found += [(m + off, dets) for m in meshes]
        if found:
            area = [float(np.prod(m.max(0) - m.min(0))) for m, _ in found]
            mesh, dets = found[int(np.argmax(area))]
            return _landmarks(mesh, dets, None), windows is not None or k > 0
    return None, False


# ------------------------------------------------------------------------------ tracking
class LandmarkTracker:
    """Landmarks frame after frame, each fitted in the region of the previous frame's face.

    MediaPipe's video mode: the face detector runs on the first frame, and again only when the
    mesh model's face-presence score on the region carried from the previous frame falls below
    ``min_tracking_confidence`` (the face left, turned away, or a jump cut moved it). A frame
    on which the video graph finds no face is searched as :func:`detect_landmarks` does
    (whole frame, then windows). A face found only in a window (too small for the whole
    frame) is followed by detecting it again on every frame in a window 3 times its box
    around its last position, until its box reaches 1/5 of the longer image side. Measured
    frames/s are in bench/results/landmarks.md (mediapipe) and
    bench/results/landmarks_engines.md (both engines). The litert engine carries the region
    the same way (:class:`facedyn.tracking._litert_mesh.VideoMesh`: a square 1.5 times the mesh's
    box,
    rotated by the eye line).

    Parameters
    ----------
    params : LandmarkParams, optional

    Attributes
    ----------
    n_frames_ : int
        Frames given to :meth:`update`.
    n_detected_ : int
        Frames on which the face detector ran and found the face.

    Notes
    -----
    Not thread-safe. Use it as a context manager, or call :meth:`close`, to free the graph.
    """

    def __init__(self, params: LandmarkParams = LandmarkParams()) -> None:
        self.params = params
        self.n_frames_ = 0
        self.n_detected_ = 0
        self._graph: Any = None
        self._score: float | None = None
        self._small: Landmarks | None = None

    def update(self, image_rgb: ArrayLike) -> Landmarks | None:
        """Landmarks of the face in the next frame, or None when no face is found.

        Parameters
        ----------
        image_rgb : ndarray of shape (height, width, 3), uint8

        Returns
        -------
        Landmarks or None
            ``detected`` says whether the face detector ran on this frame.

        Raises
        ------
        LandmarkBackendMissingError, LandmarkInputError
            As :func:`detect_landmarks`.
        """
        rgb = _rgb(image_rgb)
        self.n_frames_ += 1
        lm, small = None, False
        if self._small is not None:  # a small face: detect it again in a window around it
            lm, _ = _detect(rgb, self.params, [_around(self._small.box, rgb.shape)])
            small = lm is not None and max(lm.box[2:]) < _LARGE * max(rgb.shape[:2])
        else:
            if self._graph is None:
                self._graph = _video_runner(self.params)
            meshes, dets = self._graph.process(rgb)
            if meshes:
                lm = _landmarks(meshes[0], dets, self._score)
        if lm is None:  # lost, or never found in the whole frame: search the windows too
            lm, small = _detect(rgb, self.params)
        if self._small is not None and not small:  # grown: back to the video graph
            self.reset()
        self._small = lm if small else None
        self._score = None if lm is None else lm.score
        self.n_detected_ += lm is not None and lm.detected
        return lm

    def reset(self) -> None:
        """Forget the face: the next frame is searched by the face detector (e.g. after a cut)."""
        self.close()

    def close(self) -> None:
        """Free the graph (a later :meth:`update` builds a new one)."""
        if self._graph is not None:
            self._graph.close()
            self._graph = None
        self._score = None
        self._small = None

    def __enter__(self) -> LandmarkTracker:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def track_landmarks(
    frames: Iterable[ArrayLike], params: LandmarkParams = LandmarkParams()
) -> Iterator[Landmarks | None]:
    """Landmarks of each frame of a sequence (None where no face is found).

    Parameters
    ----------
    frames : iterable of ndarray of shape (height, width, 3), uint8
        E.g. ``facedyn.io.media.iter_frames(path)``.
    params : LandmarkParams, optional

    Yields
    ------
    Landmarks or None
        One per frame, see :class:`LandmarkTracker`.

    Raises
    ------
    LandmarkBackendMissingError, LandmarkInputError
        As :func:`detect_landmarks`.
    """
    with LandmarkTracker(params) as tracker:
        for frame in frames:
            yield tracker.update(frame)


def _interocular(points: NDArray[np.float64]) -> float:
    eyes = points[list(GROUPS["left_eye"])].mean(0) - points[list(GROUPS["right_eye"])].mean(0)
    return float(np.hypot(*eyes))


# ------------------------------------------------------------------------------ geometry
def _points(landmarks: Landmarks | ArrayLike, what: str = "landmarks") -> NDArray[np.float64]:
    if landmarks is None:
        raise LandmarkInputError(f"{what} is None (no face was found on that frame?).")
    if isinstance(landmarks, Landmarks):
        return landmarks.points
    return as_array(
        landmarks,
        what,
        (N_LANDMARKS, 2),
        error=LandmarkInputError,
        layout="(or a Landmarks)",
        fix=_FIX_68,
    )


def face_size(landmarks: Landmarks | ArrayLike) -> FaceSize:
    """Inter-ocular distance, height and width of a face in pixels.

    Parameters
    ----------
    landmarks : Landmarks or ndarray of shape (68, 2)

    Returns
    -------
    FaceSize
    """
    p = _points(landmarks)
    brows = p[list(GROUPS["right_brow"] + GROUPS["left_brow"])].mean(0)
    return FaceSize(
        interocular=_interocular(p),
        height=float(np.hypot(*(p[CHIN] - brows))),
        width=float(np.hypot(*(p[16] - p[0]))),
    )


def _opening(p: NDArray[np.float64], pairs: tuple[NDArray, NDArray]) -> float:
    return float(np.mean(np.linalg.norm(p[pairs[0]] - p[pairs[1]], axis=1)))


def inner_lip_opening(landmarks: Landmarks | ArrayLike) -> float:
    """Mouth opening in px: mean distance of the inner-lip pairs 61-67, 62-66, 63-65.

    Parameters
    ----------
    landmarks : Landmarks or ndarray of shape (68, 2)

    Returns
    -------
    float
        0 for a closed mouth. Divide by ``face_size(...).interocular`` to compare faces.
    """
    return _opening(_points(landmarks), _INNER_PAIRS)


def outer_lip_opening(landmarks: Landmarks | ArrayLike) -> float:
    """Outer lip height in px: mean distance of the outer-lip pairs 50-58, 51-57, 52-56.

    Parameters
    ----------
    landmarks : Landmarks or ndarray of shape (68, 2)

    Returns
    -------
    float
        The lips' thickness plus the opening.
    """
    return _opening(_points(landmarks), _OUTER_PAIRS)


def lower_face_polygon(
    landmarks: Landmarks | ArrayLike, top: float = 0.5, margin: float = 0.1
) -> NDArray[np.float64]:
    """Polygon around the lower face: the jaw line below a line across the nose.

    The top edge is the line perpendicular to the face's vertical axis (from the eyes'
    midpoint to the chin) that crosses the axis at ``eyes + top * (nose_tip - eyes)``; the
    rest is the jaw line (points 0-16) below it, cut where it crosses the top edge (or, when
    an end of the jaw line lies below the top edge, continued from it straight up onto it).
    Each vertex is then moved ``margin * interocular`` away from the polygon's centroid.

    Parameters
    ----------
    landmarks : Landmarks or ndarray of shape (68, 2)
    top : float, default 0.5
        Height of the top edge: 0 through the eyes, 1 through the nose tip.
    margin : float, default 0.1
        Outward offset of each vertex in units of the inter-ocular distance (negative
        shrinks the polygon).

    Returns
    -------
    ndarray of shape (n_vertices, 2), float64
        Vertices in order along the jaw from the image left to the image right, closed by the
        top edge; for the tracker's mask use
        ``TrackingParams(mask="polygon", polygon=tuple(map(tuple, poly)))``.

    Raises
    ------
    LandmarkInputError
        The landmarks are malformed or the chin is not below the top edge.
    """
    p = _points(landmarks)
    if not np.isfinite(top) or not np.isfinite(margin):
        raise LandmarkInputError(f"top and margin must be finite, got {top!r} and {margin!r}.")
    eyes = 0.5 * (p[list(GROUPS["left_eye"])].mean(0) + p[list(GROUPS["right_eye"])].mean(0))
    axis = p[CHIN] - eyes
    axis /= max(float(np.hypot(*axis)), 1e-12)
    q = eyes + top * (p[NOSE_TIP] - eyes)
    jaw = p[list(GROUPS["jaw"])]
    h = (jaw - q) @ axis  # > 0 below the top edge
    if h[CHIN] <= 0:
        raise LandmarkInputError(
            f"the chin is not below the top edge (top={top}); use a top between 0 and 1."
        )
    verts = []
    if h[0] > 0:
        verts.append(jaw[0] - h[0] * axis)
    for i in range(len(jaw)):
        if i > 0 and (h[i - 1] > 0) != (h[i] > 0):
            t = h[i - 1] / (h[i - 1] - h[i])
            verts.append(jaw[i - 1] + t * (jaw[i] - jaw[i - 1]))
        if h[i] > 0:
            verts.append(jaw[i])
    if h[-1] > 0:
        verts.append(jaw[-1] - h[-1] * axis)
    v = np.array(verts)
    out = v - v.mean(0)
    norm = np.linalg.norm(out, axis=1, keepdims=True)
    return v + margin * _interocular(p) * out / np.maximum(norm, 1e-12)


# ---------------------------------------------------------------------- piecewise affine
def piecewise_affine_map(
    src_landmarks: Landmarks | ArrayLike,
    dst_landmarks: Landmarks | ArrayLike,
    indices: ArrayLike | None = None,
) -> PiecewiseAffineMap:
    """Piecewise-affine map from one image's landmarks to another's.

    The source landmarks are triangulated (Delaunay); each triangle carries the affine map
    that sends its three corners onto the corresponding destination landmarks. A point is
    mapped with the barycentric coordinates of the triangle that holds it; a point outside
    the hull with the affine map of the nearest triangle. This registers a reference point
    set into another clip, or across a jump cut, from the landmarks of both frames.

    Parameters
    ----------
    src_landmarks, dst_landmarks : Landmarks or ndarray of shape (n, 2)
        Corresponding points (any n >= 3, not all on a line; a :class:`Landmarks` gives its
        68 points).
    indices : array-like of int, optional
        Use only these landmarks (e.g. leave out ``GROUPS["inner_lip"]``, whose points meet
        when the mouth is closed).

    Returns
    -------
    PiecewiseAffineMap
        Callable: ``m(points)`` maps ``(m, 2)`` source points into the destination image.

    Raises
    ------
    LandmarkInputError
        The sets differ in shape, hold NaN/Inf, have fewer than 3 points, or are collinear.

    Notes
    -----
    The map is :func:`facedyn.render.warp.piecewise_affine_map`, the one piecewise-affine map
    of the package (its Notes say which triangles it drops), raising
    :class:`LandmarkInputError`.
    """
    s = src_landmarks.points if isinstance(src_landmarks, Landmarks) else src_landmarks
    d = dst_landmarks.points if isinstance(dst_landmarks, Landmarks) else dst_landmarks
    for what, x in (("src_landmarks", s), ("dst_landmarks", d)):
        if x is None:
            raise LandmarkInputError(f"{what} is None (no face was found on that frame?).")
    return _warp.piecewise_affine_map(
        s, d, indices, error=LandmarkInputError, names=("src_landmarks", "dst_landmarks")
    )
