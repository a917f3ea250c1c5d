"""GRID: how stable the automatic orders are across folds of clips, and what the per-clip
offsets do to the innovations.

Usage: .venv/bin/python bench/grid_orders.py TRACKS... --audio AUDIO... [--config FILE]
       [--folds 5] [--out bench/results/grid_orders.md]
   or: .venv/bin/python bench/grid_orders.py --clips config/grid_clips.tsv
       [--results results/grid_s1] [--clips-root ../shared/data/grid/s1]
       [--config config/grid.yaml]

TRACKS are ``tracks.npz`` files of one speaker tracked with one point set, AUDIO the sound of
each (a video or a sound file, same order). ``--clips`` reads them from a clip table instead
(every clip whose ``{results}/clips/{clip}/tracks.npz`` exists, any role; ``--results`` is
the dataset's folder, ``results/{dataset}``). The audio and model
parameters are the config's (``audio:`` and ``model:``; orders and horizon as given there,
``null`` = automatic), exactly what ``facedyn fit`` uses.

1. The training signals: :func:`facedyn.synthesis.synthesizer.fit_face_model` on all the clips (no
   textures) gives the shape and speech bases; each clip's ``(u, y)`` is then its speech
   through the basis and its shapes through the shape model, the signals ``fit`` identifies.
2. Fold stability: the clips are split into ``--folds`` folds (clip ``k`` in fold
   ``k mod folds``); on each fold's training clips (the other folds) the decoupled model is
   identified with the config's settings (automatic orders: leave-clips-out cross-validation
   inside those clips) and its orders, cap flags and horizon are reported; also the orders
   each inner fold prefers on all clips (``fold_best``).
3. Innovation kurtosis before and after the offset handling: the excess kurtosis of the ICA
   sources (what ``model.json`` reports as ``innovation_kurtosis``) of the innovations the
   dynamic ICA is given, (a) as before issue 12: no per-clip offsets, every clip's predictor
   from zero with one horizon of start-up dropped; (b) offsets, zero start, same burn; (c)
   now: offsets and each clip from its fitted initial states (``initial="training"``).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import yaml

from facedyn._atomic import atomic_path
from facedyn.identify.ica import DynamicICA
from facedyn.io.media import read_audio
from facedyn.speech.features import AudioParams
from facedyn.synthesis.synthesizer import (
    FitParams,
    Synthesizer,
    TrainingClip,
    fit_face_model,
    system_estimator,
)
from facedyn.tracking.params import load_tracks

REPO = Path(__file__).resolve().parents[1]


def load_clips(args) -> tuple[list[Path], list[Path]]:
    if args.clips:
        tracks, audio = [], []
        with open(args.clips) as fh:
            for row in csv.DictReader(fh, delimiter="\t"):
                t = Path(args.results) / "clips" / row["clip"] / "tracks.npz"
                if t.exists():
                    tracks.append(t)
                    audio.append(Path(args.clips_root) / row["video"])
        return tracks, audio
    if len(args.tracks) != len(args.audio):
        sys.exit(f"{len(args.tracks)} tracks but {len(args.audio)} audio files: give one each")
    return [Path(t) for t in args.tracks], [Path(a) for a in args.audio]


def signals(tracks, audio, cfg):
    """``(us, ys, model, params)``: every clip's training signals through one fitted model."""
    clips = []
    for t, a in zip(tracks, audio, strict=True):
        tr = load_tracks(t)
        clips.append(TrainingClip(tr, read_audio(a), (0, tr.points.shape[0]), None))
    ap = AudioParams(**dict(cfg.get("audio") or {}))
    fp = FitParams(**{**dict(cfg.get("model") or {}), "textures": False})
    model = fit_face_model(clips, ap, fp)
    syn = Synthesizer(model, mode="deterministic")
    us, ys = [], []
    for c in clips:
        order = {int(v): i for i, v in enumerate(c.tracks.point_ids)}
        sel = [order[int(i)] for i in model.point_ids]
        ys.append(model.shape.transform(c.tracks.points[:, sel]))
        us.append(syn.speech_input(c.audio, c.tracks.points.shape[0]))
    return us, ys, model, fp


