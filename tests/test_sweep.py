"""The sweep's choice (facedyn.identify.orders): deterministic settings on the validation
deterministic
RMSE, n_stoch on the full model's validation energy score at those settings; chosen.json read
back for ``model.from_sweep`` names the file and what to do when it is wrong."""

from __future__ import annotations

import json
import re
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from facedyn.errors import ConfigError
from facedyn.identify.orders import SweepParams, apply_settings, choose, settings_from_choice

NAN = float("nan")


def _point(features, u, nd, ns, rmse, es, test_es=1.0):
    return {
        "features": features,
        "u_dim": u,
        "n_det": nd,
        "n_stoch": ns,
        "val_deterministic_rmse_px": rmse,
        "val_full_energy_score": es,
        "test_full_energy_score": test_es,
    }


def _table():
    """n_det = 0 leaves everything to the noise: the best energy score (0.8) with the worst
    deterministic RMSE, as on GRID. The RMSE picks mfcc, u 4, n_det 2 (mean 2.05 over its
    n_stoch); the energy score then picks n_stoch 3 among those, not the global best."""
    return pd.DataFrame(
        [
            _point("periodogram", 4, 0, 1, 3.0, 0.80),
            _point("periodogram", 4, 0, 3, 3.1, 0.85),
            _point("periodogram", 4, 2, 1, 2.4, 1.40),
            _point("periodogram", 4, 2, 3, 2.4, 1.30),
            _point("mfcc", 4, 2, 1, 2.0, 1.50),
            _point("mfcc", 4, 2, 3, 2.1, 1.20, test_es=9.0),  # test scores never choose
            _point("mfcc", 4, 2, 5, NAN, NAN) | {"error": "too few frames"},
            _point("mfcc", 16, 2, 1, 1.9, 2.00),  # best single RMSE ...
            _point("mfcc", 16, 2, 3, 2.5, 2.10),  # ... but not on average over n_stoch
        ]
    )


def test_deterministic_settings_by_rmse_then_n_stoch_by_energy_score():
    doc = choose(_table())
    assert doc["settings"] == {"features": "mfcc", "u_dim": 4, "n_det": 2, "n_stoch": 3}
    det, sto = doc["deterministic"], doc["stochastic"]
    assert (det["criterion"], det["column"]) == (
        "deterministic_rmse_px",
        "val_deterministic_rmse_px",
    )
    assert det["chosen"] == {"features": "mfcc", "u_dim": 4, "n_det": 2}
    np.testing.assert_allclose(det["score"], 2.05, rtol=1e-12)
    cand = {(c["features"], c["u_dim"], c["n_det"]): c for c in det["candidates"]}
    assert cand[("mfcc", 4, 2)]["points"] == 2  # the failed point does not count
    np.testing.assert_allclose(cand[("mfcc", 16, 2)]["score"], 2.2, rtol=1e-12)
    assert (sto["criterion"], sto["chosen"]) == ("full_energy_score", {"n_stoch": 3})
    assert [c["n_stoch"] for c in sto["candidates"]] == [1, 3]  # only mfcc, u 4, n_det 2
    assert sto["score"] == 1.2 and doc["chosen"]["test_full_energy_score"] == 9.0


def test_the_energy_score_alone_would_choose_other_deterministic_settings():
    t = _table()
    alone = t.loc[t["val_full_energy_score"].idxmin()]
    assert (alone["features"], alone["n_det"]) == ("periodogram", 0)  # the GRID failure
    assert choose(t)["settings"]["n_det"] == 2


def test_automatic_orders_stay_automatic_and_nothing_fitted_chooses_nothing():
    t = pd.DataFrame(
        [_point("logmel", 4, None, None, 2.0, 1.0), _point("mfcc", 4, None, None, 1.5, 1.1)]
    )
    doc = choose(t)
    assert doc["settings"] == {"features": "mfcc", "u_dim": 4, "n_det": None, "n_stoch": None}
    json.dumps(doc, allow_nan=False)  # JSON as it is (no NaN, no numpy scalars)
    failed = pd.DataFrame([_point("mfcc", 4, 1, 1, NAN, NAN) | {"error": "x"}])
    doc = choose(failed)
    assert doc["settings"] is None and doc["chosen"] is None


