"""The fitted face model and synthesis of facial motion from novel speech (paper section 5).

:func:`fit_face_model` learns everything synthesis needs from training clips of one speaker
(shape model, speech basis and lead, the decoupled model of eq. (3), the dynamic ICA of the
innovations, the mesh and the training textures) into one :class:`FaceModel`, saved as one
self-contained file (:mod:`facedyn.io.modelfile`). :class:`Synthesizer` then turns any speech into
point trajectories, in batch (:meth:`Synthesizer.synthesize`) or causally, one video frame at a
time, as the audio arrives (:meth:`Synthesizer.step`).

Synthesis (eq. 3, driven by novel speech ``u_n``)::

    xi_d(t+1) = A_d xi_d(t) + B_d u_n(t)          xi_s(t+1) = A_s xi_s(t) + K_s e(t)
    y(t) = C_d xi_d(t) + D_d u_n(t) + C_s xi_s(t) + e(t),      e(t) = D v(t)

with ``v_i(t)`` drawn IID from the fitted densities ``q_i`` (mode ``"full"``, the paper),
``e = 0`` (mode ``"deterministic"``: ``E[y | u]``) or Gaussian ``e`` of the same covariance
(mode ``"gaussian"``, a baseline); the shape is ``s(t) = s_mean + W y(t)`` (eq. 2). The
deterministic state starts at zero (the face at rest). The deterministic mode is centred on the
system's ``y_mean_``, the offset of a typical training clip (the per-clip offsets are mean
zero), since novel speech has no clip of its own; a sampled motion adds the offset of a clip
drawn from the training clips' spread and starts ``xi_s`` from its stationary distribution
(:func:`start_distribution`), so that its spread is that of a new clip from the first frame
(``calibrated=False``: offset 0 and ``xi_s = 0``, as before). The model is stable, so silence
drives it to idle motion around the mean shape and long inputs neither drift nor grow.
"""

from __future__ import annotations

import dataclasses
import os
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from facedyn._atomic import atomic_path
from facedyn._params import check_params, param
from facedyn._progress import Progress, get_logger
from facedyn._validation import as_array, check_finite
from facedyn._version import __version__
from facedyn.errors import (
    AudioFeatureError,
    AudioTooShortError,
    CorruptModelError,
    FacedynError,
    FacedynWarning,
)
from facedyn.identify.ica import OUTLIER_THRESHOLD, DynamicICA, robust_outliers
from facedyn.identify.lookahead import choose_lookahead, lead_candidates
from facedyn.identify.shape import ShapePCA
from facedyn.identify.sysid import DecoupledSubspaceID, rest_state
from facedyn.io.media import Audio
from facedyn.io.modelfile import FacedynModel, load_model, register_component, save_model
from facedyn.render.texture import TextureRenderer, triangulate
from facedyn.speech.features import (
    ANALYSIS_RATE,
    AudioParams,
    AudioPCA,
    StreamingPeriodogram,
    analysis_audio,
    frame_features,
    project,
)
from facedyn.synthesis.params import SynthesisParams
from facedyn.tracking.params import TrackingParams, Tracks

__all__ = [
    "MODES",
    "FaceModel",
    "FitParams",
    "StartDistribution",
    "StreamFrames",
    "Synthesizer",
    "TrainingClip",
    "Trajectories",
    "fit_face_model",
    "load_face_model",
    "start_distribution",
    "system_estimator",
]

#: Synthesis modes: the paper's model, its deterministic part, Gaussian innovations.
MODES = ("full", "deterministic", "gaussian")

register_component("facedyn.speech.features.AudioPCA")
register_component("facedyn.speech.features.AudioParams")
register_component("facedyn.render.texture.TextureRenderer")
register_component("facedyn.synthesis.synthesizer.FitParams")


@dataclass(frozen=True)
class FitParams:
    """Parameters of :func:`fit_face_model` (the config's ``model:`` section).

    Parameters
    ----------
    n_det, n_stoch : int or None
        Orders of the deterministic and stochastic subsystems (None: automatic, see
        :class:`facedyn.identify.sysid.DecoupledSubspaceID`).
    horizon : int or None
        Block rows of the subspace method (None: from the data length, at most
        ``horizon_seconds`` of frames).
    horizon_seconds : float
        Longest automatic horizon, in seconds (0.8 s: 20 frames at 25 fps). With
        ``horizon=None`` the horizon is chosen among 0.2, 0.4, 0.8 s (those the data support)
        together with the look-ahead and ``n_det`` by leave-clips-out cross-validation
        (:mod:`facedyn.identify.lookahead`); 0.2 s, the earlier fixed value, kept the model's
        memory to
        one syllable.
    method : {"paper", "refined", "oe"} or None
        Identification method (:class:`facedyn.identify.sysid.DecoupledSubspaceID`): the paper's
        steps
        alone, with the prediction-error refinement of the whole model, or with the
        output-error refinement of the deterministic subsystem (its simulation error, what
        synthesis from novel speech is). None: ``"paper"`` or ``"oe"``, whichever simulates
        held-out training clips better in the cross-validation that chose the look-ahead
        (recorded in ``metadata["method_choice"]``).
    shape_components : int or None
        Number ``kw`` of shape coordinates y(t) (None: by ``shape_variance``, at most
        ``max_shape_components``).
    shape_variance : float, default 0.99
        Retained shape variance when ``shape_components`` is None. 0.99, the value of every
        shipped config and measured result (the command line used 0.95 before, which kept
        fewer mouth coordinates than the workflow did).
    max_shape_components : int or None, default 20
        Most shape coordinates the variance rule keeps. On real tracks the variance rule
        also keeps tracking noise (GRID s1, 12 clips: 116 coordinates for 0.99 of the
        variance, 23 for 0.9), which identification cannot afford on short clips; the
        speech-driven motion is in the first few (bench/tracking.py, README).
    seed : int
        Seed of FastICA.
    jpeg_quality : int
        Quality of the stored training textures.
    textures : bool
        Store the training textures (needed for rendering; off for sweeps).
    max_textures : int
        Most training frames stored as textures (evenly spaced over the training frames), so
        a long recording gives a model file of bounded size.
    filled_weight : float
        Weight in [0, 1] of the filled samples in the shape model (eq. 2): 1 uses them as
        measured, 0 treats them as missing (the principal subspace is fitted by EM on the
        measured samples only).
    innovation_max_filled : float, default 0.0
        A frame whose fraction of filled points (``~tracks.valid``) exceeds this is left out
        of the dynamic ICA and its densities: 0 leaves out every frame with any filled point
        (a filled point is an interpolation, not a measurement, and one bad point is enough
        to put a glitch into every shape coordinate). Raise it when the tracker fills points
        in most frames and too few innovations would be left.
    innovation_start_frames : int or None, default None
        First frames of each training sequence (a clip, or a piece of one between cuts or a
        lost face) left out of the dynamic ICA, where the predictor is still settling.
        None: the identified horizon (the past window the predictor's state is built from).
    innovation_outlier_threshold : float or None, default 7.0
        Innovations with a whitened channel further than this many robust standard
        deviations from its median are left out of the dynamic ICA (see
        :func:`facedyn.identify.ica.robust_outliers`: a Gaussian loses 3e-12 per channel, a Laplace
        7.5e-4). None: no outlier rule.
    det_initial : {"rest", "fitted"}, default "rest"
        How a held-out clip is scored when the look-ahead, horizon and orders are chosen
        (and how synthesis starts the deterministic state): ``"rest"`` exactly as a test clip
        is synthesized, the state at rest for its first input and a typical training clip's
        level; ``"fitted"``, the earlier protocol, fits the held-out clip's offset on that clip
        and starts its state at zero (see :class:`facedyn.identify.sysid.DecoupledSubspaceID`).
    order_rule : {"min", "one_se"}, default "min"
        The cross-validated order: the held-out minimum, or the smallest within one standard
        error of it (the earlier rule, which kept ``n_det = 1`` on GRID s1).
    from_sweep : bool, default False
        The speech features, ``u_dim``, ``n_det`` and ``n_stoch`` come from the sweep's
        choice (``results/{dataset}/sweep/chosen.json``, see :mod:`facedyn.identify.orders`): the
        workflow's fit rule and ``facedyn fit --sweep-chosen`` lay them over the config
        (:func:`facedyn.pipeline.fit.fit_dataset`) and record which in the model's metadata
        (``sweep_choice``). :func:`fit_face_model` fits with the settings it is given.
    """

    n_det: int | None = param(None, ge=0, le=40)
    n_stoch: int | None = param(None, ge=0, le=40)
    horizon: int | None = param(None, ge=2, le=60)
    horizon_seconds: float = param(0.8, gt=0, le=10)
    method: str | None = param(None, choices=("paper", "refined", "oe", None))
    shape_components: int | None = param(None, ge=1, le=200)
    shape_variance: float = param(0.99, gt=0, le=1)
    max_shape_components: int | None = param(20, ge=1, le=400)
    seed: int = param(0, ge=0)
    jpeg_quality: int = param(90, ge=10, le=100)
    textures: bool = True
    max_textures: int = param(1000, ge=1, le=100000)
    filled_weight: float = param(1.0, ge=0, le=1)
    innovation_max_filled: float = param(0.0, ge=0, le=1)
    innovation_start_frames: int | None = param(None, ge=0)
    innovation_outlier_threshold: float | None = param(OUTLIER_THRESHOLD, gt=0)
    det_initial: str = param("rest", choices=("rest", "fitted"))
    order_rule: str = param("min", choices=("min", "one_se"))
    from_sweep: bool = False

    def __post_init__(self) -> None:
        check_params(self, "model")


