"""One function per workflow stage: read the inputs, call the science, write the outputs.

The command line (:mod:`facedyn.cli`) and the Snakemake rules (``workflow/scripts``) call these
same functions. Every file is written atomically (see :mod:`facedyn._atomic`).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from facedyn._atomic import atomic_path

PathLike = str | os.PathLike[str]

log = logging.getLogger(__name__)


def run_logged(log: PathLike, fn, *args: Any, **kwargs: Any) -> Any:
    """Run ``fn(*args, **kwargs)`` with its log records and standard error going to ``log``.

    Used by the Snakemake scripts: a failure writes its message (a facedyn error) or its
    traceback (anything else) into the log before it propagates, so the rule's log says why.
    Progress bars stay silent there (not a terminal); each logs one summary line instead.
    """
    import contextlib
    import sys
    import traceback

    from facedyn._progress import configure_logging
    from facedyn.errors import FacedynError

    configure_logging(0)  # to sys.stderr, which is the log file in the block below
    with open(log, "w", encoding="utf-8") as fh, contextlib.redirect_stderr(fh):
        try:
            return fn(*args, **kwargs)
        except FacedynError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise
        except BaseException:
            traceback.print_exc(file=sys.stderr)
            raise


def for_each_clip(
    fn: Callable[[Any], Any], items: Sequence[Any], what: str, name: Callable[[Any], Any]
) -> None:
    """``fn(item)`` for each item of one batch job, one log line each (``what``, the
    position in the batch, ``name(item)``: the file the call writes): a job of the workflow
    does a batch of clips, as its start-up costs more than one short clip."""
    for i, item in enumerate(items, start=1):
        log.info("%s %d/%d: %s", what, i, len(items), name(item))
        fn(item)


def write_json(path: PathLike, data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented, key-sorted JSON (reruns give identical bytes)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=_jsonable) + "\n")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def load_reference(path: PathLike):
    """The point set to reuse: a ``tracks.npz`` or a face model written by ``facedyn fit``."""
    import zipfile

    from facedyn.tracking import load_tracks

    try:
        with zipfile.ZipFile(path) as z:
            is_model = "__header__.npy" in z.namelist()
    except (OSError, zipfile.BadZipFile):
        is_model = False
    if is_model:
        from facedyn.synthesis import load_face_model

        return load_face_model(path).tracks_reference()
    return load_tracks(path)


# ---------------------------------------------------------------------------- parameters
def as_tracking_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.tracking.TrackingParams` from the config's ``tracking:`` section.

    YAML lists become the tuples the dataclass holds (``face_fraction``, ``polygon``).
    """
    from facedyn.tracking import TrackingParams

    fields = dict(params or {})
    for key in ("face_fraction", "polygon"):
        if fields.get(key) is not None:
            fields[key] = tuple(tuple(v) if isinstance(v, list | tuple) else v for v in fields[key])
    return TrackingParams(**fields)


def as_audio_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.audio.AudioParams` from the config's ``audio:`` section."""
    from facedyn.audio import AudioParams

    return AudioParams(**dict(params or {}))


def as_fit_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.synthesis.FitParams` from the config's ``model:`` section."""
    from facedyn.synthesis import FitParams

    return FitParams(**dict(params or {}))


# ------------------------------------------------------------------------------- tracking
def track_clip(
    video: PathLike,
    out: PathLike,
    params: Mapping[str, Any] | None = None,
    *,
    reference: PathLike | None = None,
    figure: PathLike | None = None,
    stats: PathLike | None = None,
):
    """Track one clip and write ``tracks.npz`` (+ statistics JSON and the Fig. 2 QC figure).

    Parameters
    ----------
    video : path
        The clip's video.
    out : path
        Output ``tracks.npz`` (its statistics are written beside it as ``.json``).
    params : mapping, optional
        Fields of :class:`facedyn.tracking.TrackingParams` (the config's ``tracking:`` section).
    reference : path, optional
        A ``tracks.npz`` of the dataset's reference clip (or a model) whose point set is reused.
    figure, stats : path, optional
        Where to write the tracked-points figure and another copy of the statistics JSON.
    """
    from facedyn.tracking import track

    ref = load_reference(reference) if reference else None
    tracks = track(video, as_tracking_params(params), reference=ref, progress=True)
    tracks.save(out)
    if stats is not None and Path(stats) != Path(out).with_suffix(".json"):
        write_json(stats, tracks.stats)
    if figure:
        from facedyn import plots  # matplotlib only when a figure is asked for

        plots.plot_tracked_points(tracks, figure)
    return tracks


def audio_features_clip(
    media: PathLike,
    out: PathLike,
    params: Mapping[str, Any] | None = None,
    *,
    tracks: PathLike | None = None,
    fps: float | None = None,
    n_frames: int | None = None,
    train_fraction: float = 0.5,
    figure: PathLike | None = None,
):
    """Per-frame speech features of one clip on their own: periodograms and a PCA u(t).

    ``facedyn audio-features`` (a look at one clip's speech). The frame rate and count come
    from ``tracks`` (whose motion also drives an automatic lead estimate) or from ``fps`` and
    ``n_frames``; the PCA is fitted on the first ``train_fraction`` of the frames. A fitted
    model has its own basis over every training clip: :func:`speech_figure` shows that one.
    """
    from facedyn import plots
    from facedyn.audio import extract_features
    from facedyn.errors import ConfigError
    from facedyn.media import read_audio
    from facedyn.shape import motion_energy
    from facedyn.tracking import load_tracks

    mouth = None
    if tracks is not None:
        tr = load_tracks(tracks)
        fps, n_frames = tr.fps, tr.points.shape[0]
        mouth = motion_energy(tr.points)
    if fps is None or n_frames is None:
        raise ConfigError(
            "audio features need the video's frame rate and length: give --tracks "
            "or both --fps and --frames."
        )
    audio = read_audio(media)
    n_train = max(1, round(train_fraction * n_frames))
    feats = extract_features(
        audio, fps, n_frames, as_audio_params(params), train=(0, n_train), mouth_motion=mouth
    )
    feats.save(out)
    if figure:
        plots.plot_audio_features(feats, audio.samples, audio.rate, figure)
    return feats


def list_outputs(config_path: PathLike) -> list[str]:
    """Lines naming what the workflow wrote for ``config_path`` (printed by ``make demo``)."""
    from facedyn.config import read_config

    cfg = read_config(config_path)
    # every output of a dataset, its clips' tracks too, is under results/{dataset}/
    names = [d["name"] for d in cfg["datasets"]] or [cfg["dataset"]]
    folders = [Path("results") / n for n in names]
    if cfg["datasets"]:
        folders.append(Path("results") / "summary")
    shown = {".png", ".svg", ".mp4", ".tsv", ".html"}
    lines = []
    for folder in folders:
        files = sorted(p for p in folder.rglob("*") if p.is_file()) if folder.is_dir() else []
        lines.append(f"{folder}/: {len(files)} files")
        lines += [f"  {p}" for p in files if p.suffix in shown and "sweep/nd~" not in str(p)]
    for folder in folders:
        lines += _tracking_note(folder)
    report = Path("results/report.html")
    if report.is_file():
        lines.append(f"report: {report}  (open it in a browser)")
    return lines


