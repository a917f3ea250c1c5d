"""Sanity triple of every evaluation column on real GRID tracks.

Three "methods" are scored by the production scoring path (:func:`facedyn.evaluate.protocol.
score_methods`, the scoring half of :func:`~facedyn.evaluate.protocol.evaluate_split`) against the
tracked truth of two GRID s1 test clips, with the mean shape of a third clip as the
training set:

(i) ``truth``: the truth itself (a point mass at the truth) must score perfectly;
(ii) ``constant``: the mean training shape on every frame must show no correlation with
     the truth (undefined or |r| <= 0.05);
(iii) ``other``: the tracked truth of the OTHER test sentence, cut to length and moved to
     the training mean shape (its own time mean replaced by the constant's: a model knows
     the training mean, not the test clip's head position, so the absolute errors of (ii)
     and (iii) share the clip's offset and differ in the motion only), must score no better
     than the constant on the scores of correspondence.

:data:`RULES` gives the rule of every column of :data:`facedyn.evaluate.protocol.COLUMNS` (a new
column without one fails :func:`test_every_column_has_a_sanity_rule`).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from facedyn.evaluate import protocol
from facedyn.evaluate.protocol import COLUMNS, EvaluateParams, score_methods

pytestmark = [pytest.mark.data, pytest.mark.slow]

FPS = 25.0
#: The constant may correlate with the truth at most this much (rule ii).
NO_CORRELATION = 0.05
#: Another sentence is "no better" than the constant within this factor on the absolute
#: errors (both are dominated by the clip's offset from the training mean, which they share).
OFFSET_TIES = 0.97

#: column -> (rule, why). Rules:
#: ``count``: every method scores the same frames, ``samples`` = 1 (point forecasts);
#: ``error``: truth 0, constant > 0, other >= constant (strictly no better);
#: ``offset_error``: truth 0, constant > 0, other >= OFFSET_TIES x constant;
#: ``correlation``: truth 1, constant NaN or |r| <= NO_CORRELATION, other below the truth
#: (GRID's chance level: see the note below);
#: ``landmark_correlation``: like correlation, but the truth is the tracker's aperture
#: against the landmark detector's (not 1: two measurements of one opening);
#: ``point_coverage``: 0 for every point forecast (an empty interval covers nothing);
#: ``point_pit``: NaN for every point forecast (no PIT histogram of one sample);
#: ``distribution``: truth 0, constant NaN or > 0, other finite (a statistic of how motion
#: moves, not of its correspondence with this speech: another sentence may match it, so
#: (iii) does not apply);
#: ``truth_value``: the truth's own value, NaN for the constant (no motion, no timing),
#: anything finite or NaN for another sentence (judged by the distance from the truth's);
#: ``diversity``: 0 for every point forecast.
RULES: dict[str, tuple[str, str]] = {
    "samples": ("count", "one motion per method: point forecasts"),
    "scored_frames": ("count", "the truth's mask decides which frames count, for everybody"),
    "rmse_px": ("offset_error", "absolute positions: the clip's offset dominates"),
    "rmse_norm": ("offset_error", "rmse_px over the mouth width"),
    "rmse_motion_px": ("error", "the motion about each series' own mean: offset-free"),
    "lmd_px": ("offset_error", "mean mouth-point distance: the clip's offset dominates"),
    "lve_px2": ("error", "worst mouth point per frame: the motion decides"),
    "velocity_error_px": ("error", "increments: offset-free"),
    "energy_score": ("offset_error", "a point mass: the Euclidean error of the frame"),
    "energy_score_motion": ("error", "energy score of the motion about its own mean"),
    "variogram_score": ("error", "differences between points: the shape's motion"),
    "coverage_50": ("point_coverage", "interval of one sample is empty"),
    "coverage_90": ("point_coverage", "interval of one sample is empty"),
    "pit_deviation": ("point_pit", "no PIT of a point forecast"),
    "aperture_corr": ("correlation", "correspondence of the mouth opening"),
    "aperture_corr_landmarks": ("landmark_correlation", "against an independent truth"),
    "lsd_aperture_db": ("distribution", "spectrum of the aperture"),
    "lsd_velocity_db": ("distribution", "spectrum of the velocities"),
    "w1_velocity_px": ("distribution", "distribution of the velocities"),
    "increment_kurtosis": ("truth_value", "the truth's heavy tails are the target"),
    "kurtosis_gap": ("distribution", "distance from the truth's kurtosis"),
    "av_offset_frames": ("truth_value", "the truth's own AV lag is the target"),
    "av_offset_ms": ("truth_value", "the truth's own AV lag is the target"),
    "av_peak_corr": ("truth_value", "the truth's own AV peak is the target"),
    "diversity_px": ("diversity", "spread of samples: none for one sample"),
}
# Note on GRID's chance level: every GRID sentence has the same six-word grammar and starts
# and ends with the mouth closed, so the apertures of two different sentences correlate
# (0.54-0.67 between the tracked clips here; the other sentence scores aperture_corr
# 0.64-0.68). A correlation of the aperture is therefore only evidence of following the
# speech above that level; the rule asserts it stays well below the truth's.


@pytest.fixture(scope="module")
def grid_tracks(grid_dir):
    """Three GRID s1 clips tracked with one point set (75 frames each, ~4 s per clip)."""
    from facedyn.tracking.tracker import track

    clips = sorted(grid_dir.glob("*.mpg"))[:3]
    ref = track(clips[0])
    return clips, [ref, *(track(c, reference=ref) for c in clips[1:])]


def _part(clip, tracks, lips):
    from facedyn.io.media import read_audio
    from facedyn.pipeline._inputs import landmark_opening

    pts = tracks.points.astype(np.float64)
    T = pts.shape[0]
    mask = tracks.valid & tracks.in_segment[:, None] & np.isfinite(pts).all(axis=2)
    opening, _ = landmark_opening(tracks, clip, 0, T, "auto")
    return protocol.TestPart(
        pts, mask, read_audio(clip), [(0, T)], landmark_opening=opening, lips=lips
    )


@pytest.fixture(scope="module")
def triples(grid_tracks):
    """The evaluation table of each test clip with the rows truth, constant and other."""
    from facedyn.evaluate.metrics import lip_points
    from facedyn.pipeline._inputs import as_68

    clips, tracks = grid_tracks
    train = tracks[0].points.astype(np.float64)
    lips = lip_points(tracks[0].reference_points, as_68(tracks[0].reference_landmarks))
    mean_shape = train.mean(axis=0)
    out = []
    for k, j in ((1, 2), (2, 1)):
        part = _part(clips[k], tracks[k], lips)
        T = part.points.shape[0]
        other = tracks[j].points.astype(np.float64)[:T]
        assert other.shape[0] == T and np.isfinite(other).all()
        other = other - other.mean(axis=0) + mean_shape
        samples = {
            "truth": np.where(part.mask[:, :, None], part.points, 0.0)[None],
            "constant": np.repeat(mean_shape[None], T, axis=0)[None],
            "other": other[None],
        }
        ev = score_methods(samples, [train], part, fps=FPS, params=EvaluateParams())
        out.append((part, ev))
    return out


def test_every_column_has_a_sanity_rule():
    assert list(RULES) == list(COLUMNS)


def _check(rule: str, column: str, truth: float, const: float, other: float, part) -> None:
    nan = math.isnan
    where = f"{column} ({rule}): truth {truth}, constant {const}, other {other}"
    if rule == "count":
        if column == "samples":
            assert truth == const == other == 1, where
        else:
            assert truth == const == other == int(part.mask.any(axis=1).sum()), where
    elif rule in ("error", "offset_error"):
        assert truth == pytest.approx(0.0, abs=1e-9), where
        assert const > 0, where
        factor = 1.0 if rule == "error" else OFFSET_TIES
        assert other >= factor * const, where
    elif rule == "correlation":
        assert truth == pytest.approx(1.0, abs=1e-9), where
        assert nan(const) or abs(const) <= NO_CORRELATION, where
        assert nan(other) or other < truth - 0.2, where
    elif rule == "landmark_correlation":
        if nan(truth):  # no landmark detector installed: undefined for everybody
            assert nan(const) and nan(other), where
            return
        assert truth >= 0.5, where
        assert nan(const) or abs(const) <= NO_CORRELATION, where
        assert nan(other) or other < truth, where
    elif rule == "point_coverage":
        assert truth == const == other == 0.0, where
    elif rule == "point_pit":
        assert nan(truth) and nan(const) and nan(other), where
    elif rule == "distribution":
        assert truth == pytest.approx(0.0, abs=1e-9), where
        assert nan(const) or const > 0, where
        assert nan(other) or other >= 0, where
    elif rule == "truth_value":
        assert nan(const), where
    elif rule == "diversity":
        assert truth == const == other == 0.0, where
    else:
        raise AssertionError(f"unknown rule {rule!r} of {column}")


@pytest.mark.parametrize("column", COLUMNS)
def test_sanity_triple_on_grid(triples, column):
    rule, _why = RULES[column]
    for part, ev in triples:
        row = ev.table.set_index("method")
        vals = (float(row.loc[m, column]) for m in ("truth", "constant", "other"))
        _check(rule, column, *vals, part)
        # the per-unit table (the bootstrap's) obeys the same rule
        u = ev.units.set_index("method")
        _check(
            rule, column, *(float(u.loc[m, column]) for m in ("truth", "constant", "other")), part
        )


def test_constant_aperture_is_constant_whatever_the_truth_measured(triples):
    """The leak this guards against: the constant's aperture came from the lip points the
    truth measured on each frame, so tracker dropouts gave it a time-varying aperture."""
    for part, ev in triples:
        assert not part.mask.all()  # the clip has unmeasured samples on some lip points
        assert math.isnan(float(ev.table.set_index("method").loc["constant", "aperture_corr"]))
