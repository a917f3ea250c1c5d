"""facedyn.identify.lookahead: the look-ahead, horizon and n_det chosen together by leave-clips-out
cross-validation recover a known look-ahead, and the candidates are what the docs say."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import lfilter

from facedyn.identify.lookahead import horizon_candidates, lead_candidates
from facedyn.io.media import Audio
from facedyn.speech.features import AudioParams, frame_periodograms
from facedyn.synthesis.synthesizer import FitParams, TrainingClip, fit_face_model
from facedyn.tracking.params import Tracks

FPS = 25.0
RATE = 16000
LEAD_FRAMES = 6  # 240 ms: the face moves this long before the sound


def _speech(rng: np.random.Generator, seconds: float) -> np.ndarray:
    """Noise syllables at ~5 Hz with pauses."""
    n = int(seconds * RATE)
    syl = RATE // 5
    on = np.repeat(rng.random(n // syl + 1) > 0.35, syl)[:n]
    tone = np.sin(
        2 * np.pi * np.cumsum(np.repeat(rng.uniform(150, 900, n // syl + 1), syl)[:n]) / RATE
    )
    return (0.15 * (rng.standard_normal(n) + 2 * tone) * on).astype(np.float32)


def _clip(rng: np.random.Generator, mean: np.ndarray, basis: np.ndarray, T: int = 100):
    """A clip whose points follow the speech energy LEAD_FRAMES frames ahead of them."""
    x = _speech(rng, T / FPS + 0.05)
    P = frame_periodograms(x, RATE, FPS, T, lead_ms=LEAD_FRAMES * 1000 / FPS)
    drive = P.mean(axis=1)
    drive = (drive - drive.mean()) / drive.std()
    y = lfilter([0.5], [1, -0.6], drive)
    pts = mean + y[:, None, None] * basis + 0.05 * rng.standard_normal((T, *mean.shape))
    l = mean.shape[0]
    tracks = Tracks(
        points=pts.astype(np.float32),
        fps=FPS,
        frame_size=(400, 400),
        reference_frame=np.zeros((400, 400, 3), np.uint8),
        reference_points=mean.astype(np.float64),
        point_ids=np.arange(l),
        fb_error=np.zeros(l, np.float32),
        mask_polygon=np.zeros((0, 2)),
    )
    return TrainingClip(tracks, Audio(x, RATE), (0, T))


def test_candidates():
    assert lead_candidates(25.0, 400.0) == [k * 40.0 for k in range(11)]
    at60 = lead_candidates(60.0, 400.0)
    assert at60[0] == 0.0 and len(at60) <= 11 and at60[-1] <= 400.0
    assert horizon_candidates(25.0, 0.8) == [5, 10, 20]
    assert horizon_candidates(25.0, 0.2) == [5]


@pytest.mark.slow
def test_known_look_ahead_is_recovered(logged):
    rng = np.random.default_rng(3)
    l = 12
    mean = rng.uniform(100, 300, size=(l, 2))
    basis = rng.standard_normal((l, 2))
    clips = [_clip(rng, mean, basis) for _ in range(15)]
    with logged("facedyn.fit") as said:
        model = fit_face_model(
            clips,
            AudioParams(lead_ms=None, u_dim=2),
            FitParams(
                textures=False,
                n_stoch=0,
                shape_components=2,
                horizon_seconds=0.4,
                order_rule="one_se",
            ),
            progress=True,
        )
    look = model.metadata["lookahead"]
    # the log says what was chosen and how: the search's own n_det (chosen again by the
    # identification), and the method's cross-validated scores, never a bare "None"
    assert not [m for m in said if "None" in m], said
    assert (
        f"facedyn fit: look-ahead {model.lead_ms:.0f} ms, horizon {look['horizon']} by "
        f"leave-clips-out CV, the search's best n_det {look['n_det']} (chosen again below)"
    ) in said, said
    method = [m for m in said if m.startswith("facedyn fit: identification method ")]
    assert len(method) == 1 and "by leave-clips-out CV (paper " in method[0], said
    true_ms, frame_ms = LEAD_FRAMES * 1000 / FPS, 1000 / FPS
    # a look-ahead at least the true one (a longer one is representable as a pure delay, so
    # it predicts as well up to noise; it may be chosen, a shorter one may not)
    assert true_ms - frame_ms - 1e-9 <= model.lead_ms <= true_ms + 3 * frame_ms, look["table"]
    assert look["lead_ms"] == model.lead_ms
    assert {r["lead_ms"] for r in look["table"]} >= set(lead_candidates(FPS, 400.0))
    # the same data without the look-ahead (lead fixed at 0) fit worse on held-out clips
    scores = {r["lead_ms"]: r["score"] for r in look["table"] if r["horizon"] == look["horizon"]}
    assert scores[0.0] > 5 * scores[model.lead_ms]
    assert scores[true_ms - 2 * frame_ms] > 1.5 * scores[model.lead_ms]
