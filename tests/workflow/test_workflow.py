"""End to end: Snakemake on a tiny config (4 s demo clip, 60 points, 2-point sweep) in a
temporary directory; every expected output exists, metrics are finite, reruns are no-ops.
The run itself is the session fixture ``reference_run`` shared with the rerun/resume tests."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml
from conftest import write_tiny_config

REPO = Path(__file__).resolve().parents[2]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")


def tiny_config(work: Path) -> Path:
    return write_tiny_config(work)


def run(work: Path, config: Path, *extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)  # no venv on PATH: the rules call sys.executable -m facedyn
    return subprocess.run(
        [
            str(SNAKEMAKE),
            "-s",
            str(REPO / "Snakefile"),
            "--directory",
            str(work),
            "--configfile",
            str(config),
            "--cores",
            "2",
            *extra,
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=900,
    )


@pytest.fixture(scope="module")
def workflow_run(reference_run):
    """The session's uninterrupted run of the tiny config (tests/workflow/conftest.py)."""
    return reference_run


EXPECTED = [
    "data/demo/demo.mp4",
    "data/demo/truth.npz",
    "results/tiny/clips/demo/tracks.npz",
    "results/tiny/clips/demo/figures/tracked_points.png",
    "results/tiny/figures/speech/demo.png",
    "results/tiny/tables/model.html",
    "results/tiny/tables/tracks.html",
    "results/tiny/model.npz",
    "results/tiny/model.json",
    "results/tiny/figures/innovations.png",
    "results/tiny/metrics.tsv",
    "results/tiny/claims.tsv",
    "results/tiny/tables/metrics.html",
    "results/tiny/baselines.npz",
    "results/tiny/baselines.json",
    "results/tiny/figures/pit.png",
    "results/tiny/figures/spectra.png",
    "results/tiny/figures/scores.png",
    "results/tiny/test/demo/units.tsv",
    "results/tiny/test/demo/synth.npz",
    "results/tiny/test/demo/side_by_side.mp4",
    "results/tiny/test/demo/figures/filmstrip.png",
    "results/tiny/test/demo/figures/error_field.png",
    "results/tiny/test/demo/figures/point_error.png",
    "results/tiny/test/demo/figures/metrics.png",
    "results/tiny/test/demo/metrics.json",
    "results/tiny/sweep/periodogram/nd~1/ns~1/u~2/metrics.json",
    "results/tiny/sweep/periodogram/nd~2/ns~1/u~2/metrics.json",
    "results/tiny/sweep/summary.tsv",
    "results/tiny/sweep/heatmap.png",
    "results/tiny/sweep/chosen.json",
]


def test_every_output_exists_and_is_not_empty(workflow_run):
    work, _ = workflow_run
    for rel in EXPECTED:
        p = work / rel
        assert p.is_file() and p.stat().st_size > 0, rel
    # every rule logs under logs/
    assert (work / "logs/tiny/fit.log").is_file()
    # nothing half-written is left behind
    assert not list(work.rglob(".*.tmp*"))


def test_metrics_are_finite_and_model_beats_mean_shape(workflow_run):
    work, _ = workflow_run
    table = pd.read_csv(work / "results/tiny/metrics.tsv", sep="\t")
    rmse = table[table["metric"] == "rmse_px"].set_index("method")
    methods = ("mean_shape", "lagged_ridge", "arx", "nearest_neighbour", "deterministic", "full")
    for method in (*methods, "gaussian", "lagged_ridge_sampled"):
        assert math.isfinite(rmse.loc[method, "value"]), method
    assert rmse.loc["deterministic", "value"] < rmse.loc["mean_shape", "value"]
    # every comparison with the paper's model carries its interval and reading
    others = rmse.drop(index=["full", "truth"])
    assert others[["diff_low", "diff_high", "reference_wins"]].notna().all().all()
    assert set(others["reading"]) <= {"reference better", "tie", "reference worse"}
    meta = json.loads((work / "results/tiny/test/demo/metrics.json").read_text())["meta"]
    assert "model_vs_truth" in meta  # the demo clip's identified vs generating model
    claims = pd.read_csv(work / "results/tiny/claims.tsv", sep="\t")
    assert "innovations_non_gaussian" in set(claims["id"])


