"""Speed of one sweep point of GRID s1 (rule ``sweep_point``: the fit with the look-ahead
search on the training clips less every 5th, then the scoring of the 40 validation clips and
the 40 test clips) by the package in this checkout or in another source tree (the peer: an
older commit).

    git worktree add ../facedyn_old 6bc2042
    .venv/bin/python bench/sweep_time.py --src ../facedyn_old/src --out /tmp/sweep_old
    .venv/bin/python bench/sweep_time.py --out /tmp/sweep_new --compare /tmp/sweep_old

Needs a finished run of config/grid.yaml (results/grid_s1: the tracks and the training list).
One process, one core (``OMP_NUM_THREADS=1`` is set here before numpy loads). Prints the wall
and CPU seconds of ``facedyn.pipeline.sweep.sweep_point`` (its progress line gives the
scoring's share); with ``--compare``, also whether the point's metrics.json is byte-identical
to the one in that folder.
"""

from __future__ import annotations

import os
import time

from _peer import REPO, grid_config, grid_run, peer_args

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> None:
    args = peer_args(
        __doc__,
        "folder for the point's metrics.json",
        "a folder with the metrics.json of another run",
        lambda p: p.add_argument(
            "--features", default="periodogram", help="the point's speech features"
        ),
    )
    import pandas as pd

    from facedyn.pipeline.sweep import sweep_point

    root = grid_run()
    cfg = grid_config()
    table = pd.read_csv(REPO / cfg["clips"], sep="\t")
    test = list(table["clip"][table["role"] == "test"])
    data = REPO / cfg["clips_root"]
    train = pd.read_csv(root / "train.tsv", sep="\t")  # older trees lack the list's reader
    args.out.mkdir(parents=True, exist_ok=True)
    os.chdir(REPO)  # the training list's paths are relative to the run's folder
    t0, c0 = time.perf_counter(), time.process_time()
    sweep_point(
        list(train["tracks"]),
        list(train["sound"]),
        [root / "clips" / c / "tracks.npz" for c in test],
        [data / f"{c}.mpg" for c in test],
        args.out / "metrics.json",
        n_det=None,
        n_stoch=None,
        u_dim=int(cfg["sweep"]["u_dim"][0]),
        features=args.features,
        audio_params=cfg["audio"],
        fit_params={k: v for k, v in cfg["model"].items() if k != "from_sweep"},
        split=cfg["split"],
        samples=cfg["sweep"]["samples"],
        seed=cfg["synthesis"]["seed"],
        validation_fraction=cfg["sweep"]["validation_fraction"],
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"package {args.src}: one GRID s1 sweep point ({args.features}) in {wall:.1f} s ", end="")
    print(f"({cpu:.1f} CPU s)")
    if args.compare is not None:
        a, b = (d / "metrics.json" for d in (args.out, args.compare))
        same = a.read_bytes() == b.read_bytes()
        print(f"metrics.json {'byte-identical to' if same else 'DIFFERS from'} {b}")


if __name__ == "__main__":
    main()
