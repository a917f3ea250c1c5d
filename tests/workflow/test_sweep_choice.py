"""The sweep feeds the model: with ``model.from_sweep`` the fit rule reads the sweep's
chosen.json (and so waits for sweep_summary); without it the graph is as before. Dry runs of
the tiny config (tests/workflow/conftest.py), so no job runs."""

from __future__ import annotations

import re

import yaml
from conftest import run_snakemake, write_tiny_config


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
