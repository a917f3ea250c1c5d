"""The SLURM profile runs a Snakemake workflow through sbatch and gets what a local run gets.

A tiny self-contained workflow (3 seeded "sweep points" + an aggregate, written into a tmp
dir) runs once locally with ``--cores 2`` and once through ``snakemake-executor-plugin-slurm``
on a throw-away one-node cluster (:class:`slurm_harness.LocalSlurm`). Three points on the
node's 2 CPUs: one of them waits in the queue for a CPU, as jobs do on a real cluster (8 points
made 4 rounds of the same and took 36 s instead of 27). The SLURM part skips
with the harness's reason where SLURM cannot come up (not root, no apt-get, ...).
"""

from __future__ import annotations

import os
import re
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import slurm_harness
import yaml
from slurm_harness import (
    JOBS_FIRST_NICE,
    LocalSlurm,
    SlurmHarnessError,
    SnakemakeTimeoutError,
    autogroup_nice_now,
    local_cluster_overrides,
    run_snakemake,
    slurm_unavailable_reason,
)

from facedyn._atomic import atomic_path

REPO = Path(__file__).resolve().parents[2]
PROFILE = REPO / "profiles" / "slurm"
N_POINTS = 3
N_DRAWS = 1000

# One "sweep point" = one job = one short Python process (a `shell:` rule, so a local run
# does not start a nested snakemake per job the way `run:` blocks do).
POINT_PY = """\
import os
import sys

import numpy as np

seed, i, n_draws, out, log = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3]), *sys.argv[4:]
value = float(i + np.random.default_rng([seed, i]).standard_normal(n_draws).mean())
with open(out, "w") as fh:
    fh.write(f"{value!r}\\n")
with open(log, "w") as fh:
    fh.write(f"SLURM_JOB_ID={os.environ.get('SLURM_JOB_ID', '')}\\n")
"""

AGGREGATE_PY = """\
import os
import sys

out, log, *inputs = sys.argv[1:]
total = sum(float(open(p).read()) for p in inputs)
with open(out, "w") as fh:
    fh.write(f"{total!r}\\n")
with open(log, "w") as fh:
    fh.write(f"SLURM_JOB_ID={os.environ.get('SLURM_JOB_ID', '')}\\n")
"""

SNAKEFILE = f"""\
import sys

N_POINTS = {N_POINTS}
N_DRAWS = {N_DRAWS}
SEED = int(config["seed"])
PYTHON = sys.executable


rule all:
    input:
        "results/total.txt",


rule point:
    input:
        script="point.py",
    output:
        value="results/point/{{i}}.txt",
    log:
        "logs/point/{{i}}.log",
    wildcard_constraints:
        i=r"\\d+",
    shell:
        "{{PYTHON}} {{input.script}} {{SEED}} {{wildcards.i}} {{N_DRAWS}} {{output.value}} {{log}}"


rule aggregate:
    input:
        script="aggregate.py",
        values=expand(rules.point.output.value, i=range(N_POINTS)),
    output:
        "results/total.txt",
    log:
        "logs/aggregate.log",
    shell:
        "{{PYTHON}} {{input.script}} {{output}} {{log}} {{input.values}}"
"""

HANG_SNAKEFILE = """\
rule all:
    output:
        "never.txt",
    shell:
        "sleep 300 & echo $! > sleep.pid; wait"
"""


def write_workflow(directory: Path, snakefile: str = SNAKEFILE) -> Path:
    """Write the tiny workflow (Snakefile + its scripts) into ``directory``; return it."""
    files = {"Snakefile": snakefile}
    if snakefile == SNAKEFILE:
        files |= {"point.py": POINT_PY, "aggregate.py": AGGREGATE_PY}
    for name, text in files.items():
        with atomic_path(directory / name) as tmp:
            tmp.write_text(text)
    return directory


def expected_values(seed: int) -> list[float]:
    """Ground truth computed here, independently of Snakemake."""
    return [
        float(i + np.random.default_rng([seed, i]).standard_normal(N_DRAWS).mean())
        for i in range(N_POINTS)
    ]


def read_results(directory: Path) -> dict[str, str]:
    res = directory / "results"
    return {str(p.relative_to(res)): p.read_text() for p in sorted(res.rglob("*.txt"))}


