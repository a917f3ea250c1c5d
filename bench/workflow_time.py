"""Where a workflow run's time goes: Snakemake's per-job benchmarks summed per rule.

Every job writes a ``benchmarks/.../*.tsv`` (wall seconds, CPU seconds, peak memory), and
its log ends with its CPU seconds and peak memory from ``getrusage``, which this prefers:
Snakemake samples a job every 30 s after its first 15 s, so its benchmark's CPU time and peak
memory miss up to 30 s at the end of a longer job (a GRID evaluate batch: 15 of its 38 CPU s).
This sums them per rule for one config's datasets and their clips and prints a Markdown table
(wall time is per job; on 2 cores two jobs run side by side, so the run's wall time is about
half the sum when the machine is otherwise idle).

    .venv/bin/python bench/workflow_time.py --config config/grid.yaml
"""

from __future__ import annotations

import argparse
from pathlib import Path

import pandas as pd
import yaml

from facedyn.pipeline._common import job_resources  # the last line of each rule's log


def rule_of(path: Path) -> str:
    """The rule (family) a benchmark file belongs to: the stage of a batch rule
    (``benchmarks/{dataset}/{stage}/batch{b}.tsv``, one job per batch of clips), the folder
    of the per-clip layout before the batches (``benchmarks/{dataset}/speech_figure/{clip}.tsv``),
    else the file's name (``benchmarks/{dataset}/fit.tsv``, ``.../clips/{clip}/track.tsv``)."""
    if path.stem.startswith("batch") or path.parent.name == "speech_figure":
        return path.parent.name
    return path.stem


def collect(config: Path, root: Path) -> pd.DataFrame:
    """Every benchmark file of the config's datasets (a ``datasets:`` list, else ``dataset``),
    their clips and batches, the summary, and the jobs of no dataset (``benchmarks/*.tsv``:
    the demo clip) included."""
    cfg = yaml.safe_load(config.read_text())
    names = [d["name"] for d in cfg.get("datasets") or []] or [cfg["dataset"]]
    if cfg.get("datasets"):
        names.append("summary")
    files = [f for n in names for f in sorted((root / "benchmarks" / n).rglob("*.tsv"))]
    files += sorted((root / "benchmarks").glob("*.tsv"))
    rows = []
    for f in files:
        if not f.is_file():
            continue
        b = pd.read_csv(f, sep="\t").iloc[-1]
        log = root / "logs" / f.relative_to(root / "benchmarks").with_suffix(".log")
        own = job_resources(log)
        rows.append(
            {
                "rule": rule_of(f),
                "wall_s": float(b["s"]),
                "cpu_s": own[0] if own else float(b["cpu_time"]),
                "max_rss_mb": own[1] if own else float(b["max_rss"]),
                "own": own is not None,
            }
        )
    return pd.DataFrame(rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, required=True)
    p.add_argument("--root", type=Path, default=Path("."))
    args = p.parse_args()
    t = collect(args.config, args.root)
    g = t.groupby("rule").agg(
        jobs=("wall_s", "size"),
        wall_s=("wall_s", "sum"),
        mean_s=("wall_s", "mean"),
        cpu_s=("cpu_s", "sum"),
        cpu_mean_s=("cpu_s", "mean"),
        max_rss_mb=("max_rss_mb", "max"),
    )
    g = g.sort_values("wall_s", ascending=False)
    g.loc["total"] = [
        g["jobs"].sum(),
        g["wall_s"].sum(),
        g["wall_s"].sum() / g["jobs"].sum(),
        g["cpu_s"].sum(),
        g["cpu_s"].sum() / g["jobs"].sum(),
        g["max_rss_mb"].max(),
    ]
    own = int(t["own"].sum())
    print(
        f"CPU and peak RSS of {own} of {len(t)} jobs from their logs' getrusage line; "
        f"{len(t) - own} from Snakemake's sampled benchmark (which misses the end of a job "
        "longer than 15 s). Wall time from the benchmark.\n"
    )
    print(
        "| rule | jobs | wall s (sum) | wall s per job | CPU s (sum) | CPU s per job "
        "| peak RSS MB |"
    )
    print("|---|---|---|---|---|---|---|")
    for rule, r in g.iterrows():
        print(
            f"| {rule} | {int(r['jobs'])} | {r['wall_s']:.0f} | {r['mean_s']:.1f} | "
            f"{r['cpu_s']:.0f} | {r['cpu_mean_s']:.1f} | {r['max_rss_mb']:.0f} |"
        )


if __name__ == "__main__":
    main()
