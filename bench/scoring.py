"""Speed of the scoring: the evaluation of GRID s1's first test clips against the fitted model,
by the package in this checkout or in another source tree (the peer: an older commit).

    git worktree add ../facedyn_old b0e824c
    .venv/bin/python bench/scoring.py --src ../facedyn_old/src --out /tmp/scoring_old
    .venv/bin/python bench/scoring.py --out /tmp/scoring_new --compare /tmp/scoring_old

Needs a finished run of config/grid.yaml (results/grid_s1: tracks, model, baselines and the
training list). One process, one core (``OMP_NUM_THREADS=1`` is set here before numpy loads).
Prints the wall and CPU seconds of ``facedyn.pipeline.evaluate.evaluate_clips`` on ``--clips``
test clips; with ``--compare``, also whether every table it wrote is byte-identical to those in
that folder.
"""

from __future__ import annotations

import os
import time

from _peer import REPO, grid_run, peer_args

os.environ.setdefault("OMP_NUM_THREADS", "1")


def main() -> None:
    args = peer_args(
        __doc__,
        "folder for the metric tables",
        "a folder of tables written by another run",
        lambda p: p.add_argument("--clips", type=int, default=4, help="test clips scored"),
    )
    import pandas as pd
    import yaml

    from facedyn.pipeline.evaluate import evaluate_clips

    root = grid_run()
    cfg = yaml.safe_load((REPO / "config" / "grid.yaml").read_text())
    table = pd.read_csv(REPO / cfg["clips"], sep="\t")
    test = list(table["clip"][table["role"] == "test"])[: args.clips]
    data = REPO / cfg["clips_root"]
    out = args.out
    out.mkdir(parents=True, exist_ok=True)
    clips = [
        {
            "test_tracks": root / "clips" / c / "tracks.npz",
            "test_sound": data / f"{c}.mpg",
            "video": data / f"{c}.mpg",
            "truth": None,
            "out_tsv": out / f"{c}.tsv",
            "out_json": out / f"{c}.json",
            "out_npz": out / f"{c}.npz",
            "out_units": out / f"{c}_units.tsv",
            "out_observed_tsv": out / f"{c}_observed.tsv",
        }
        for c in test
    ]
    os.chdir(REPO)  # the training list's paths are relative to the run's folder
    t0, c0 = time.perf_counter(), time.process_time()
    evaluate_clips(
        root / "model.npz",
        list(pd.read_csv(root / "train.tsv", sep="\t")["tracks"]),  # older trees lack the reader
        root / "baselines.npz",
        clips,
        split=cfg["split"],
        params=cfg.get("evaluate") or {},
        seed=cfg["synthesis"]["seed"],
        calibrated=cfg["synthesis"].get("calibrated", True),
    )
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"package {args.src}: {len(test)} test clips scored in {wall:.1f} s ({cpu:.1f} CPU s)")
    if args.compare is not None:
        names = sorted(f.name for f in out.glob("*.tsv"))
        same = [n for n in names if (args.compare / n).read_bytes() == (out / n).read_bytes()]
        print(f"{len(same)} of {len(names)} tables byte-identical to {args.compare}")


if __name__ == "__main__":
    main()
