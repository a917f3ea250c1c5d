"""Resumption: SIGINT to Snakemake while a long rule runs leaves no output of the killed job;
rerunning finishes the run with the same outputs as an uninterrupted run."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest


@pytest.mark.parametrize("rule_log", ["logs/tiny/render/batch0.log"], ids=["render"])
def test_interrupted_run_resumes_to_the_same_outputs(reference_run, wf, tmp_path, rule_log):
    ref, _ = reference_run
    config = wf.write_tiny_config(tmp_path)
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
    log = tmp_path / rule_log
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
    for rel in ("side_by_side.mp4", "figures/filmstrip.png"):
        assert not (tmp_path / "results/tiny/test/demo" / rel).exists(), rel
    assert not list((tmp_path / "results").rglob(".*.tmp*"))
    out = wf.run(tmp_path, config, "--rerun-incomplete")
    assert out.returncode == 0, out.stderr[-4000:]
    assert wf.compare_runs(ref, tmp_path) == {}
