"""A rule's log ends with its job's CPU time and peak memory (facedyn.pipeline._common), and
bench/workflow_time.py takes them from there rather than from Snakemake's sampled benchmark."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: A job in a fresh process: 400 MB touched, then 0.6 s of CPU in a child it waits for.
_JOB = textwrap.dedent(
    """
    import subprocess, sys
    import numpy as np
    from facedyn.pipeline._common import run_logged

    def job(fail):
        big = np.ones(400 * 2**20 // 8)  # 400 MiB, every page touched
        del big
        burn = "import time\\nt = time.process_time()\\nwhile time.process_time() - t < 0.6: pass"
        subprocess.run([sys.executable, "-c", burn], check=True)
        if fail:
            raise RuntimeError("the job failed")

    run_logged(sys.argv[1], job, sys.argv[2] == "fail")
    """
)


#: Starts the job of _JOB (its arguments after ours) from a process that holds 900 MiB.
_BIG_PARENT = textwrap.dedent(
    """
    import subprocess, sys
    import numpy as np

    held = np.ones(900 * 2**20 // 8)  # every page touched
    sys.exit(subprocess.run([sys.executable, *sys.argv[1:]]).returncode)
    """
)


def _workflow_time():
    spec = importlib.util.spec_from_file_location("wt", REPO / "bench" / "workflow_time.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize(
    "outcome, parent", [("ok", False), ("fail", False), ("ok", True)], ids=["ok", "fail", "big"]
)
def test_the_log_ends_with_the_jobs_cpu_and_peak_memory(tmp_path, outcome, parent):
    """``big``: the job is started directly by a process of 900 MiB, whose peak Linux's
    ``ru_maxrss`` would carry into the job across ``exec``; the job's own peak is reported."""
    log = tmp_path / "job.log"
    start = [sys.executable, "-c", _BIG_PARENT] if parent else [sys.executable]
    proc = subprocess.run([*start, "-c", _JOB, str(log), outcome], capture_output=True, text=True)
    assert proc.returncode == (0 if outcome == "ok" else 1), proc.stderr[-2000:]
    text = log.read_text()
    assert text.splitlines()[-1].startswith("job resources: ")
    assert ("the job failed" in text) == (outcome == "fail")  # the traceback stays above it
    cpu, rss = _workflow_time().job_resources(log)
    assert cpu >= 0.6  # the child's CPU counts (the process itself spends less than that)
    assert 400 <= rss < 700  # numpy's 400 MiB and the interpreter, not the pytest worker's


def test_workflow_time_prefers_the_logs_figures_to_the_sampled_benchmark(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("dataset: d\n")
    header = "s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"
    for stage, sampled in (
        ("evaluate", "37.3\t0:00:37\t500\t0\t0\t0\t0\t0\t40\t15.4\n"),
        ("track", "20.0\t0:00:20\t300\t0\t0\t0\t0\t0\t60\t12.0\n"),
    ):
        bench = tmp_path / "benchmarks" / "d" / stage / "batch0.tsv"
        bench.parent.mkdir(parents=True)
        bench.write_text(header + sampled)
    log = tmp_path / "logs" / "d" / "evaluate" / "batch0.log"
    log.parent.mkdir(parents=True)
    from facedyn.pipeline._common import RESOURCES

    log.write_text("evaluate 1/1: x\n" + RESOURCES.format(38.01, 540.6) + "\n")
    # a job of no dataset (the demo clip) counts too; another dataset's does not
    (tmp_path / "benchmarks" / "demo_clip.tsv").write_text(
        header + "6.3\t0:00:06\t256\t0\t0\t0\t0\t0\t90\t6.1\n"
    )
    (tmp_path / "logs" / "demo_clip.log").write_text(RESOURCES.format(6.06, 256.5) + "\n")
    other = tmp_path / "benchmarks" / "e" / "fit.tsv"
    other.parent.mkdir(parents=True)
    other.write_text(header + "9.0\t0:00:09\t300\t0\t0\t0\t0\t0\t90\t8.0\n")
    t = _workflow_time().collect(cfg, tmp_path).set_index("rule")
    assert sorted(t.index) == ["demo_clip", "evaluate", "track"]
    assert t.loc["evaluate", "cpu_s"] == 38.01 and t.loc["evaluate", "max_rss_mb"] == 540.6
    assert t.loc["track", "cpu_s"] == 12.0 and not t.loc["track", "own"]  # no log: sampled
    assert t.loc["evaluate", "wall_s"] == 37.3
    assert t.loc["demo_clip", "cpu_s"] == 6.06 and t.loc["demo_clip", "wall_s"] == 6.3