def _tracking_note(folder: Path) -> list[str]:
    """Which landmark backend tracked the clips under ``folder``, and the frames left
    untracked (no trustworthy face): said where a user looks, after ``make demo``."""
    stats = [json.loads(p.read_text()) for p in sorted(folder.glob("clips/*/tracks.json"))]
    if not stats:
        return []
    engines = sorted({str(s.get("landmarks")) for s in stats if s.get("landmarks")})
    untrusted: dict[str, int] = {}
    for s in stats:
        for k, v in (s.get("untrusted_frames") or {}).items():
            untrusted[k] = untrusted.get(k, 0) + int(v)
    untracked = sum(int(s.get("untracked_frames", 0)) for s in stats)
    frames = sum(int(s.get("n_frames", 0)) for s in stats)
    lines = []
    if engines:
        lines.append(f"{folder}: facial landmarks by {', '.join(engines)} ({len(stats)} clips)")
    else:
        lines.append(
            f"WARNING {folder}: no facial-landmark detector ran; the tracker used the Haar face "
            f"box, whose lip opening follows the lips far less closely (README, 'Facial "
            f"landmarks'): run `make install` again, which installs one for this Python."
        )
    if untracked:
        why = ", ".join(f"{v} {k}" for k, v in untrusted.items() if v) or "no face found"
        lines.append(f"{folder}: {untracked} of {frames} frames untracked ({why})")
    return lines


# ------------------------------------------------------------------------- fit / synthesize
def parse_clip(spec: str) -> tuple[Path, Path]:
    """``VIDEO`` or ``VIDEO:SOUND`` -> (video, sound); the sound defaults to the video's track."""
    p = Path(spec)
    if p.exists() or ":" not in spec:
        return p, p
    video, _, sound = spec.rpartition(":")
    return Path(video), Path(sound)


def training_clips(tracks: list, sounds: list[PathLike], videos: list, split=None) -> list:
    """One :class:`~facedyn.synthesis.TrainingClip` per training clip, its frames by ``split``.

    ``tracks`` holds paths of ``tracks.npz`` files or :class:`~facedyn.tracking.Tracks`;
    ``sounds`` and ``videos`` are parallel lists (``videos`` may hold None: no textures).
    """
    from facedyn.media import read_audio
    from facedyn.split import train_range
    from facedyn.synthesis import TrainingClip
    from facedyn.tracking import Tracks, load_tracks

    clips = []
    for t, s, v in zip(tracks, sounds, videos, strict=True):
        tr = t if isinstance(t, Tracks) else load_tracks(t)
        clips.append(TrainingClip(tr, read_audio(s), train_range(tr.points.shape[0], split), v))
    return clips


def _sweep_choice(chosen: PathLike | None, audio, fit, sweep) -> tuple[dict, dict, dict | None]:
    """The audio and model sections with the sweep's choice (``chosen``) laid over them.

    Returns (audio, model, what to record in the model's metadata, or None without a
    choice). ``model.from_sweep`` true without a ``chosen.json`` is an error.
    """
    from facedyn.errors import ConfigError
    from facedyn.sweep import apply_settings, settings_from_choice

    audio, fit = dict(audio or {}), dict(fit or {})
    if chosen is None:
        if fit.get("from_sweep"):
            raise ConfigError(
                "model.from_sweep is true but no sweep choice was given: the workflow's fit "
                "rule passes results/{dataset}/sweep/chosen.json; on the command line give "
                "--sweep-chosen PATH, or set model.from_sweep: false (--no-from-sweep)."
            )
        return audio, fit, None
    try:
        doc = json.loads(Path(chosen).read_text())
    except FileNotFoundError:
        raise ConfigError(
            f"{chosen}: no such sweep choice; run the sweep first (its sweep_summary rule "
            "writes results/{dataset}/sweep/chosen.json) or set model.from_sweep: false."
        ) from None
    except json.JSONDecodeError as exc:
        raise ConfigError(
            f"{chosen}: not JSON ({exc}); run the sweep again (snakemake --forcerun "
            "sweep_summary) or set model.from_sweep: false."
        ) from None
    features = audio.get("features") or as_audio_params().features
    settings = settings_from_choice(doc, str(chosen), sweep=sweep, audio_features=features)
    audio, fit = apply_settings(settings, audio, fit)
    record = {
        "file": str(chosen),
        "settings": settings,
        **{
            kind: {k: doc[kind].get(k) for k in ("criterion", "column", "score")}
            for kind in ("deterministic", "stochastic")
            if isinstance(doc.get(kind), Mapping)
        },
    }
    return audio, fit, record


def _fit_and_save(
    clips: list,
    out: PathLike,
    audio,
    fit,
    summary: PathLike | None,
    chosen: PathLike | None = None,
    sweep: Mapping[str, Any] | None = None,
):
    from facedyn.synthesis import fit_face_model

    audio, fit, record = _sweep_choice(chosen, audio, fit, sweep)
    model = fit_face_model(clips, as_audio_params(audio), as_fit_params(fit), progress=True)
    if record is not None:
        model.metadata["sweep_choice"] = record
        log.info("fit: settings from the sweep (%s): %s", chosen, record["settings"])
    model.save(out)
    if summary is not None:
        write_json(summary, model_summary(model))
    return model


def fit_dataset(
    tracks: list[PathLike],
    sounds: list[PathLike],
    videos: list[PathLike],
    out: PathLike,
    *,
    split: Mapping[str, Any] | None = None,
    audio_params: Mapping[str, Any] | None = None,
    fit_params: Mapping[str, Any] | None = None,
    summary: PathLike | None = None,
    chosen: PathLike | None = None,
    sweep: Mapping[str, Any] | None = None,
):
    """Fit the face model on the training frames of each clip (by ``split``) and save it.

    ``tracks``, ``sounds`` and ``videos`` are parallel lists (one entry per training clip,
    tracked with one shared point set). Writes ``out`` (the model) and, if given, a JSON
    ``summary`` of the identified model (:func:`model_summary`).

    With ``chosen`` (the sweep's ``chosen.json``; the workflow passes it when
    ``model.from_sweep`` is true) its features and ``u_dim`` replace the audio section's and
    its ``n_det`` and ``n_stoch`` the model section's (an automatic choice stays automatic),
    after checking them against ``sweep`` (the config's grid) and the grid the file records;
    the model's metadata records the choice (``sweep_choice``) and ``fit_params.from_sweep``.

    Raises
    ------
    ConfigError
        ``chosen`` is missing a setting, names one outside the grid or chose nothing; or
        ``fit_params`` says ``from_sweep`` without a ``chosen``.
    """
    clips = training_clips(tracks, sounds, videos, split)
    return _fit_and_save(clips, out, audio_params, fit_params, summary, chosen, sweep)


