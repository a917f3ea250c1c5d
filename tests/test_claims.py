"""Tests of facedyn.evaluate.claims: the paper's claims as measured statements (on the ``split``
fixture of conftest.py)."""

from __future__ import annotations

from facedyn.evaluate.claims import CLAIM_COLUMNS, paper_claims


def test_claims_are_measured_statements(split):
    units = split.result.units.assign(unit=lambda d: d["unit"].astype(str))
    summary = {"innovation_kurtosis": [2.5, 0.1], "innovation_normality_p": [1e-9, 0.4]}
    c = paper_claims(units, summary, n_resamples=500).set_index("id")
    assert list(c.columns) == list(CLAIM_COLUMNS)[1:]
    assert bool(c.loc["innovations_non_gaussian", "holds"])
    assert bool(c.loc["deterministic_follows_mouth_aperture_corr", "holds"])
    assert bool(c.loc["goal_deterministic_rmse", "holds"])
    assert bool(c.loc["goal_full_energy_below_deterministic", "holds"])
    assert "full_beats_gaussian_energy_score" in c.index
    gauss = {"innovation_kurtosis": [0.0], "innovation_normality_p": [0.5]}
    assert (
        not paper_claims(units, gauss, n_resamples=200)
        .set_index("id")
        .loc["innovations_non_gaussian", "holds"]
    )
