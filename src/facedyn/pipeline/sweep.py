"""The sweep rules: the validation metrics of grid points (a batch of them per job), and the
sweep's choice."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from facedyn._atomic import atomic_path
from facedyn.identify.orders import SweepParams
from facedyn.pipeline._common import PathLike, as_audio_params, as_fit_params, log, write_json
from facedyn.pipeline.fit import finite_or_none, training_clips
from facedyn.speech.features import AudioParams
from facedyn.synthesis.params import SynthesisParams


# ----------------------------------------------------------------------------------- sweep
def _validation_split(clips: list, split: Mapping[str, Any], fraction: float):
    """The training clips cut into a fitting part and a validation part (never test frames).

    A split into clips holds out every ``round(1 / fraction)``-th training clip (the first,
    the reference, always fits); a half split holds out the last ``fraction`` of every
    clip's training frames. Returns (fitting clips, [(clip, (start, stop)), ...]).
    """
    from facedyn.evaluate.split import SplitParams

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


#: The evaluation columns a sweep point records for each of the model's modes (the sweep's
#: criteria choose among them, facedyn.identify.orders.CRITERIA).
SCORED = ("rmse_px", "aperture_corr", "energy_score", "lsd_velocity_db", "kurtosis_gap")


def _mode_scores(row, prefix: str) -> dict[str, float | None]:
    """Scores of the model's modes from a table indexed by method, keys ``<prefix><mode>_*``."""
    from facedyn.evaluate.protocol import MODES

    out: dict[str, float | None] = {}
    for method in MODES:
        for col in SCORED:
            out[f"{prefix}{method}_{col}"] = finite_or_none(float(row.loc[method, col]))
    return out


def _part_of(model, clip, frames):
    """A TestPart over ``frames`` of a clip (validation frames of a training clip)."""
    from facedyn.evaluate.protocol import TestPart
    from facedyn.evaluate.split import split_audio
    from facedyn.pipeline._inputs import lips_of, model_columns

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
    features: str = AudioParams.features,
    audio_params: Mapping[str, Any] | None = None,
    fit_params: Mapping[str, Any] | None = None,
    split: Mapping[str, Any],
    samples: int = SweepParams.samples,
    seed: int = SynthesisParams.seed,
    validation_fraction: float = SweepParams.validation_fraction,
) -> dict[str, Any]:
    """Fit one grid point on the training data less a validation part; score both parts.

    The model (fixed orders, or None: the automatic ones; ``u_dim`` and speech ``features``;
    no textures) is fitted on the
    training frames less the validation part (:func:`_validation_split`), scored there
    (``val_*``: what the sweep chooses on) and on the test clips (``test_*``: reported, never
    chosen on). A grid point the data cannot support (orders too large) is an honest
    result, recorded as ``{"error": ...}`` rather than failing the sweep.
    """
    point = {"n_det": n_det, "n_stoch": n_stoch, "u_dim": u_dim, "features": features}
    return sweep_points(
        train_tracks,
        train_sounds,
        test_tracks,
        test_sounds,
        [point],
        [out],
        audio_params=audio_params,
        fit_params=fit_params,
        split=split,
        samples=samples,
        seed=seed,
        validation_fraction=validation_fraction,
    )[0]


def sweep_points(
    train_tracks: list[PathLike],
    train_sounds: list[PathLike],
    test_tracks: list[PathLike],
    test_sounds: list[PathLike],
    points: Sequence[Mapping[str, Any]],
    outs: Sequence[PathLike],
    *,
    audio_params: Mapping[str, Any] | None = None,
    fit_params: Mapping[str, Any] | None = None,
    split: Mapping[str, Any],
    samples: int = SweepParams.samples,
    seed: int = SynthesisParams.seed,
    validation_fraction: float = SweepParams.validation_fraction,
) -> list[dict[str, Any]]:
    """:func:`sweep_point` for several grid points in one process (one job of rule sweep).

    ``points`` are mappings with ``n_det``, ``n_stoch`` (int or None: automatic), ``u_dim``
    and optionally ``features``; ``outs`` the metrics JSON of each, in the same order. The
    training clips and the test clips' tracks are read once for all of them; each point is
    fitted and scored as :func:`sweep_point` does it alone, with the same seeds, so a point
    gives the same numbers in a batch of any size.
    """
    from facedyn.tracking.params import load_tracks

    if len(points) != len(outs):
        raise ValueError(
            f"sweep_points got {len(points)} grid points and {len(outs)} output files; give "
            "one metrics file per point."
        )
    clips = training_clips(train_tracks, train_sounds, [None] * len(train_tracks), split)
    tests = [(load_tracks(t), s) for t, s in zip(test_tracks, test_sounds, strict=True)]
    results = []
    for point, out in zip(points, outs, strict=True):
        results.append(
            _one_point(
                clips,
                tests,
                out,
                n_det=point["n_det"],
                n_stoch=point["n_stoch"],
                u_dim=int(point["u_dim"]),
                features=point.get("features", AudioParams.features),
                audio_params=audio_params,
                fit_params=fit_params,
                split=split,
                samples=samples,
                seed=seed,
                validation_fraction=validation_fraction,
            )
        )
    return results