@dataclass(frozen=True)
class TrainingClip:
    """One training clip: its tracks, its speech, the training frames and the video.

    ``frames`` is the ``(start, stop)`` range of frames used for training (the first half in
    the paper's cross-validation); ``video`` is read only for the textures.
    """

    tracks: Tracks
    audio: Audio
    frames: tuple[int, int]
    video: str | os.PathLike[str] | None = None


@dataclass(frozen=True)
class FaceModel:
    """Everything synthesis and rendering need, fitted on one speaker's training frames.

    Attributes
    ----------
    audio_params : AudioParams
        Speech-feature parameters (window, coefficients, log power, u dimension).
    audio_basis : AudioPCA
        PCA of the training periodograms: novel speech -> u(t).
    lead_ms : float
        Audio-visual lead used in training (audio at t + lead drives frame t).
    shape : ShapePCA
        Shape model, eq. (2).
    system : DecoupledSubspaceID
        The decoupled model of eq. (3).
    ica : DynamicICA
        Mixing ``D`` and densities ``q_i`` of the innovations (eq. 9-10).
    renderer : TextureRenderer or None
        Training shapes and compressed frames for textured rendering (section 5).
    fps : float
        Frame rate of the model.
    frame_size : tuple of int
        ``(width, height)`` of the training video.
    point_ids : ndarray of shape (l,)
        Identities of the model's points in the dataset's reference point set.
    reference_points : ndarray of shape (l, 2)
        The points on the reference frame (for tracking new clips with the same point set).
    reference_frame : ndarray of shape (H, W, 3), uint8
        The dataset's reference frame.
    triangles : ndarray of shape (M, 3)
        Delaunay mesh of the mean shape.
    fit_params : FitParams
    metadata : dict
        Provenance: training clips and frames, input hashes, facedyn version, corrections.
    """

    audio_params: AudioParams
    audio_basis: AudioPCA
    lead_ms: float
    shape: ShapePCA
    system: DecoupledSubspaceID
    ica: DynamicICA
    renderer: TextureRenderer | None
    fps: float
    frame_size: tuple[int, int]
    point_ids: NDArray[np.int64]
    reference_points: NDArray[np.float64]
    reference_frame: NDArray[np.uint8]
    triangles: NDArray[np.intp]
    fit_params: FitParams = field(default_factory=FitParams)
    metadata: dict = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        """Number ``l`` of points per frame."""
        return int(self.point_ids.shape[0])

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model to one versioned file (see :mod:`facedyn.io.modelfile`), atomically."""
        components: dict[str, object] = {
            "audio_params": self.audio_params,
            "audio_basis": self.audio_basis,
            "shape": self.shape,
            "system": self.system,
            "ica": self.ica,
            "fit_params": self.fit_params,
        }
        if self.renderer is not None:
            components["renderer"] = self.renderer
        arrays = {
            "point_ids": np.asarray(self.point_ids, np.int64),
            "reference_points": np.asarray(self.reference_points, np.float64),
            "reference_frame": np.asarray(self.reference_frame, np.uint8),
            "triangles": np.asarray(self.triangles, np.int64),
        }
        meta = dict(self.metadata)
        meta.update(
            kind="facedyn.FaceModel",
            fps=float(self.fps),
            frame_size=[int(v) for v in self.frame_size],
            lead_ms=float(self.lead_ms),
        )
        save_model(path, FacedynModel(components=components, arrays=arrays, metadata=meta))

    def tracks_reference(self) -> Tracks:
        """A :class:`Tracks` holding only the model's point set, for ``track(reference=...)``."""
        ref = np.asarray(self.reference_points, np.float64)
        return Tracks(
            points=ref[None].astype(np.float32),
            fps=float(self.fps),
            frame_size=tuple(self.frame_size),
            reference_frame=self.reference_frame,
            reference_points=ref,
            point_ids=np.asarray(self.point_ids, np.int64),
            fb_error=np.zeros(ref.shape[0], np.float32),
            mask_polygon=np.zeros((0, 2)),
            stabilization=None,
            stats={"source": "model"},
        )