def kurtosis(es, seed) -> np.ndarray:
    return DynamicICA(random_state=seed).fit(np.concatenate(es)).kurtosis_


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tracks", nargs="*")
    ap.add_argument("--audio", nargs="*", default=[])
    ap.add_argument("--clips")
    ap.add_argument("--results", default=str(REPO / "results" / "grid_s1"))
    ap.add_argument("--clips-root", default=str(REPO.parent / "shared" / "data" / "grid" / "s1"))
    ap.add_argument("--config", default=str(REPO / "config" / "grid.yaml"))
    ap.add_argument("--folds", type=int, default=5)
    ap.add_argument("--out", default=str(REPO / "bench" / "results" / "grid_orders.md"))
    args = ap.parse_args(argv)
    cfg = yaml.safe_load(Path(args.config).read_text())
    tracks, audio = load_clips(args)
    t0 = time.perf_counter()
    us, ys, model, fp = signals(tracks, audio, cfg)
    fps = float(model.fps)
    sysm = model.system
    lines = [
        f"{len(us)} clips, {sum(u.shape[0] for u in us)} frames at {fps:g} fps; p = "
        f"{ys[0].shape[1]} shape coordinates, m = {us[0].shape[1]} speech inputs; config "
        f"{Path(args.config).name} (model: {cfg.get('model')}).",
        "",
        f"All clips: n_det = {sysm.n_det_}, n_stoch = {sysm.n_stoch_}, horizon "
        f"{sysm.horizon_}, criterion {sysm.order_selection_['criterion']}; inner folds "
        "prefer n_det "
        f"{sysm.order_selection_.get('n_det', {}).get('fold_best', 'fixed')} and n_stoch "
        f"{sysm.order_selection_.get('n_stoch', {}).get('fold_best', 'fixed')}.",
        "",
        "| fold | training clips | n_det | n_stoch | at cap (det, stoch) | max order | horizon |",
        "|---|---|---|---|---|---|---|",
    ]
    chosen = []
    for f in range(args.folds):
        tr = [k for k in range(len(us)) if k % args.folds != f]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            est = system_estimator(fp, fps).fit([us[k] for k in tr], [ys[k] for k in tr])
        sel = est.order_selection_
        cap = tuple(sel.get(k, {}).get("at_cap", False) for k in ("n_det", "n_stoch"))
        mx = sel.get("n_stoch", sel.get("n_det", {})).get("max", "-")
        chosen.append((est.n_det_, est.n_stoch_))
        lines.append(
            f"| {f} | {len(tr)} | {est.n_det_} | {est.n_stoch_} | {cap} | {mx} | {est.horizon_} |"
        )
        print(lines[-1], flush=True)
    nd = [c[0] for c in chosen]
    ns = [c[1] for c in chosen]
    lines += [
        "",
        f"Across the {args.folds} folds: n_det {min(nd)}-{max(nd)} (median {np.median(nd):g}), "
        f"n_stoch {min(ns)}-{max(ns)} (median {np.median(ns):g}).",
        "",
        "Innovation kurtosis (excess kurtosis of the ICA sources of the innovations given to "
        "the dynamic ICA; max / median over sources):",
        "",
        "| handling | n_det | n_stoch | max | median |",
        "|---|---|---|---|---|",
    ]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        plain = system_estimator(fp, fps, offsets=False).fit(us, ys)
    burn = plain.horizon_
    cases = [
        ("no offsets, zero start, burn one horizon (before)", plain, "zero", burn),
        ("offsets, zero start, burn one horizon", sysm, "zero", burn),
        ("offsets, fitted initial states (now)", sysm, "training", 0),
    ]
    for label, est, initial, b in cases:
        es = est.innovations(us, ys, initial=initial)
        es = [e[b:] if e.shape[0] > 3 * b else e for e in es]
        k = kurtosis(es, int(cfg.get("model", {}).get("seed", 0) or 0))
        lines.append(
            f"| {label} | {est.n_det_} | {est.n_stoch_} | {k.max():.1f} | {np.median(k):.1f} |"
        )
        print(lines[-1], flush=True)
    lines.append(f"\nRun time {time.perf_counter() - t0:.0f} s.")
    cmd = "Command: .venv/bin/python bench/grid_orders.py " + " ".join(sys.argv[1:])
    text = "# GRID: order stability across folds, offsets and innovation kurtosis\n\n"
    text += (__doc__ or "") + "\n" + "\n".join(lines) + "\n\n" + cmd + "\n"
    with atomic_path(Path(args.out)) as tmp:
        tmp.write_text(text)
    print(text)


if __name__ == "__main__":
    main()