def fit_clips(
    specs: list[str],
    out: PathLike,
    *,
    tracking: Mapping[str, Any] | None = None,
    audio_params: Mapping[str, Any] | None = None,
    fit_params: Mapping[str, Any] | None = None,
    split: Mapping[str, Any] | None = None,
    tracks_dir: PathLike | None = None,
    summary: PathLike | None = None,
    chosen: PathLike | None = None,
    sweep: Mapping[str, Any] | None = None,
):
    """``facedyn fit CLIP [CLIP ...]``: track (one shared point set), features, identification.

    Each spec is a video with its sound track or ``VIDEO:SOUND``. The first clip is the
    reference: points are detected on its first frame and carried into the others. With the
    same clips, parameters and split this gives the model the workflow's rules do (they track
    each clip, then call :func:`fit_dataset`). ``chosen`` and ``sweep`` as there.
    """
    from facedyn.tracking import track

    tp = as_tracking_params(tracking)
    tracks, sounds, videos, reference = [], [], [], None
    for spec in specs:
        video, sound = parse_clip(spec)
        tr = track(video, tp, reference=reference, progress=True)
        if tracks_dir is not None:
            tr.save(Path(tracks_dir) / f"{Path(video).stem}.tracks.npz")
        reference = reference or tr
        tracks.append(tr)
        sounds.append(sound)
        videos.append(video)
    clips = training_clips(tracks, sounds, videos, split)
    return _fit_and_save(clips, out, audio_params, fit_params, summary, chosen, sweep)


def _bounds(model) -> list[str]:
    """Every automatic choice of the fit that landed on the largest value it was allowed (a
    bound, not a count), by name."""
    out = []
    look = model.metadata.get("lookahead") or {}
    out += [f"lookahead.{k}" for k, v in (look.get("at_bound") or {}).items() if v]
    sel = model.system.order_selection_
    out += [k for k in ("n_det", "n_stoch") if isinstance(sel.get(k), dict) and sel[k]["at_cap"]]
    return out


def model_summary(model) -> dict[str, Any]:
    """JSON-able description of a fitted face model (for people and the report)."""
    s, ica = model.system, model.ica

    def eig(a):
        ev = np.linalg.eigvals(a) if a.size else np.zeros(0)
        return [[float(v.real), float(v.imag)] for v in sorted(ev, key=lambda z: -abs(z))]

    return {
        "n_points": model.n_points,
        "shape_components": int(model.shape.n_components_),
        "shape_explained_variance": float(np.sum(model.shape.explained_variance_ratio_)),
        "u_dim": int(model.audio_basis.n_components_),
        "lead_ms": float(model.lead_ms),
        "n_det": int(s.n_det_),
        "n_stoch": int(s.n_stoch_),
        "singular_values_det": [float(v) for v in s.singular_values_det_[:12]],
        "singular_values_stoch": [float(v) for v in s.singular_values_stoch_[:12]],
        "eig_A_d": eig(s.A_d_),
        "eig_A_s": eig(s.A_s_),
        "innovation_kurtosis": [float(k) for k in ica.kurtosis_],
        "innovation_normality_p": [float(p) for p in ica.normality_pvalue_],
        "corrections": list(s.corrections_),
        "method": str(s.method),
        "horizon": int(s.horizon_),
        "order_selection": s.order_selection_,
        "from_sweep": bool(getattr(model.fit_params, "from_sweep", False)),
        "sweep_choice": model.metadata.get("sweep_choice"),
        # the look-ahead / horizon / n_det search (its table, and whether a choice is a bound),
        # the paper-or-oe choice, the innovations left out of the ICA, the fitting time
        "lookahead": model.metadata.get("lookahead"),
        "method_choice": model.metadata.get("method_choice"),
        "innovations": model.metadata.get("innovations"),
        "refinement": getattr(s, "refinement_", None),
        "at_bound": _bounds(model),
        **{
            k: v
            for k, v in model.metadata.items()
            if k in ("n_train_frames", "train_frames", "fit_seconds")
        },
    }


def synthesize_audio(
    model_path: PathLike,
    sound: PathLike,
    out: PathLike | None = None,
    *,
    samples: int = 1,
    seed: int = 0,
    mode: str = "full",
    trajectories: PathLike | None = None,
    n_frames: int | None = None,
    calibrated: bool = True,
):
    """Synthesize motion for ``sound`` with a saved model; write the video and/or trajectories.

    The video (``out``) shows the textured face of sample 0 with the speech as its sound
    track; ``trajectories`` gets every sample's points.
    """
    from facedyn.media import read_audio
    from facedyn.render import render_video
    from facedyn.synthesis import Synthesizer, load_face_model

    model = load_face_model(model_path)
    audio = read_audio(sound)
    traj = Synthesizer(model, mode=mode, seed=seed, calibrated=calibrated).synthesize(
        audio, samples, n_frames, progress=True
    )
    if trajectories is not None:
        traj.save(trajectories)
    if out is not None:
        render_video(model, traj.points[0], audio, out, progress=True)
    return traj


# ------------------------------------------------------------------------------ evaluation
def _present_model_points(tracks, model) -> tuple[np.ndarray, np.ndarray]:
    """The model's points that these tracks kept: points (T, l', 2) and their model indices."""
    from facedyn.errors import TrackingError

    where = {int(v): i for i, v in enumerate(tracks.point_ids)}
    idx = np.asarray([k for k, i in enumerate(model.point_ids) if int(i) in where], np.intp)
    if idx.size < 3:
        raise TrackingError(
            f"only {idx.size} of the model's {model.n_points} points were tracked in this clip; "
            "check the tracks (a different speaker or camera?)."
        )
    cols = [where[int(model.point_ids[k])] for k in idx]
    return tracks.points[:, cols].astype(np.float64), idx


def _test_part(model, tracks_path: PathLike, sound: PathLike, split: Mapping[str, Any]):
    """Tracks, test frame range and the speech under it of one test clip."""
    from facedyn.media import read_audio
    from facedyn.split import audio_frames, held_out_range, split_audio
    from facedyn.tracking import load_tracks

    tr = load_tracks(tracks_path)
    a, b = held_out_range(tr.points.shape[0], split)
    audio = read_audio(sound)
    b = max(a + 1, audio_frames(audio, model.fps, b))  # frames the sound covers
    return tr, (a, b), split_audio(audio, model.fps, a, b)


def _as_evaluate_params(params: Mapping[str, Any] | None):
    from facedyn.protocol import EvaluateParams

    fields = {f.name for f in dataclasses.fields(EvaluateParams)}
    return EvaluateParams(**{k: v for k, v in dict(params or {}).items() if k in fields})


def fit_baselines_dataset(
    model_path: PathLike,
    train_tracks: list[PathLike],
    train_sounds: list[PathLike],
    out: PathLike,
    *,
    split: Mapping[str, Any],
    params: Mapping[str, Any] | None = None,
    summary: PathLike | None = None,
):
    """Fit every baseline once on the model's training sequences; save them (one file).

    ``summary`` (JSON) gets what each baseline chose (window, penalty, orders, SIPPY's order
    and horizon) and the ones skipped, with why.
    """
    from facedyn._evaluation_io import training_set
    from facedyn.baselines import baseline_info
    from facedyn.model import FacedynModel, save_model
    from facedyn.protocol import fit_baselines
    from facedyn.synthesis import load_face_model

    model = load_face_model(model_path)
    clips = training_clips(train_tracks, train_sounds, [None] * len(train_tracks), split)
    fitted, skipped = fit_baselines(model, training_set(clips, model), _as_evaluate_params(params))
    info = {k: baseline_info(k, b) for k, b in fitted.items()}
    save_model(
        out,
        FacedynModel(
            components=fitted,
            metadata={"kind": "facedyn.Baselines", "skipped": skipped, "info": info},
        ),
    )
    if summary is not None:
        write_json(summary, {"baselines": info, "skipped": skipped})
    return fitted, skipped