def load_face_model(path: str | os.PathLike[str]) -> FaceModel:
    """Read a :class:`FaceModel` written by :meth:`FaceModel.save`.

    Raises
    ------
    ModelNotFoundError, CorruptModelError, ModelVersionError
        Missing file; truncated, corrupt or not a face model; another format version.
    """
    m = load_model(path)
    meta = dict(m.metadata)
    if meta.get("kind") != "facedyn.FaceModel":
        raise CorruptModelError(
            f"{path} is a facedyn model file but not a face model (kind "
            f"{meta.get('kind')!r}); give the model written by `facedyn fit`."
        )
    c, a = m.components, m.arrays
    try:
        return FaceModel(
            audio_params=c["audio_params"],
            audio_basis=c["audio_basis"],
            lead_ms=float(meta["lead_ms"]),
            shape=c["shape"],
            system=c["system"],
            ica=c["ica"],
            renderer=c.get("renderer"),
            fps=float(meta["fps"]),
            frame_size=tuple(int(v) for v in meta["frame_size"]),
            point_ids=a["point_ids"],
            reference_points=a["reference_points"],
            reference_frame=a["reference_frame"],
            triangles=a["triangles"].astype(np.intp),
            fit_params=c.get("fit_params", FitParams()),
            metadata={k: v for k, v in meta.items() if k not in {"kind"}},
        )
    except (KeyError, TypeError, ValueError) as exc:
        raise CorruptModelError(
            f"{path}: the face model is incomplete ({exc!r}); fit it again with `facedyn fit`."
        ) from exc


# ---------------------------------------------------------------------------------- fitting
def _common_ids(clips: Sequence[TrainingClip]) -> NDArray[np.int64]:
    ids = np.asarray(clips[0].tracks.point_ids, np.int64)
    for c in clips[1:]:
        ids = np.intersect1d(ids, c.tracks.point_ids)
    return np.sort(ids)


def _select(tracks: Tracks, ids: NDArray[np.int64]) -> NDArray[np.intp]:
    order = {int(v): i for i, v in enumerate(tracks.point_ids)}
    return np.asarray([order[int(i)] for i in ids], np.intp)


@dataclass(frozen=True)
class _Sequence:
    """A stretch of training frames without a break: one clip, inside one tracked segment."""

    clip: int
    start: int
    stop: int


def _sequences(clips: Sequence[TrainingClip], min_len: int = 2) -> list[_Sequence]:
    """The training frames of every clip cut at its segment boundaries (jump cuts, a face
    that was lost): identification treats each piece as its own sequence."""
    out = []
    for k, c in enumerate(clips):
        a, b = c.frames
        for s0, s1 in np.asarray(c.tracks.segments, np.int64).reshape(-1, 2):
            lo, hi = max(a, int(s0)), min(b, int(s1))
            if hi - lo >= min_len:
                out.append(_Sequence(k, lo, hi))
    return out


