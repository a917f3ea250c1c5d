"""Where the test suite's CPU time goes: every test's CPU seconds, and their sums per file.

    .venv/bin/python bench/test_cpu.py [--workers 2] [--top 25] [-- PYTEST_ARGS ...]

Runs the suite as ``make test`` runs pytest (``OMP_NUM_THREADS=1``, pytest-xdist with
``--dist loadgroup --no-loadscope-reorder``) with bench/_plugins/cpu_time.py loaded, then
prints the run's wall time and CPU time (user + system of pytest and everything it waited
for), the tests that took the most CPU and the CPU of each test file. A test's CPU is its
process's and its waited-for children's (a Snakemake run with its jobs counts in full;
processes that no test waits for, such as the SLURM daemons' jobs, do not). With 2 cores, 10
minutes of pytest hold at most 1200 CPU s: the sum says how far the suite is from that.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2, help="pytest-xdist workers (make test: 2)")
    ap.add_argument("--top", type=int, default=25, help="tests listed, costliest first")
    ap.add_argument("pytest_args", nargs="*", help="after --: passed on to pytest")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "tests.jsonl"
        extra = os.environ.get("PYTHONPATH", "").split(os.pathsep)
        paths = [str(REPO / "bench" / "_plugins"), *filter(None, extra)]
        env = {
            **os.environ,
            "OMP_NUM_THREADS": "1",
            "PYTHONPATH": os.pathsep.join(paths),
            "FACEDYN_TEST_CPU_OUT": str(out),
        }
        cmd = [sys.executable, "-m", "pytest", "-p", "cpu_time", "-q"]
        if args.workers > 0:
            cmd += ["-n", str(args.workers), "--dist", "loadgroup", "--no-loadscope-reorder"]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run([*cmd, *args.pytest_args], cwd=REPO, env=env)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        rows = [json.loads(line) for line in out.read_text().splitlines()] if out.exists() else []

    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    print(f"\npytest exit status {proc.returncode}: {len(rows)} tests, {wall:.0f} s wall")
    print(f"CPU of the whole run: {cpu:.0f} s ({cpu / wall:.2f} cores busy on average)")
    total = sum(r["cpu_self"] + r["cpu_children"] for r in rows)
    print(f"CPU inside the tests: {total:.0f} s\n")
    rows.sort(key=lambda r: -(r["cpu_self"] + r["cpu_children"]))
    print("| CPU s | of it in children | wall s | test |")
    print("|---|---|---|---|")
    for r in rows[: args.top]:
        print(
            f"| {r['cpu_self'] + r['cpu_children']:.1f} | {r['cpu_children']:.1f} "
            f"| {r['wall']:.1f} | `{r['test']}` |"
        )
    per_file: collections.Counter[str] = collections.Counter()
    count: collections.Counter[str] = collections.Counter()
    for r in rows:
        name = r["test"].split("::")[0]
        per_file[name] += r["cpu_self"] + r["cpu_children"]
        count[name] += 1
    print("\n| CPU s | tests | file |")
    print("|---|---|---|")
    for name, s in per_file.most_common():
        print(f"| {s:.1f} | {count[name]} | `{name}` |")
    sys.exit(proc.returncode)


if __name__ == "__main__":
    main()