def test_sweep_points_have_their_orders_in_one_job(workflow_run):
    work, _ = workflow_run
    # one speech feature set and u_dim: one job (its log), a metrics file per point
    assert [p.name for p in (work / "logs/tiny/sweep").glob("batch*.log")] == ["batch0.log"]
    summary = pd.read_csv(work / "results/tiny/sweep/summary.tsv", sep="\t")
    assert sorted(summary["n_det"]) == [1, 2]
    assert set(summary["u_dim"]) == {2} and set(summary["features"]) == {"periodogram"}
    assert summary["val_deterministic_rmse_px"].notna().all()
    assert summary["test_full_energy_score"].notna().all()
    chosen = json.loads((work / "results/tiny/sweep/chosen.json").read_text())
    assert chosen["deterministic"]["criterion"] == "deterministic_rmse_px"
    assert chosen["stochastic"]["criterion"] == "full_energy_score"
    assert chosen["settings"]["n_det"] in (1, 2) and chosen["settings"]["n_stoch"] == 1
    # n_det by the validation deterministic RMSE (one point per n_det here)
    best = summary.loc[summary["val_deterministic_rmse_px"].idxmin()]
    assert chosen["settings"]["n_det"] == best["n_det"]
    # the main model is fitted with the config's settings (model.from_sweep is false)
    model = json.loads((work / "results/tiny/model.json").read_text())
    assert model["from_sweep"] is False and model["sweep_choice"] is None


def test_a_sweep_point_alone_gives_what_its_batch_gave(workflow_run, tmp_path, monkeypatch):
    """The sweep job fits its points one after the other from clips read once: the second
    point fitted alone (facedyn.pipeline.sweep.sweep_point) gives the batch's numbers."""
    from facedyn.identify.orders import SweepParams
    from facedyn.pipeline.sweep import sweep_point
    from facedyn.pipeline.train_list import with_train_list

    work, config = workflow_run
    cfg = yaml.safe_load(config.read_text())
    monkeypatch.chdir(work)  # the training list's paths are relative to the working folder
    out = tmp_path / "alone.json"
    with_train_list(
        "results/tiny/train.tsv",
        sweep_point,
        {"train_tracks": "tracks", "train_sounds": "sounds"},
        test_tracks=["results/tiny/clips/demo/tracks.npz"],
        test_sounds=["data/demo/demo.wav"],
        out=out,
        n_det=2,
        n_stoch=1,
        u_dim=2,
        audio_params=cfg["audio"],
        fit_params={k: v for k, v in cfg["model"].items() if k != "from_sweep"},
        split=cfg["split"],
        samples=cfg["sweep"]["samples"],
        seed=cfg["synthesis"]["seed"],
        validation_fraction=cfg["sweep"].get(
            "validation_fraction", SweepParams().validation_fraction
        ),
    )
    batch = work / "results/tiny/sweep/periodogram/nd~2/ns~1/u~2/metrics.json"
    assert json.loads(out.read_text()) == json.loads(batch.read_text())


def test_rerun_has_nothing_to_do(workflow_run):
    work, config = workflow_run
    out = run(work, config, "--dry-run")
    assert out.returncode == 0
    assert "Nothing to be done" in out.stdout + out.stderr


def test_bad_config_key_stops_before_any_job(tmp_path):
    config = tiny_config(tmp_path)
    cfg = yaml.safe_load(config.read_text())
    cfg["tracking"]["max_pionts"] = 10
    config.write_text(yaml.safe_dump(cfg))
    out = run(tmp_path, config, "--dry-run")
    assert out.returncode != 0
    assert "tracking.max_pionts" in out.stderr + out.stdout
    assert not (tmp_path / "results").exists()
