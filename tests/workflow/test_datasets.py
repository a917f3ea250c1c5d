"""Several datasets in one config: each its own clips, tracking reference, model and sweep,
and one summary across them; bad ``datasets:`` entries stop the run naming entry and key.

The run is the session fixture ``two_dataset_run`` (tests/workflow/conftest.py): spk_a is the
demo clip with a 2-point sweep, spk_b another demo clip (seed 1) with its own fixed orders and
no sweep. Both call their clip ``demo``, so outputs that were not namespaced by dataset would
collide.
"""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import TWO_DATASETS, job_counts, run_snakemake, write_two_dataset_config
from scipy import stats

A, B = TWO_DATASETS


def test_same_clip_id_in_two_datasets_keeps_two_tracks(two_dataset_run):
    work, _, _ = two_dataset_run
    ta = np.load(work / f"results/{A}/clips/demo/tracks.npz")
    tb = np.load(work / f"results/{B}/clips/demo/tracks.npz")
    # two different recordings (another face and speech), tracked each on its own
    assert ta["points"].shape[0] == tb["points"].shape[0]  # 4 s at the same frame rate
    assert not np.allclose(ta["points"][0], tb["points"][0], equal_nan=True)
    assert not (work / "results/demo").exists()  # nothing at the one-dataset clip path


def test_each_dataset_has_its_own_settings_model_and_sweep(two_dataset_run):
    work, _, _ = two_dataset_run
    ma = json.loads((work / f"results/{A}/model.json").read_text())
    mb = json.loads((work / f"results/{B}/model.json").read_text())
    assert (mb["n_det"], mb["n_stoch"]) == (2, 1)  # spk_b's override of model:
    assert mb["order_selection"]["criterion"] == "fixed"
    assert ma["order_selection"]["criterion"] != "fixed"  # spk_a: the shared automatic orders
    assert (work / f"results/{A}/sweep/summary.tsv").is_file()
    # spk_b's `sweep: {n_det: []}` switched its sweep off
    assert not (work / f"results/{B}/sweep").exists()
    assert (work / f"logs/{B}/track/batch0.log").is_file()
    assert (work / f"benchmarks/{B}/track/batch0.tsv").is_file()


def test_summary_gathers_both_datasets_with_intervals_over_them(two_dataset_run):
    work, _, _ = two_dataset_run
    summary = pd.read_csv(work / "results/summary/metrics.tsv", sep="\t", keep_default_na=False)
    assert list(dict.fromkeys(summary["dataset"])) == ["all", A, B]
    for name in (A, B):
        own = pd.read_csv(work / f"results/{name}/metrics.tsv", sep="\t", keep_default_na=False)
        rows = summary[summary["dataset"] == name].reset_index(drop=True)
        for col in ("method", "metric", "reading"):
            assert list(rows[col]) == list(own[col]), (name, col)
        np.testing.assert_allclose(
            rows["value"].astype(float), own["value"].astype(float), rtol=1e-6, atol=1e-6
        )
    # the row over datasets, recomputed here from the two datasets' own tables
    per = summary[summary["dataset"] != "all"].set_index(["dataset", "method", "metric"])
    across = summary[summary["dataset"] == "all"].set_index(["method", "metric"])
    for method in ("mean_shape", "deterministic", "full"):
        v = np.array([float(per.loc[(n, method, "rmse_px"), "value"]) for n in (A, B)])
        row = across.loc[(method, "rmse_px")]
        half = stats.t.ppf(0.975, 1) * v.std(ddof=1) / math.sqrt(2)
        assert float(row["value"]) == pytest.approx(v.mean(), abs=2e-6)
        assert float(row["value_low"]) == pytest.approx(v.mean() - half, abs=2e-6)
        assert int(row["datasets"]) == 2
    d = np.array([float(per.loc[(n, "mean_shape", "rmse_px"), "diff"]) for n in (A, B)])
    assert float(across.loc[("mean_shape", "rmse_px"), "diff"]) == pytest.approx(d.mean(), 2e-6)
    counts = across.loc[("mean_shape", "rmse_px"), ["reference_better", "ties", "reference_worse"]]
    assert sum(int(c) for c in counts) == 2
    assert (work / "results/summary/methods.png").stat().st_size > 0
    html = (work / "results/summary/metrics.html").read_text()
    assert f"<h3>{A}:" in html and f"<h3>{B}:" in html


def _dry_run(tmp_path, second_clip, edit):
    config = write_two_dataset_config(tmp_path, second_clip)
    cfg = yaml.safe_load(config.read_text())
    edit(cfg)
    config.write_text(yaml.safe_dump(cfg))
    return run_snakemake(tmp_path, config, "--dry-run", "--quiet", "rules")


def test_dry_run_plans_every_dataset_and_one_summary(tmp_path, second_clip):
    out = _dry_run(tmp_path, second_clip, lambda cfg: None)
    counts = job_counts(out)
    # one tracking job per dataset (one clip each: the reference alone), named per dataset
    track = [k for k in counts if k.startswith("track_")]
    assert sorted(track) == ["track_spk_a_0", "track_spk_b_0"], counts
    assert counts["fit"] == counts["metrics_summary"] == 2
    # spk_a only: its two grid points (one speech feature set and u_dim) in one job
    assert counts["sweep_spk_a_0"] == 1 and counts["sweep_summary"] == 1
    assert not [k for k in counts if k.startswith("sweep_spk_b")], counts
    assert counts["datasets_summary"] == 1
    # the summary's folder is not a dataset: no rule's input function is tried on it (Snakemake
    # printed a KeyError of metrics_summary's in every run with a summary)
    assert "Exception" not in out.stdout + out.stderr, out.stderr[-3000:]


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda cfg: cfg["datasets"][1].update(tracking={"max_pionts": 5}),
            r"datasets\[1\] \(spk_b\): unknown key tracking\.max_pionts",
        ),
        (
            lambda cfg: cfg["datasets"][1]["model"].update(n_det=-1),
            r"datasets\[1\] \(spk_b\): key 'model\.n_det'",
        ),
        (
            lambda cfg: cfg["datasets"][1].update(name="spk_a"),
            r"dataset name 'spk_a' repeats",
        ),
        (
            lambda cfg: cfg["datasets"][1].update(name="summary"),
            r"the dataset name 'summary' is reserved",
        ),
        (  # the batch rules are named track_spk_a_0 ...: '.' cannot be told from '_'
            lambda cfg: cfg["datasets"][1].update(name="spk.a"),
            r"dataset names spk_a, spk\.a differ only in '\.' or '-'",
        ),
    ],
    ids=["override-typo", "override-range", "repeat", "reserved", "rule-name-clash"],
)
def test_bad_dataset_entry_stops_before_any_job(tmp_path, second_clip, edit, message):
    """What only the merged dataset config shows (the entries' own keys: tests/test_config.py)."""
    out = _dry_run(tmp_path, second_clip, edit)
    text = out.stdout + out.stderr
    assert out.returncode != 0
    assert re.search(message, text), text[-3000:]
    assert "two.yaml" in text  # the message names the config file
    assert not (tmp_path / "results").exists()