def test_the_aperture_criterion_prefers_the_higher_score():
    t = pd.DataFrame([_point("mfcc", 4, 1, 1, 2.0, 1.0), _point("mfcc", 4, 2, 1, 2.5, 1.0)])
    t["val_deterministic_aperture_corr"] = [0.3, 0.6]
    doc = choose(t, {"criterion_deterministic": "deterministic_aperture_corr"})
    assert doc["settings"]["n_det"] == 2 and doc["deterministic"]["sense"] == "higher"
    with pytest.raises(ConfigError, match=r"sweep\.criterion_stochastic = 'deterministic_rmse_px'"):
        SweepParams(criterion_stochastic="deterministic_rmse_px")


GRID = {"n_det": [1, 2], "n_stoch": [1, 3], "u_dim": [4], "features": ["mfcc"]}


def _doc(**settings):
    s = {"features": "mfcc", "u_dim": 4, "n_det": 2, "n_stoch": 3} | settings
    return {"settings": s, "grid": GRID}


def test_a_choice_is_laid_over_the_config_sections():
    grid = GRID | {"n_det": [None, 2]}  # an automatic order in the grid: null, "auto"
    doc = _doc(n_det=None) | {"grid": grid}
    s = settings_from_choice(doc, "chosen.json", sweep=grid)
    audio, model = apply_settings(s, {"features": "periodogram", "u_dim": 8}, {"seed": 3})
    assert audio == {"features": "mfcc", "u_dim": 4}
    assert model == {"seed": 3, "n_det": None, "n_stoch": 3, "from_sweep": True}


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ({"chosen": {}}, "no 'settings' key"),
        ({"settings": {"features": "mfcc", "u_dim": 4, "n_det": 2}}, "'settings' has no n_stoch"),
        (_doc(n_det=8), "the chosen n_det = 8 is not in the grid it records"),
        (_doc(features="logmel"), "the chosen features = 'logmel' is not in"),
        ({"settings": None, "errors": {"too few frames": 4}}, "the sweep chose no point"),
    ],
)
def test_a_bad_chosen_json_names_the_file_and_what_to_do(doc, message):
    where = "results/tiny/sweep/chosen.json"
    with pytest.raises(ConfigError, match=message) as err:
        settings_from_choice(doc, where, sweep=GRID)
    text = str(err.value)
    assert text.startswith(where)
    assert "model.from_sweep: false" in text


def test_a_choice_outside_the_configs_grid_is_refused():
    """A chosen.json from an earlier grid (the config's grid changed since)."""
    doc = _doc(n_det=1) | {"grid": None}
    with pytest.raises(
        ConfigError, match=r"n_det = 1 is not in the config's sweep grid \(n_det: \[auto, 2\]\)"
    ):
        settings_from_choice(doc, "c.json", sweep=GRID | {"n_det": [None, 2]})


def test_from_sweep_reads_the_file_and_refuses_to_fit_without_it(tmp_path):
    from facedyn.pipeline.fit import _sweep_choice

    path = tmp_path / "chosen.json"
    doc = _doc() | {
        "deterministic": {"criterion": "deterministic_rmse_px", "column": "c", "score": 2.0},
        "stochastic": {"criterion": "full_energy_score", "column": "e", "score": 1.2},
    }
    path.write_text(json.dumps(doc))
    audio, model, record = _sweep_choice(path, {"u_dim": 8}, {"from_sweep": True}, GRID)
    assert (audio["u_dim"], model["n_det"], model["from_sweep"]) == (4, 2, True)
    assert record["file"] == str(path) and record["settings"]["n_stoch"] == 3
    assert record["deterministic"]["score"] == 2.0 and record["stochastic"]["score"] == 1.2
    with pytest.raises(ConfigError, match=r"model\.from_sweep is true but no sweep choice"):
        _sweep_choice(None, {}, {"from_sweep": True}, None)
    with pytest.raises(ConfigError, match="no such sweep choice; run the sweep first"):
        _sweep_choice(tmp_path / "missing.json", {}, {}, GRID)
    path.write_text("{")
    with pytest.raises(ConfigError, match=re.escape(f"{path}: not JSON")):
        _sweep_choice(path, {}, {}, GRID)


