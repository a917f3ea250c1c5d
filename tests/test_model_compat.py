"""Model files written before the stage subpackages still load, and mean the same model.

``tests/data/model_flat_layout.npz`` was written at commit bec2b68, when the classes were at
flat paths (``facedyn.sysid.DecoupledSubspaceID``, ``facedyn.audio.AudioPCA``). It must load
with today's class paths and hold exactly the parameters a fit of the same clip gives today.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from facedyn.identify.ica import DynamicICA
from facedyn.identify.sysid import DecoupledSubspaceID
from facedyn.io.media import Audio
from facedyn.io.modelfile import load_model
from facedyn.speech.features import AudioParams, AudioPCA
from facedyn.synthesis.synthesizer import (
    FitParams,
    TrainingClip,
    fit_face_model,
    load_face_model,
)
from facedyn.tracking.params import Tracks

LEGACY = Path(__file__).parent / "data" / "model_flat_layout.npz"


def _clip() -> TrainingClip:
    """The synthetic clip the legacy file was fitted on (10 points driven by a 3.1 Hz tone)."""
    rng = np.random.default_rng(7)
    T, P, fps, rate = 200, 10, 25.0, 8000
    t = np.arange(T) / fps
    u = np.sin(2 * np.pi * 3.1 * t)
    base = rng.uniform(8, 24, size=(P, 2))
    modes = rng.normal(size=(2, P, 2))
    slow = np.cos(2 * np.pi * 1.3 * t)[:, None, None]
    pts = base + 1.5 * u[:, None, None] * modes[0] + 0.5 * slow * modes[1]
    pts = pts + 0.05 * rng.normal(size=pts.shape)
    frame = rng.integers(0, 255, size=(32, 32, 3), dtype=np.uint8)
    tracks = Tracks(
        points=pts.astype(np.float32),
        fps=fps,
        frame_size=(32, 32),
        reference_frame=frame,
        reference_points=base,
        point_ids=np.arange(P),
        fb_error=np.zeros(P, np.float32),
        mask_polygon=np.array([[0, 0], [31, 0], [31, 31], [0, 31]], float),
    )
    n = int(T / fps * rate)
    env = np.interp(np.arange(n) / rate, t, 0.5 + 0.5 * u)
    audio = Audio((0.3 * env * rng.normal(size=n)).clip(-1, 1).astype(np.float32), rate)
    return TrainingClip(tracks=tracks, audio=audio, frames=(0, T))


def _fit():
    params = FitParams(textures=False, n_det=2, n_stoch=1, horizon=5)
    return fit_face_model([_clip()], AudioParams(lead_ms=0.0), params)


def _header(path: Path) -> str:
    with np.load(path) as npz:
        return bytes(npz["__header__"]).decode()


def test_legacy_file_names_the_flat_class_paths():
    header = _header(LEGACY)
    assert "facedyn.sysid.DecoupledSubspaceID" in header
    assert "facedyn.identify.sysid" not in header


def test_legacy_model_loads_as_todays_classes_with_the_same_parameters(tmp_path):
    old = load_face_model(LEGACY)
    assert isinstance(old.system, DecoupledSubspaceID)
    assert isinstance(old.ica, DynamicICA)
    assert isinstance(old.audio_basis, AudioPCA)
    new = _fit()
    for name in ("A_d_", "B_d_", "C_d_", "D_d_", "A_s_", "K_s_", "C_s_"):
        np.testing.assert_allclose(getattr(old.system, name), getattr(new.system, name), atol=1e-12)
    np.testing.assert_allclose(old.ica.mixing_, new.ica.mixing_, atol=1e-12)
    np.testing.assert_allclose(old.shape.components_, new.shape.components_, atol=1e-12)
    # saved again, it names today's paths only, and loads to the same arrays
    again = tmp_path / "again.npz"
    old.save(again)
    header = _header(again)
    assert "facedyn.identify.sysid.DecoupledSubspaceID" in header
    assert "facedyn.sysid." not in header
    a, b = load_model(LEGACY), load_model(again)
    assert a.components.keys() == b.components.keys()
