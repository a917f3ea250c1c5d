"""The fit rule: the face model of a dataset from its training clips, and its summary tables."""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from facedyn._atomic import atomic_path
from facedyn.pipeline._common import (
    PathLike,
    as_audio_params,
    as_fit_params,
    as_tracking_params,
    log,
    write_json,
)


def parse_clip(spec: str) -> tuple[Path, Path]:
    """``VIDEO`` or ``VIDEO:SOUND`` -> (video, sound); the sound defaults to the video's track."""
    p = Path(spec)
    if p.exists() or ":" not in spec:
        return p, p
    video, _, sound = spec.rpartition(":")
    return Path(video), Path(sound)


def training_clips(tracks: list, sounds: list[PathLike], videos: list, split=None) -> list:
    """One :class:`~facedyn.synthesis.synthesizer.TrainingClip` per training clip, its frames by
    ``split``.

    ``tracks`` holds paths of ``tracks.npz`` files or :class:`~facedyn.tracking.params.Tracks`;
    ``sounds`` and ``videos`` are parallel lists (``videos`` may hold None: no textures).
    """
    from facedyn.errors import AudioTooShortError
    from facedyn.evaluate.split import audio_frames, train_range
    from facedyn.io.media import read_audio
    from facedyn.synthesis.synthesizer import TrainingClip
    from facedyn.tracking.params import Tracks, load_tracks

    clips = []
    for t, s, v in zip(tracks, sounds, videos, strict=True):
        tr = t if isinstance(t, Tracks) else load_tracks(t)
        audio = read_audio(s)
        n = int(tr.points.shape[0])
        a, b = train_range(n, split)
        # the training frames the sound covers: a recording whose sound stops a few frames
        # before its picture trains on the frames up to there (the test parts are cut the
        # same way); one whose sound covers less than half of it has the wrong sound, more
        # likely
        covered = audio_frames(audio, tr.fps, n)
        if covered < b:
            lost = f"{audio.duration:.3f} s of sound under {n / tr.fps:.3f} s of picture"
            if covered < n / 2 or covered <= a + 1:
                raise AudioTooShortError(
                    f"{s}: {lost} ({n} frames at {tr.fps:g} fps; shorter by "
                    f"{n / tr.fps - audio.duration:.3f} s): the sound covers fewer than half "
                    "of the frames. Check that it belongs to this video (or give the separate "
                    "sound file as VIDEO:SOUND)."
                )
            log.warning(
                "facedyn fit: %s: %s: its last %d training frames have no sound and are left out",
                s,
                lost,
                b - covered,
            )
            b = covered
        clips.append(TrainingClip(tr, audio, (a, b), v))
    return clips


def _sweep_choice(chosen: PathLike | None, audio, fit, sweep) -> tuple[dict, dict, dict | None]:
    """The audio and model sections with the sweep's choice (``chosen``) laid over them.

    Returns (audio, model, what to record in the model's metadata, or None without a
    choice). ``model.from_sweep`` true without a ``chosen.json`` is an error.
    """
    from facedyn.errors import ConfigError
    from facedyn.identify.orders import apply_settings, settings_from_choice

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
    from facedyn.synthesis.synthesizer import fit_face_model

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
    from facedyn.io.media import probe_video
    from facedyn.synthesis.synthesizer import different_rates
    from facedyn.tracking.tracker import track

    tp = as_tracking_params(tracking)
    parsed = [parse_clip(spec) for spec in specs]
    # one model has one frame rate: said before any clip is tracked
    rates = {str(video): probe_video(video).fps for video, _ in parsed}
    if len({round(r, 6) for r in rates.values()}) > 1:
        raise different_rates(rates)
    tracks, sounds, videos, reference = [], [], [], None
    for video, sound in parsed:
        tr = track(video, tp, reference=reference, progress=True)
        if tracks_dir is not None:
            tr.save(Path(tracks_dir) / f"{Path(video).stem}.tracks.npz")
        reference = reference or tr
        tracks.append(tr)
        sounds.append(sound)
        videos.append(video)
    clips = training_clips(tracks, sounds, videos, split)
    return _fit_and_save(clips, out, audio_params, fit_params, summary, chosen, sweep)


def finite_or_none(x: float | None) -> float | None:
    """``x`` as a float for JSON, None when it is missing or not finite (no stationary
    distribution, or no data to compare with)."""
    return float(x) if x is not None and np.isfinite(x) else None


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
        # the stochastic subsystem's stationary variance over its training data's (~1 when
        # its samples are as wide as the data; not the paper's, a check on it)
        "stochastic_variance_ratio": finite_or_none(getattr(s, "stochastic_variance_ratio_", None)),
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


def innovations_figure(model_path: PathLike, out: PathLike) -> None:
    """Fig. 1: histograms of the independent components of the innovations."""
    from facedyn.figures.identify import plot_innovation_histograms
    from facedyn.synthesis.synthesizer import load_face_model

    plot_innovation_histograms(load_face_model(model_path).ica, out)