def _one_point(
    clips: list,
    tests: list,
    out: PathLike,
    *,
    n_det: int | None,
    n_stoch: int | None,
    u_dim: int,
    features: str,
    audio_params: Mapping[str, Any] | None,
    fit_params: Mapping[str, Any] | None,
    split: Mapping[str, Any],
    samples: int,
    seed: int,
    validation_fraction: float,
) -> dict[str, Any]:
    """One grid point of :func:`sweep_points`, from the training clips (``training_clips``)
    and the test clips as (tracks, sound file) pairs."""
    # imported here, not with the module: the sweep_summary job reads JSON and draws a
    # figure, and needs neither the model (scikit-learn) nor the scores
    from facedyn._progress import Progress
    from facedyn.errors import FacedynError, IdentificationError
    from facedyn.evaluate.protocol import EvaluateParams, split_table
    from facedyn.pipeline._inputs import test_part, training_set
    from facedyn.synthesis.synthesizer import fit_face_model

    ap = dict(audio_params or {}, u_dim=u_dim, features=features)
    fp = dict(fit_params or {}, n_det=n_det, n_stoch=n_stoch, textures=False, from_sweep=False)
    point = {"n_det": n_det, "n_stoch": n_stoch, "u_dim": u_dim, "features": features}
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
    with Progress(len(val) + len(tests), f"sweep point {point}", unit="part") as bar:
        for clip, frames in val:
            part = _part_of(model, clip, frames)
            if part.mask.any():
                ev = split_table(model, train, part, SCORED, ep, seed=seed)
                tables["val_"].append(ev.set_index("method"))
            bar.update()
        for tracks, sound in tests:
            part, _, _ = test_part(model, tracks, sound, split, landmarks="off")
            ev = split_table(model, train, part, SCORED, ep, seed=seed)
            tables["test_"].append(ev.set_index("method"))
            bar.update()
    result = {
        **point,
        "n_det_fitted": int(model.system.n_det_),
        "n_stoch_fitted": int(model.system.n_stoch_),
        "n_fit_frames": int(train.n_frames),
        "n_validation_parts": len(tables["val_"]),
        "shape_components": int(model.shape.n_components_),
        "corrections": list(model.system.corrections_),
        # the stochastic subsystem's stationary variance over its training data's (~1: its
        # samples are as wide as the data; model.json has the same for the fitted model)
        "stochastic_variance_ratio": finite_or_none(model.system.stochastic_variance_ratio_),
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
    ``params["criterion_stochastic"]`` (:func:`facedyn.identify.orders.choose`), both on the
    validation
    part of the training data; the test scores are reported next to them, never used to
    choose. Written to ``chosen`` (JSON: ``settings``, what ``model.from_sweep`` fits with,
    each criterion with the scores that decided it, the grid, and the best point of every
    speech feature set, so the features compare at their own best settings).
    ``model_summary_path`` is the main model's ``model.json`` when it does not come from the
    sweep (its automatic orders are reported and marked), else None.
    """
    import pandas as pd

    from facedyn.figures.sweep import plot_sweep_heatmap
    from facedyn.identify.orders import CRITERIA, choose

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
        plot_sweep_heatmap(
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
    plot_sweep_heatmap(
        facets, heatmap, x="n_det", y="n_stoch", value=value, chosen=marks or None, facet="facet"
    )
