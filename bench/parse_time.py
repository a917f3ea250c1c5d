"""How long the workflow takes to parse and plan (a dry run), for one GRID speaker and for the
34-speaker config, against Snakemake's own start-up (``snakemake --version``, the floor no
workflow can go under) and the dry run of a one-rule workflow (the floor of a dry run: it adds
the imports of the installed executor plugins; the SLURM plugin imports pandas). Also the jobs
each plan holds and how many sbatch jobs they are under ``profiles/slurm`` (the ``localrules``
run on the login node, and a dataset's fit and baselines are one job), and what one cluster
job's own Snakemake takes to parse the 34-speaker workflow and plan its job.

    .venv/bin/python bench/parse_time.py [--repeat 3]

Needs ``data/grid/s1`` (``make grid SPEAKER=s1``). The 34-speaker plan is
``config/grid_all.yaml`` with every speaker's table standing in by s1's 240 clips (the tables
of s2..s34 and their videos need not exist here: only their number of rows matters to the
plan). Every dry run works in a fresh temporary folder (nothing done yet) that sees the
repository's config/ and data/. Best of ``--repeat`` runs, wall seconds.

``--phases`` also times the parts of the 240-clip dry run from inside its process (the best
of ``--repeat`` runs, each part's minimum): Snakemake's imports, reading the Snakefile and
the rule files (of it, Snakemake's parser turning them into Python), and planning (building
the DAG); the rest is the command line, the plugins and printing the plan.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[1]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")
sys.path.insert(0, str(REPO / "tests" / "workflow"))
from slurm_harness import sbatch_jobs  # noqa: E402 (the localrules and the profile's groups)

TRIVIAL = """rule all:
    input: "a.txt"


rule a:
    output: "a.txt"
    shell: "touch {output}"
"""


def timed(cmd: list[str], repeat: int) -> tuple[float, str]:
    best, out = float("inf"), ""
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
        dt = time.perf_counter() - t0
        if res.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed:\n{res.stderr[-3000:]}")
        best, out = min(best, dt), res.stdout + res.stderr
    return best, out


#: Run by ``--phases`` as ``python -c``, with Snakemake's arguments: Snakemake's main, with
#: clocks around its workflow loading, its parser and its DAG building; prints them (stderr).
_PHASES = r"""
import sys, time
t0 = time.perf_counter()
import snakemake.api
import snakemake.parser as P
import snakemake.workflow as W
t_import = time.perf_counter() - t0
spent = {"snakefile": 0.0, "parser": 0.0, "dag": 0.0}
depth = [0]


def clocked(fn, key, outer=False):
    def run(*a, **k):
        depth[0] += outer
        t = time.perf_counter()
        try:
            return fn(*a, **k)
        finally:
            depth[0] -= outer
            if not outer or depth[0] == 0:
                spent[key] += time.perf_counter() - t
    return run


W.Workflow.include = clocked(W.Workflow.include, "snakefile", outer=True)
W.parse = clocked(P.parse, "parser")
W.Workflow._build_dag = clocked(W.Workflow._build_dag, "dag")
from snakemake.cli import main
sys.argv = ["snakemake", *sys.argv[1:]]
try:
    main()
finally:
    total = time.perf_counter() - t0
    print("PHASES", t_import, spent["snakefile"], spent["parser"], spent["dag"], total,
          file=sys.stderr)
"""


def phases(cmd: list[str], repeat: int) -> dict[str, float]:
    """{part: seconds} of one dry run (``cmd`` without the snakemake executable)."""
    best: dict[str, float] = {}
    keys = ("imports", "Snakefile and rule files", "of it Snakemake's parser", "planning", "total")
    for _ in range(repeat):
        res = subprocess.run(
            [sys.executable, "-c", _PHASES, *cmd], cwd=REPO, capture_output=True, text=True
        )
        line = next((x for x in res.stderr.splitlines() if x.startswith("PHASES ")), None)
        if line is None:
            sys.exit(f"--phases failed:\n{res.stderr[-3000:]}")
        for key, value in zip(keys, map(float, line.split()[1:]), strict=True):
            best[key] = min(best.get(key, float("inf")), value)
    return best


def plan(text: str) -> tuple[int, int]:
    """(jobs, sbatch jobs under profiles/slurm) of a dry run's job table."""
    counts = {k: int(v) for k, v in re.findall(r"^(\w+)\s+(\d+)$", text, re.M)}
    return counts["total"], sbatch_jobs(counts)


