"""Speed and peak memory of the fit of GRID s1's model (rule ``fit``: the look-ahead search,
the identification, the dynamic ICA, the textures) by the package in this checkout or in
another source tree (the peer: an older commit).

    git worktree add ../facedyn_old 7b191e3
    .venv/bin/python bench/fit_time.py --src ../facedyn_old/src --out /tmp/fit_old
    .venv/bin/python bench/fit_time.py --out /tmp/fit_new --compare /tmp/fit_old

Needs a finished run of config/grid.yaml (results/grid_s1: the tracks and the training list).
One process, one core (``OMP_NUM_THREADS=1`` is set here before numpy loads). Prints the wall
and CPU seconds of ``facedyn.pipeline.fit.fit_dataset`` and the process's peak RSS; with
``--compare``, also whether the model it wrote has the same arrays and the same model.json as
the one in that folder, but for ``fit_seconds``.
"""

from __future__ import annotations

import json
import os
import resource
import time
from pathlib import Path

from _peer import REPO, grid_config, grid_run, peer_args

os.environ.setdefault("OMP_NUM_THREADS", "1")


def _strip(obj):
    """``obj`` without its ``fit_seconds`` entries (the one wall-clock field of a model)."""
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in obj.items() if k != "fit_seconds"}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    return obj


def _same_model(a: Path, b: Path) -> str:
    import numpy as np

    with np.load(a / "model.npz") as za, np.load(b / "model.npz") as zb:
        if za.files != zb.files:
            return "different arrays"
        bad = [
            k
            for k in za.files
            if k != "__header__" and not (za[k].shape == zb[k].shape and (za[k] == zb[k]).all())
        ]
        ha, hb = (json.loads(bytes(z["__header__"]).decode()) for z in (za, zb))
    if bad:
        return f"{len(bad)} arrays differ (first {bad[0]})"
    ja, jb = (json.loads((d / "model.json").read_text()) for d in (a, b))
    if _strip(ha) != _strip(hb) or _strip(ja) != _strip(jb):
        return "same arrays, but the header or model.json differs"
    return "the same model: every array, the header and model.json (but fit_seconds)"


def main() -> None:
    args = peer_args(
        __doc__, "folder for model.npz and model.json", "a folder with the model of another run"
    )
    import pandas as pd

    from facedyn.pipeline.fit import fit_dataset

    root = grid_run()
    train = pd.read_csv(root / "train.tsv", sep="\t")  # older trees lack the list's reader
    cfg = grid_config()
    args.out.mkdir(parents=True, exist_ok=True)
    os.chdir(REPO)  # the training list's paths are relative to the run's folder
    t0, c0 = time.perf_counter(), time.process_time()
    fit_dataset(
        tracks=list(train["tracks"]),
        sounds=list(train["sound"]),
        videos=list(train["video"]),
        out=args.out / "model.npz",
        split=cfg["split"],
        audio_params=cfg["audio"],
        fit_params={k: v for k, v in cfg["model"].items() if k != "from_sweep"},
        summary=args.out / "model.json",
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"package {args.src}: GRID s1 fitted in {wall:.1f} s ({cpu:.1f} CPU s), ", end="")
    print(f"peak RSS {peak:.0f} MB")
    if args.compare is not None:
        print(f"against {args.compare}: {_same_model(args.out, args.compare)}")


if __name__ == "__main__":
    main()