def load_baselines(path: PathLike) -> tuple[dict[str, Any], dict[str, str]]:
    """The baselines written by :func:`fit_baselines_dataset`: (fitted, skipped)."""
    import facedyn.baselines  # noqa: F401 (registers the classes a file may rebuild)
    from facedyn.errors import CorruptModelError
    from facedyn.model import load_model

    m = load_model(path)
    if m.metadata.get("kind") != "facedyn.Baselines":
        raise CorruptModelError(
            f"{path} is a facedyn model file but not fitted baselines; write it with the "
            "workflow's rule baselines (facedyn.stages.fit_baselines_dataset)."
        )
    return dict(m.components), dict(m.metadata.get("skipped", {}))


def evaluate_clip(
    model_path: PathLike,
    train_tracks: list[PathLike],
    train_sounds: list[PathLike],
    test_tracks: PathLike,
    test_sound: PathLike,
    out_tsv: PathLike,
    out_json: PathLike,
    out_npz: PathLike,
    *,
    split: Mapping[str, Any],
    params: Mapping[str, Any] | None = None,
    seed: int = 0,
    out_units: PathLike | None = None,
    video: PathLike | None = None,
    truth: PathLike | None = None,
    baselines: PathLike | None = None,
    out_observed_tsv: PathLike | None = None,
    calibrated: bool = True,
):
    """Cross-validate a model on one test clip against the baselines; write the metrics.

    The baselines are fitted on exactly the model's training sequences; only the test
    samples that were measured inside the tracked segments are scored. Writes the metrics
    table over the whole test part (TSV), the per-unit table the bootstrap resamples
    (``out_units``), the metadata with every metric (JSON) and the per-method synthesized
    points, per-point errors, PIT histograms and spectra (NPZ, for the figures). ``params``
    is the config's ``evaluate:`` section; ``video`` lets the landmark detector measure the
    inner-lip opening of the test frames; ``baselines`` the baselines fitted once for the
    dataset (:func:`fit_baselines_dataset`; default: fitted here). With ``truth`` (the demo
    clip's ``truth.npz``), the JSON also compares the identified model with the generating one.
    With ``out_observed_tsv``, also the observed-start protocol
    (:func:`facedyn.protocol.evaluate_observed`: the first 0.2 s observed) beside the cold
    start, both scored on the frames after the observed window (TSV, columns ``protocol``,
    ``method`` and the metrics).
    """
    from facedyn._evaluation_io import training_points, training_set
    from facedyn.synthesis import load_face_model

    model = load_face_model(model_path)
    if baselines is not None and model.metadata.get("train_sequences"):
        train = training_points(train_tracks, model)  # no speech needed: baselines are fitted
    else:
        clips = training_clips(train_tracks, train_sounds, [None] * len(train_tracks), split)
        train = training_set(clips, model)
    fitted = load_baselines(baselines) if baselines is not None else None
    return _evaluate_loaded(
        model,
        train,
        fitted,
        test_tracks,
        test_sound,
        out_tsv,
        out_json,
        out_npz,
        split=split,
        params=params,
        seed=seed,
        out_units=out_units,
        video=video,
        truth=truth,
        out_observed_tsv=out_observed_tsv,
        calibrated=calibrated,
    )


def evaluate_clips(
    model_path: PathLike,
    train_tracks: list[PathLike],
    baselines: PathLike,
    clips: list[Mapping[str, Any]],
    **kwargs: Any,
) -> None:
    """:func:`evaluate_clip` on several test clips (one workflow job): the model, its
    training sequences and the baselines are read once. Each entry of ``clips`` holds one
    clip's ``test_tracks``, ``test_sound``, ``out_tsv``, ``out_json``, ``out_npz`` and its
    optional keywords (``video``, ``truth``, ``out_units``, ``out_observed_tsv``); ``kwargs``
    are shared (``split``, ``params``, ``seed``, ``calibrated``)."""
    from facedyn._evaluation_io import training_points
    from facedyn.synthesis import load_face_model

    model = load_face_model(model_path)
    train = training_points(train_tracks, model)
    fitted = load_baselines(baselines)
    for_each_clip(
        lambda c: _evaluate_loaded(model, train, fitted, **c, **kwargs),
        clips,
        "evaluate",
        lambda c: c["out_tsv"],
    )


def _evaluate_loaded(
    model,
    train,
    fitted,
    test_tracks: PathLike,
    test_sound: PathLike,
    out_tsv: PathLike,
    out_json: PathLike,
    out_npz: PathLike,
    *,
    split: Mapping[str, Any],
    params: Mapping[str, Any] | None = None,
    seed: int = 0,
    out_units: PathLike | None = None,
    video: PathLike | None = None,
    truth: PathLike | None = None,
    out_observed_tsv: PathLike | None = None,
    calibrated: bool = True,
):
    """:func:`evaluate_clip` once the model, its training set and the baselines are read."""
    from facedyn._evaluation_io import test_part
    from facedyn.protocol import evaluate_split
    from facedyn.tracking import load_tracks
    from facedyn.truth import compare_to_truth

    ep = _as_evaluate_params(params)
    test_tr = load_tracks(test_tracks)
    part, (a, b), source = test_part(
        model,
        test_tr,
        test_sound,
        split,
        video=video,
        block_seconds=ep.block_seconds,
        landmarks=ep.landmarks,
    )
    ev = evaluate_split(model, train, part, ep, seed=seed, baselines=fitted, calibrated=calibrated)
    meta = dict(ev.meta)
    meta["test_frames"] = [int(a), int(b)]
    meta["excluded"] = dict(meta["excluded"], frames_without_sound=int(test_tr.n_frames - b))
    meta["landmark_truth"] = source
    if truth is not None:
        from facedyn.demo import load_truth

        meta["model_vs_truth"] = compare_to_truth(model, load_truth(truth))
    ev = dataclasses.replace(ev, meta=meta)
    ev.save(out_tsv, out_json, out_units)
    if out_observed_tsv is not None:
        from facedyn.protocol import evaluate_observed

        obs = evaluate_observed(
            model, train, part, ep, seed=seed, baselines=fitted, calibrated=calibrated
        )
        with atomic_path(out_observed_tsv) as tmp:
            obs.table.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")
    spectra = ev.spectra
    with atomic_path(out_npz) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh,
            test_frames=np.asarray([a, b]),
            fps=np.float64(model.fps),
            methods=np.asarray(list(ev.synth)),
            freqs=np.asarray(spectra["freqs"], np.float64),
            freqs_velocity=np.asarray(spectra["freqs_velocity"], np.float64),
            **{f"synth_{k}": v.astype(np.float32) for k, v in ev.synth.items()},
            **{f"error_{k}": v.astype(np.float32) for k, v in ev.per_point_error.items()},
            **{f"pit_{k}": np.asarray(v, np.int64) for k, v in ev.pit.items()},
            **{f"psd_aperture_{k}": np.asarray(v) for k, v in spectra["aperture"].items()},
            **{f"psd_velocity_{k}": np.asarray(v) for k, v in spectra["velocity"].items()},
        )
    return ev


