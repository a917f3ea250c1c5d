"""What each addition buys: the paper's model, then one addition at a time (issue 20 item 9).

For one dataset of a workflow run (its tracks ``results/{dataset}/clips/{clip}/tracks.npz``
and the test clips' ``results/{dataset}/test/{clip}/units.tsv``), fits six cumulative variants
on the workflow's training clips and frames (same split, same config sections, textures off)
and scores each on the workflow's test parts with the production scoring
(:func:`facedyn.evaluate.protocol.evaluate_split` without the baselines, the evaluate section's
parameters, the synthesis seed), each column a mean over the evaluation's units (test clips
of a split into clips, blocks of a half split) with a 95 % paired-bootstrap interval
(:class:`facedyn.evaluate.bootstrap.PairedBootstrap`, the config's resamples and seed):

0. ``paper``: the paper's steps under the earlier protocol (fitted-offset CV, one-SE order
   rule, no look-ahead, 0.2 s horizon, every innovation in the ICA, uncalibrated samples);
1. ``+ CV as the test``: held-out clips scored from rest, the minimum-CV order;
2. ``+ look-ahead and horizon by CV``: lead 0-400 ms and horizon up to 0.8 s by CV;
3. ``+ output-error refinement``: method ``oe`` at variant 2's lead and horizon;
4. ``+ robust innovations``: the package's defaults of the innovation rules;
5. ``+ calibrated samples``: variant 4's model, calibrated sampling.

The config is read as Snakemake reads it (``config/config.yaml`` of the working directory
when it exists, as the Snakefile's ``configfile:``, then every ``--configfile`` laid over it
key by key), validated by :mod:`facedyn.config`, the dataset's overrides laid over the shared
sections; with ``model.from_sweep`` the sweep's ``chosen.json`` is applied as the fit rule
does. The lagged-ridge and mean-shape rows come from the workflow's own units tables (scored
against the workflow's final model's training set, same units and resamples).

    .venv/bin/python bench/ablation.py --configfile config/grid.yaml --dataset grid_s1 \
        --out bench/results/ablation_grid_s1.md --cache results/grid_s1/ablation
"""

from __future__ import annotations

import argparse
import copy
import dataclasses
import json
import math
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from facedyn._progress import configure_logging, get_logger
from facedyn.config import load_clips, schema_path, validate_config
from facedyn.evaluate.bootstrap import PairedBootstrap
from facedyn.evaluate.protocol import evaluate_split
from facedyn.pipeline._common import as_audio_params, as_evaluate_params, as_fit_params
from facedyn.pipeline._inputs import test_part, training_points
from facedyn.pipeline.fit import _sweep_choice, training_clips
from facedyn.synthesis.synthesizer import FitParams, fit_face_model, load_face_model
from facedyn.tracking.params import load_tracks

log = get_logger("bench.ablation")

#: (name, audio overrides, model overrides, calibrated); each laid over the one before.
#: Variant 3's lead and horizon and variant 4's innovation rules are filled in at run time.
_ROBUST = ("innovation_max_filled", "innovation_start_frames", "innovation_outlier_threshold")
VARIANTS = (
    (
        "paper",
        {"lead_ms": 0.0},
        {
            "method": "paper",
            "horizon_seconds": 0.2,
            "det_initial": "fitted",
            "order_rule": "one_se",
            "innovation_max_filled": 1.0,
            "innovation_start_frames": 0,
            "innovation_outlier_threshold": None,
        },
        False,
    ),
    ("+ CV as the test", {}, {"det_initial": "rest", "order_rule": "min"}, False),
    (
        "+ look-ahead and horizon by CV",
        {"lead_ms": None, "max_lead_ms": 400},
        {"horizon_seconds": 0.8},
        False,
    ),
    ("+ output-error refinement", {}, {"method": "oe"}, False),
    ("+ robust innovations", {}, {k: getattr(FitParams(), k) for k in _ROBUST}, False),
    ("+ calibrated samples", {}, {}, True),
)
#: Table columns: (method, metric, header).
COLUMNS = (
    ("deterministic", "rmse_px", "det. RMSE (px)"),
    ("deterministic", "rmse_motion_px", "det. RMSE motion (px)"),
    ("deterministic", "aperture_corr", "det. aperture corr."),
    ("full", "energy_score", "full energy score"),
    ("full", "energy_score_motion", "full energy score motion"),
    ("full", "coverage_90", "full 90 % coverage"),
    ("gaussian", "energy_score", "gaussian energy score"),
)
#: The paired differences from the previous variant: (method, metric, header).
DIFFS = (
    ("deterministic", "rmse_motion_px", "Δ det. RMSE motion"),
    ("full", "energy_score", "Δ full energy score"),
)
BASELINES = ("lagged_ridge", "mean_shape")