def _usable_points(
    clips: Sequence[TrainingClip],
    seqs: list[_Sequence],
    ids: NDArray[np.int64],
    max_fill: float,
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Points filled in at most ``max_fill`` of their training samples, and every fraction."""
    filled = np.zeros(ids.size)
    total = 0
    for q in seqs:
        tr = clips[q.clip].tracks
        filled += (~tr.valid[q.start : q.stop][:, _select(tr, ids)]).sum(axis=0)
        total += q.stop - q.start
    frac = filled / max(total, 1)
    return frac <= max_fill, frac


_logger = get_logger("fit")


def _log(progress: bool, msg: str) -> None:
    if progress:
        _logger.info("facedyn fit: %s", msg)


def _horizons(params: FitParams, fps: float, ys: list[NDArray[np.float64]], m: int) -> list[int]:
    """Candidate horizons (0.2, 0.4, 0.8 s ... up to ``horizon_seconds``) the data support:
    at most the automatic rule's largest horizon for these sequences."""
    from facedyn.identify import _subspace
    from facedyn.identify.lookahead import horizon_candidates
    from facedyn.identify.sysid import _HORIZON_RATIO

    cands = horizon_candidates(fps, params.horizon_seconds)
    cap = _subspace.auto_horizon(
        [y.shape[0] for y in ys], m, ys[0].shape[1], max(cands), _HORIZON_RATIO
    )
    return [h for h in cands if h <= cap] or [min(cands[0], cap)]


def different_rates(rates: Mapping[str, float]) -> FacedynError:
    """The error for training clips of different frame rates (``{clip: fps}``)."""
    listed = ", ".join(f"{clip}: {r:g} fps" for clip, r in rates.items())
    return FacedynError(
        f"the training clips have different frame rates ({listed}); one model has one frame "
        "rate: re-encode the videos at one rate (e.g. ffmpeg -i IN -r 25 OUT.mp4) or fit each "
        "rate on its own."
    )


def _choose_method(params, fps, us, ys, horizon, n_det, choice) -> tuple[str, dict | None]:
    """``"paper"`` or ``"oe"``, whichever simulates held-out clips better at the chosen
    look-ahead, horizon and ``n_det`` (the same leave-clips-out cross-validation, each fold's
    model refined by output error for ``"oe"``); ``"paper"`` when no cross-validation runs."""
    if choice is None or choice.horizon is None or not n_det:
        return "paper", None
    scores = {"paper": float(choice.score)}
    try:
        cv = system_estimator(
            params, fps, horizon=int(horizon), n_det=None, method="oe", order_criterion="cv"
        ).deterministic_cv(us, ys, orders=[int(n_det)])
        v = float(cv["score"][0])
        scores["oe"] = v if np.isfinite(v) else float("inf")
    except FacedynError as exc:
        return "paper", {"paper": scores["paper"], "oe": None, "reason": str(exc)}
    best = min(scores, key=lambda k: (scores[k], k != "paper"))
    return best, scores


def system_estimator(params: FitParams, fps: float, **overrides: Any) -> DecoupledSubspaceID:
    """The :class:`~facedyn.identify.sysid.DecoupledSubspaceID` that :func:`fit_face_model` fits.

    Orders, horizon and method from ``params``; the longest automatic horizon is
    ``horizon_seconds`` of frames at ``fps``; ``stabilize=True`` because synthesis needs a
    stable model (silence must drive it to rest); ``output_weights="equal"`` because the
    shape coordinates are pixels in an orthonormal basis (the orders are chosen by the
    held-out point error in pixels). ``overrides`` replace any of these (for experiments,
    e.g. ``bench/grid_orders.py``).
    """
    kw: dict[str, Any] = dict(
        n_det=params.n_det,
        n_stoch=params.n_stoch,
        horizon=params.horizon,
        max_horizon=max(2, round(fps * params.horizon_seconds)),
        stabilize=True,
        output_weights="equal",
        det_initial=params.det_initial,
        order_rule=params.order_rule,
    )
    if params.method is not None:
        kw["method"] = params.method
    return DecoupledSubspaceID(**{**kw, **overrides})


def fit_face_model(
    clips: Sequence[TrainingClip],
    audio_params: AudioParams = AudioParams(),
    params: FitParams = FitParams(),
    progress: bool = False,
) -> FaceModel:
    """Fit the face model of section 3-4 on the training frames of one or more clips.

    Parameters
    ----------
    clips : sequence of TrainingClip
        Clips of one speaker tracked with one shared point set (``point_ids``); only the
        points present in every clip are modelled.
    audio_params : AudioParams
        Speech features; ``lead_ms=None`` estimates the lead on the training frames of all
        clips (peak cross-correlation of audio energy and mouth-motion energy).
    params : FitParams
        Orders, shape dimension, seed, textures.
    progress : bool
        Print one line per stage to stderr.

    Returns
    -------
    FaceModel

    Raises
    ------
    FacedynError
        No clips, fewer than 3 common points, clips at different frame rates, bad ranges;
        identification errors (too few samples for the orders) from
        :class:`~facedyn.identify.sysid.DecoupledSubspaceID` with the largest orders that fit.
    AudioFeatureError
        A clip's sound is silent (all samples 0: no speech to model).

    Notes
    -----
    1. Shapes of the training frames -> :class:`~facedyn.identify.shape.ShapePCA` -> y(t) (eq. 2).
    2. Periodograms of the training frames -> :class:`~facedyn.speech.features.AudioPCA` -> u(t).
    3. (u, y) of every clip -> :class:`~facedyn.identify.sysid.DecoupledSubspaceID` (eq. 3), with
    one
       offset per clip (registration residuals are not dynamics) and a stable model.
    4. Innovations of the fitted model (eq. 9), each clip from its fitted initial states and
       offset (the signal ``innovation_cov_`` describes) ->
       :class:`~facedyn.identify.ica.DynamicICA`
       (eq. 10), without the frames with filled points, the first frames of each sequence
       and the robust outliers (``FitParams.innovation_*``; counted in
       ``metadata["innovations"]``). Its mean and covariance, from the same kept rows, are
       those of the ``gaussian`` synthesis mode.
    5. Training shapes and frames -> :class:`~facedyn.render.texture.TextureRenderer` (section 5).
    """
    if not clips:
        raise FacedynError("fit_face_model needs at least one training clip.")
    fps = float(clips[0].tracks.fps)
    for c in clips:
        if abs(c.tracks.fps - fps) > 1e-6:

            def name(clip: TrainingClip) -> str:
                return str(clip.video or clip.tracks.stats.get("source", "a clip"))

            raise different_rates({name(clips[0]): fps, name(c): float(c.tracks.fps)})
        a, b = c.frames
        if not (0 <= a < b <= c.tracks.points.shape[0]):
            raise FacedynError(
                f"training frames {c.frames} are outside the clip's "
                f"{c.tracks.points.shape[0]} frames."
            )
    for i, c in enumerate(clips):
        if not np.any(c.audio.samples):
            name = c.video if c.video is not None else f"training clip {i}"
            raise AudioFeatureError(
                f"the sound of {name} is silent (every one of its {c.audio.samples.shape[0]} "
                "samples is 0): there is no speech to drive the model. Check that it is the "
                "right sound file or track (VIDEO:SOUND gives a separate one)."
            )
    ids = _common_ids(clips)
    seqs = _sequences(clips)
    if not seqs:
        raise FacedynError(
            "no training frames lie inside a tracked segment of the clips (the face was not "
            "found there); check the tracks (facedyn track writes the segments to its JSON)."
        )
    # a point filled from its mesh neighbours in more than tracking.max_fill_fraction of its
    # training samples is left out (the tracks carry the tracking parameters)
    max_fill = float(
        clips[0]
        .tracks.stats.get("params", {})
        .get("max_fill_fraction", TrackingParams().max_fill_fraction)
    )
    usable, _fill = _usable_points(clips, seqs, ids, max_fill)
    dropped = ids[~usable]
    if dropped.size:
        _logger.warning(
            "facedyn fit: dropped %d of %d points filled from their neighbours in more than "
            "%.0f%% of their training samples (ids %s)",
            dropped.size,
            ids.size,
            100 * max_fill,
            dropped[:10].tolist() + (["..."] if dropped.size > 10 else []),
        )
    ids = ids[usable]
    if ids.size < 3:
        raise FacedynError(
            f"only {ids.size} points are tracked in every training clip and measured in at "
            f"least {1 - max_fill:.0%} of their training frames; track the clips with one "
            "shared point set (facedyn track --reference) and check the tracks."
        )
    t0 = time.perf_counter()
    pts, filled_masks = [], []
    for q in seqs:
        tr = clips[q.clip].tracks
        sel = _select(tr, ids)
        pts.append(tr.points[q.start : q.stop][:, sel])
        filled_masks.append(~tr.valid[q.start : q.stop][:, sel])
    shape = ShapePCA(
        n_components=params.shape_components,
        variance=params.shape_variance,
        max_components=params.max_shape_components,
    )
    shape.fit(
        np.concatenate(pts),
        filled=np.concatenate(filled_masks),
        filled_weight=params.filled_weight,
    )
    ys = [shape.transform(p) for p in pts]
    n_filled = int(sum(m.sum() for m in filled_masks))
    n_samples = int(sum(m.size for m in filled_masks))
    _log(
        progress,
        f"shape model: {ids.size} points, kw = {shape.n_components_}; {len(seqs)} training "
        f"sequence{'' if len(seqs) == 1 else 's'}, {n_filled / max(n_samples, 1):.1%} of the "
        "samples filled from neighbours",
    )

    # speech: features at a lead, their basis; the look-ahead, horizon and n_det by CV
    feature_cache: dict[tuple[int, float], NDArray[np.float64]] = {}
    # the leads the look-ahead search tries (it scores every one): a clip's features at all of
    # them come from one resampling of its sound (identical features; the sound is not kept)
    search_leads: list[float] = []

    def features_at(lead_ms: float) -> list[NDArray[np.float64]]:
        out = []
        for q in seqs:
            key = (q.clip, float(lead_ms))
            if key not in feature_cache:
                c = clips[q.clip]
                # the frames this clip trains on (a sound a little shorter than the video is fine)
                n = max(r.stop for r in seqs if r.clip == q.clip)
                x = analysis_audio(c.audio.samples, c.audio.rate)
                for lead in dict.fromkeys([float(lead_ms), *search_leads]):
                    if (q.clip, lead) not in feature_cache:
                        feature_cache[(q.clip, lead)] = frame_features(
                            x, ANALYSIS_RATE, fps, n, audio_params, lead
                        )
            out.append(feature_cache[key][q.start : q.stop])
        return out

    def inputs_at(lead_ms: float) -> list[NDArray[np.float64]]:
        Ps = features_at(lead_ms)
        basis = AudioPCA(n_components=audio_params.u_dim).fit(np.concatenate(Ps))
        return [basis.transform(P) for P in Ps]

    choice = None
    horizon, n_det = params.horizon, params.n_det
    if audio_params.lead_ms is None or params.horizon is None:
        leads = (
            lead_candidates(fps, audio_params.max_lead_ms)
            if audio_params.lead_ms is None
            else [float(audio_params.lead_ms)]
        )
        hs = (
            [params.horizon]
            if params.horizon is not None
            else _horizons(params, fps, ys, audio_params.u_dim)
        )
        search_leads[:] = [float(v) for v in leads]
        choice = choose_lookahead(
            inputs_at,
            ys,
            lambda h: system_estimator(
                params, fps, horizon=int(h), n_det=None, order_criterion="cv"
            ),
            leads,
            hs,
            n_det=params.n_det,
            rule=params.order_rule,
            progress=(lambda msg: _log(progress, f"look-ahead: {msg}")) if progress else None,
        )
        if choice.horizon is not None:
            # the search scored a coarse grid of orders; the identification chooses n_det
            # again on every candidate order at the chosen look-ahead and horizon
            horizon = choice.horizon
        lead = float(choice.lead_ms)
        for what, hit in choice.at_bound.items():
            if hit:
                _logger.warning(
                    "facedyn fit: the chosen %s is the largest candidate (a bound, not a "
                    "count); see model.json's lookahead table",
                    what,
                )
        # n_det given: fixed; else the search's best order is only the method choice's (the
        # identification chooses n_det again, by its own criterion)
        if n_det is not None:
            orders = f", n_det {n_det}"
        elif choice.n_det is not None:
            orders = f", the search's best n_det {choice.n_det} (chosen again below)"
        else:
            orders = ""
        if choice.horizon is None:  # no candidate could be scored: the defaults are kept
            how = f": not cross-validated ({choice.reason})"
        else:
            how = f" by leave-clips-out CV{orders}"
            how += f" (not scored: {choice.reason})" if choice.reason else ""
        _log(progress, f"look-ahead {lead:.0f} ms, horizon {horizon}{how}")
    else:
        lead = float(audio_params.lead_ms)
    lead_estimated = choice is not None and audio_params.lead_ms is None
    Ps = features_at(lead)
    # the search is over: its features at the other leads go (GRID s1: 10 leads x 200
    # clips x 256 coefficients, 300 MB)
    for key in [k for k in feature_cache if k[1] != float(lead)]:
        del feature_cache[key]
    basis = AudioPCA(n_components=audio_params.u_dim).fit(np.concatenate(Ps))
    us = [basis.transform(P) for P in Ps]
    _log(progress, f"speech basis: u_dim = {audio_params.u_dim}, lead {lead:.1f} ms")
    method, method_choice = params.method, None
    if method is None:
        method, method_choice = _choose_method(
            params,
            fps,
            us,
            ys,
            horizon,
            n_det if n_det is not None else choice and choice.n_det,
            choice,
        )
        if method_choice is None:
            # the cases of _choose_method that run no cross-validation
            if choice is None:
                why = "no look-ahead search ran"
            elif choice.horizon is None:
                why = choice.reason or "the look-ahead search could not cross-validate"
            else:
                why = "n_det is 0, no speech dynamics to refine by output error"
            _log(progress, f"identification method {method} (not cross-validated: {why})")
        else:
            scores = ", ".join(
                f"{k} {v:.4g}" for k, v in method_choice.items() if isinstance(v, float)
            )
            failed = method_choice.get("reason")
            _log(
                progress,
                f"identification method {method} by leave-clips-out CV ({scores}"
                f"{'; oe failed: ' + failed if failed else ''})",
            )

    system = system_estimator(params, fps, horizon=horizon, n_det=n_det, method=method).fit(us, ys)
    _log(
        progress,
        f"decoupled model: n_det = {system.n_det_}, n_stoch = {system.n_stoch_}, horizon "
        f"{system.horizon_} ({system.order_selection_['criterion']})",
    )
    # ICA gets exactly the signal the stochastic model describes: the innovations of the
    # final predictor, each clip started from its fitted initial states and offset
    es = system.innovations(us, ys, initial="training")
    # ... but only where they are innovations of the face: not at filled samples, not while
    # the predictor settles, not at tracking glitches (they would dominate the densities q_i)
    keep, innovation_counts = _innovation_mask(
        es, [m.mean(axis=1) for m in filled_masks], system, params
    )
    ica = DynamicICA(random_state=params.seed).fit(
        np.concatenate(es), lengths=[e.shape[0] for e in es], sample_mask=keep
    )
    _log(
        progress,
        f"dynamic ICA of the innovations done ({innovation_counts['kept']} of "
        f"{innovation_counts['total']} frames kept)",
    )

    triangles = triangulate(shape.mean_)
    renderer = None
    if params.textures:
        renderer = _fit_renderer(
            clips, seqs, ids, triangles, params.jpeg_quality, params.max_textures, progress
        )
    ref = clips[0].tracks
    sel = _select(ref, ids)
    meta = {
        "facedyn_version": __version__,
        "train_frames": [list(map(int, c.frames)) for c in clips],
        "train_sequences": [[q.clip, q.start, q.stop] for q in seqs],
        "n_points_tracked": int(usable.size),
        "points_dropped_filled": [int(v) for v in dropped],
        "filled_fraction": n_filled / max(n_samples, 1),
        "filled_weight": float(params.filled_weight),
        "n_train_frames": int(sum(q.stop - q.start for q in seqs)),
        "lead_estimated": lead_estimated,
        "corrections": list(getattr(system, "corrections_", [])),
        "order_selection": system.order_selection_,
        "lookahead": None if choice is None else choice.as_dict(),
        "method": method,
        "method_choice": method_choice,
        "innovations": innovation_counts,
        "fit_seconds": round(time.perf_counter() - t0, 3),
        "videos": [str(c.video) if c.video else "" for c in clips],
    }
    return FaceModel(
        audio_params=dataclasses.replace(audio_params, lead_ms=lead),
        audio_basis=basis,
        lead_ms=lead,
        shape=shape,
        system=system,
        ica=ica,
        renderer=renderer,
        fps=fps,
        frame_size=tuple(ref.frame_size),
        point_ids=ids,
        reference_points=np.asarray(ref.reference_points, np.float64)[sel],
        reference_frame=ref.reference_frame,
        triangles=triangles,
        fit_params=params,
        metadata=meta,
    )


def _innovation_mask(
    es: list[NDArray[np.float64]],
    filled_fractions: list[NDArray[np.float64]],
    system: DecoupledSubspaceID,
    params: FitParams,
) -> tuple[NDArray[np.bool_], dict[str, Any]]:
    """Rows of the concatenated innovations that the dynamic ICA fits on, and the counts.

    A row is left out, and counted once, under the first reason that applies: its frame has
    more than ``params.innovation_max_filled`` of its points filled (``"excluded_filled"``);
    it is one of the first ``params.innovation_start_frames`` of its sequence
    (``"excluded_start"``); it is a robust outlier among the rows left
    (``"excluded_outliers"``, :func:`facedyn.identify.ica.robust_outliers`). If fewer than
    :meth:`DynamicICA.min_samples` rows would be left, every row is kept, with a warning,
    and ``"fallback"`` says so.
    """
    lengths = [e.shape[0] for e in es]
    total = int(sum(lengths))
    p = es[0].shape[1]
    n_start = params.innovation_start_frames
    if n_start is None:
        n_start = int(system.horizon_)
    if int(n_start) < 0:
        raise FacedynError(
            f"innovation_start_frames must be >= 0 (or None for the horizon), got {n_start}."
        )
    limit = float(params.innovation_max_filled)
    if not 0.0 <= limit <= 1.0:
        raise FacedynError(f"innovation_max_filled must be in [0, 1], got {limit}.")
    filled = np.concatenate([np.asarray(f) > limit for f in filled_fractions])
    start = np.concatenate([np.arange(n) < int(n_start) for n in lengths])
    start &= ~filled
    candidate = ~filled & ~start
    k = params.innovation_outlier_threshold
    outliers = np.zeros(total, bool)
    if k is not None and candidate.sum() >= 2:
        outliers = robust_outliers(np.concatenate(es), float(k), candidate) & candidate
    keep = candidate & ~outliers
    fallback = bool(keep.sum() < DynamicICA.min_samples(p))
    if fallback:
        warnings.warn(
            f"only {int(keep.sum())} of the {total} training innovations are left after "
            f"leaving out {int(filled.sum())} frames with filled points, {int(start.sum())} "
            f"start frames and {int(outliers.sum())} outliers, fewer than the dynamic ICA's "
            f"{DynamicICA.min_samples(p)}: it is fitted on all of them (raise "
            "model.innovation_max_filled, lower model.innovation_start_frames, or give more "
            "training frames).",
            FacedynWarning,
            stacklevel=3,
        )
        keep = np.ones(total, bool)
    counts = {
        "total": total,
        "kept": int(keep.sum()),
        "excluded_filled": int(filled.sum()),
        "excluded_start": int(start.sum()),
        "excluded_outliers": int(outliers.sum()),
        "threshold": None if k is None else float(k),
        "start_frames": int(n_start),
        "max_filled_fraction": limit,
        "fallback": fallback,
    }
    return keep, counts


def _fit_renderer(
    clips: Sequence[TrainingClip],
    seqs: list[_Sequence],
    ids: NDArray[np.int64],
    triangles: NDArray[np.intp],
    jpeg_quality: int,
    max_textures: int,
    progress: bool,
) -> TextureRenderer:
    import cv2

    from facedyn.io.media import iter_frames

    total = sum(q.stop - q.start for q in seqs)
    keep = set(np.linspace(0, total - 1, min(total, max(1, max_textures))).round().astype(int))
    shapes, encoded, offset = [], [], 0
    for q in seqs:
        c = clips[q.clip]
        if c.video is None:
            raise FacedynError("textures need each training clip's video (TrainingClip.video).")
        raw = c.tracks.raw_points()[q.start : q.stop][:, _select(c.tracks, ids)]
        wanted = [k for k in range(q.stop - q.start) if offset + k in keep]
        if wanted:
            for k, frame in enumerate(iter_frames(c.video, start=q.start, stop=q.stop)):
                if offset + k not in keep:
                    continue
                ok, buf = cv2.imencode(
                    ".jpg", frame[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)]
                )
                if not ok:
                    raise FacedynError(f"{c.video}: could not encode training frame {q.start + k}.")
                encoded.append(buf.reshape(-1))
                shapes.append(raw[k])
        offset += q.stop - q.start
    _log(progress, f"textures: {len(encoded)} frames, {sum(e.size for e in encoded) >> 10} KiB")
    return TextureRenderer(triangles=triangles, jpeg_quality=jpeg_quality).fit(
        np.stack(shapes), encoded
    )


