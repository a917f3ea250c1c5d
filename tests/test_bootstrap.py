"""Tests of facedyn.evaluate.bootstrap: paired bootstrap intervals, readings and coverage."""

from __future__ import annotations

import numpy as np
import pytest

from facedyn.errors import InvalidSignalError
from facedyn.evaluate.bootstrap import REPORTED, SENSE, PairedBootstrap, compare_methods, loss


def test_paired_bootstrap_intervals_and_readings(rng):
    n = 40
    ref = rng.normal(1.0, 0.3, n)
    units = []
    for k in range(n):
        units += [
            {"unit": k, "method": "full", "energy_score": ref[k], "aperture_corr": 0.5},
            {"unit": k, "method": "same", "energy_score": ref[k], "aperture_corr": 0.5},
            {"unit": k, "method": "worse", "energy_score": ref[k] + 0.2, "aperture_corr": 0.4},
            {
                "unit": k,
                "method": "noisy",
                "energy_score": ref[k] + rng.normal(0, 0.3),
                "aperture_corr": np.nan if k == 0 else 0.5,
            },
        ]
    import pandas as pd

    t = compare_methods(pd.DataFrame(units), n_resamples=1000, seed=1).set_index(
        ["method", "metric"]
    )
    assert t.loc[("same", "energy_score"), "reading"] == "tie"
    assert t.loc[("same", "energy_score"), "diff_low"] == 0.0
    w = t.loc[("worse", "energy_score")]
    assert w["reading"] == "reference better" and w["reference_wins"] == 1.0
    assert w["diff"] == pytest.approx(0.2) and w["diff_low"] == pytest.approx(0.2)
    assert t.loc[("worse", "aperture_corr"), "reading"] == "reference better"  # higher is better
    assert t.loc[("noisy", "aperture_corr"), "units"] == n - 1
    full = t.loc[("full", "energy_score")]
    assert full["value_low"] < ref.mean() < full["value_high"] and np.isnan(full["diff"])
    again = compare_methods(pd.DataFrame(units), n_resamples=1000, seed=1)
    pd.testing.assert_frame_equal(again.set_index(["method", "metric"]), t)


def test_every_evaluation_column_is_compared_or_declared_reported():
    from facedyn.evaluate.protocol import COLUMNS

    assert set(SENSE) | set(REPORTED) == set(COLUMNS)
    assert not set(SENSE) & set(REPORTED)


def test_truth_metrics_are_judged_by_their_distance_from_the_truth(rng):
    """The AV offset has no better direction: the method that reproduces the truth's offset
    on each unit wins, whether the reference's offset is too large or too small."""
    import pandas as pd

    n = 30
    truth = rng.normal(40.0, 20.0, n)
    for shift in (+60.0, -60.0):
        units = []
        for k in range(n):
            units += [
                {"unit": k, "method": "truth", "av_offset_ms": truth[k], "av_peak_corr": 0.6},
                {"unit": k, "method": "close", "av_offset_ms": truth[k] + 5, "av_peak_corr": 0.6},
                {
                    "unit": k,
                    "method": "full",
                    "av_offset_ms": truth[k] + shift,
                    "av_peak_corr": 0.9,
                },
            ]
        t = compare_methods(pd.DataFrame(units), n_resamples=500, seed=3)
        t = t.set_index(["method", "metric"])
        close = t.loc[("close", "av_offset_ms")]
        assert close["sense"] == "truth" and close["reading"] == "reference worse"
        assert close["reference_wins"] == 0.0
        assert close["diff"] == pytest.approx(5.0 - shift)
        # a peak correlation above the truth's is not better: 0.9 against the truth's 0.6
        assert t.loc[("close", "av_peak_corr"), "reading"] == "reference worse"
    without_truth = pd.DataFrame([u for u in units if u["method"] != "truth"])
    assert "av_offset_ms" not in set(compare_methods(without_truth, n_resamples=100)["metric"])
    with pytest.raises(InvalidSignalError, match="distance from the truth"):
        loss("av_offset_ms", [1.0])


def test_bootstrap_interval_covers_the_true_mean(rng):
    hits = 0
    for _ in range(100):
        x = rng.normal(0.0, 1.0, 30)
        iv = PairedBootstrap(30, 500, seed=int(rng.integers(1 << 30))).mean(x)
        hits += iv.low < 0.0 < iv.high
    assert 85 <= hits <= 99  # nominal 95 %
