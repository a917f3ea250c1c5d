"""Shared by the rerun and resume tests: a tiny config, a Snakemake runner, one uninterrupted
reference run per session, and a comparison of two runs' outputs (arrays exactly, tables and
figures byte for byte, JSON with wall-clock timings removed)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")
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


@pytest.fixture(scope="session")
def wf() -> SimpleNamespace:
    """The helpers above, for test modules (a conftest is not importable by name)."""
    return SimpleNamespace(
        write_tiny_config=write_tiny_config,
        cmd=snakemake_cmd,
        env=snakemake_env,
        run=run_snakemake,
        outputs=outputs,
        compare_runs=compare_runs,
    )