# --------------------------------------------------------------- synthesis of a test part
def synthesize_test(
    model_path: PathLike,
    tracks: PathLike,
    sound: PathLike,
    out: PathLike,
    *,
    split: Mapping[str, Any],
    samples: int = 5,
    seed: int = 0,
    mode: str = "full",
    calibrated: bool = True,
):
    """Synthesize the test part of a clip from its speech; write the trajectories (.npz)."""
    from facedyn.synthesis import Synthesizer, load_face_model

    model = load_face_model(model_path)
    _, (a, b), audio = _test_part(model, tracks, sound, split)
    traj = Synthesizer(model, mode=mode, seed=seed, calibrated=calibrated).synthesize(
        audio, samples, n_frames=b - a, progress=True
    )
    traj.save(out)
    return traj


def render_test(
    model_path: PathLike,
    trajectories: PathLike,
    tracks: PathLike,
    video: PathLike,
    sound: PathLike,
    out_video: PathLike,
    out_filmstrip: PathLike,
    *,
    split: Mapping[str, Any],
    n_filmstrip: int = 6,
) -> None:
    """Side-by-side video (actual | synthesized, with sound) and the Fig. 4 filmstrip."""
    from facedyn import plots
    from facedyn.media import read_video
    from facedyn.render import render_video
    from facedyn.synthesis import load_face_model

    model = load_face_model(model_path)
    tr, (a, b), audio = _test_part(model, tracks, sound, split)
    with np.load(trajectories, allow_pickle=False) as z:
        pts = z["points"][0].astype(np.float64)
    present, idx = _present_model_points(tr, model)
    actual = present[a:b]
    render_video(
        model,
        pts,
        audio,
        out_video,
        actual_video=video,
        actual_frames=(a, b),
        actual_points=actual,
        draw=True,
        progress=True,
    )
    n = pts.shape[0]
    shown = np.linspace(0, n - 1, n_filmstrip + 2)[1:-1].round().astype(int).tolist()
    rendered = [model.renderer.render(pts[t]) for t in shown]
    frames = [read_video(video, start=a + t, stop=a + t + 1)[0][0] for t in shown]
    plots.plot_filmstrip(
        audio.samples,
        audio.rate,
        model.fps,
        pts,
        rendered,
        frames,
        shown,
        model.triangles,
        out_filmstrip,
        actual_points=actual if idx.size == model.n_points else None,
    )