def waited_for_a_cpu(ctld_log: str) -> set[str]:
    """The jobs of a ``slurmctld`` log that were allocated only after another job completed,
    though submitted before it: they waited in the queue for a CPU."""
    submitted: dict[str, int] = {}
    waited = set()
    done: list[tuple[int, str]] = []
    for n, line in enumerate(ctld_log.splitlines()):
        if m := re.search(r"_slurm_rpc_submit_batch_job: JobId=(\d+)", line):
            submitted[m.group(1)] = n
        elif m := re.search(r"_job_complete: JobId=(\d+) done", line):
            done.append((n, m.group(1)))
        elif m := re.search(r"sched: Allocate JobId=(\d+)", line):
            job = m.group(1)
            if any(submitted.get(job, n) < k and other != job for k, other in done):
                waited.add(job)
    return waited


def is_running(pid: int) -> bool:
    """True while ``pid`` exists and is not a zombie."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat[stat.rfind(")") + 2] != "Z"


def test_profile_holds_cluster_keys_only() -> None:
    profile = yaml.safe_load((PROFILE / "config.yaml").read_text())
    assert profile["executor"] == "slurm"
    assert profile["slurm-status-command"] == "squeue"
    assert 0 < profile["slurm-init-seconds-before-status-checks"] <= 40
    assert {"slurm_partition", "slurm_account"} <= set(profile["default-resources"])
    for key in ("jobs", "latency-wait", "retries", "rerun-incomplete"):
        assert key in profile
    # Experiment facts belong to config/config.yaml, never to a profile.
    assert not {"config", "configfile", "configfiles", "directory"} & set(profile)


def test_profile_is_accepted_by_snakemake_and_the_plugin(tmp_path: Path) -> None:
    # A misspelt key or a setting the plugin does not know fails here, even without SLURM.
    pytest.importorskip("snakemake_executor_plugin_slurm")
    wf = write_workflow(tmp_path)
    res = run_snakemake(
        ["--profile", str(PROFILE), "--dry-run", "--config", "seed=1"], wf, dict(os.environ), 60
    )
    assert res.returncode == 0, res.stderr
    assert "This was a dry-run" in res.stdout + res.stderr
    assert not (wf / "results").exists()


def test_steady_polls_wait_the_initial_interval_every_time(monkeypatch) -> None:
    # what tests/workflow/_steady_polls.py changes in the plugin: the back-off only
    slurm = pytest.importorskip("snakemake_executor_plugin_slurm")
    from types import SimpleNamespace

    import _steady_polls

    ex = object.__new__(slurm.Executor)
    ex.workflow = SimpleNamespace(
        executor_settings=SimpleNamespace(init_seconds_before_status_checks=3),
        remote_execution_settings=SimpleNamespace(seconds_between_status_checks=10),
    )
    ex._next_seconds_between_status_checks = None
    ex.next_seconds_between_status_checks = 13  # the plugin, after a check with none finished
    assert ex.next_seconds_between_status_checks == 13  # unpatched: it backs off
    monkeypatch.setattr(slurm.Executor, "next_seconds_between_status_checks", _steady_polls.STEADY)
    ex._next_seconds_between_status_checks = None
    assert ex.next_seconds_between_status_checks == 10  # snakemake's default before any check
    ex.next_seconds_between_status_checks = 13
    assert ex.next_seconds_between_status_checks == 3
    ex.next_seconds_between_status_checks = 2  # shorter waits are kept
    assert ex.next_seconds_between_status_checks == 2


@pytest.mark.parametrize(
    ("euid", "plugin_installed", "expected"),
    [
        (1000, True, r"needs root"),
        (0, False, r"snakemake-executor-plugin-slurm is not installed"),
    ],
    ids=["not-root", "no-plugin"],
)
def test_unavailable_reason_names_what_is_missing(
    monkeypatch: pytest.MonkeyPatch,
    tmp_path: Path,
    euid: int,
    plugin_installed: bool,
    expected: str,
) -> None:
    import slurm_harness

    monkeypatch.setattr(slurm_harness.sys, "platform", "linux")
    monkeypatch.setattr(slurm_harness.os, "geteuid", lambda: euid)
    if not plugin_installed:
        monkeypatch.setattr(slurm_harness.importlib.util, "find_spec", lambda name: None)
    reason = slurm_unavailable_reason()
    assert reason is not None and re.search(expected, reason), reason
    never = tmp_path / "cluster"
    with pytest.raises(
        SlurmHarnessError, match=r"cannot start a local SLURM cluster: .*" + expected
    ):
        with LocalSlurm(never):
            pass
    assert not never.exists()


def test_run_snakemake_timeout_kills_process_group(tmp_path: Path) -> None:
    wf = write_workflow(tmp_path, HANG_SNAKEFILE)
    with pytest.raises(SnakemakeTimeoutError, match=r"did not finish within 12 s") as info:
        run_snakemake(["--cores", "1"], wf, dict(os.environ), timeout_s=12)
    assert "--cores" in str(info.value)
    pid_file = wf / "sleep.pid"
    assert pid_file.is_file(), f"the hanging job never started:\n{info.value}"
    pid = int(pid_file.read_text())
    deadline = time.monotonic() + 5
    while is_running(pid) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not is_running(pid), "a process of the timed-out snakemake survived the kill"


_LOCAL_RUNS: dict[int, Path] = {}


@pytest.fixture
def local_run(tmp_path_factory: pytest.TempPathFactory, seed: int) -> Path:
    """The workflow run locally with ``--cores 2`` (run once per seed, shared by tests)."""
    if seed not in _LOCAL_RUNS:
        wf = write_workflow(tmp_path_factory.mktemp("local_run"))
        res = run_snakemake(["--cores", "2", "--config", f"seed={seed}"], wf, dict(os.environ), 120)
        assert res.returncode == 0, res.stderr
        _LOCAL_RUNS[seed] = wf
    return _LOCAL_RUNS[seed]


def test_local_run_matches_ground_truth(local_run: Path, seed: int) -> None:
    got = read_results(local_run)
    truth = expected_values(seed)
    assert len(got) == N_POINTS + 1
    for i, value in enumerate(truth):
        assert float(got[f"point/{i}.txt"]) == value
    np.testing.assert_allclose(float(got["total.txt"]), sum(truth), rtol=1e-12)
    # A local run is not a SLURM job.
    assert (local_run / "logs" / "aggregate.log").read_text() == "SLURM_JOB_ID=\n"


def test_slurm_run_matches_local_run(tmp_path: Path, seed: int, local_run: Path) -> None:
    reason = slurm_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    on_slurm = write_workflow(tmp_path / "slurm")
    args = ["--config", f"seed={seed}"]

    cluster = LocalSlurm(tmp_path / "cluster", timeout_s=60)
    with cluster:
        res = run_snakemake(
            [
                "--profile",
                str(PROFILE),
                *local_cluster_overrides(mem_mb=500, jobs=str(N_POINTS)),
                *args,
            ],
            on_slurm,
            cluster.env,
            timeout_s=100,
            steady_polls=True,
        )
        ctld_log = cluster.log_text("slurmctld")
        assert res.returncode == 0, f"{res.stderr}\n--- slurmctld log ---\n{ctld_log}"
        job_ids = set(cluster.job_ids())

    # Every rule job went through sbatch: slurmctld accepted N_POINTS + 1 batch jobs ...
    submitted = set(re.findall(r"_slurm_rpc_submit_batch_job: JobId=(\d+)", ctld_log))
    assert len(submitted) == N_POINTS + 1, ctld_log
    assert submitted <= job_ids
    # ... each job ran inside its own SLURM allocation ...
    logs = [*sorted((on_slurm / "logs" / "point").glob("*.log")), on_slurm / "logs/aggregate.log"]
    seen = {re.fullmatch(r"SLURM_JOB_ID=(\d+)\n", p.read_text()).group(1) for p in logs}
    assert seen == submitted
    # ... one point waited in the queue for a CPU (submitted with the others, allocated when
    # one of them had ended) ...
    assert waited_for_a_cpu(ctld_log), ctld_log
    # ... and the plugin kept one sbatch log per job.
    slurm_logs = list((on_slurm / ".snakemake" / "slurm_logs").rglob("*.log"))
    assert len(slurm_logs) == N_POINTS + 1

    assert read_results(on_slurm) == read_results(local_run)

    # Nothing the harness started is left running.
    assert cluster.pids.keys() == {"munged", "slurmctld", "slurmd"}
    assert not [name for name, pid in cluster.pids.items() if is_running(pid)]
    assert not cluster.remaining_pids()


def test_waited_for_a_cpu_reads_the_queue() -> None:
    lines = [
        "[t] _slurm_rpc_submit_batch_job: JobId=1 InitPrio=3 usec=5",
        "[t] _slurm_rpc_submit_batch_job: JobId=2 InitPrio=2 usec=5",
        "[t] sched: Allocate JobId=1 NodeList=vm #CPUs=1 Partition=debug",
        "[t] _job_complete: JobId=1 WEXITSTATUS 0",
        "[t] _job_complete: JobId=1 done",
        "[t] sched: Allocate JobId=2 NodeList=vm #CPUs=1 Partition=debug",
        "[t] _job_complete: JobId=2 done",
        "[t] _slurm_rpc_submit_batch_job: JobId=3 InitPrio=1 usec=5",
        "[t] sched: Allocate JobId=3 NodeList=vm #CPUs=1 Partition=debug",
    ]
    # 2 waited for 1's CPU; 3 was submitted after both had ended and started at once
    assert waited_for_a_cpu("\n".join(lines)) == {"2"}
    # both allocated at once: nobody waited
    at_once = [lines[i] for i in (0, 1, 2, 5, 4, 6)]
    assert waited_for_a_cpu("\n".join(at_once)) == set()


@pytest.mark.parametrize(
    ("text", "before", "after"),
    [
        # lowered to JOBS_FIRST_NICE, and the old value returned
        ("/autogroup-1301 nice 3\n", 3, f"{JOBS_FIRST_NICE}\n"),
        # already there: left as it is
        (
            f"/autogroup-1301 nice {JOBS_FIRST_NICE}\n",
            JOBS_FIRST_NICE,
            f"/autogroup-1301 nice {JOBS_FIRST_NICE}\n",
        ),
        ("", None, ""),  # the root group (CI's container): nothing to lower
        (None, None, None),  # no such file (not Linux, no autogroups)
    ],
)
def test_autogroup_is_lowered_only_where_the_session_has_one(
    tmp_path: Path, monkeypatch, text: str | None, before: int | None, after: str | None
) -> None:
    path = tmp_path / "autogroup"
    if text is not None:
        path.write_text(text)
    monkeypatch.setattr(slurm_harness, "AUTOGROUP", path)
    assert autogroup_nice_now() == before
    assert slurm_harness._autogroup_nice(JOBS_FIRST_NICE) == before
    assert (path.read_text() if path.exists() else None) == after


def test_exit_cancels_running_jobs_and_stops_daemons(tmp_path: Path) -> None:
    reason = slurm_unavailable_reason()
    if reason is not None:
        pytest.skip(reason)
    pid_file = tmp_path / "job.pid"
    nice_before = autogroup_nice_now()
    cluster = LocalSlurm(tmp_path / "cluster", timeout_s=60)
    with cluster:
        res = subprocess.run(
            ["sbatch", "-o", "/dev/null", "--wrap", f"echo $$ > {pid_file}; exec sleep 300"],
            env=cluster.env,
            capture_output=True,
            text=True,
            check=True,
        )
        job_id = re.fullmatch(r"Submitted batch job (\d+)\n", res.stdout).group(1)
        deadline = time.monotonic() + 30
        while not pid_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        assert pid_file.is_file(), cluster.log_text("slurmctld")
        assert cluster.active_job_ids() == [job_id]
        job_pid = int(pid_file.read_text())
        assert is_running(job_pid)
        # the job runs in a session of its own (slurmstepd's): the scheduler's autogroups
        # weigh it against this whole session, which yields to it while the cluster is up
        assert os.getsid(job_pid) != os.getsid(0)
        assert cluster._yielded == nice_before
        if nice_before is not None:  # it had an autogroup to lower (Linux)
            assert autogroup_nice_now() == JOBS_FIRST_NICE
    assert not is_running(job_pid), "the running job survived LocalSlurm.__exit__"
    assert autogroup_nice_now() == nice_before  # as it was
    assert not [name for name, pid in cluster.pids.items() if is_running(pid)]
    assert not cluster.remaining_pids()
