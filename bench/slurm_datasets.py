"""A multi-dataset config run locally with --cores 2 and through profiles/slurm: wall times,
whether every output is identical, and where SLURM's extra time goes.

    .venv/bin/python bench/slurm_datasets.py --config my_datasets.yaml --work /tmp/bench \\
        [--clips-tables a.tsv b.tsv] [TARGET ...]

The config (and the clip tables it names by relative path, given with ``--clips-tables``) is
copied into ``WORK/local`` and ``WORK/slurm``; each folder runs the workflow once, the second
through ``snakemake-executor-plugin-slurm`` on the one-node SLURM of
``tests/workflow/slurm_harness.py`` (needs root; it installs ``slurm-wlm`` if missing). The
breakdown reads slurmctld's log: per job the time in the queue (submit -> allocate), in the
allocation (allocate -> complete) against the rule's own ``benchmark:`` seconds (the rest is
the job step's Snakemake start-ups), and the core-seconds with a CPU free between the first
start and the last end (nothing runnable yet, mostly because the plugin had not yet polled
the end of the job the next one waits for).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import sys
import time
from datetime import datetime
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests" / "workflow"))
from conftest import benchmark_seconds, compare_runs  # noqa: E402
from slurm_harness import LocalSlurm, run_snakemake  # noqa: E402

_TS = r"\[(\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d+)\]"


def _times(log: str, pattern: str) -> dict[str, datetime]:
    return {m.group(2): datetime.fromisoformat(m.group(1)) for m in re.finditer(_TS + pattern, log)}


def breakdown(log: str, work: Path, cpus: int) -> list[str]:
    """Lines saying where a SLURM run's time went (see the module docstring)."""
    sub = _times(log, r" _slurm_rpc_submit_batch_job: JobId=(\d+)")
    alloc = _times(log, r" sched: Allocate JobId=(\d+)")
    done = _times(log, r" _job_complete: JobId=(\d+) done")
    ids = [i for i in sorted(sub, key=int) if i in alloc and i in done]
    queue = sum((alloc[i] - sub[i]).total_seconds() for i in ids)
    inside = sum((done[i] - alloc[i]).total_seconds() for i in ids)
    own = sum(benchmark_seconds(work).values())
    events = sorted([(alloc[i], 1) for i in ids] + [(done[i], -1) for i in ids])
    busy, last, free = 0, events[0][0], 0.0
    for t, step in events:
        free += max(cpus - busy, 0) * (t - last).total_seconds()
        busy, last = busy + step, t
    span = (events[-1][0] - min(sub[i] for i in ids)).total_seconds()
    n = len(ids)
    return [
        f"{n} sbatch jobs, {span:.0f} s from the first submission to the last completion",
        f"in the queue: {queue:.0f} s in all, {queue / n:.1f} s per job",
        f"in the allocation: {inside:.0f} s, of which the rules' own work {own:.0f} s; "
        f"{(inside - own) / n:.1f} s per job outside the rule (job step start-ups)",
        f"core-seconds with a CPU free between first start and last end: {free:.0f} of "
        f"{cpus * (events[-1][0] - events[0][0]).total_seconds():.0f}",
    ]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", type=Path, required=True)
    p.add_argument("--work", type=Path, required=True)
    p.add_argument("--clips-tables", type=Path, nargs="*", default=[])
    p.add_argument("targets", nargs="*")
    args = p.parse_args()
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}:{os.environ['PATH']}")
    for name in ("local", "slurm"):
        (args.work / name).mkdir(parents=True, exist_ok=True)
        for f in (args.config, *args.clips_tables):
            shutil.copy(f, args.work / name / f.name)

    def cmd(name: str) -> list[str]:
        work = str(args.work / name)
        return [
            "-s",
            str(REPO / "Snakefile"),
            "--directory",
            work,
            "--configfile",
            args.config.name,
        ]

    t0 = time.perf_counter()
    r = run_snakemake(
        [*cmd("local"), "--cores", "2", *args.targets], args.work / "local", env, 7200
    )
    local_s = time.perf_counter() - t0
    if r.returncode:
        sys.exit(f"the local run failed:\n{r.stderr[-3000:]}")
    with LocalSlurm(args.work / "cluster", timeout_s=60) as cluster:
        t0 = time.perf_counter()
        r = run_snakemake(
            [
                *cmd("slurm"),
                *("--profile", str(REPO / "profiles" / "slurm")),
                *("--default-resources", "slurm_partition=debug", "mem_mb=1000", "runtime=30"),
                *("--slurm-no-account", "--latency-wait", "5", "--retries", "0", "--jobs", "8"),
                *args.targets,
            ],
            args.work / "slurm",
            dict(cluster.env, PATH=f"{Path(sys.executable).parent}:{cluster.env['PATH']}"),
            7200,
        )
        slurm_s = time.perf_counter() - t0
        log = cluster.log_text("slurmctld")
    if r.returncode:
        sys.exit(f"the SLURM run failed:\n{r.stderr[-3000:]}")
    diffs = compare_runs(args.work / "local", args.work / "slurm")
    print(f"local --cores 2: {local_s:.1f} s wall")
    print(f"SLURM, one node with {os.cpu_count()} CPUs: {slurm_s:.1f} s wall")
    print(f"outputs that differ: {len(diffs)} {dict(list(diffs.items())[:5])}")
    for line in breakdown(log, args.work / "slurm", os.cpu_count() or 1):
        print(line)


if __name__ == "__main__":
    main()