# ----------------------------------------------------------------------------------- figures
def error_figures(
    evaluation: PathLike,
    metrics_json: PathLike,
    metrics_tsv: PathLike,
    video: PathLike,
    *,
    field: PathLike,
    trace: PathLike,
    bars: PathLike,
    point: int | None = None,
) -> None:
    """The paper's Fig. 3 (error vector field of a typical frame; one point's error over
    time) and a bar chart of the metrics of every method."""
    import pandas as pd

    from facedyn import plots
    from facedyn.media import read_video

    with np.load(evaluation, allow_pickle=False) as z:
        truth = z["synth_truth"].astype(np.float64)
        full = z["synth_full"].astype(np.float64)
        err = {str(m): z[f"error_{m}"] for m in z["methods"] if str(m) != "truth"}
        a, _ = (int(v) for v in z["test_frames"])
        fps = float(z["fps"])
    meta = json.loads(Path(metrics_json).read_text())["meta"]
    measured = np.isfinite(truth).all(axis=2)  # (T, l): the scored samples
    with np.errstate(invalid="ignore"):
        frame_err = np.where(measured.any(axis=1), np.nanmean(err["full"], axis=1), np.inf)
    order = np.argsort(frame_err)
    n_scored = int(np.isfinite(frame_err).sum())
    t = int(order[n_scored // 2])  # the typical (median-error) scored frame
    image = read_video(video, start=a + t, stop=a + t + 1)[0][0]
    ok = measured[t]
    plots.plot_error_field(image, truth[t, ok], full[t, ok], field, frame_index=a + t)
    n_points = truth.shape[1]
    if point is None:
        if n_points > 100:
            point = 100
        else:
            mouth = meta["mouth_idx"]
            spread = np.nanstd(truth[:, mouth], axis=0).sum(axis=1)
            point = int(mouth[int(np.nanargmax(spread))])
    others = {k: err[k][:, point] for k in ("deterministic", "mean_shape") if k in err}
    plots.plot_point_error_trace(err["full"][:, point], fps, trace, point, others=others)
    table = pd.read_csv(metrics_tsv, sep="\t")
    plots.plot_metrics_bars(
        table[table["method"] != "truth"],
        bars,
        metrics=("rmse_px", "energy_score", "aperture_corr"),
    )


def speech_figure(
    model_path: PathLike,
    tracks: PathLike,
    sound: PathLike,
    out: PathLike,
    *,
    split: Mapping[str, Any] | None = None,
    role: str = "train",
) -> None:
    """The speech input of one clip as the fitted model sees it (waveform, periodogram, u(t)).

    The periodogram uses the model's window and lead and u(t) is the projection of the
    model's speech features (the periodogram, or its log-mel or MFCC features) on its own
    basis (fitted on every training clip), so the figure shows the u(t) the model was
    identified from and is driven by. The clip's training frames (by ``split`` and ``role``)
    are shaded; frames after the end of the sound are left out.
    """
    from facedyn import plots
    from facedyn.audio import AudioFeatures, frame_features, frame_periodograms
    from facedyn.media import read_audio
    from facedyn.split import SplitParams, audio_frames, split_frames
    from facedyn.synthesis import load_face_model
    from facedyn.tracking import load_tracks

    model = load_face_model(model_path)
    audio = read_audio(sound)
    n = audio_frames(audio, model.fps, load_tracks(tracks).points.shape[0])
    ap = model.audio_params
    P = frame_periodograms(
        audio.samples,
        audio.rate,
        model.fps,
        n,
        ap.window_ms,
        ap.n_coeffs,
        ap.log_power,
        model.lead_ms,
    )
    sp = SplitParams.from_config(split)
    train, _ = split_frames(n, sp.kind, role, sp.train_fraction)
    basis = model.audio_basis
    F = (
        P
        if ap.features == "periodogram"
        else frame_features(audio.samples, audio.rate, model.fps, n, ap, model.lead_ms)
    )
    feats = AudioFeatures(
        periodogram=P,
        u=basis.transform(F),
        basis=basis,
        explained_variance_ratio=basis.explained_variance_ratio_.copy(),
        lead_ms=float(model.lead_ms),
        lead_estimated=bool(model.metadata.get("lead_estimated", False)),
        fps=float(model.fps),
        rate=float(audio.rate),
        window_ms=float(ap.window_ms),
        log_power=bool(ap.log_power),
        train_frames=train or (0, 0),
    )
    plots.plot_audio_features(feats, audio.samples, audio.rate, out)


def summary_tables(
    model_json: PathLike, tracks_json: list[PathLike], out_model: PathLike, out_tracks: PathLike
) -> None:
    """HTML tables of ``model.json`` and of every clip's ``tracks.json`` (for the report).

    Wall-clock measurements (``seconds``, ``fps_processing``) are left out, so a rerun writes
    the same tables.
    """
    import pandas as pd

    wall_clock = {"seconds", "fps_processing", "fit_seconds", "elapsed", "elapsed_s"}

    def flat(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in d.items():
            if k in wall_clock:
                continue
            if isinstance(v, Mapping):
                out.update(flat(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = json.dumps(v) if isinstance(v, list) else v
        return out

    model = flat(json.loads(Path(model_json).read_text()))
    rows = pd.DataFrame({"key": list(model), "value": list(model.values())})
    clips = {Path(p).parent.name: flat(json.loads(Path(p).read_text())) for p in tracks_json}
    per_clip = pd.DataFrame.from_dict(clips, orient="index").rename_axis("clip").reset_index()
    for table, out, title in (
        (rows, out_model, "Identified model"),
        (per_clip, out_tracks, "Tracking statistics"),
    ):
        html = table.to_html(index=False, border=0, na_rep="", float_format=lambda v: f"{v:.6g}")
        with atomic_path(out) as tmp:
            tmp.write_text(
                f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{title}</title>"
                "<style>td,th{padding:2px 8px;text-align:left;font-family:monospace}</style>"
                f"</head><body><h3>{title}</h3>{html}</body></html>\n",
                encoding="utf-8",
            )


def _unit_table(tables: list[PathLike], units: list[PathLike] | None):
    """Every (unit, method) row over the test clips: the clips' ``units.tsv`` (unit key
    ``clip/unit``), or each clip's metrics table as one unit."""
    import pandas as pd

    frames = []
    if units:
        for t in units:
            clip = Path(t).parent.name
            df = pd.read_csv(t, sep="\t")
            df.insert(0, "clip", clip)
            df["unit"] = [f"{clip}/{u}" for u in df["unit"]]
            frames.append(df)
    else:
        for t in tables:
            clip = Path(t).parent.name
            df = pd.read_csv(t, sep="\t")
            df.insert(0, "clip", clip)
            df.insert(1, "unit", clip)
            frames.append(df)
    return pd.concat(frames, ignore_index=True)


def summarize(
    tables: list[PathLike],
    out: PathLike,
    *,
    units: list[PathLike] | None = None,
    model_json: PathLike | None = None,
    claims: PathLike | None = None,
    html: PathLike | None = None,
    n_resamples: int = 2000,
    seed: int = 0,
    reference: str = "full",
) -> None:
    """Every method against the paper's model over the test units, with bootstrap intervals.

    Writes ``out``: the long table of :func:`facedyn.bootstrap.compare_methods` (per method
    and metric: the mean over units with its 95 % interval, the difference from ``reference``
    with its interval, the fraction of resamples in which ``reference`` wins, and the
    reading). The units are the rows of the test clips' ``units`` tables (blocks of a half
    split), else every metrics table is one unit (a test clip). With ``model_json``, also the
    paper's claims (``claims``, TSV); with ``html``, a table for the report.
    """
    from facedyn.bootstrap import compare_methods

    allu = _unit_table(tables, units)
    methods = list(dict.fromkeys(allu["method"]))
    ref = reference if reference in methods else methods[-1]
    table = compare_methods(allu, ref, n_resamples=n_resamples, seed=seed)
    clips = allu.groupby("method", sort=False)["clip"].nunique()
    table.insert(2, "test_clips", table["method"].map(clips).astype(np.int64))
    with atomic_path(out) as tmp:
        table.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")
    if model_json is not None and claims is not None:
        from facedyn.claims import paper_claims

        c = paper_claims(
            allu, json.loads(Path(model_json).read_text()), n_resamples=n_resamples, seed=seed
        )
        with atomic_path(claims) as tmp:
            c.to_csv(tmp, sep="\t", index=False)
    if html is not None:
        _comparison_html(table, html, ref)


def observed_summary(tables: list[PathLike], out: PathLike) -> None:
    """The cold- and observed-start protocols over a dataset's test clips: each column's mean
    over the clips per protocol and method (``clips``: how many scored it), one TSV."""
    import pandas as pd

    frames = [pd.read_csv(t, sep="\t") for t in tables]
    df = pd.concat(frames, ignore_index=True)
    keys = ["protocol", "method"]
    cols = [c for c in df.columns if c not in keys]
    order = {m: i for i, m in enumerate(dict.fromkeys(df["method"]))}
    g = df.groupby(keys, sort=False)
    mean = g[cols].mean(numeric_only=True).reset_index()
    mean.insert(2, "clips", g.size().to_numpy())
    mean = mean.sort_values(
        ["protocol", "method"], key=lambda c: c.map(order) if c.name == "method" else c
    )
    with atomic_path(out) as tmp:
        mean.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")


def _comparison_rows(table, reference: str, wins: str = "wins {} %") -> str:
    """The HTML table of one comparison: a cell per method and metric holding the mean
    [95 % interval], and the difference from the reference with its interval, the reference's
    share of wins (``wins`` formats it) and the reading."""
    import html as _html

    def f(v):
        return "" if not np.isfinite(v) else f"{v:.4g}"

    metrics = list(dict.fromkeys(table["metric"]))
    rows = []
    for method, g in table.groupby("method", sort=False):
        cells = [f"<th>{_html.escape(str(method))}</th>"]
        bym = g.set_index("metric")
        for m in metrics:
            if m not in bym.index:
                cells.append("<td></td>")
                continue
            r = bym.loc[m]
            text = f"{f(r['value'])}<br><small>[{f(r['value_low'])}, {f(r['value_high'])}]</small>"
            if method != reference and np.isfinite(r["diff"]):
                share = wins.format(f(100 * r["reference_wins"]))
                text += (
                    f"<br><small>&Delta; {f(r['diff'])} [{f(r['diff_low'])}, "
                    f"{f(r['diff_high'])}], {reference} {share}"
                    f" ({_html.escape(str(r['reading']) or 'no interval')})</small>"
                )
            cells.append(f"<td>{text}</td>")
        rows.append("<tr>" + "".join(cells) + "</tr>")
    head = "".join(f"<th>{_html.escape(m)}</th>" for m in metrics)
    return f"<table border=0><tr><th>method</th>{head}</tr>{''.join(rows)}</table>"


def _html_document(title: str, body: str, out: PathLike) -> None:
    import html as _html

    doc = (
        f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{_html.escape(title)}</title>"
        "<style>td,th{padding:2px 6px;text-align:right;font-family:monospace;"
        f"vertical-align:top}}</style></head><body>{body}</body></html>\n"
    )
    with atomic_path(out) as tmp:
        tmp.write_text(doc, encoding="utf-8")


def _comparison_html(table, out: PathLike, reference: str) -> None:
    """One cell per method and metric: mean [95 % interval], and the difference from the
    reference with its interval and the reference's share of wins."""
    import html as _html

    body = (
        "<h3>Every method against the paper's model "
        f"({_html.escape(reference)}): mean over test units [95 % bootstrap interval]; "
        f"&Delta; = method - reference</h3>{_comparison_rows(table, reference)}"
    )
    _html_document("Metrics", body, out)


def summarize_datasets(
    tables: list[PathLike],
    names: list[str],
    out: PathLike,
    *,
    html: PathLike | None = None,
    figure: PathLike | None = None,
    reference: str = "full",
) -> None:
    """The methods across datasets: one table (TSV, ``html``) and one ``figure``.

    Reads each dataset's ``metrics.tsv`` (``tables``, parallel to ``names``) and writes the
    table of :func:`facedyn.summary.across_datasets`: per method and metric the mean over
    datasets with its t interval over datasets, the mean difference from ``reference`` with
    its interval and in how many datasets the reference was better, tied or worse; then each
    dataset's own rows (bootstrap intervals over its test units).
    """
    import html as _html

    from facedyn.plots import plot_dataset_summary
    from facedyn.summary import ACROSS, across_datasets, read_dataset_tables

    summary = across_datasets(read_dataset_tables(tables, names), reference=reference)
    with atomic_path(out) as tmp:
        summary.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")
    if html is not None:
        n = len(names)
        parts = [
            f"<h3>Every method against the paper's model ({_html.escape(reference)}) over "
            f"{n} dataset(s): mean of the datasets' means [95 % t interval over datasets]; "
            "&Delta; = method - reference; the share is of datasets in which the reference "
            "has the lower loss</h3>",
            _comparison_rows(summary[summary["dataset"] == ACROSS], reference, "better in {} %"),
        ]
        for name in names:
            parts += [
                f"<h3>{_html.escape(name)}: mean over its test units [95 % bootstrap "
                "interval]; the share is of resamples</h3>",
                _comparison_rows(summary[summary["dataset"] == name], reference),
            ]
        _html_document("Metrics across datasets", "".join(parts), html)
    if figure is not None:
        plot_dataset_summary(summary, figure, across=ACROSS)


def evaluation_figures(
    evaluations: list[PathLike],
    metrics_tsv: PathLike,
    *,
    pit: PathLike,
    spectra: PathLike,
    scores: PathLike,
) -> None:
    """Calibration (PIT histograms), spectra (lip aperture, point velocity) and the score
    differences from the paper's model, over every test clip (the report's dataset figures)."""
    import pandas as pd

    from facedyn import plots

    counts: dict[str, np.ndarray] = {}
    psd: dict[str, dict[str, list[np.ndarray]]] = {"aperture": {}, "velocity": {}}
    grids: dict[str, dict[int, np.ndarray]] = {}
    for path in evaluations:
        with np.load(path, allow_pickle=False) as z:
            for key in z.files:
                if key.startswith("pit_"):
                    m = key[4:]
                    counts[m] = counts.get(m, 0) + z[key]
                for kind in ("aperture", "velocity"):
                    if key.startswith(f"psd_{kind}_"):
                        psd[kind].setdefault(key[len(f"psd_{kind}_") :], []).append(z[key])
            for kind, key in (("aperture", "freqs"), ("velocity", "freqs_velocity")):
                grids.setdefault(kind, {}).setdefault(z[key].size, z[key])
    plots.plot_pit_histograms(counts, pit)
    mean_psd = {kind: {m: _mean_same_length(v) for m, v in by.items()} for kind, by in psd.items()}
    freqs = {}
    for kind, by in mean_psd.items():
        size = next((v.size for v in by.values()), 0)
        freqs[kind] = grids.get(kind, {}).get(size, np.zeros(size))
    plots.plot_spectra(freqs, mean_psd, spectra)
    plots.plot_score_differences(pd.read_csv(metrics_tsv, sep="\t"), scores)


def _mean_same_length(arrays: list[np.ndarray]) -> np.ndarray:
    """Mean of the spectra on the most common frequency grid (clips of other lengths left out)."""
    sizes = [a.size for a in arrays]
    n = max(set(sizes), key=sizes.count)
    same = [a for a in arrays if a.size == n and np.all(np.isfinite(a))]
    return np.mean(same, axis=0) if same else np.full(n, np.nan)


def innovations_figure(model_path: PathLike, out: PathLike) -> None:
    """Fig. 1: histograms of the independent components of the innovations."""
    from facedyn import plots
    from facedyn.synthesis import load_face_model

    plots.plot_innovation_histograms(load_face_model(model_path).ica, out)


# ----------------------------------------------------------------------------------- sweep
def _validation_split(clips: list, split: Mapping[str, Any], fraction: float):
    """The training clips cut into a fitting part and a validation part (never test frames).

    A split into clips holds out every ``round(1 / fraction)``-th training clip (the first,
    the reference, always fits); a half split holds out the last ``fraction`` of every
    clip's training frames. Returns (fitting clips, [(clip, (start, stop)), ...]).
    """
    from facedyn.split import SplitParams

    if SplitParams.from_config(split).kind == "clips" and len(clips) >= 2:
        every = max(2, round(1.0 / fraction))
        val = [k for k in range(len(clips)) if k % every == every - 1]
        fit = [c for k, c in enumerate(clips) if k not in val]
        return fit, [(clips[k], clips[k].frames) for k in val]
    fit, val = [], []
    for c in clips:
        a, b = c.frames
        cut = a + max(2, round((1.0 - fraction) * (b - a)))
        fit.append(dataclasses.replace(c, frames=(a, cut)))
        if cut < b:
            val.append((c, (cut, b)))
    return fit, val


def _mode_scores(row, prefix: str) -> dict[str, float | None]:
    """Scores of the model's modes from a table indexed by method, keys ``<prefix><mode>_*``."""
    keys = ("rmse_px", "aperture_corr", "energy_score", "lsd_velocity_db", "kurtosis_gap")
    out: dict[str, float | None] = {}
    for method in ("deterministic", "gaussian", "full"):
        for col in keys:
            v = float(row.loc[method, col])
            out[f"{prefix}{method}_{col}"] = v if np.isfinite(v) else None
    return out


def _part_of(model, clip, frames):
    """A TestPart over ``frames`` of a clip (validation frames of a training clip)."""
    from facedyn._evaluation_io import lips_of, model_columns
    from facedyn.protocol import TestPart
    from facedyn.split import split_audio

    a, b = frames
    tr = clip.tracks
    cols = model_columns(tr, model)
    pts = tr.points[a:b][:, cols].astype(np.float64)
    mask = tr.valid[a:b][:, cols] & tr.in_segment[a:b][:, None] & np.isfinite(pts).all(axis=2)
    audio = split_audio(clip.audio, model.fps, a, b)
    return TestPart(pts, mask, audio, [(0, b - a)], lips=lips_of(tr, model))


def sweep_point(
    train_tracks: list[PathLike],
    train_sounds: list[PathLike],
    test_tracks: list[PathLike],
    test_sounds: list[PathLike],
    out: PathLike,
    *,
    n_det: int | None,
    n_stoch: int | None,
    u_dim: int,
    features: str = "periodogram",
    audio_params: Mapping[str, Any] | None = None,
    fit_params: Mapping[str, Any] | None = None,
    split: Mapping[str, Any],
    samples: int = 5,
    seed: int = 0,
    validation_fraction: float = 0.2,
) -> dict[str, Any]:
    """Fit one grid point on the training data less a validation part; score both parts.

    The model (fixed orders, or None: the automatic ones; ``u_dim`` and speech ``features``;
    no textures) is fitted on the
    training frames less the validation part (:func:`_validation_split`), scored there
    (``val_*``: what the sweep chooses on) and on the test clips (``test_*``: reported, never
    chosen on). A grid point the data cannot support (orders too large) is an honest
    result, recorded as ``{"error": ...}`` rather than failing the sweep.
    """
    from facedyn._evaluation_io import test_part, training_set
    from facedyn._progress import Progress
    from facedyn.errors import FacedynError, IdentificationError
    from facedyn.protocol import EvaluateParams, evaluate_split
    from facedyn.synthesis import fit_face_model
    from facedyn.tracking import load_tracks

    ap = dict(audio_params or {}, u_dim=u_dim, features=features)
    fp = dict(fit_params or {}, n_det=n_det, n_stoch=n_stoch, textures=False, from_sweep=False)
    point = {"n_det": n_det, "n_stoch": n_stoch, "u_dim": u_dim, "features": features}
    clips = training_clips(train_tracks, train_sounds, [None] * len(train_tracks), split)
    fit_clips_, val = _validation_split(clips, split, validation_fraction)
    try:
        model = fit_face_model(fit_clips_, as_audio_params(ap), as_fit_params(fp))
    except (IdentificationError, FacedynError) as exc:
        result = {**point, "error": str(exc)}
        write_json(out, result)
        return result
    train = training_set(fit_clips_, model)
    ep = EvaluateParams(samples=samples, sippy=False, landmarks="off")
    tables: dict[str, list] = {"val_": [], "test_": []}
    with Progress(len(val) + len(test_tracks), f"sweep point {point}", unit="part") as bar:
        for clip, frames in val:
            part = _part_of(model, clip, frames)
            if part.mask.any():
                ev = evaluate_split(model, train, part, ep, seed=seed, include_baselines=False)
                tables["val_"].append(ev.table.set_index("method"))
            bar.update()
        for t, s in zip(test_tracks, test_sounds, strict=True):
            part, _, _ = test_part(model, load_tracks(t), s, split, landmarks="off")
            ev = evaluate_split(model, train, part, ep, seed=seed, include_baselines=False)
            tables["test_"].append(ev.table.set_index("method"))
            bar.update()
    result = {
        **point,
        "n_det_fitted": int(model.system.n_det_),
        "n_stoch_fitted": int(model.system.n_stoch_),
        "n_fit_frames": int(train.n_frames),
        "n_validation_parts": len(tables["val_"]),
        "shape_components": int(model.shape.n_components_),
        "corrections": list(model.system.corrections_),
    }
    for prefix, rows in tables.items():
        if rows:
            result.update(_mode_scores(sum(rows) / len(rows), prefix))
    write_json(out, result)
    return result


def sweep_summary(
    points: list[PathLike],
    model_summary_path: PathLike | None,
    out: PathLike,
    heatmap: PathLike,
    *,
    params: Mapping[str, Any] | None = None,
    chosen: PathLike | None = None,
) -> None:
    """Table of every grid point, the point the validation criteria choose, and heatmaps.

    The deterministic settings (speech features, ``u_dim``, ``n_det``) are chosen on
    ``params["criterion_deterministic"]``, then ``n_stoch`` among their points on
    ``params["criterion_stochastic"]`` (:func:`facedyn.sweep.choose`), both on the validation
    part of the training data; the test scores are reported next to them, never used to
    choose. Written to ``chosen`` (JSON: ``settings``, what ``model.from_sweep`` fits with,
    each criterion with the scores that decided it, the grid, and the best point of every
    speech feature set, so the features compare at their own best settings).
    ``model_summary_path`` is the main model's ``model.json`` when it does not come from the
    sweep (its automatic orders are reported and marked), else None.
    """
    import pandas as pd

    from facedyn import plots
    from facedyn.sweep import CRITERIA, SweepParams, choose

    sp = SweepParams.from_config(params)
    rows = [json.loads(Path(p).read_text()) for p in points]
    table = pd.DataFrame(rows)
    if "features" not in table:
        table["features"] = "periodogram"
    table = table.sort_values(["features", "u_dim", "n_det", "n_stoch"], na_position="first")
    with atomic_path(out) as tmp:
        table.to_csv(tmp, sep="\t", index=False, float_format="%.6f", na_rep="nan")
    det_key = CRITERIA[sp.criterion_deterministic][0]
    key = CRITERIA[sp.criterion_stochastic][0]
    auto = json.loads(Path(model_summary_path).read_text()) if model_summary_path else None
    valid = table.dropna(subset=[det_key]) if det_key in table else table.iloc[0:0]
    failed = table["error"].dropna() if "error" in table else pd.Series(dtype=object)
    if not failed.empty:
        # a point that cannot be fitted (e.g. too few validation-training frames for its
        # shape dimension) is a result of the sweep, not a crash: counted, named, drawn grey
        log.warning(
            "sweep: %d of %d points could not be fitted (%s)",
            failed.size,
            len(table),
            "; ".join(f"{n}x: {e}" for e, n in failed.value_counts().items()),
        )
    choice = choose(table, sp)
    if chosen is not None:

        def values(col):
            return sorted(
                {
                    None if pd.isna(v) else (int(v) if col != "features" else str(v))
                    for v in table[col]
                },
                key=lambda v: (v is not None, v),
            )

        doc = {
            **choice,
            "grid": {c: values(c) for c in ("features", "u_dim", "n_det", "n_stoch")},
            "best_per_features": {
                f: choose(g, sp)["chosen"] for f, g in table.groupby("features", sort=True)
            },
            "automatic_orders": None
            if auto is None
            else {"n_det": auto.get("n_det"), "n_stoch": auto.get("n_stoch")},
            "failed_points": int(failed.size),
            "errors": {str(e): int(n) for e, n in failed.value_counts().items()},
        }
        write_json(chosen, doc)
    shown = valid if not valid.empty else table
    value = key if key in shown else "val_deterministic_rmse_px"
    if value not in shown:
        shown = shown.assign(**{value: np.nan})  # every point failed: an all-grey grid
    if shown[["n_det", "n_stoch"]].isna().any().any():
        # automatic orders: one cell per speech feature set and input dimension
        orders = [
            f"n_det {'auto' if pd.isna(a) else int(a)}, n_stoch {'auto' if pd.isna(b) else int(b)}"
            for a, b in zip(shown["n_det"], shown["n_stoch"], strict=True)
        ]
        plots.plot_sweep_heatmap(
            shown.assign(orders=orders),
            heatmap,
            x="u_dim",
            y="features",
            value=value,
            facet="orders",
        )
        return
    labels = [f"{f}, u={u}" for f, u in zip(shown["features"], shown["u_dim"], strict=True)]
    facets = shown.assign(facet=labels)
    # the main model's orders: its automatic ones, or (from the sweep) the sweep's choice
    main = auto if auto is not None else (choice["settings"] or {})
    marks = {}
    if main.get("n_det") is not None and main.get("n_stoch") is not None:
        pt = (int(main["n_det"]), int(main["n_stoch"]))
        marks = {
            fv: pt
            for fv, g in facets.groupby("facet")
            if ((g["n_det"] == pt[0]) & (g["n_stoch"] == pt[1])).any()
        }
    plots.plot_sweep_heatmap(
        facets, heatmap, x="n_det", y="n_stoch", value=value, chosen=marks or None, facet="facet"
    )
