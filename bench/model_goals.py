"""The goals of "the paper's model at its best" on one dataset of a workflow run, with paired
intervals: the deterministic part against the lagged ridge and the mean shape, the energy-score
order full < Gaussian < sampled ridge, the calibration of the full model, and the observed-start
protocol beside the cold start.

Reads ``results/{dataset}/test/*/units.tsv`` (the bootstrap units of every test clip) and
``results/{dataset}/metrics_observed.tsv``; prints Markdown.

    .venv/bin/python bench/model_goals.py --dataset grid_s1
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from facedyn.evaluate.bootstrap import PairedBootstrap
from facedyn.evaluate.params import EvaluateParams


def _units(root: Path) -> pd.DataFrame:
    frames = []
    for f in sorted((root / "test").glob("*/units.tsv")):
        df = pd.read_csv(f, sep="\t")
        df["unit"] = [f"{f.parent.name}/{u}" for u in df["unit"]]
        frames.append(df)
    if not frames:
        raise SystemExit(f"no {root}/test/*/units.tsv: run the workflow for this dataset first")
    return pd.concat(frames, ignore_index=True)


def _fmt(iv) -> str:
    return f"{iv.point:.3g} [{iv.low:.3g}, {iv.high:.3g}]"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dataset", required=True)
    p.add_argument("--results", type=Path, default=Path("results"))
    p.add_argument("--resamples", type=int, default=EvaluateParams.bootstrap)
    args = p.parse_args()
    root = args.results / args.dataset
    units = _units(root)
    keys = list(dict.fromkeys(units["unit"]))
    boot = PairedBootstrap(len(keys), args.resamples, EvaluateParams.bootstrap_seed)

    def v(method: str, metric: str) -> np.ndarray:
        sub = units[units["method"] == method].set_index("unit").reindex(keys)
        return sub[metric].to_numpy(dtype=np.float64, na_value=np.nan)

    rows = []

    def goal(text: str, measured: str, met: bool) -> None:
        rows.append((text, measured, "met" if met else "**not met**"))

    d = boot.diff(v("deterministic", "aperture_corr"), v("lagged_ridge", "aperture_corr"))
    goal(
        "deterministic aperture corr. >= the lagged ridge's, no interval favouring the ridge",
        f"{_fmt(boot.mean(v('deterministic', 'aperture_corr')))} against "
        f"{_fmt(boot.mean(v('lagged_ridge', 'aperture_corr')))}; difference {_fmt(d)}",
        d.point >= 0 and d.high >= 0,
    )
    d = boot.diff(v("deterministic", "rmse_px"), v("lagged_ridge", "rmse_px"))
    goal(
        "deterministic RMSE <= the lagged ridge's, no interval favouring the ridge",
        f"{_fmt(boot.mean(v('deterministic', 'rmse_px')))} against "
        f"{_fmt(boot.mean(v('lagged_ridge', 'rmse_px')))} px; difference {_fmt(d)}",
        d.point <= 0 and d.low <= 0,
    )
    r = boot.ratio(v("deterministic", "rmse_motion_px"), v("mean_shape", "rmse_motion_px"))
    goal(
        "deterministic motion RMSE <= 0.80 x the mean shape's",
        f"ratio {_fmt(r)}",
        r.point <= 0.80,
    )
    d1 = boot.diff(v("full", "energy_score"), v("gaussian", "energy_score"))
    d2 = boot.diff(v("gaussian", "energy_score"), v("lagged_ridge_sampled", "energy_score"))
    goal(
        "energy score: full < Gaussian (paired interval excludes 0)",
        f"{_fmt(boot.mean(v('full', 'energy_score')))} against "
        f"{_fmt(boot.mean(v('gaussian', 'energy_score')))}; difference {_fmt(d1)}",
        d1.high < 0,
    )
    goal(
        "energy score: Gaussian < sampled lagged ridge (paired interval excludes 0)",
        f"{_fmt(boot.mean(v('gaussian', 'energy_score')))} against "
        f"{_fmt(boot.mean(v('lagged_ridge_sampled', 'energy_score')))}; difference {_fmt(d2)}",
        d2.high < 0,
    )
    c = boot.mean(v("full", "coverage_90"))
    goal("full model 90 % coverage in [0.80, 0.95]", _fmt(c), 0.80 <= c.point <= 0.95)
    print(f"**{args.dataset}**: {len(keys)} bootstrap units, {args.resamples} resamples (seed 0)")
    print()
    print("| goal | measured [95 % paired-bootstrap interval] | |")
    print("|---|---|---|")
    for row in rows:
        print("| " + " | ".join(row) + " |")
    obs = root / "metrics_observed.tsv"
    if obs.is_file():
        t = pd.read_csv(obs, sep="\t")
        cols = ["rmse_px", "rmse_motion_px", "energy_score", "coverage_90", "aperture_corr"]
        show = ["mean_shape", "lagged_ridge", "lagged_ridge_sampled", "deterministic", "full"]
        print()
        print(f"Observed start against cold start (mean over {int(t['clips'].max())} test clips,")
        print("both scored on the frames after the first 0.2 s):")
        print()
        print("| method | " + " | ".join(f"{c} cold / observed" for c in cols) + " |")
        print("|---|" + "---|" * len(cols))
        for m in show:
            cold = t[(t["protocol"] == "cold") & (t["method"] == m)]
            seen = t[(t["protocol"] == "observed") & (t["method"] == m)]
            if cold.empty or seen.empty:
                continue
            cells = [f"{cold[c].iloc[0]:.3g} / {seen[c].iloc[0]:.3g}" for c in cols]
            print(f"| {m} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
