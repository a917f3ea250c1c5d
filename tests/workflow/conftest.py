"""Shared by the rerun and resume tests: a tiny config, a Snakemake runner, one uninterrupted
reference run per session, and a comparison of two runs' outputs (arrays exactly, tables and
figures byte for byte, JSON with wall-clock timings removed)."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")

# The jobs of a workflow test run in its temporary folder, where a relative PYTHONPATH (the
# worktrees' `PYTHONPATH=src`) names no folder: they imported the installed facedyn, not the
# one under test that the tests and the Snakemake process import. Made absolute once, for
# every subprocess of these tests.
if os.environ.get("PYTHONPATH"):
    os.environ["PYTHONPATH"] = os.pathsep.join(
        str(Path(p).resolve()) for p in os.environ["PYTHONPATH"].split(os.pathsep) if p
    )

#: Keys that hold wall-clock measurements (legitimately different between runs).
TIMING_KEYS = frozenset({"seconds", "fit_seconds", "fps_processing", "elapsed", "elapsed_s"})


def write_tiny_config(work: Path, sweep: dict | None = None, truth: bool = True) -> Path:
    """A tiny config (4 s demo clip, 60 points, 2 to 4 samples, no SIPPY) in ``work``.

    ``sweep`` replaces the sweep grid (default: two points, n_det 1 and 2).
    """
    work.mkdir(parents=True, exist_ok=True)
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    cfg["dataset"] = "tiny"
    cfg["clips"] = str(work / "clips.tsv")
    cfg["demo"]["seconds"] = 4
    cfg["tracking"]["max_points"] = 60
    cfg["tracking"]["min_points"] = 20
    cfg["model"]["horizon"] = 8  # 120 training frames: the default 10 leaves too few windows
    cfg["synthesis"]["samples"] = 2
    cfg["evaluate"]["sippy"] = False
    cfg["evaluate"]["filmstrip_frames"] = 3
    cfg["evaluate"]["samples"] = 4
    cfg["evaluate"]["bootstrap"] = 200
    cfg["sweep"] = sweep or {"n_det": [1, 2], "n_stoch": [1], "u_dim": [2], "samples": 2}
    row = "demo\tdata/demo/demo.mp4\tdata/demo/demo.wav"
    if truth:
        (work / "clips.tsv").write_text(f"clip\tvideo\taudio\ttruth\n{row}\tdata/demo/truth.npz\n")
    else:
        (work / "clips.tsv").write_text(f"clip\tvideo\taudio\n{row}\n")
    path = work / "tiny.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


#: The two datasets of :func:`write_two_dataset_config` (both name their one clip ``demo``).
TWO_DATASETS = ("spk_a", "spk_b")


def second_demo_clip(dest: Path, seed: int = 1) -> Path:
    """A second 4-s demo clip (another seed: another face, speech and motion) in ``dest``."""
    if not (dest / "demo.mp4").is_file():
        cmd = [sys.executable, "-m", "facedyn", "demo-clip", "--out", str(dest)]
        subprocess.run(
            [*cmd, "--seed", str(seed), "--seconds", "4"],
            check=True,
            capture_output=True,
            timeout=300,
        )
    return dest


def write_two_dataset_config(work: Path, clip_b: Path) -> Path:
    """The tiny config with ``datasets:`` spk_a (the demo clip, a 2-point sweep) and spk_b
    (the clip in ``clip_b``, its own orders, no sweep); both call their clip ``demo``."""
    config = write_tiny_config(
        work, sweep={"n_det": [1, 2], "n_stoch": [1], "u_dim": [2], "samples": 2}
    )
    cfg = yaml.safe_load(config.read_text())
    b = work / "data" / "demo_b"
    if not b.exists():
        shutil.copytree(clip_b, b)
    (work / "clips_b.tsv").write_text(
        "clip\tvideo\taudio\ttruth\n"
        "demo\tdata/demo_b/demo.mp4\tdata/demo_b/demo.wav\tdata/demo_b/truth.npz\n"
    )
    cfg["datasets"] = [
        {"name": TWO_DATASETS[0], "clips": str(work / "clips.tsv")},
        {
            "name": TWO_DATASETS[1],
            "clips": str(work / "clips_b.tsv"),
            "model": {"n_det": 2, "n_stoch": 1},
            "sweep": {"n_det": []},
        },
    ]
    path = work / "two.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def snakemake_cmd(work: Path, config: Path, *extra: str) -> list[str]:
    return [
        *(str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "--directory", str(work)),
        *("--configfile", str(config), "--cores", "2", *extra),
    ]


def snakemake_env() -> dict[str, str]:
    """The caller's environment as it is: the rules need no venv on PATH."""
    return dict(os.environ)