def test_sweep_validation_never_uses_test_frames():
    from facedyn.pipeline.sweep import _validation_split

    clips = [SimpleNamespace(frames=(0, 75), name=k) for k in range(10)]
    fit, val = _validation_split(clips, {"kind": "clips"}, 0.2)
    assert [c.name for c, _ in val] == [4, 9] and len(fit) == 8 and fit[0].name == 0
    from facedyn.synthesis.synthesizer import TrainingClip

    half = [TrainingClip(tracks=None, audio=None, frames=(0, 250))]
    fit, val = _validation_split(half, {"kind": "half", "train_fraction": 0.5}, 0.2)
    assert fit[0].frames == (0, 200) and val[0][1] == (200, 250)


def test_sweep_summary_chooses_on_validation_and_reports_features(tmp_path):
    import json

    from facedyn.pipeline.sweep import sweep_summary

    points = []
    for k, (feat, u, val, test) in enumerate(
        [("periodogram", 4, 3.0, 2.0), ("mfcc", 4, 2.5, 2.9), ("mfcc", 16, 2.7, 1.0)]
    ):
        p = tmp_path / f"p{k}.json"
        p.write_text(
            json.dumps(
                {
                    "n_det": None,
                    "n_stoch": None,
                    "u_dim": u,
                    "features": feat,
                    "val_deterministic_rmse_px": val,
                    "test_deterministic_rmse_px": test,
                    "val_full_energy_score": 1.0,
                }
            )
        )
        points.append(p)
    model = tmp_path / "model.json"
    model.write_text('{"n_det": 3, "n_stoch": 15}')
    chosen = tmp_path / "chosen.json"
    sweep_summary(points, model, tmp_path / "s.tsv", tmp_path / "h.png", chosen=chosen)
    doc = json.loads(chosen.read_text())
    # the lowest validation score wins, not the lowest test score; automatic orders stay so
    assert doc["settings"] == {"features": "mfcc", "u_dim": 4, "n_det": None, "n_stoch": None}
    assert doc["deterministic"]["criterion"] == "deterministic_rmse_px"
    assert doc["stochastic"]["criterion"] == "full_energy_score"
    assert doc["best_per_features"]["periodogram"]["val_deterministic_rmse_px"] == 3.0
    assert doc["grid"] == {
        "features": ["mfcc", "periodogram"],
        "u_dim": [4, 16],
        "n_det": [None],
        "n_stoch": [None],
    }
    assert doc["automatic_orders"] == {"n_det": 3, "n_stoch": 15}
    assert (tmp_path / "h.png").stat().st_size > 0
    # from the sweep (model.from_sweep): no main model to report, the choice is marked
    sweep_summary(points, None, tmp_path / "s.tsv", tmp_path / "h.png", chosen=chosen)
    assert json.loads(chosen.read_text())["automatic_orders"] is None


def test_sweep_summary_reports_points_that_could_not_be_fitted(tmp_path):
    """A sweep whose every point failed (too few frames) is reported, not a crash."""
    import json

    from facedyn.pipeline.sweep import sweep_summary

    err = "DynamicICA needs at least 100 innovation samples for 10 channels, got T=80"
    points = []
    for k, nd in enumerate((2, 8)):
        p = tmp_path / f"p{k}.json"
        p.write_text(
            json.dumps({"n_det": nd, "n_stoch": 4, "u_dim": 4, "features": "mfcc", "error": err})
        )
        points.append(p)
    model = tmp_path / "model.json"
    model.write_text('{"n_det": 2, "n_stoch": 4}')
    chosen = tmp_path / "chosen.json"
    sweep_summary(points, model, tmp_path / "s.tsv", tmp_path / "h.png", chosen=chosen)
    doc = json.loads(chosen.read_text())
    assert doc["chosen"] is None and doc["settings"] is None
    assert doc["failed_points"] == 2 and doc["errors"] == {err: 2}
    assert (tmp_path / "h.png").stat().st_size > 0


def test_a_batch_needs_one_output_per_point(tmp_path):
    from facedyn.pipeline.sweep import sweep_points

    points = [{"n_det": 1, "n_stoch": 1, "u_dim": 2}, {"n_det": 2, "n_stoch": 1, "u_dim": 2}]
    with pytest.raises(ValueError, match="2 grid points and 1 output files"):
        sweep_points([], [], [], [], points, [tmp_path / "a.json"], split={"kind": "half"})
    assert not list(tmp_path.iterdir())
