"""Tests of facedyn.evaluate.protocol: the paper's protocol on one test part (the ``split``
fixture of conftest.py), cold and observed start."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from facedyn.errors import InvalidSignalError
from facedyn.evaluate.metrics import rmse_px
from facedyn.evaluate.protocol import (
    COLUMNS,
    METHODS,
    MODES,
    evaluate_split,
    fit_baselines,
    half_split_units,
    split_table,
)


def test_evaluate_split_table_has_every_method_and_is_finite(split):
    tab = split.result.table
    expected = [m for m in METHODS if not m.startswith("n4sid_sippy")]
    assert list(tab["method"]) == expected
    assert "n4sid_sippy" in split.result.meta["skipped"]
    assert list(tab.columns) == ["method", *COLUMNS]
    row = tab.set_index("method")
    assert row.loc["truth", "rmse_px"] == 0.0 and row.loc["truth", "energy_score"] == 0.0
    assert row.loc["gaussian", "samples"] == 20 and row.loc["deterministic", "samples"] == 1
    assert row.loc["full", "diversity_px"] > 0 and row.loc["deterministic", "diversity_px"] == 0
    model_rows = row.loc[["deterministic", "gaussian", "full", "lagged_ridge", "arx"]]
    undefined = ["aperture_corr_landmarks", "pit_deviation"]  # no landmarks; point forecasts
    assert np.isfinite(model_rows.drop(columns=undefined).to_numpy(float)).all()
    assert np.isfinite(row.loc[["gaussian", "full"], "pit_deviation"]).all()
    # NaN only where documented (the mean shape never moves; no landmark truth here)
    for method, notes in split.result.meta["undefined"].items():
        nan_cols = [c for c in COLUMNS if np.isnan(float(row.loc[method, c]))]
        assert all(any(n.startswith(c) for n in notes) for c in nan_cols), (method, nan_cols)


@pytest.mark.parametrize(
    "columns",
    [
        COLUMNS[2:],  # every column
        ("rmse_px", "aperture_corr", "energy_score", "lsd_velocity_db", "kurtosis_gap"),
        ("kurtosis_gap",),  # needs increment_kurtosis, which is not asked for
        ("rmse_norm", "av_peak_corr", "lsd_aperture_db", "pit_deviation"),
        ("energy_score_motion", "coverage_90", "variogram_score", "w1_velocity_px"),
    ],
)
def test_split_table_gives_the_columns_of_evaluate_split_bit_for_bit(split, columns):
    methods = ("truth", *MODES)
    tab = split_table(
        split.model, split.train, split.part, columns, split.params, split.seed, methods=methods
    )
    asked = {"samples", "scored_frames", *columns}
    assert list(tab.columns) == ["method", *(c for c in COLUMNS if c in asked)]  # in order
    assert list(tab["method"]) == list(methods)
    full = split.result.table.set_index("method").loc[list(methods), tab.columns[1:]]
    got = tab.set_index("method")
    # the same values, NaN where evaluate_split has NaN (the deterministic mode's PIT)
    assert got.equals(full), (got - full).abs().max()


def test_one_unit_of_every_frame_scores_as_the_part(split):
    # a split into clips: each test clip is one unit, whose rows are the part's own
    from dataclasses import replace

    from facedyn.evaluate import protocol

    T = split.part.points.shape[0]
    part = replace(split.part, units=[(0, T)])
    ev = evaluate_split(split.model, split.train, part, split.params, seed=split.seed)
    unit = ev.units.drop(columns=["unit", "start", "stop"]).reset_index(drop=True)
    assert unit.equals(ev.table) and list(ev.units["stop"].unique()) == [T]
    # ... and they are what scoring the unit on its own gives (the old way, column by column)
    samples = {m: np.asarray(ev.synth[m])[None] for m in ("deterministic",)}
    tep, mask, smp, ctx, lm, _ = protocol._scoring_inputs(
        samples,
        split.train,
        part,
        fps=split.fps,
        window_ms=40.0,
        params=split.params,
        seed=split.seed,
        n_mouth=8,
        start=0,
    )
    rows, _, _ = protocol._score_unit(tep, mask, smp, lm, ctx)
    got = ev.units.set_index("method").loc["deterministic", list(COLUMNS)]
    assert np.allclose(got.to_numpy(float), [rows[0][c] for c in COLUMNS], equal_nan=True)


def test_units_score_as_each_unit_scored_on_its_own(split, rng):
    """The units take the part's per-frame energy scores, variogram scores and coverage
    counts sliced (_score_unit's ``frames``) instead of scoring again: their rows are what
    scoring each unit on its own gives, bit for bit, and so are the coverage by frame."""
    import dataclasses

    from facedyn.evaluate import protocol, scores

    truth = np.nan_to_num(split.part.points)
    T = truth.shape[0]
    samples = {
        "truth": truth[None],
        "one": truth[None] + rng.normal(0.0, 1.0, (1, *truth.shape)),
        "many": truth[None] + rng.normal(0.3, 2.0, (20, *truth.shape)),
    }
    kw = dict(fps=split.fps, params=split.params, seed=split.seed)
    ev = protocol.score_methods(samples, split.train, split.part, **kw)
    assert len(ev.meta["units"]) > 1
    tep, mask, smp, ctx, _lm, units = protocol._scoring_inputs(
        samples, split.train, split.part, window_ms=40.0, n_mouth=8, start=0, **kw
    )
    for u, (a, b) in enumerate(units):
        sub = {k: v[:, a:b] for k, v in smp.items()}
        uctx = dataclasses.replace(ctx, env=ctx.env[a:b])
        rows, _, _ = protocol._score_unit(tep[a:b], mask[a:b], sub, None, uctx)
        got = ev.units[ev.units["unit"] == u].set_index("method")
        for row in rows:
            for c in COLUMNS:
                want, have = row[c], got.loc[row["method"], c]
                assert (np.isnan(want) and np.isnan(have)) or want == have, (u, row["method"], c)
    filled = np.where(mask[:, :, None], tep, 0.0)
    for level in (50, 90):
        c, n = scores.coverage_by_frame(filled, smp["many"], level / 100, mask)
        by_frame = ev.meta["coverage_by_frame"]
        assert np.array_equal(by_frame[f"coverage_{level}"]["many"], c, equal_nan=True)
        assert np.array_equal(by_frame["scored"], n)
    assert T == ev.meta["n_test"]


def test_split_table_names_unknown_columns_and_methods(split):
    with pytest.raises(ValueError, match=r"unknown columns \['rmse'\] and methods \['arx'\]"):
        split_table(split.model, split.train, split.part, ("rmse",), methods=("arx",))


def test_filled_samples_and_frames_outside_segments_are_excluded_and_counted(split):
    meta = split.result.meta
    assert meta["excluded"] == {
        "frames_outside_segments": 10,
        "filled_samples": 20,
        "samples_in_segments": 390 * 24,
    }
    row = split.result.table.set_index("method")
    assert row.loc["full", "rmse_px"] < 10  # the 1e6 of the filled samples never entered
    assert np.isnan(split.result.per_point_error["full"][100:110]).all()


def test_the_sampled_model_beats_its_mean_on_the_energy_score(split):
    """A proper score rewards the spread the point forecast lacks; RMSE does the reverse."""
    row = split.result.table.set_index("method")
    assert row.loc["full", "energy_score"] < row.loc["deterministic", "energy_score"]
    assert row.loc["deterministic", "rmse_px"] < row.loc["full", "rmse_px"]
    assert row.loc["full", "rmse_px"] < 0.5 * row.loc["mean_shape", "rmse_px"]
    assert row.loc["deterministic", "aperture_corr"] > 0.8
    assert row.loc["full", "coverage_90"] > 0.5 and row.loc["deterministic", "coverage_90"] == 0.0
    # the sampled baselines are dispersed like their residuals: better ES than their mean
    assert row.loc["lagged_ridge_sampled", "energy_score"] < row.loc["lagged_ridge", "energy_score"]


def test_units_are_the_blocks_of_the_half_split(split):
    units = split.result.units
    assert sorted(set(units["unit"])) == list(range(8))
    assert set(units.groupby("unit")["method"].count()) == {len(split.result.table)}
    first = units[units["unit"] == 0].iloc[0]
    assert (first["start"], first["stop"]) == (0, 50)
    assert half_split_units(420, 50.0, 1.0)[-1] == (350, 420)  # remainder < half a block joins
    assert half_split_units(430, 50.0, 1.0)[-1] == (400, 430)


def test_evaluation_save_is_byte_identical_and_reproducible(split, tmp_path):
    names = ("t.tsv", "m.json", "u.tsv")
    a = [tmp_path / f"a{n}" for n in names]
    b = [tmp_path / f"b{n}" for n in names]
    split.result.save(*a)
    again = evaluate_split(split.model, split.train, split.part, split.params, seed=split.seed)
    again.save(*b)
    for x, y in zip(a, b, strict=True):
        assert x.read_bytes() == y.read_bytes(), x.name
    import json

    doc = json.loads(a[1].read_text())
    mean_row = next(r for r in doc["table"] if r["method"] == "mean_shape")
    assert mean_row["aperture_corr"] is None  # NaN -> null, documented in meta.undefined


def test_baselines_fitted_once_give_the_same_evaluation(split):
    fitted = fit_baselines(split.model, split.train, split.params)
    other = evaluate_split(
        split.model, split.train, split.part, split.params, seed=split.seed, baselines=fitted
    )
    import pandas as pd

    pd.testing.assert_frame_equal(other.table, split.result.table)
    only = evaluate_split(
        split.model, split.train, split.part, split.params, seed=1, include_baselines=False
    )
    assert list(only.table["method"]) == ["truth", "deterministic", "gaussian", "full"]


def test_evaluate_split_bad_inputs(split):
    from facedyn.evaluate.protocol import TestPart, TrainingSet

    p = split.part
    with pytest.raises(InvalidSignalError, match="the model has"):
        evaluate_split(
            split.model,
            split.train,
            TestPart(p.points[:, :-1], p.mask[:, :-1], p.audio, p.units),
            split.params,
        )
    with pytest.raises(InvalidSignalError, match="no test sample is measured"):
        evaluate_split(
            split.model,
            split.train,
            TestPart(p.points, np.zeros_like(p.mask), p.audio, p.units),
            split.params,
        )
    with pytest.raises(InvalidSignalError, match="frames but points"):
        TrainingSet(u=[np.zeros((5, 4))], points=[np.zeros((6, 24, 2))], groups=[0])
    with pytest.raises(InvalidSignalError, match="outside"):
        TestPart(p.points, p.mask, p.audio, [(0, 10**6)])


def test_observed_start_protocol_scores_both_protocols_on_the_same_frames(split):
    from facedyn.evaluate.protocol import evaluate_observed

    obs = evaluate_observed(
        split.model,
        split.train,
        split.part,
        split.params,
        seed=split.seed,
        baselines=fit_baselines(split.model, split.train, split.params),
    )
    n0 = round(0.2 * split.fps)
    assert obs.meta["n_observed"] == n0 and obs.meta["scored_from"] == n0
    tab = obs.table.set_index(["protocol", "method"])
    assert list(obs.table.columns) == ["protocol", "method", *COLUMNS]
    assert set(obs.table["protocol"]) == {"cold", "observed"}
    for m in ("deterministic", "full", "mean_shape", "arx"):
        assert np.isfinite(tab.loc[("observed", m), "rmse_px"])
    # a baseline's observed version is its prediction plus a constant: same motion scores
    for m in ("mean_shape", "lagged_ridge"):
        for c in ("rmse_motion_px", "energy_score_motion", "velocity_error_px"):
            assert tab.loc[("observed", m), c] == pytest.approx(tab.loc[("cold", m), c])
    # the cold rows are the cold start scored on the frames after the window
    det = split.result.synth["deterministic"][n0:]
    truth = split.part.points[n0:]
    m = split.part.mask[n0:] & np.isfinite(truth).all(axis=2)
    assert tab.loc[("cold", "deterministic"), "rmse_px"] == pytest.approx(
        rmse_px(np.where(m[:, :, None], np.nan_to_num(truth), 0.0), det, m)
    )


def test_observed_protocol_without_units_gives_the_same_table(split):
    # the workflow keeps only the table of the observed-start protocol (observed.tsv), so it
    # skips the units' scoring: the table and the meta must not change, the units be empty
    from facedyn.evaluate.protocol import evaluate_observed

    kw = dict(seed=split.seed, baselines=fit_baselines(split.model, split.train, split.params))
    full = evaluate_observed(split.model, split.train, split.part, split.params, **kw)
    lean = evaluate_observed(
        split.model, split.train, split.part, split.params, score_units=False, **kw
    )
    assert len(full.units) > 0 and set(full.units["protocol"]) == {"cold", "observed"}
    assert len(lean.units) == 0 and list(lean.units.columns) == list(full.units.columns)
    pd.testing.assert_frame_equal(lean.table, full.table)
    np.testing.assert_equal(lean.meta, full.meta)
