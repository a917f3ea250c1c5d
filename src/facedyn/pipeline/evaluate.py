"""The evaluate rules: the baselines of a dataset, every method's metrics on each test clip, and
the error figures.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from facedyn._atomic import atomic_path
from facedyn.pipeline._common import PathLike, as_evaluate_params, for_each_clip, write_json
from facedyn.pipeline.fit import training_clips
from facedyn.synthesis.synthesizer import SynthesisParams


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
    from facedyn.evaluate.split import audio_frames, held_out_range, split_audio
    from facedyn.io.media import read_audio
    from facedyn.tracking.params import load_tracks

    tr = load_tracks(tracks_path)
    a, b = held_out_range(tr.points.shape[0], split)
    audio = read_audio(sound)
    b = max(a + 1, audio_frames(audio, model.fps, b))  # frames the sound covers
    return tr, (a, b), split_audio(audio, model.fps, a, b)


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
    from facedyn.evaluate.baselines import baseline_info
    from facedyn.evaluate.protocol import fit_baselines
    from facedyn.io.modelfile import FacedynModel, save_model
    from facedyn.pipeline._inputs import training_set
    from facedyn.synthesis.synthesizer import load_face_model

    model = load_face_model(model_path)
    clips = training_clips(train_tracks, train_sounds, [None] * len(train_tracks), split)
    fitted, skipped = fit_baselines(model, training_set(clips, model), as_evaluate_params(params))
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
    import facedyn.evaluate.baselines  # noqa: F401 (registers the classes a file may rebuild)
    from facedyn.errors import CorruptModelError
    from facedyn.io.modelfile import load_model

    m = load_model(path)
    if m.metadata.get("kind") != "facedyn.Baselines":
        raise CorruptModelError(
            f"{path} is a facedyn model file but not fitted baselines; write it with the "
            "workflow's rule baselines (facedyn.pipeline.evaluate.fit_baselines_dataset)."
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
    seed: int = SynthesisParams.seed,
    out_units: PathLike | None = None,
    video: PathLike | None = None,
    truth: PathLike | None = None,
    baselines: PathLike | None = None,
    out_observed_tsv: PathLike | None = None,
    calibrated: bool = SynthesisParams.calibrated,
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
    (:func:`facedyn.evaluate.protocol.evaluate_observed`: the first 0.2 s observed) beside the cold
    start, both scored on the frames after the observed window (TSV, columns ``protocol``,
    ``method`` and the metrics).
    """
    from facedyn.pipeline._inputs import training_points, training_set
    from facedyn.synthesis.synthesizer import load_face_model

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
    from facedyn.pipeline._inputs import training_points
    from facedyn.synthesis.synthesizer import load_face_model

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
    seed: int = SynthesisParams.seed,
    out_units: PathLike | None = None,
    video: PathLike | None = None,
    truth: PathLike | None = None,
    out_observed_tsv: PathLike | None = None,
    calibrated: bool = SynthesisParams.calibrated,
):
    """:func:`evaluate_clip` once the model, its training set and the baselines are read."""
    from facedyn.evaluate.protocol import evaluate_split
    from facedyn.evaluate.truth import compare_to_truth
    from facedyn.pipeline._inputs import test_part
    from facedyn.tracking.params import load_tracks

    ep = as_evaluate_params(params)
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
        from facedyn.data.demo import load_truth

        meta["model_vs_truth"] = compare_to_truth(model, load_truth(truth))
    ev = dataclasses.replace(ev, meta=meta)
    ev.save(out_tsv, out_json, out_units)
    if out_observed_tsv is not None:
        from facedyn.evaluate.protocol import evaluate_observed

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

    from facedyn.figures.evaluate import plot_metrics_bars
    from facedyn.figures.synthesis import plot_error_field, plot_point_error_trace
    from facedyn.io.media import read_video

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
    plot_error_field(image, truth[t, ok], full[t, ok], field, frame_index=a + t)
    n_points = truth.shape[1]
    if point is None:
        if n_points > 100:
            point = 100
        else:
            mouth = meta["mouth_idx"]
            spread = np.nanstd(truth[:, mouth], axis=0).sum(axis=1)
            point = int(mouth[int(np.nanargmax(spread))])
    others = {k: err[k][:, point] for k in ("deterministic", "mean_shape") if k in err}
    plot_point_error_trace(err["full"][:, point], fps, trace, point, others=others)
    table = pd.read_csv(metrics_tsv, sep="\t")
    plot_metrics_bars(
        table[table["method"] != "truth"],
        bars,
        metrics=("rmse_px", "energy_score", "aperture_corr"),
    )
