"""Resumption: SIGINT to Snakemake while a long rule runs leaves no output of the killed job;
rerunning finishes the run with the same outputs as an uninterrupted run.

The interrupted run starts from a copy of the session's finished run (timestamps and
Snakemake's records kept) without the interrupted rule's outputs, so that it does that rule
and what follows it, not the whole workflow again."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import time
from pathlib import Path

import pytest

#: The interrupted job's files (relative to a run's folder), removed from the copy.
RENDER = {
    "outputs": (
        "results/tiny/test/demo/side_by_side.mp4",
        "results/tiny/test/demo/figures/filmstrip.png",
    ),
    "log": "logs/tiny/render/batch0.log",
    "benchmark": "benchmarks/tiny/render/batch0.tsv",
}


def _without_job(ref: Path, dest: Path, job: dict) -> None:
    """The finished run in ``ref`` copied into ``dest`` (timestamps kept), less ``job``'s files."""
    shutil.copytree(ref, dest, symlinks=True, dirs_exist_ok=True)
    for rel in (*job["outputs"], job["log"], job["benchmark"]):
        (dest / rel).unlink()


@pytest.mark.parametrize("job", [RENDER], ids=["render"])
def test_interrupted_run_resumes_to_the_same_outputs(reference_run, wf, tmp_path, job):
    ref, _ = reference_run
    _without_job(ref, tmp_path, job)
    config = wf.write_tiny_config(tmp_path)
    # the copy needs exactly the removed job (and the target `all`): nothing else reruns
    planned = set(wf.job_counts(wf.run(tmp_path, config, "--dry-run"))) - {"total"}
    assert planned == {"render_tiny_0", "all"}, planned
    proc = subprocess.Popen(
        wf.cmd(tmp_path, config),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=wf.env(),
        start_new_session=True,  # its own process group: SIGINT reaches the running job too
        # a test run started in the background (`make test &`, nohup, some CI runners)
        # inherits SIGINT ignored, and so would Snakemake: give it the default back
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    log = tmp_path / job["log"]
    deadline = time.monotonic() + 600
    while not log.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None, "the workflow ended before the rule started:\n" + proc.stdout.read()
    time.sleep(1.0)  # well inside the rule (rendering takes several seconds)
    assert proc.poll() is None, "the rule finished before the interrupt; use a longer rule"
    os.killpg(proc.pid, signal.SIGINT)
    text, _ = proc.communicate(timeout=120)
    assert proc.returncode != 0, text[-3000:]
    # the killed job's outputs: none exists, and no temporary file is left
    for rel in job["outputs"]:
        assert not (tmp_path / rel).exists(), rel
    assert not list((tmp_path / "results").rglob(".*.tmp*"))
    out = wf.run(tmp_path, config, "--rerun-incomplete")
    assert out.returncode == 0, out.stderr[-4000:]
    assert wf.compare_runs(ref, tmp_path) == {}
