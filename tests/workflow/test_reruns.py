"""Exact reruns: the same config and seeds in another folder give identical outputs (every npz
array, metrics tables and figures byte for byte, JSON up to wall-clock timings); a changed
package module reruns the jobs that can import it, and only those."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
from pathlib import Path


def test_second_run_in_another_folder_is_identical(reference_run, wf, tmp_path):
    ref, _ = reference_run
    config = wf.write_tiny_config(tmp_path)
    out = wf.run(tmp_path, config)
    assert out.returncode == 0, out.stderr[-4000:]
    files = wf.outputs(ref)
    assert any(f.endswith(".png") for f in files) and any(f.endswith(".tsv") for f in files)
    assert any(f.endswith(".mp4") for f in files) and any(f.endswith(".npz") for f in files)
    assert wf.compare_runs(ref, tmp_path) == {}


def _package_copy(dest: Path) -> Path:
    """A copy of the facedyn the runs import (sources only), under ``dest``."""
    spec = importlib.util.find_spec("facedyn")
    src = Path(next(iter(spec.submodule_search_locations)))
    shutil.copytree(src, dest / "facedyn", ignore=shutil.ignore_patterns("__pycache__"))
    return dest / "facedyn"


def _plan(out) -> dict[str, str]:
    """{rule: reason} of the jobs a dry run schedules (one job per rule here; the jobs of a
    group job, a test batch's evaluation and error figures, are printed indented under it)."""
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-4000:]
    return dict(
        re.findall(
            r"^ *(?:local)?rule (\w+):\n(?:(?!\n\n).)*?^\s+reason: ([^\n]*)", text, re.M | re.S
        )
    )


def test_a_changed_module_reruns_the_jobs_that_can_import_it(reference_run, wf, tmp_path):
    """Each rule's params carry a hash of the package modules its adapter can import
    (common.smk): with the package as it was nothing is scheduled; a module the evaluation
    imports and the tracking does not reruns the one and not the other."""
    work, config = reference_run
    pkg = _package_copy(tmp_path)
    paths = [str(tmp_path), *filter(None, os.environ.get("PYTHONPATH", "").split(os.pathsep))]
    env = {**wf.env(), "PYTHONPATH": os.pathsep.join(paths)}

    def dry_run():
        cmd = wf.cmd(work, config, "--dry-run")
        return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)

    out = dry_run()
    text = out.stdout + out.stderr
    assert out.returncode == 0 and "Nothing to be done" in text, text[-3000:]
    with (pkg / "evaluate" / "metrics.py").open("a") as fh:
        fh.write("\n# changed\n")
    plan = _plan(dry_run())
    assert "evaluate_tiny_0" in plan and "baselines" in plan, plan
    assert not {"demo_clip", "track_tiny_0", "fit"} & set(plan), plan
    changed = {rule for rule, reason in plan.items() if reason.startswith("Params have changed")}
    assert "baselines" in changed, plan
    assert "baselines.py and " in plan["baselines"] and "facedyn modules" in plan["baselines"]
    # every other job is scheduled because a job it reads from is
    for rule in set(plan) - changed:
        assert plan[rule].startswith("Input files updated by another job"), (rule, plan[rule])
