"""The evaluate rules: every method's metrics on each test clip."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any

import numpy as np

from facedyn._atomic import atomic_path
from facedyn.pipeline._common import PathLike, as_evaluate_params, for_each_clip
from facedyn.pipeline.baselines import load_baselines
from facedyn.pipeline.fit import training_clips
from facedyn.synthesis.synthesizer import SynthesisParams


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

        obs = evaluate_observed(  # its table alone is written: no unit is scored
            model,
            train,
            part,
            ep,
            seed=seed,
            baselines=fitted,
            calibrated=calibrated,
            score_units=False,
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