# ------------------------------------------------------------------------------ config
def _update(base: dict, over: dict) -> dict:
    """``over`` laid over ``base`` key by key (Snakemake's ``update_config``)."""
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(base.get(key), dict):
            _update(base[key], value)
        else:
            base[key] = copy.deepcopy(value)
    return base


def dataset_config(files: list[Path], name: str | None) -> dict:
    """The validated config of one dataset, as the workflow's common.smk builds it."""
    default = Path("config/config.yaml")
    paths = [default] if default.is_file() else []
    paths += [p for p in files if not (default.is_file() and p.resolve() == default.resolve())]
    cfg: dict = {}
    for p in paths:
        _update(cfg, yaml.safe_load(p.read_text(encoding="utf-8")) or {})
    where = ", ".join(map(str, paths))
    schema = schema_path("config")
    cfg = validate_config(cfg, schema, where=where)
    if not cfg["datasets"]:
        if name not in (None, cfg["dataset"]):
            raise SystemExit(f"{where}: the one dataset is {cfg['dataset']!r}, not {name!r}")
        return cfg
    entries = {d["name"]: d for d in cfg["datasets"]}
    if name is None and len(entries) > 1:
        raise SystemExit(f"{where}: several datasets ({', '.join(entries)}); give --dataset")
    entry = entries.get(name or next(iter(entries)))
    if entry is None:
        raise SystemExit(f"{where}: no dataset {name!r} (datasets: {', '.join(entries)})")
    sections = yaml.safe_load(schema.read_text())["properties"]["datasets"]["items"]
    sections = [k for k in sections["properties"] if k not in ("name", "clips", "clips_root")]
    own = {k: v for k, v in cfg.items() if k != "datasets"}
    own.update(dataset=entry["name"], clips=entry["clips"], clips_root=entry.get("clips_root"))
    own = _update(own, {k: entry[k] for k in sections if entry.get(k)})
    return validate_config(own, schema, where=f"{where}, dataset {entry['name']}")


def clip_lists(cfg: dict) -> tuple[pd.DataFrame, list[str], list[str]]:
    """The clip table and the training and test clips (common.smk's load_dataset)."""
    clips = load_clips(cfg["clips"], schema_path("clips"), cfg["clips_root"])
    if cfg["split"]["kind"] == "half":
        return clips, list(clips.index), list(clips.index)
    roles = clips["role"] if "role" in clips else pd.Series("", index=clips.index)
    return clips, list(clips.index[roles == "train"]), list(clips.index[roles == "test"])