# -------------------------------------------------------------------------------- synthesis
@dataclass(frozen=True)
class Trajectories:
    """Synthesized motion.

    Attributes
    ----------
    points : ndarray of shape (n_samples, T, l, 2)
        Point positions, ``(x, y)`` pixels of the model's reference frame.
    y : ndarray of shape (n_samples, T, kw)
        Shape coordinates (eq. 2).
    u : ndarray of shape (T, k)
        Speech input the motion was driven by.
    fps : float
    mode : str
    seed : int
    """

    points: NDArray[np.float64]
    y: NDArray[np.float64]
    u: NDArray[np.float64]
    fps: float
    mode: str
    seed: int

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write ``points`` (samples, T, l, 2), ``y``, ``u``, ``fps``, ``mode``, ``seed`` (.npz)."""
        with atomic_path(path) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(
                fh,
                points=self.points.astype(np.float32),
                y=self.y,
                u=self.u,
                fps=np.float64(self.fps),
                mode=np.asarray(self.mode),
                seed=np.int64(self.seed),
                facedyn_version=np.asarray(__version__),
            )


@dataclass(frozen=True)
class StreamFrames:
    """Frames returned by one call of :meth:`Synthesizer.step_frames` (or ``finish_frames``).

    Attributes
    ----------
    u : ndarray of shape (n, k)
        Speech input of each frame.
    y : ndarray of shape (n, kw)
        Shape coordinates (eq. 2).
    points : ndarray of shape (n, l, 2)
        Point positions, ``(x, y)`` pixels.
    """

    u: NDArray[np.float64]
    y: NDArray[np.float64]
    points: NDArray[np.float64]


def _sample_seed(seed: int, index: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence(int(seed)).spawn(index + 1)[index])


def _sample_seeds(seed: int, n: int) -> list[np.random.Generator]:
    """``_sample_seed(seed, i)`` for ``i < n`` (the same children, spawned once)."""
    return [np.random.default_rng(c) for c in np.random.SeedSequence(int(seed)).spawn(n)]


def _psd_root(S: NDArray[np.float64]) -> NDArray[np.float64]:
    """``R`` with ``R R^T = S`` for a symmetric PSD ``S`` (negative rounding clipped)."""
    S = 0.5 * (S + S.T)
    evals, evecs = np.linalg.eigh(S)
    return evecs * np.sqrt(np.clip(evals, 0.0, None))


@dataclass(frozen=True)
class StartDistribution:
    """Where a calibrated sample of :class:`Synthesizer` starts: clip offset and ``x_s(0)``.

    Both are Gaussian: ``c ~ N(0, offset_cov)`` is added to ``y_mean_`` for the whole
    sample, ``x_s(0) ~ N(state_mean, state_cov)``.

    Attributes
    ----------
    offset_cov : ndarray of shape (p, p)
        Covariance of the clip offsets between training sequences, less their estimation
        noise (see :func:`start_distribution`).
    offset_cov_raw : ndarray of shape (p, p)
        Covariance of the fitted offsets ``system.offsets_`` as they are.
    offset_noise_cov : ndarray of shape (p, p)
        Their estimation noise that was taken out.
    state_mean : ndarray of shape (n_stoch,)
    state_cov : ndarray of shape (n_stoch, n_stoch)
        Stationary mean and covariance of ``x_s`` under the drawn innovations.
    innovation_cov : ndarray of shape (p, p)
        Covariance of the drawn innovations ``Re``.
    """

    offset_cov: NDArray[np.float64]
    offset_cov_raw: NDArray[np.float64]
    offset_noise_cov: NDArray[np.float64]
    state_mean: NDArray[np.float64]
    state_cov: NDArray[np.float64]
    innovation_cov: NDArray[np.float64]

    def output_cov(self, system: DecoupledSubspaceID) -> NDArray[np.float64]:
        """Spread of ``y(0)`` about its deterministic part: ``offset_cov + C_s P C_s^T + Re``."""
        C = system.C_s_
        return self.offset_cov + C @ self.state_cov @ C.T + self.innovation_cov


def start_distribution(
    system: DecoupledSubspaceID, ica: DynamicICA, mode: str = "full"
) -> StartDistribution:
    """The start of a calibrated sample: offset of an unseen clip, stationary ``x_s(0)``.

    Parameters
    ----------
    system : DecoupledSubspaceID
        Fitted model of eq. (3), with its per-sequence ``offsets_``.
    ica : DynamicICA
        Fitted innovation model (eq. 10).
    mode : {"full", "gaussian"}
        Which innovations are drawn: ``D v + mean_`` (covariance ``D D^T``) or
        ``N(mean_, covariance_)``.

    Returns
    -------
    StartDistribution

    Raises
    ------
    FacedynError
        ``mode`` is not a sampled mode, or ``A_s`` is not stable (no stationary state).

    Notes
    -----
    **Offset.** A new clip has its own registration residual ``c``, unknown from its speech;
    the training sequences' fitted offsets ``c_k`` (mean zero about ``y_mean_``) are samples
    of it. A Gaussian with their covariance is drawn rather than one of them resampled: with
    a dozen training clips resampling would give a dozen discrete offsets, and the Gaussian
    is what the sample covariance knows. Each ``c_k`` is the (GLS) mean of a stationary
    process over ``T_k`` frames and carries its estimation error, of covariance about
    ``S(0) / T_k`` with ``S(0) = H(1) Re_train H(1)^T`` the output spectrum of the
    stochastic subsystem at frequency 0 (``H(z) = I + C_s (zI - A_s)^{-1} K_s``,
    ``Re_train = innovation_cov_``). So ``offset_cov`` is the positive part (eigenvalues
    clipped at 0) of ``sum_k c_k c_k^T / (K - 1) - mean_k S(0) / T_k``: without the
    correction the spread of the stochastic subsystem would be counted twice. One training
    sequence gives no offset spread (0). The uncertainty of ``y_mean_`` itself
    (``offset_cov / K``) is neglected.

    **State.** ``x_s(t+1) = A_s x_s(t) + K_s e(t)`` with IID ``e`` of mean ``m_e`` and
    covariance ``Re`` is stationary at mean ``(I - A_s)^{-1} K_s m_e`` and covariance ``P``,
    the solution of the discrete Lyapunov equation ``P = A_s P A_s^T + K_s Re K_s^T``. Its
    distribution is taken Gaussian (the sum of many innovations filtered by ``A_s``).
    """
    if mode not in ("full", "gaussian"):
        raise FacedynError(
            f"start_distribution is for the sampled modes full and gaussian, got {mode!r}."
        )
    from scipy.linalg import solve_discrete_lyapunov

    p = system.C_d_.shape[0]
    A, K, C = system.A_s_, system.K_s_, system.C_s_
    ns = A.shape[0]
    D = np.asarray(ica.mixing_, np.float64)
    Re = D @ D.T if mode == "full" else np.asarray(ica.covariance_, np.float64)
    me = np.asarray(ica.mean_, np.float64)
    if ns:
        rho = float(np.max(np.abs(np.linalg.eigvals(A))))
        if rho >= 1.0:
            raise FacedynError(
                f"the stochastic subsystem is not stable (spectral radius of A_s {rho:.4f}), so "
                "it has no stationary state to start from; fit with stabilisation (the "
                "default of fit_face_model) or synthesize with calibrated=False."
            )
        P = solve_discrete_lyapunov(A, K @ Re @ K.T)
        P = 0.5 * (P + P.T)
        m = np.linalg.solve(np.eye(ns) - A, K @ me)
        H1 = np.eye(p) + C @ np.linalg.solve(np.eye(ns) - A, K)
    else:
        P, m, H1 = np.zeros((0, 0)), np.zeros(0), np.eye(p)
    cs = np.asarray(system.offsets_, np.float64).reshape(-1, p)
    n_seq = cs.shape[0]
    if n_seq >= 2:
        raw = cs.T @ cs / (n_seq - 1)
        lengths = np.asarray(system.sequence_lengths_, np.float64)
        S0 = H1 @ np.asarray(system.innovation_cov_, np.float64) @ H1.T
        noise = 0.5 * (S0 + S0.T) * float(np.mean(1.0 / lengths))
        root = _psd_root(raw - noise)
        offset = root @ root.T
    else:
        raw = noise = offset = np.zeros((p, p))
    return StartDistribution(
        offset_cov=offset,
        offset_cov_raw=raw,
        offset_noise_cov=noise,
        state_mean=m,
        state_cov=P,
        innovation_cov=Re,
    )


class Synthesizer:
    """Speech -> facial motion with a fitted :class:`FaceModel` (eq. 3 and 2).

    Parameters
    ----------
    model : FaceModel
    mode : {"full", "deterministic", "gaussian"}, default "full"
        ``full``: innovations ``e = D v``, ``v_i`` IID from the densities ``q_i`` (the paper);
        ``deterministic``: ``e = 0``, the conditional mean ``E[y | u]``;
        ``gaussian``: Gaussian ``e`` with the innovation covariance (a baseline).
    seed : int, default ``SynthesisParams.seed``
        Seed of the innovations; sample ``i`` uses the ``i``-th child of
        ``SeedSequence(seed)``, so a batch of N samples and N separate runs agree.
    sample : int, default 0
        Which sample stream :meth:`step` follows.
    calibrated : bool, default ``SynthesisParams.calibrated``
        In the sampled modes, start every sample from a clip offset drawn from the spread of
        the training clips' offsets and from a stochastic state drawn from its stationary
        distribution (:func:`start_distribution`), so that the samples' spread includes the
        unknown offset of a new clip and is stationary from the first frame. False: every
        sample starts on the typical clip's offset with ``x_s = 0`` (the model before;
        kept for ablations, it gives the same samples as then). The deterministic mode is
        not affected (it is ``E[y | u]``).

    Attributes
    ----------
    start_ : StartDistribution or None
        The start of the calibrated samples (None when not calibrated or deterministic).

    Notes
    -----
    Sample ``i`` draws, from its own child seed, first the offset (``p`` standard normals),
    then ``x_s(0)`` (``n_stoch``), then the innovations frame by frame; uncalibrated, only
    the innovations.
    The batch and streaming paths run the same per-frame recursion; speech features come from
    :func:`facedyn.speech.features.project` (batch) or
    :class:`facedyn.speech.features.StreamingPeriodogram`
    (stream), which agree to rounding error; the innovation draws consume the random stream
    row by row, so both paths give the same motion.
    """

    def __init__(
        self,
        model: FaceModel,
        mode: str = "full",
        seed: int = SynthesisParams.seed,
        sample: int = 0,
        calibrated: bool = SynthesisParams.calibrated,
    ) -> None:
        if mode not in MODES:
            raise FacedynError(f"mode must be one of {', '.join(MODES)}, got {mode!r}.")
        self.model = model
        self.mode = mode
        self.seed = int(seed)
        self.sample = int(sample)
        self.calibrated = bool(calibrated)
        self.start_: StartDistribution | None = None
        if self.calibrated and mode != "deterministic":
            self.start_ = start_distribution(model.system, model.ica, mode)
            self._offset_root = _psd_root(self.start_.offset_cov)
            self._state_root = _psd_root(self.start_.state_cov)
        self._stream: StreamingPeriodogram | None = None

    # -- the recursion -------------------------------------------------------------------
    def _draw(self, rng: np.random.Generator, n: int) -> NDArray[np.float64]:
        ica = self.model.ica
        p = self.model.system.C_d_.shape[0]
        if self.mode == "full":
            return ica.sample_innovations(n, rng)
        if self.mode == "gaussian":
            return ica.gaussian_sample_innovations(n, rng)
        return np.zeros((n, p))

    def _init_state(self, rng: np.random.Generator | None = None) -> dict[str, Any]:
        """The start of one sample (the one place that defines it): deterministic state,
        stochastic state and clip offset; calibrated samples draw the last two from ``rng``."""
        s = self.model.system
        p = s.C_d_.shape[0]
        # a model identified with det_initial="rest" starts its deterministic state at rest for
        # the first input (set by _advance, which sees it), as its cross-validation scored it
        rest = getattr(s, "det_initial", "fitted") == "rest"
        state = {
            "xd": None if rest else np.zeros(s.A_d_.shape[0]),
            "xs": np.zeros(s.A_s_.shape[0]),
            "offset": np.zeros(p),
        }
        if self.start_ is not None and rng is not None:
            state["offset"] = self._offset_root @ rng.standard_normal(p)
            z = rng.standard_normal(s.A_s_.shape[0])
            state["xs"] = self.start_.state_mean + self._state_root @ z
        return state

    def _advance(self, state: dict[str, Any], u: NDArray[np.float64], e: NDArray[np.float64]):
        """Shape coordinates y(t) for inputs u (n, k) and innovations e (n, p); updates state."""
        s = self.model.system
        uc = u - s.u_mean_
        out = np.empty((u.shape[0], s.C_d_.shape[0]))
        xd, xs = state["xd"], state["xs"]
        if xd is None:
            xd = rest_state(s.A_d_, s.B_d_, uc[0]) if u.shape[0] else None
        level = s.y_mean_ + state["offset"]
        for t in range(u.shape[0]):
            out[t] = s.C_d_ @ xd + s.D_d_ @ uc[t] + s.C_s_ @ xs + e[t] + level
            xd = s.A_d_ @ xd + s.B_d_ @ uc[t]
            xs = s.A_s_ @ xs + s.K_s_ @ e[t]
        state["xd"], state["xs"] = xd, xs
        return out

    def _points(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.model.shape.inverse_transform(y)

    # -- batch ---------------------------------------------------------------------------
    def speech_input(self, audio: Audio, n_frames: int | None = None) -> NDArray[np.float64]:
        """u(t) of ``audio`` through the model's speech basis, shape (T, k)."""
        m = self.model
        return project(audio, m.audio_basis, m.fps, n_frames, m.audio_params, m.lead_ms)

    def synthesize(
        self,
        audio: Audio,
        n_samples: int = SynthesisParams.samples,
        n_frames: int | None = None,
        progress: bool = False,
    ) -> Trajectories:
        """Synthesize ``n_samples`` independent motions for the same speech.

        Parameters
        ----------
        audio : Audio
            Any speech (any rate; stereo is down-mixed).
        n_samples : int, default ``SynthesisParams.samples``
        n_frames : int, optional
            Frames to synthesize (default: all the audio covers, ``floor(duration * fps)``).
        progress : bool, default False
            A progress bar over the samples (see :mod:`facedyn._progress`).

        Returns
        -------
        Trajectories

        Raises
        ------
        AudioFeatureError
            Audio too short for one frame, or NaN/Inf samples.
        """
        if n_samples < 1:
            raise FacedynError(f"n_samples must be >= 1, got {n_samples}.")
        _check_audio(audio, self.model.fps)
        return self.synthesize_input(self.speech_input(audio, n_frames), n_samples, progress)

    def synthesize_input(
        self, u: ArrayLike, n_samples: int = SynthesisParams.samples, progress: bool = False
    ) -> Trajectories:
        """Like :meth:`synthesize`, driven by given speech input ``u`` of shape (T, k).

        Raises
        ------
        FacedynError
            ``n_samples < 1`` or ``u`` not of shape (T, k) with the model's ``k``.
        """
        if n_samples < 1:
            raise FacedynError(f"n_samples must be >= 1, got {n_samples}.")
        k = self.model.system.D_d_.shape[1]
        u = as_array(
            u, "u", ("T", k), error=FacedynError, empty=True, layout="(the model's speech input)"
        )
        ys, pts = [], []
        desc = f"synthesize ({self.mode}, {u.shape[0]} frames)"
        with Progress(n_samples, desc, unit="sample", enabled=progress) as bar:
            for rng in _sample_seeds(self.seed, n_samples):
                state = self._init_state(rng)
                e = self._draw(rng, u.shape[0])
                y = self._advance(state, u, e)
                ys.append(y)
                pts.append(self._points(y))
                bar.update()
        return Trajectories(
            points=np.stack(pts),
            y=np.stack(ys),
            u=u,
            fps=self.model.fps,
            mode=self.mode,
            seed=self.seed,
        )

    # -- streaming -----------------------------------------------------------------------
    def start(self, rate: float) -> None:
        """Begin a stream of audio at ``rate`` Hz (resets the state)."""
        m = self.model
        ap = m.audio_params
        self._stream = StreamingPeriodogram(
            rate, m.fps, ap.window_ms, ap.n_coeffs, ap.log_power, m.lead_ms, params=ap
        )
        self._rng = _sample_seed(self.seed, self.sample)
        self._state = self._init_state(self._rng)

    def _emit(self, P: NDArray[np.float64]) -> StreamFrames:
        m = self.model
        if P.shape[0] == 0:
            kw, k = m.system.C_d_.shape[0], m.system.D_d_.shape[1]
            return StreamFrames(np.zeros((0, k)), np.zeros((0, kw)), np.zeros((0, m.n_points, 2)))
        u = m.audio_basis.transform(P)
        e = self._draw(self._rng, u.shape[0])
        y = self._advance(self._state, u, e)
        return StreamFrames(u=u, y=y, points=self._points(y))

    def _check_started(self, what: str) -> StreamingPeriodogram:
        if self._stream is None:
            raise FacedynError(f"call start(rate) before {what}().")
        return self._stream

    def step_frames(self, chunk: ArrayLike) -> StreamFrames:
        """Like :meth:`step`, returning the frames' speech input and shape coordinates too."""
        stream = self._check_started("step")
        x = np.asarray(chunk, dtype=np.float64)
        check_finite(x, "audio chunk", error=AudioFeatureError, at=("sample",))
        return self._emit(stream.push(x))

    def step(self, chunk: ArrayLike) -> NDArray[np.float64]:
        """Feed audio samples; return the shapes of the frames now complete, (n, l, 2).

        Causal: frame ``t`` is emitted once the audio up to ``t / fps + lead + window / 2``
        has arrived (and the audio covers the frame's period; see
        :meth:`facedyn.speech.features.StreamingPeriodogram.samples_needed`).
        Cost per frame is constant; memory is bounded.
        """
        return self.step_frames(chunk).points

    def finish_frames(self) -> StreamFrames:
        """Like :meth:`finish`, returning the frames' speech input and shape coordinates too."""
        out = self._emit(self._check_started("finish").finish())
        self._stream = None
        return out

    def finish(self) -> NDArray[np.float64]:
        """End the stream; return the remaining frames, (n, l, 2)."""
        return self.finish_frames().points


def _check_audio(audio: Audio, fps: float) -> None:
    x = np.asarray(audio.samples)
    check_finite(
        x, "the speech", error=AudioFeatureError, at=("sample",), fix="give a valid sound file"
    )
    if x.shape[0] / audio.rate < 1.0 / fps:
        raise AudioTooShortError(
            f"the speech lasts {x.shape[0] / audio.rate:.4f} s, shorter than one video frame "
            f"({1.0 / fps:.4f} s at {fps:g} fps): nothing to synthesize; give longer audio."
        )
