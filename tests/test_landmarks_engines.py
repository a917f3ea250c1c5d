"""facedyn.tracking.landmarks engines: the litert engine's numpy parts against known answers, the
engine
choice and its errors, and whichever engines are installed on the demo clip (true mouth motion)
and on the first frames of a real video (skipped when no engine or ../shared is absent).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from facedyn.errors import LandmarkBackendMissingError, LandmarkInputError
from facedyn.tracking import _litert_mesh as lm
from facedyn.tracking import landmarks as fl


# ------------------------------------------------------------------ the numpy parts
def test_ssd_anchors_are_blazeface_short_range():
    a = lm.ssd_anchors()
    assert a.shape == (896, 2)
    # 16x16 cells x 2 anchors at stride 8, then 8x8 cells x 6 anchors for the 3 stride-16 layers
    np.testing.assert_allclose(a[0], [0.5 / 16, 0.5 / 16])
    np.testing.assert_allclose(a[1], a[0])
    np.testing.assert_allclose(a[2], [1.5 / 16, 0.5 / 16])
    np.testing.assert_allclose(a[511], [15.5 / 16, 15.5 / 16])
    np.testing.assert_allclose(a[512:518], np.tile([0.5 / 8, 0.5 / 8], (6, 1)))
    np.testing.assert_allclose(a[-1], [7.5 / 8, 7.5 / 8])


def test_weighted_nms_merges_overlaps_by_score_and_keeps_the_rest():
    boxes = np.array([[0, 0, 10, 10], [1, 0, 11, 10], [50, 50, 60, 60.0]])
    scores = np.array([0.9, 0.3, 0.6])
    kp = np.arange(3 * 6 * 2, dtype=float).reshape(3, 6, 2)
    out = lm.weighted_nms(boxes, scores, kp)
    assert len(out) == 2
    box, score, k = out[0]
    assert score == 0.9
    np.testing.assert_allclose(box, (0.9 * boxes[0] + 0.3 * boxes[1]) / 1.2)
    np.testing.assert_allclose(k, (0.9 * kp[0] + 0.3 * kp[1]) / 1.2)
    np.testing.assert_allclose(out[1][0], boxes[2])
    assert out[1][1] == 0.6
    # IoU below 0.3: not merged
    far = np.array([[0, 0, 10, 10], [6, 0, 16, 10.0]])  # IoU 4/16 = 0.25
    assert len(lm.weighted_nms(far, np.array([0.9, 0.8]), kp[:2])) == 2


@pytest.mark.parametrize("angle", [0.0, 0.3, -1.2])
def test_roi_sampling_and_projection_agree(angle):
    """A point drawn in the crop lands where the ROI's projection puts it, and the ROI of a
    mesh rotated by a known angle recovers that angle."""
    import cv2

    roi = lm.Roi(cx=120.0, cy=90.0, side=80.0, angle=angle)
    img = np.zeros((200, 260, 3), np.uint8)
    target = np.array([140.0, 70.0])  # facedyn pixels (centres at integers)
    cv2.circle(img, tuple(int(v) for v in target), 2, (255, 255, 255), -1)
    crop = cv2.warpAffine(
        img, roi.sampling_matrix(64), (64, 64), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    )
    ys, xs = np.nonzero(crop[..., 0] > 100)
    w = crop[ys, xs, 0].astype(float)
    centre = np.array([(xs * w).sum(), (ys * w).sum()]) / w.sum()  # crop pixel indices
    # MediaPipe's map: crop index u samples input index to_image(u / size) (no half pixels)
    back = roi.to_image((centre / 64)[None])
    np.testing.assert_allclose(back[0], target, atol=0.3)
    # eye corners 33 -> 263 along the direction (cos a, sin a): the ROI's angle is a
    mesh = np.zeros((468, 2))
    mesh[:, 0] = np.linspace(0, 10, 468)
    mesh[33], mesh[263] = (0.0, 0.0), (30 * math.cos(angle), 30 * math.sin(angle))
    assert lm.roi_from_mesh(mesh).angle == pytest.approx(angle, abs=1e-12)


def test_custom_ops_known_answers():
    # TransformLandmarks: x' = A x + t
    m = np.eye(4, dtype=np.float32)
    m[:2, :2] = [[0.0, -2.0], [2.0, 0.0]]
    m[:2, 3] = [5.0, -1.0]
    p = np.array([[[1.0, 0.0], [0.0, 3.0]]], np.float32)
    np.testing.assert_allclose(lm._transform_landmarks(p, m[None])[0], [[5, 1], [-1, -1]])
    # TransformTensorBilinear: the identity map reproduces the map (pixel centres, corners
    # aligned); a half-pixel shift averages neighbours; outside the map is 0
    feat = np.random.default_rng(0).random((1, 6, 7, 3)).astype(np.float32)
    out = lm._transform_tensor_bilinear(feat, np.eye(4, dtype=np.float32)[None], (6, 7))
    np.testing.assert_allclose(out, feat, atol=1e-6)
    shift = np.eye(4, dtype=np.float32)
    shift[0, 3] = 0.5
    out = lm._transform_tensor_bilinear(feat, shift[None], (6, 7))
    np.testing.assert_allclose(out[0, :, :6], (feat[0, :, :6] + feat[0, :, 1:]) / 2, atol=1e-6)
    assert (out[0, :, 6] == 0).all()
    # Landmarks2TransformMatrix: a level box of landmarks; the crop's centre maps onto the
    # box's centre and its corner onto the box corner enlarged 1.5 times
    pts = np.zeros((10, 3), np.float32)
    pts[:4, :2] = [[10, 20], [50, 20], [50, 40], [10, 40]]
    opt = {"left_rotation_idx": 0, "right_rotation_idx": 1, "subset_idxs": [0, 1, 2, 3],
           "target_rotation_radians": 0.0, "output_width": 16, "output_height": 16,
           "scale_x": 1.5, "scale_y": 1.5}  # fmt: skip
    t = lm._landmarks_to_transform_matrix(pts[None], opt)[0]
    np.testing.assert_allclose(t @ [8, 8, 0, 1], [30, 30, 0, 1], atol=1e-5)
    np.testing.assert_allclose(t @ [16, 16, 0, 1], [60, 45, 0, 1], atol=1e-5)
    # rotated by 90 degrees (right landmark straight below the left): the crop's x axis
    # runs down the image
    pts[1, :2] = [10, 60]
    opt["subset_idxs"] = [0, 1]
    t = lm._landmarks_to_transform_matrix(pts[None], opt)[0]
    np.testing.assert_allclose(t[:2, 0] / np.linalg.norm(t[:2, 0]), [0, 1], atol=1e-6)


# ------------------------------------------------------------------ choice and errors
@pytest.fixture
def fresh_caches():
    def clear():
        fl._solution.cache_clear()
        fl._static_graph.cache_clear()
        fl._litert_model.cache_clear()

    clear()
    yield
    clear()


def test_engine_parameter_and_environment_are_checked(monkeypatch):
    with pytest.raises(LandmarkInputError, match="engine"):
        fl.LandmarkParams(engine="dlib")
    monkeypatch.setenv(fl.ENGINE_ENV, "onnx")
    with pytest.raises(LandmarkInputError, match="FACEDYN_LANDMARKS_ENGINE='onnx'"):
        fl.engine()
    monkeypatch.setenv(fl.ENGINE_ENV, "litert")
    assert fl.engine_name(fl.LandmarkParams(engine="mediapipe")) in ("mediapipe", None)


def test_forcing_a_missing_litert_names_the_install_command(monkeypatch, tmp_path, fresh_caches):
    monkeypatch.setattr(lm, "models_dir", lambda: tmp_path)
    p = fl.LandmarkParams(engine="litert")
    assert fl.available(p) is False and fl.engine(p) is None
    assert "make landmarks-litert" in fl.install_hint(p)
    img = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(LandmarkBackendMissingError, match="make landmarks-litert"):
        fl.detect_landmarks(img, p)
    why = lm.missing()  # the runtime, or (when it is installed) the first model file
    assert why is not None and ("ai-edge-litert" in why or "face_detection_short_range" in why)
    with pytest.raises(LandmarkBackendMissingError, match=re.escape(why)):
        fl.LandmarkTracker(p).update(img)
    monkeypatch.setenv(fl.ENGINE_ENV, "litert")  # the variable forces it the same way
    with pytest.raises(LandmarkBackendMissingError, match="make landmarks-litert"):
        fl.detect_landmarks(img)


def test_forcing_a_missing_mediapipe_names_the_install_command(monkeypatch, fresh_caches):
    monkeypatch.setattr(fl, "_mediapipe_root", lambda: None)
    p = fl.LandmarkParams(engine="mediapipe")
    assert fl.available(p) is False and fl.engine(p) is None
    with pytest.raises(LandmarkBackendMissingError, match="make landmarks-install"):
        fl.detect_landmarks(np.zeros((64, 64, 3), np.uint8), p)


def test_auto_takes_mediapipe_then_litert(monkeypatch):
    monkeypatch.delenv(fl.ENGINE_ENV, raising=False)
    mp, lt = fl._mediapipe_ready(), lm.missing() is None
    assert fl.engine_name() == ("mediapipe" if mp else "litert" if lt else None)
    assert fl.available() == (mp or lt)
    name = fl.engine()
    assert name is None or name in ("litert-attention-mesh", "mediapipe-0.10.14-attention-mesh")


# ------------------------------------------------------------------ installed engines
def _params(engine: str) -> fl.LandmarkParams:
    p = fl.LandmarkParams(engine=engine)
    if not fl.available(p):
        pytest.skip(f"landmark engine {engine} not installed ({fl.install_hint(p)})")
    return p


@pytest.fixture(scope="module")
def demo_clip(tmp_path_factory):
    from facedyn.data import demo
    from facedyn.io.media import iter_frames

    clip = demo.make_demo(tmp_path_factory.mktemp("demo"), seed=0, seconds=4.0)
    truth = demo.load_truth(clip.truth)
    c = demo._lip_curves(np.array([0.3, 0.5, 0.7]))
    up = np.column_stack([c["x"], c["upper_inner"]])
    lo = np.column_stack([c["x"], c["lower_inner"]])
    tr = demo.project_points(truth, np.vstack([up, lo]))
    return list(iter_frames(clip.video)), np.linalg.norm(tr[:, 3:] - tr[:, :3], axis=2).mean(1)


def _track(frames, params):
    with fl.LandmarkTracker(params) as tracker:
        return [tracker.update(f) for f in frames]


def _mouth_in_face(lms):
    for x in lms:
        assert x is not None
        bx, by, bw, bh = x.box
        mouth = x.group("outer_lip")
        assert (mouth[:, 0] > bx).all() and (mouth[:, 0] < bx + bw).all()
        assert (mouth[:, 1] > by + bh / 2).all() and (mouth[:, 1] < by + bh).all()


@pytest.mark.parametrize("engine", fl.ENGINES)
def test_installed_engine_follows_the_demo_mouth(engine, demo_clip):
    frames, true_open = demo_clip
    lms = _track(frames, _params(engine))
    _mouth_in_face(lms)
    assert lms[0].detected and sum(x.detected for x in lms) <= 3
    assert lms[0].mesh.shape == (478, 2)
    opening = np.array([fl.inner_lip_opening(x) for x in lms])
    # measured r = 0.980 and slope 1.14 px/px with both engines (the same attention mesh)
    assert np.corrcoef(opening, true_open)[0, 1] > 0.95
    assert 0.7 < np.polyfit(true_open, opening, 1)[0] < 1.6


@pytest.fixture(scope="module")
def anchor_frames():
    from facedyn.io.media import iter_frames

    shared = Path(os.environ.get("FACEDYN_SHARED", Path(__file__).resolve().parents[2] / "shared"))
    path = shared / "data" / "talking" / "anchor_de_20s.mp4"
    if not path.is_file():
        pytest.skip(f"real talking video not found at {path}")
    return list(itertools.islice(iter_frames(path), 50))


@pytest.mark.data
@pytest.mark.parametrize("engine", fl.ENGINES)
def test_installed_engine_on_a_real_video(engine, anchor_frames):
    lms = _track(anchor_frames, _params(engine))
    _mouth_in_face(lms)
    iod = np.array([fl.face_size(x).interocular for x in lms])
    assert np.ptp(iod) < 0.1 * iod.mean()  # the anchor holds still


@pytest.mark.data
@pytest.mark.parametrize("refine", [True, False])
def test_engines_agree_where_both_are_installed(anchor_frames, refine):
    """The same model through both engines: the same points and lip openings."""
    lt, mp = _params("litert"), _params("mediapipe")
    a = _track(anchor_frames, dataclasses.replace(lt, refine=refine))
    b = _track(anchor_frames, dataclasses.replace(mp, refine=refine))
    assert a[0].mesh.shape == b[0].mesh.shape == ((478 if refine else 468), 2)
    iod = np.array([fl.face_size(y).interocular for y in b])
    d = np.array([np.linalg.norm(x.points - y.points, axis=1) for x, y in zip(a, b, strict=True)])
    assert np.median(d / iod[:, None]) < 0.005
    for f in (fl.inner_lip_opening, fl.outer_lip_opening):
        r = np.corrcoef([f(x) for x in a], [f(y) for y in b])[0, 1]
        assert r >= 0.99, f.__name__
