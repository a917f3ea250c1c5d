"""An 8-point sweep of the real workflow runs as SLURM jobs and equals a local run.

The upstream stages (demo clip, tracking, fit) run locally in both folders; the sweep points
(one job each, n_det x n_stoch x u_dim = 2 x 2 x 2) then run locally with ``--cores 2`` in
one folder and through ``snakemake-executor-plugin-slurm`` on a one-node SLURM that the test
brings up (tests/workflow/slurm_harness.py) in the other. Skips with the harness's reason
where SLURM cannot come up (not root, no apt-get).
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import write_tiny_config
from slurm_harness import LocalSlurm, run_snakemake, slurm_unavailable_reason

REPO = Path(__file__).resolve().parents[2]
PROFILE = REPO / "profiles" / "slurm"
POINTS = [(nd, ns, u) for nd in (1, 2) for ns in (1, 2) for u in (2, 4)]


def write_config(work: Path) -> Path:
    return write_tiny_config(
        work, sweep={"n_det": [1, 2], "n_stoch": [1, 2], "u_dim": [2, 4], "samples": 2}, truth=False
    )


def base_args(work: Path, config: Path) -> list[str]:
    return ["-s", str(REPO / "Snakefile"), "--directory", str(work), "--configfile", str(config)]


def env_with_venv(env: dict) -> dict:
    bindir = str(Path(sys.executable).parent)
    return dict(env, PATH=f"{bindir}:{env.get('PATH', '')}")


def sweep_results(work: Path) -> dict:
    out = {}
    for nd, ns, u in POINTS:
        p = work / f"results/tiny/sweep/periodogram/nd~{nd}/ns~{ns}/u~{u}/metrics.json"
        out[(nd, ns, u)] = json.loads(p.read_text())
    return out


def assert_same_numbers(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        ra, rb = a[key], b[key]
        assert ra.keys() == rb.keys(), key
        for name in ra:
            va, vb = ra[name], rb[name]
            if isinstance(va, float) and isinstance(vb, float):
                np.testing.assert_allclose(va, vb, rtol=1e-9, atol=1e-12, err_msg=f"{key} {name}")
            else:
                assert va == vb, (key, name)


@pytest.fixture(scope="module")
def upstream(tmp_path_factory):
    """Two folders with the upstream stages done locally: one for each executor."""
    import os

    env = env_with_venv(dict(os.environ))
    dirs = {}
    for name in ("local", "slurm"):
        work = tmp_path_factory.mktemp(name)
        config = write_config(work)
        res = run_snakemake(
            [*base_args(work, config), "--cores", "2", "results/tiny/model.json"],
            work,
            env,
            timeout_s=300,
        )
        assert res.returncode == 0, res.stderr[-3000:]
        dirs[name] = (work, config)
    return dirs, env


def test_sweep_through_slurm_equals_local_run(upstream):
    reason = slurm_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    dirs, env = upstream
    work, config = dirs["local"]
    t0 = time.perf_counter()
    res = run_snakemake(
        [*base_args(work, config), "--cores", "2", "results/tiny/sweep/summary.tsv"],
        work,
        env,
        timeout_s=300,
    )
    local_s = time.perf_counter() - t0
    assert res.returncode == 0, res.stderr[-3000:]

    work_s, config_s = dirs["slurm"]
    cluster = LocalSlurm(work_s.parent / f"{work_s.name}-cluster", timeout_s=60)
    with cluster:
        t0 = time.perf_counter()
        res = run_snakemake(
            [
                *base_args(work_s, config_s),
                "--profile",
                str(PROFILE),
                "--default-resources",
                "slurm_partition=debug",
                "mem_mb=1000",
                "runtime=10",
                "--slurm-no-account",
                "--slurm-init-seconds-before-status-checks",
                "1",
                "--latency-wait",
                "5",
                "--retries",
                "0",
                "--jobs",
                "8",
                "results/tiny/sweep/summary.tsv",
            ],
            work_s,
            env_with_venv(cluster.env),
            timeout_s=420,
        )
        slurm_s = time.perf_counter() - t0
        ctld = cluster.log_text("slurmctld")
        assert res.returncode == 0, f"{res.stderr[-4000:]}\n--- slurmctld ---\n{ctld[-3000:]}"
    submitted = set(re.findall(r"_slurm_rpc_submit_batch_job: JobId=(\d+)", ctld))
    # every sweep point (and the summary) went through sbatch
    assert len(submitted) >= len(POINTS), ctld[-3000:]
    assert not cluster.remaining_pids()
    assert_same_numbers(sweep_results(work_s), sweep_results(work))
    summary_local = (work / "results/tiny/sweep/summary.tsv").read_text()
    summary_slurm = (work_s / "results/tiny/sweep/summary.tsv").read_text()
    assert summary_local.splitlines()[0] == summary_slurm.splitlines()[0]
    print(f"\n8-point sweep: local --cores 2 {local_s:.1f} s, SLURM one node {slurm_s:.1f} s")