def all_speakers_config(folder: Path) -> Path:
    cfg = yaml.safe_load((REPO / "config/grid_all.yaml").read_text())
    for entry in cfg["datasets"]:
        entry.update(
            clips=str(REPO / "config/grid_clips.tsv"), clips_root=str(REPO / "data/grid/s1")
        )
    path = folder / "grid_all_s1x34.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--phases", action="store_true", help="also time the 240-clip run's parts")
    args = p.parse_args()
    if not (REPO / "data/grid/s1").is_dir():
        sys.exit("data/grid/s1 is missing: run `make grid SPEAKER=s1` first.")
    floor, _ = timed([str(SNAKEMAKE), "--version"], args.repeat)
    rows = [("`snakemake --version` (the floor)", floor, None, None)]
    with tempfile.TemporaryDirectory() as tmp:
        # the floor of a dry run: a one-rule workflow (Snakemake's start-up, the imports of
        # its installed plugins, one tiny plan; no facedyn code)
        trivial = Path(tmp) / "trivial"
        trivial.mkdir()
        (trivial / "Snakefile").write_text(TRIVIAL)
        cmd = [str(SNAKEMAKE), "-s", str(trivial / "Snakefile"), "--directory", str(trivial)]
        seconds, text = timed([*cmd, "--dry-run", "--quiet", "rules", "--cores", "1"], args.repeat)
        rows.append(("a one-rule workflow (the floor of a dry run)", seconds, *plan(text)))
        # a fresh working folder (no results yet) that sees the repository's config and data
        for name in ("config", "data"):
            (Path(tmp) / name).symlink_to(REPO / name)
        every = all_speakers_config(Path(tmp))
        # a cluster job's Snakemake: started for its one job (as the SLURM plugin starts it,
        # twice a job), here the tracking of a batch of speaker 5's clips
        job = ["--target-jobs", "track_grid_s5_0:", "--allowed-rules", "track_grid_s5_0"]
        for name, config, extra in (
            ("config/grid.yaml (240 clips)", REPO / "config/grid.yaml", []),
            ("config/grid_all.yaml (34 x 240 clips)", every, []),
            ("one cluster job of the 34-speaker plan (a tracking batch)", every, job),
        ):
            cmd = [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "--configfile", str(config)]
            cmd += ["--dry-run", "--quiet", "rules", "--cores", "1", "--directory", tmp]
            seconds, text = timed([*cmd, *extra, *(["--force"] if extra else [])], args.repeat)
            rows.append((name, seconds, *plan(text)))
        if args.phases:
            cmd = ["-s", str(REPO / "Snakefile"), "--configfile", str(REPO / "config/grid.yaml")]
            cmd += ["--dry-run", "--quiet", "rules", "--cores", "1", "--directory", tmp]
            parts = phases(cmd, args.repeat)
    print(f"| dry run (best of {args.repeat}) | wall s | jobs | sbatch jobs |")
    print("|---|---|---|---|")
    for name, s, jobs, remote in rows:
        print(f"| {name} | {s:.2f} | {jobs if jobs is not None else ''} | {remote or ''} |")
    if args.phases:
        print()
        print(f"| the 240-clip dry run, timed inside (each part's best of {args.repeat}) | s |")
        print("|---|---|")
        for key, value in parts.items():
            print(f"| {key} | {value:.3f} |")


if __name__ == "__main__":
    main()