# ---------------------------------------------------------------------------- variants
def variant_settings(audio: dict, model: dict, upto: int, chosen2, search=None) -> list[tuple]:
    """(name, audio, model, calibrated) of variants 0..upto, cumulative. ``search``: the lead
    and horizon the workflow's own fit chose by the same cross-validation (variant 2 then
    takes them instead of running the identical search again)."""
    out, a, m = [], dict(audio), dict(model, textures=False)
    for k, (name, da, dm, calibrated) in enumerate(VARIANTS[: upto + 1]):
        a, m = {**a, **da}, {**m, **dm}
        if k == 2 and search is not None:
            a, m = {**a, "lead_ms": search[0]}, {**m, "horizon": search[1]}
        if k == 3:
            lead, horizon = chosen2()
            a, m = {**a, "lead_ms": lead}, {**m, "horizon": horizon}
        out.append((name, a, m, calibrated))
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--configfile", type=Path, nargs="+", required=True)
    p.add_argument("--dataset")
    p.add_argument("--results", type=Path, default=Path("results"))
    p.add_argument("--out", type=Path)
    p.add_argument("--variants", default=",".join(str(k) for k in range(len(VARIANTS))))
    p.add_argument("--cache", type=Path)
    p.add_argument(
        "--lookahead-from-workflow",
        action="store_true",
        help="variant 2 takes the lead and horizon the workflow's fit chose (the same search "
        "on the same training data) instead of running it again",
    )
    p.add_argument(
        "--test-every",
        type=int,
        default=1,
        help="score every K-th test clip only (a declared subset, for time; the table says so)",
    )
    p.add_argument(
        "--landmarks-off",
        action="store_true",
        help="skip the landmark detector's truth (no column of the table uses it)",
    )
    p.add_argument(
        "--fit-only",
        action="store_true",
        help="fit and score the variants (into --cache) without the table, which needs the "
        "workflow's per-clip units tables",
    )
    args = p.parse_args()
    configure_logging(0)
    wanted = sorted({int(v) for v in args.variants.split(",")})
    if not wanted or wanted[0] < 0 or wanted[-1] >= len(VARIANTS):
        raise SystemExit(f"--variants: numbers 0..{len(VARIANTS) - 1}, got {args.variants}")
    cfg = dataset_config(args.configfile, args.dataset)
    name = cfg["dataset"]
    root = args.results / name
    clips, train, test = clip_lists(cfg)
    test = test[:: max(1, int(args.test_every))]

    def tracks(c):
        return root / "clips" / c / "tracks.npz"

    def sound(c):
        return clips.loc[c, "audio"] or clips.loc[c, "video"]

    model_section = {k: v for k, v in cfg["model"].items() if k != "from_sweep"}
    chosen = root / "sweep" / "chosen.json" if cfg["model"]["from_sweep"] else None
    audio, model_section, record = _sweep_choice(
        chosen, cfg["audio"], model_section, cfg["sweep"] if chosen else None
    )
    if record is not None:
        log.info("ablation: settings from the sweep (%s): %s", chosen, record["settings"])
    ep = as_evaluate_params(cfg["evaluate"])
    if args.landmarks_off:
        ep = dataclasses.replace(ep, landmarks="off")
    seed = int(cfg["synthesis"]["seed"])
    train_tracks = [tracks(c) for c in train]
    needed = [*{tracks(c) for c in train + test}, root / "model.npz"]
    if not args.fit_only:
        needed += [root / "test" / c / "units.tsv" for c in test]
    missing = [str(f) for f in needed if not f.is_file()]
    if missing:
        raise SystemExit(
            f"{len(missing)} workflow output(s) missing ({', '.join(missing[:3])}...): run the "
            f"workflow first (snakemake --configfile ... results/{name}/metrics.tsv) or give "
            "--results."
        )
    workflow_model = load_face_model(root / "model.npz")
    search = None
    if args.lookahead_from_workflow:
        look = workflow_model.metadata.get("lookahead") or {}
        if look.get("horizon") is None:
            raise SystemExit(
                f"{root / 'model.npz'} has no look-ahead search to take (lead or horizon was "
                "fixed in its config): run without --lookahead-from-workflow"
            )
        search = (float(look["lead_ms"]), int(look["horizon"]))
        log.info("ablation: variant 2 takes the workflow's lead %.0f ms, horizon %d", *search)
    sounds = [sound(c) for c in train]
    fit_clips = training_clips(train_tracks, sounds, [None] * len(train), cfg["split"])
    test_tracks = {c: load_tracks(tracks(c)) for c in test}
    openings: dict[str, object] = {}  # landmark truth of each test clip (the same per model)
    models: dict[int, object] = {}
    units: dict[int, pd.DataFrame] = {}

    def cached(k: int) -> Path | None:
        """Variant ``k``'s cache folder, emptied when its settings changed."""
        if args.cache is None:
            return None
        _, a, m, calibrated = variant_settings(audio, model_section, k, chosen2, search)[k]
        settings = {
            "dataset": name,
            "audio": a,
            "model": m,
            "calibrated": calibrated,
            "split": cfg["split"],
            "evaluate": cfg["evaluate"],
            "seed": seed,
            "test_clips": list(test),
            "landmarks": ep.landmarks,
        }
        d = args.cache / f"v{k}"
        d.mkdir(parents=True, exist_ok=True)
        key = d / "settings.json"
        text = json.dumps(settings, indent=2, sort_keys=True, default=str) + "\n"
        if not key.is_file() or key.read_text() != text:
            for f in ("model.npz", "units.tsv"):
                (d / f).unlink(missing_ok=True)
            key.write_text(text)
        return d

    def describe(m) -> str:
        return (
            f"lead {m.lead_ms:.0f} ms, horizon {m.system.horizon_}, n_det {m.system.n_det_}, "
            f"n_stoch {m.system.n_stoch_}, method {m.metadata.get('method')}"
        )

    def fit(k: int):
        """Variant ``k``'s model: from the cache, else fitted (5 reuses 4's)."""
        if k in models:
            return models[k]
        if k == 5:
            models[5] = fit(4)
            return models[5]
        vname, a, m, _ = variant_settings(audio, model_section, k, chosen2, search)[k]
        d = cached(k)
        if d is not None and (d / "model.npz").is_file():
            models[k] = load_face_model(d / "model.npz")
            log.info("variant %d (%s): model from %s; %s", k, vname, d, describe(models[k]))
            return models[k]
        t0 = time.perf_counter()
        models[k] = fit_face_model(fit_clips, as_audio_params(a), as_fit_params(m))
        log.info(
            "variant %d (%s): fitted in %.1f s; %s",
            k,
            vname,
            time.perf_counter() - t0,
            describe(models[k]),
        )
        if d is not None:
            models[k].save(d / "model.npz")
        if models[k].metadata["train_sequences"] != workflow_model.metadata["train_sequences"]:
            raise SystemExit(
                f"variant {k} trained on other frames than {root / 'model.npz'} "
                f"({models[k].metadata['train_sequences']} != "
                f"{workflow_model.metadata['train_sequences']}): the config is not the run's."
            )
        return models[k]

    def chosen2():
        if search is not None:
            return search
        m2 = fit(2)
        return float(m2.lead_ms), int(m2.system.horizon_)

    def evaluate(k: int) -> pd.DataFrame:
        *_, calibrated = variant_settings(audio, model_section, k, chosen2, search)[k]
        d = cached(k)
        if d is not None and (d / "units.tsv").is_file():
            return pd.read_csv(d / "units.tsv", sep="\t")
        model = fit(k)
        trainset = training_points(train_tracks, model)  # as evaluate_clip with baselines
        frames = []
        for c in test:
            landmarks = "off" if c in openings else ep.landmarks
            part, _, _ = test_part(
                model,
                test_tracks[c],
                sound(c),
                cfg["split"],
                video=clips.loc[c, "video"],
                block_seconds=ep.block_seconds,
                landmarks=landmarks,
            )
            if c in openings:
                part = dataclasses.replace(part, landmark_opening=openings[c])
            openings[c] = part.landmark_opening
            ev = evaluate_split(
                model,
                trainset,
                part,
                ep,
                seed=seed,
                include_baselines=False,
                calibrated=calibrated,
            )
            df = ev.units.copy()
            df.insert(0, "clip", c)
            df["unit"] = [f"{c}/{u}" for u in df["unit"]]
            frames.append(df)
        table = pd.concat(frames, ignore_index=True)
        if d is not None:
            table.to_csv(d / "units.tsv", sep="\t", index=False, float_format="%.9g")
        return table

    for k in wanted:
        units[k] = evaluate(k)
    if args.fit_only:
        return
    # the workflow's own units of the baselines (scored with the final model's training set)
    wf = []
    for c in test:
        df = pd.read_csv(root / "test" / c / "units.tsv", sep="\t")
        df.insert(0, "clip", c)
        df["unit"] = [f"{c}/{u}" for u in df["unit"]]
        wf.append(df)
    wf = pd.concat(wf, ignore_index=True)
    keys = list(dict.fromkeys(wf["unit"]))
    boot = PairedBootstrap(
        len(keys), int(cfg["evaluate"]["bootstrap"]), cfg["evaluate"]["bootstrap_seed"]
    )

    def values(table: pd.DataFrame, method: str, metric: str) -> np.ndarray:
        sub = table[table["method"] == method].set_index("unit").reindex(keys)
        if metric not in sub:
            return np.full(len(keys), np.nan)
        return sub[metric].to_numpy(dtype=np.float64, na_value=np.nan)

    unit = f"blocks of {ep.block_seconds} s" if cfg["split"]["kind"] == "half" else "test clips"
    lines = [
        f"**{name}**: {len(test)} test clip(s)"
        + (f" (every {args.test_every}th of the split's)" if args.test_every > 1 else "")
        + f", {len(keys)} bootstrap unit(s) ({unit}), "
        f"{boot.counts_.shape[0]} resamples (seed {cfg['evaluate']['bootstrap_seed']}); "
        f"{ep.samples} samples per sampled mode.",
        "",
        "| variant | lead / horizon / n_det / n_stoch / method | "
        + " | ".join(h for *_, h in COLUMNS + DIFFS)
        + " |",
        "|---|---|" + "---|" * (len(COLUMNS) + len(DIFFS)),
    ]
    for k in wanted:
        m = fit(k)  # from the cache when its units were
        settings = (
            f"{m.lead_ms:.0f} ms / {m.system.horizon_} / {m.system.n_det_} / "
            f"{m.system.n_stoch_} / {m.metadata.get('method')}"
        )
        cells = [_cell(boot.mean(values(units[k], me, mt))) for me, mt, _ in COLUMNS]
        for me, mt, _ in DIFFS:
            if k - 1 in units:
                cells.append(
                    _cell(boot.diff(values(units[k], me, mt), values(units[k - 1], me, mt)))
                )
            else:
                cells.append("—")
        lines.append(f"| {k}. {VARIANTS[k][0]} | {settings} | " + " | ".join(cells) + " |")
    for b in BASELINES:
        cells = []
        for me, mt, _ in COLUMNS:
            source = b if me == "deterministic" else (f"{b}_sampled" if me == "full" else None)
            cells.append("—" if source is None else _cell(boot.mean(values(wf, source, mt))))
        lines.append(f"| {b} (workflow) | — | " + " | ".join(cells) + " | — | — |")
    lines += [
        "",
        "Mean over units [95 % paired-bootstrap interval]; Δ: this variant minus the one "
        "before, paired over the same units (negative: the addition helps). Deterministic "
        "columns score the model's deterministic mode, energy scores and coverage its full "
        "mode (ICA innovations) and gaussian mode. The baseline rows are the workflow's "
        f"own per-unit scores (results/{name}/test/*/units.tsv, evaluated with the "
        "workflow's final model: its training set and seed): deterministic columns the "
        "baseline's prediction, full columns its `_sampled` version (prediction + Gaussian "
        "noise of its out-of-fold residuals).",
    ]
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        command = shlex.join([Path(sys.executable).name, *sys.argv])
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(f"`{command}`\n\n{text}\n", encoding="utf-8")


def _f(v: float) -> str:
    if not math.isfinite(v):
        return "n/a"
    return f"{v:.3g}" if abs(v) < 100 else f"{v:.0f}"


def _cell(iv) -> str:
    if not math.isfinite(iv.point):
        return "n/a"
    text = _f(iv.point)
    if math.isfinite(iv.low):
        text += f" [{_f(iv.low)}, {_f(iv.high)}]"
    return text


if __name__ == "__main__":
    main()
