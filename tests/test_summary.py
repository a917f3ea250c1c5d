"""The methods across datasets: means and t intervals over datasets, readings, counts."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from facedyn.errors import InvalidSignalError
from facedyn.evaluate.summary import ACROSS, COLUMNS, across_datasets, read_dataset_tables


def _dataset_table(rng, worse_by: float, noisy_sd: float) -> pd.DataFrame:
    """A metrics.tsv as compare_methods writes it, for methods full, worse, noisy, truth."""
    ref = rng.normal(1.5, 0.2)
    rows = []
    for method, value in (
        ("truth", 0.0),
        ("worse", ref + worse_by),
        ("noisy", ref + rng.normal(0, noisy_sd)),
        ("full", ref),
    ):
        for metric, v in (("rmse_px", value), ("coverage_90", 0.9 if method == "full" else 0.6)):
            diff = math.nan if method == "full" else v - (ref if metric == "rmse_px" else 0.9)
            rows.append(
                {
                    "method": method,
                    "metric": metric,
                    "test_clips": 10,
                    "sense": "lower" if metric == "rmse_px" else "0.9",
                    "units": 10,
                    "value": v,
                    "value_low": v - 0.1,
                    "value_high": v + 0.1,
                    "reference_value": ref if metric == "rmse_px" else 0.9,
                    "diff": diff,
                    "diff_low": diff - 0.05,
                    "diff_high": diff + 0.05,
                    "reference_wins": math.nan if method == "full" else 0.9,
                    "reading": "" if method == "full" else "reference better",
                }
            )
    return pd.DataFrame(rows)


@pytest.fixture
def tables(rng, tmp_path):
    paths = []
    for k in range(5):
        p = tmp_path / f"d{k}.tsv"
        _dataset_table(rng, worse_by=0.2, noisy_sd=0.3).to_csv(p, sep="\t", index=False)
        paths.append(p)
    return paths


def test_across_rows_are_means_with_t_intervals_over_datasets(tables):
    names = [f"d{k}" for k in range(5)]
    stacked = read_dataset_tables(tables, names)
    out = across_datasets(stacked)
    assert list(out.columns) == list(COLUMNS)
    all_rows = out[out["dataset"] == ACROSS].set_index(["method", "metric"])
    per = stacked.set_index(["dataset", "method", "metric"])
    v = np.array([per.loc[(n, "noisy", "rmse_px"), "value"] for n in names])
    half = stats.t.ppf(0.975, 4) * v.std(ddof=1) / math.sqrt(5)
    row = all_rows.loc[("noisy", "rmse_px")]
    assert row["value"] == pytest.approx(v.mean())
    assert row["value_low"] == pytest.approx(v.mean() - half)
    assert row["value_high"] == pytest.approx(v.mean() + half)
    assert row["datasets"] == 5 and row["test_clips"] == 50
    assert row["interval"] == "t over datasets"
    # always 0.2 px worse: the reference wins on every dataset, the interval excludes 0
    worse = all_rows.loc[("worse", "rmse_px")]
    assert worse["diff"] == pytest.approx(0.2)
    assert worse["diff_low"] == pytest.approx(0.2) and worse["diff_high"] == pytest.approx(0.2)
    assert worse["reference_wins"] == 1.0 and worse["reading"] == "reference better"
    assert (worse["reference_better"], worse["ties"], worse["reference_worse"]) == (5, 0, 0)
    # a target metric: 0.6 is farther from 0.9 than the reference's 0.9
    assert all_rows.loc[("worse", "coverage_90"), "reading"] == "reference better"
    # the reference itself carries no difference
    assert math.isnan(all_rows.loc[("full", "rmse_px"), "diff"])
    # each dataset's rows follow, unchanged
    own = out[out["dataset"] == "d3"].set_index(["method", "metric"])
    assert own.loc[("noisy", "rmse_px"), "value"] == per.loc[("d3", "noisy", "rmse_px"), "value"]
    assert own.loc[("noisy", "rmse_px"), "interval"] == "bootstrap over test units"
    assert list(dict.fromkeys(out["dataset"])) == [ACROSS, *names]


def test_one_dataset_has_no_interval_over_datasets(tables):
    out = across_datasets(read_dataset_tables(tables[:1], ["only"]))
    row = out[(out["dataset"] == ACROSS) & (out["method"] == "worse")].iloc[0]
    assert math.isnan(row["value_low"]) and math.isnan(row["diff_low"])
    assert row["reading"] == "" and row["datasets"] == 1


def test_a_table_that_is_not_metrics_tsv_is_named(tmp_path, tables):
    bad = tmp_path / "bad.tsv"
    bad.write_text("method\tvalue\nfull\t1\n")
    with pytest.raises(InvalidSignalError, match=r"bad.tsv is not a dataset's metrics.tsv"):
        read_dataset_tables([tables[0], bad], ["a", "b"])
    with pytest.raises(InvalidSignalError, match="names repeat"):
        read_dataset_tables(tables[:2], ["a", "a"])
    with pytest.raises(InvalidSignalError, match="one metrics table per dataset"):
        read_dataset_tables(tables[:2], ["a"])


def test_figure_and_html_are_written_and_rerun_identically(tables, tmp_path):
    from facedyn.pipeline.summary import summarize_datasets

    names = [f"d{k}" for k in range(5)]
    outs = []
    for run in ("one", "two"):
        d = tmp_path / run
        summarize_datasets(
            tables, names, d / "m.tsv", html=d / "m.html", figure=d / "f.png"
        )  # fmt: skip
        outs.append([(d / f).read_bytes() for f in ("m.tsv", "m.html", "f.png")])
    assert outs[0] == outs[1]
    html = (tmp_path / "one" / "m.html").read_text()
    assert "over 5 dataset(s)" in html and all(f"<h3>{n}:" in html for n in names)


def test_summarize_writes_intervals_claims_and_html(tmp_path, rng):
    import pandas as pd

    from facedyn.pipeline.summary import summarize

    units = []
    for clip in ("c1", "c2", "c3"):
        d = tmp_path / clip
        d.mkdir()
        rows = []
        for u in range(4):
            for method, es in (("deterministic", 2.0), ("gaussian", 1.6), ("full", 1.5)):
                rows.append(
                    {
                        "unit": u,
                        "start": 25 * u,
                        "stop": 25 * u + 25,
                        "method": method,
                        "energy_score": es + rng.normal(0, 0.05),
                        "rmse_px": 1.0 + (method != "deterministic") * 0.3,
                        "aperture_corr": 0.6,
                    }
                )
        pd.DataFrame(rows).to_csv(d / "units.tsv", sep="\t", index=False)
        units.append(d / "units.tsv")
    model = tmp_path / "model.json"
    model.write_text('{"innovation_kurtosis": [4.0], "innovation_normality_p": [1e-6]}')
    out, claims, html = tmp_path / "m.tsv", tmp_path / "c.tsv", tmp_path / "m.html"
    summarize([], out, units=units, model_json=model, claims=claims, html=html, n_resamples=300)
    t = pd.read_csv(out, sep="\t").set_index(["method", "metric"])
    row = t.loc[("gaussian", "energy_score")]
    assert row["test_clips"] == 3 and row["units"] == 12
    assert row["reading"] == "reference better"  # full (1.5) beats gaussian (1.6)
    c = pd.read_csv(claims, sep="\t").set_index("id")
    assert bool(c.loc["full_beats_gaussian_energy_score", "holds"])
    assert "reference" in html.read_text() or "full wins" in html.read_text()


def test_summarize_an_empty_table_is_a_data_error_naming_it(tmp_path, capsys):
    from facedyn.cli import main

    empty = tmp_path / "clip" / "metrics.tsv"
    empty.parent.mkdir()
    empty.write_text("")
    code = main(["summarize", str(empty), "--out", str(tmp_path / "out.tsv")])
    err = capsys.readouterr().err
    assert code == 3, err
    assert str(empty) in err and "Traceback" not in err
    assert not (tmp_path / "out.tsv").exists()
