"""A two-dataset config runs through SLURM and gives what a local run gives, byte for byte.

The session's local run (``two_dataset_run``, tests/workflow/conftest.py: two speakers from
two demo clips, both with a clip called ``demo``; spk_a with a 2-point sweep, spk_b with its
own orders) builds both datasets' tracks, models, baselines, evaluations and metrics, spk_a's
sweep and the summary across datasets with ``--cores 2``. The same config then runs in
another folder through ``snakemake-executor-plugin-slurm`` on a one-node SLURM that the test
brings up (tests/workflow/slurm_harness.py): every job but the small localrules (the
training lists, tables, figures and summaries of common.smk's ``localrules:``) is one sbatch
job (tracking, sweeps, evaluations; each dataset's fit and baselines together, the profile's
group ``identify``), the datasets' jobs side by side. Both runs start
from the same clips: spk_b's is given, and spk_a's demo clip is the one the local run made
(copied in with its times, so the cluster's chain starts at tracking; the demo clip's job
was 9 of the run's 51 s on the one-node cluster, and what it makes is an input here like any
user's recording).
Skips with the harness's reason where SLURM cannot come up (not root, no apt-get).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import (
    TWO_DATASET_TARGETS,
    TWO_DATASETS,
    benchmark_seconds,
    compare_runs,
    job_counts,
    write_two_dataset_config,
)
from slurm_harness import (
    LocalSlurm,
    local_cluster_overrides,
    local_rules,
    run_snakemake,
    sbatch_jobs,
    slurm_unavailable_reason,
)

REPO = Path(__file__).resolve().parents[2]
PROFILE = REPO / "profiles" / "slurm"


def base_args(work: Path, config: Path) -> list[str]:
    return ["-s", str(REPO / "Snakefile"), "--directory", str(work), "--configfile", str(config)]


def env_with_venv(env: dict) -> dict:
    bindir = str(Path(sys.executable).parent)
    return dict(env, PATH=f"{bindir}:{env.get('PATH', '')}")


def planned_jobs(run: subprocess.CompletedProcess) -> int:
    """Jobs a run submits to SLURM, from the plan it prints first (its job table; its
    localrules run on the head node, and each dataset's fit and baselines are one job)."""
    counts = job_counts(run)
    assert "total" in counts, run.stderr[-3000:]
    return sbatch_jobs(counts)


def test_two_datasets_through_slurm_equal_the_local_run(two_dataset_run, second_clip, tmp_path):
    reason = slurm_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    local, _, local_s = two_dataset_run
    work = tmp_path / "slurm"
    config = write_two_dataset_config(work, second_clip)
    shutil.copytree(local / "data" / "demo", work / "data" / "demo")  # spk_a's clip, as made

    cluster = LocalSlurm(tmp_path / "cluster", timeout_s=60)
    with cluster:
        t0 = time.perf_counter()
        res = run_snakemake(
            [
                *base_args(work, config),
                "--profile",
                str(PROFILE),
                *local_cluster_overrides(mem_mb=1000, jobs=8),
                *TWO_DATASET_TARGETS,
            ],
            work,
            env_with_venv(cluster.env),
            timeout_s=480,
            steady_polls=True,
        )
        slurm_s = time.perf_counter() - t0
        ctld = cluster.log_text("slurmctld")
        assert res.returncode == 0, f"{res.stderr[-4000:]}\n--- slurmctld ---\n{ctld[-3000:]}"
    n_sbatch = planned_jobs(res)
    # every job of the plan (both datasets, the sweep points, the summary) went through sbatch,
    # each dataset's fit and baselines as one job (the profile's group "identify")
    counts = job_counts(res)
    n_local = sum(n for rule, n in counts.items() if rule in local_rules())
    assert n_sbatch == counts["total"] - n_local - len(TWO_DATASETS)
    submitted = set(re.findall(r"_slurm_rpc_submit_batch_job: JobId=(\d+)", ctld))
    assert len(submitted) == n_sbatch, ctld[-3000:]
    root = work / ".snakemake" / "slurm_logs"
    slurm_logs = list(root.rglob("*.log"))
    assert len(slurm_logs) == n_sbatch
    parts = {part for p in slurm_logs for part in p.relative_to(root).parts}
    groups = [p for p in slurm_logs if p.relative_to(root).parts[0].startswith("group_identify")]
    assert len(groups) == len(TWO_DATASETS), parts
    assert not {"rule_fit", "rule_baselines"} & parts, parts
    rules = {part for part in parts if part[:5] == "rule_"}
    assert "rule_sweep_spk_a_0" in rules  # sbatch jobs, not localrules
    assert any(r.startswith("rule_track_") for r in rules), rules
    assert "rule_demo_clip" not in rules  # the local run's clip was taken as it is
    assert not cluster.remaining_pids()

    # identical per-dataset results and one summary: every array, table and figure
    assert compare_runs(local, work) == {}
    for name in TWO_DATASETS:
        assert (work / f"results/{name}/metrics.tsv").is_file()
    assert (work / "results/summary/metrics.tsv").read_bytes() == (
        local / "results/summary/metrics.tsv"
    ).read_bytes()

    own_local, own_slurm = (
        sum(benchmark_seconds(local).values()),
        sum(benchmark_seconds(work).values()),
    )
    print(
        f"\n{n_sbatch} sbatch jobs of two datasets: local --cores 2 {local_s:.1f} s wall "
        f"({own_local:.1f} s in the jobs' own benchmarks), SLURM one node {slurm_s:.1f} s wall "
        f"({own_slurm:.1f} s in the jobs)"
    )
