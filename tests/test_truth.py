"""Tests of facedyn.evaluate.truth: the identified model against the system that made the clip
(the ``split`` fixture of conftest.py)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from facedyn.evaluate.truth import compare_to_truth


def test_compare_to_truth_reports_poles_orders_and_kurtosis(split, rng):
    truth = SimpleNamespace(
        A_d=np.diag([0.7, 0.5]),
        A_s=np.array([[0.8]]),
        v=rng.laplace(size=(4000, 2)) / np.sqrt(2),
        fps=split.fps,
    )
    out = compare_to_truth(split.model, truth)
    det, sto = out["deterministic"], out["stochastic"]
    assert det["order_true"] == 2 and det["order_identified"] == split.model.system.n_det_
    assert len(det["matched"]) == min(2, split.model.system.n_det_)
    assert len(det["matched"]) + len(det["unmatched_true"]) == 2
    best = min(p["abs_error"] for p in det["matched"])
    assert best < 0.1  # the dominant speech-driven pole 0.7 is found
    assert sto["order_true"] == 1
    assert out["innovations"]["mean_kurtosis_true"] == pytest.approx(3.0, abs=0.6)
    assert len(out["innovations"]["kurtosis_identified"]) == split.model.ica.n_components_
    import json

    json.dumps(out)  # serialisable as is
