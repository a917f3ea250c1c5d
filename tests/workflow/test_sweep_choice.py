"""The sweep feeds the model: with ``model.from_sweep`` the fit rule reads the sweep's
chosen.json (and so waits for sweep_summary); without it the graph is as before. Dry runs of
the tiny config (tests/workflow/conftest.py), so no job runs."""

from __future__ import annotations

import re
import subprocess

import yaml
from conftest import (
    REPO,
    job_counts,
    run_snakemake,
    snakemake_cmd,
    snakemake_env,
    write_tiny_config,
)


def _plan(tmp_path, target, **model):
    config = write_tiny_config(tmp_path)
    cfg = yaml.safe_load(config.read_text())
    cfg["model"].update(model)
    config.write_text(yaml.safe_dump(cfg))
    out = run_snakemake(tmp_path, config, target, "--dry-run", "--quiet", "rules")
    return out, dict(re.findall(r"^(\w+)\s+(\d+)$", out.stdout + out.stderr, re.M))


def test_from_sweep_makes_the_fit_wait_for_the_sweep(tmp_path):
    out, jobs = _plan(tmp_path, "results/tiny/model.json", from_sweep=True)
    assert out.returncode == 0, out.stderr[-3000:]
    assert jobs["fit"] == "1" and jobs["sweep_summary"] == "1" and jobs["sweep_tiny_0"] == "1"
    # and the sweep no longer reads that model (no cycle): its summary plans no fit
    out, jobs = _plan(tmp_path, "results/tiny/sweep/chosen.json", from_sweep=True)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "fit" not in jobs and jobs["sweep_summary"] == "1"


def test_without_from_sweep_the_fit_does_not_depend_on_the_sweep(tmp_path):
    out, jobs = _plan(tmp_path, "results/tiny/model.json")
    assert out.returncode == 0, out.stderr[-3000:]
    assert jobs["fit"] == "1"
    assert "sweep_summary" not in jobs and "sweep_tiny_0" not in jobs
    # the summary still reports the main model's automatic orders
    out, jobs = _plan(tmp_path, "results/tiny/sweep/chosen.json", from_sweep=False)
    assert out.returncode == 0, out.stderr[-3000:]
    assert jobs["fit"] == "1" and jobs["sweep_summary"] == "1"


def test_from_sweep_without_a_grid_stops_before_any_job(tmp_path):
    config = write_tiny_config(tmp_path)
    cfg = yaml.safe_load(config.read_text())
    cfg["model"]["from_sweep"] = True
    cfg["sweep"] = {"n_det": [], "n_stoch": [], "u_dim": []}
    config.write_text(yaml.safe_dump(cfg))
    out = run_snakemake(tmp_path, config, "--dry-run")
    assert out.returncode != 0
    text = out.stdout + out.stderr
    assert "model.from_sweep is true but the sweep grid is empty" in text
    assert "set model.from_sweep: false" in text
    assert not (tmp_path / "results").exists()


def test_the_old_single_criterion_key_is_named(tmp_path):
    """sweep.criterion became two keys: an old config stops, naming the new ones."""
    config = write_tiny_config(tmp_path)
    cfg = yaml.safe_load(config.read_text())
    cfg["sweep"]["criterion"] = "full_energy_score"
    config.write_text(yaml.safe_dump(cfg))
    out = run_snakemake(tmp_path, config, "--dry-run")
    assert out.returncode != 0
    text = out.stdout + out.stderr
    assert "sweep.criterion" in text and "criterion_deterministic" in text


def test_sweep_features_overlay_widens_the_sweep_and_nothing_else(tmp_path):
    """config/sweep_features.yaml (the README's six-point sweep) after a config: the sweep's
    jobs cover three speech features at two input dimensions; every other rule's jobs are
    the same as without it."""
    config = write_tiny_config(tmp_path)
    plan = ("--dry-run", "--quiet", "rules")
    cmd = snakemake_cmd(tmp_path, config, *plan)
    wide = cmd.copy()
    wide.insert(cmd.index(str(config)) + 1, str(REPO / "config" / "sweep_features.yaml"))
    jobs = {}
    for name, c in (("base", cmd), ("wide", wide)):
        out = subprocess.run(c, capture_output=True, text=True, env=snakemake_env(), timeout=300)
        jobs[name] = job_counts(out)

    def sweep(j):
        return sum(n for r, n in j.items() if r.startswith("sweep_tiny_"))

    def others(j):
        return {r: n for r, n in j.items() if not r.startswith("sweep_tiny_") and r != "total"}

    assert others(jobs["wide"]) == others(jobs["base"])
    # one (features, u_dim) pair before, six after; each pair's points share their jobs
    assert sweep(jobs["base"]) >= 1
    assert sweep(jobs["wide"]) == 6 * sweep(jobs["base"])