def run_snakemake(work: Path, config: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        snakemake_cmd(work, config, *extra),
        capture_output=True,
        text=True,
        env=snakemake_env(),
        timeout=900,
    )


def job_counts(out: subprocess.CompletedProcess) -> dict[str, int]:
    """{rule: jobs} of a dry run's job table (with its ``total``); the run must have succeeded."""
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-3000:]
    return {k: int(v) for k, v in re.findall(r"^(\w+)\s+(\d+)$", text, re.M)}


def outputs(work: Path) -> list[str]:
    """Every output file of a run (results/ and data/), relative paths, sorted."""
    files = []
    for top in ("results", "data"):
        root = work / top
        if root.is_dir():
            files += [str(p.relative_to(work)) for p in root.rglob("*") if p.is_file()]
    return sorted(files)


def _strip_timing(obj):
    if isinstance(obj, dict):
        return {k: _strip_timing(v) for k, v in obj.items() if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [_strip_timing(v) for v in obj]
    return obj


def _json_array(a: np.ndarray):
    """The JSON inside an npz entry (model header, stats), or None if it holds none."""
    try:
        if a.dtype == np.uint8 and a.ndim == 1:
            text = a.tobytes().decode("utf-8")
        elif a.dtype.kind == "U" and a.ndim == 0:
            text = str(a)
        else:
            return None
        return json.loads(text)
    except (UnicodeDecodeError, ValueError):
        return None


def cli_fit(
    work: Path, config: Path | str, clips: list[str], out: str, env: dict | None = None
) -> Path:
    """``facedyn -q fit --config CONFIG CLIPS --out OUT`` run in ``work`` (the model the
    workflow's is compared with); returns ``work / out``."""
    cmd = [sys.executable, "-m", "facedyn", "-q", "fit", "--config", str(config)]
    proc = subprocess.run(
        [*cmd, *clips, "--out", out],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return work / out


def compare_file(a: Path, b: Path) -> str | None:
    """None if the two outputs are equal (see module docstring), else what differs."""
    if a.suffix == ".npz":
        with np.load(a, allow_pickle=False) as za, np.load(b, allow_pickle=False) as zb:
            if sorted(za.files) != sorted(zb.files):
                return f"entries {sorted(za.files)} != {sorted(zb.files)}"
            for k in za.files:
                x, y = za[k], zb[k]
                jx, jy = _json_array(x), _json_array(y)
                if jx is not None and jy is not None:
                    if _strip_timing(jx) != _strip_timing(jy):
                        return f"entry {k}: JSON differs"
                elif (
                    x.shape != y.shape
                    or x.dtype != y.dtype
                    or not np.array_equal(x, y, equal_nan=x.dtype.kind in "fc")
                ):
                    return f"entry {k} differs"
        return None
    if a.suffix == ".json":
        ja, jb = json.loads(a.read_text()), json.loads(b.read_text())
        return None if _strip_timing(ja) == _strip_timing(jb) else "JSON differs"
    return None if a.read_bytes() == b.read_bytes() else "bytes differ"


def compare_runs(a: Path, b: Path) -> dict[str, str]:
    """{relative path: what differs} between the outputs of two runs (empty: identical)."""
    fa, fb = outputs(a), outputs(b)
    diffs = {p: "only in the first run" for p in sorted(set(fa) - set(fb))}
    diffs |= {p: "only in the second run" for p in sorted(set(fb) - set(fa))}
    for rel in sorted(set(fa) & set(fb)):
        why = compare_file(a / rel, b / rel)
        if why:
            diffs[rel] = why
    return diffs


@pytest.fixture(scope="session")
def reference_run(tmp_path_factory) -> tuple[Path, Path]:
    """One uninterrupted run of the tiny config (shared by the workflow, rerun and resume tests)."""
    if not SNAKEMAKE.exists():
        pytest.skip("snakemake is not installed in this environment")
    work = tmp_path_factory.mktemp("reference")
    config = write_tiny_config(work)
    out = run_snakemake(work, config)
    assert out.returncode == 0, out.stderr[-4000:]
    return work, config


#: What the two-dataset runs build: both datasets' metrics (tracking, fit, baselines,
#: evaluation), spk_a's sweep and the summary across them (16 jobs; the figures and videos of
#: a dataset are the one-dataset tests' business).
TWO_DATASET_TARGETS = ("results/summary/metrics.tsv", "results/spk_a/sweep/summary.tsv")


def benchmark_seconds(work: Path) -> dict[str, float]:
    """{job: seconds} from the ``benchmark:`` files of a run (the jobs' own run time)."""
    out = {}
    for p in sorted((work / "benchmarks").rglob("*.tsv")):
        lines = p.read_text().splitlines()
        out[str(p.relative_to(work / "benchmarks"))] = float(lines[1].split("\t")[0])
    return out


@pytest.fixture(scope="session")
def second_clip(tmp_path_factory) -> Path:
    """The second demo clip (seed 1) of the two-dataset runs, made once per session."""
    return second_demo_clip(tmp_path_factory.mktemp("clip_b"))


@pytest.fixture(scope="session")
def two_dataset_run(tmp_path_factory, second_clip) -> tuple[Path, Path, float]:
    """The two-dataset config run locally with --cores 2: (folder, config, wall seconds)."""
    import time

    if not SNAKEMAKE.exists():
        pytest.skip("snakemake is not installed in this environment")
    work = tmp_path_factory.mktemp("two_local")
    config = write_two_dataset_config(work, second_clip)
    t0 = time.perf_counter()
    out = run_snakemake(work, config, *TWO_DATASET_TARGETS)
    wall = time.perf_counter() - t0
    assert out.returncode == 0, out.stderr[-4000:]
    return work, config, wall


#: Printed as JSON by :func:`workflow_rules`, in a process of its own (Snakemake's API changes
#: the working directory): every rule's script, shell command, params (the callables but
#: ``code`` as their repr) and output patterns.
_RULES_SCRIPT = """
import json, sys
from pathlib import Path
from types import SimpleNamespace
from snakemake.api import SnakemakeApi
from snakemake.io import strip_wildcard_constraints
from snakemake.settings.types import ConfigSettings, ResourceSettings

snakefile, work, config = sys.argv[1:]
with SnakemakeApi() as api:
    wapi = api.workflow(
        snakefile=Path(snakefile),
        workdir=Path(work),
        config_settings=ConfigSettings(configfiles=[Path(config)]),
        resource_settings=ResourceSettings(cores=1),
    )
    out = {}
    for rule in wapi._workflow.rules:
        params = dict(rule.params.items())
        if callable(params.get("code")):  # common.smk's package_code reads no wildcard
            params["code"] = params["code"](SimpleNamespace())
        out[rule.name] = {
            "script": rule.script,
            "shell": rule.shellcmd,
            "params": {k: v if isinstance(v, str) else repr(v) for k, v in params.items()},
            "output": [strip_wildcard_constraints(str(f)) for f in rule.output],
        }
print(json.dumps(out))
"""


def workflow_rules(work: Path, config: Path) -> dict[str, dict]:
    """{rule: its script, shell command, params and output patterns}, as Snakemake parses the
    workflow for ``config`` in ``work`` (nothing runs)."""
    proc = subprocess.run(
        [sys.executable, "-c", _RULES_SCRIPT, str(REPO / "Snakefile"), str(work), str(config)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="session")
def wf() -> SimpleNamespace:
    """The helpers above, for test modules (a conftest is not importable by name)."""
    return SimpleNamespace(
        write_tiny_config=write_tiny_config,
        cmd=snakemake_cmd,
        env=snakemake_env,
        run=run_snakemake,
        job_counts=job_counts,
        outputs=outputs,
        compare_runs=compare_runs,
        second_demo_clip=second_demo_clip,
        write_two_dataset_config=write_two_dataset_config,
        workflow_rules=workflow_rules,
    )
