"""facedyn.tracking.landmarks: geometry on synthetic landmark sets with known answers; the detector
on
the demo clip (astronaut photograph, true mouth motion) and, where ../shared is present, on the
real videos. Detector tests skip when the optional backend (make landmarks-install) is absent.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from matplotlib.path import Path as MplPath
from scipy.spatial import Delaunay

from facedyn.errors import LandmarkBackendMissingError, LandmarkInputError
from facedyn.tracking import landmarks as fl


# ------------------------------------------------------------------ synthetic landmark sets
def synthetic_face(
    s: float = 100.0, opening: float = 10.0, cx: float = 300.0, y_eye: float = 200.0
) -> np.ndarray:
    """A frontal 68-point face of scale ``s`` px with known distances.

    Eye centres at ``(cx -+ 0.4 s, y_eye)`` (inter-ocular 0.8 s), jaw on the lower half of an
    ellipse (semi-axes s, 1.2 s) from eye level through the chin at ``y_eye + 1.2 s``, brows
    at ``y_eye - 0.35 s``, nose tip at ``y_eye + 0.55 s``, outer lip 0.22 s high, inner-lip
    pairs exactly ``opening`` apart.
    """
    p = np.zeros((68, 2))
    th = np.pi * (1 - np.arange(17) / 16)
    p[0:17] = np.column_stack([cx + s * np.cos(th), y_eye + 1.2 * s * np.sin(th)])
    bx = np.array([-0.75, -0.6, -0.45, -0.3, -0.15])
    p[17:22] = np.column_stack([cx + bx * s, np.full(5, y_eye - 0.35 * s)])
    p[22:27] = np.column_stack([cx - bx[::-1] * s, np.full(5, y_eye - 0.35 * s)])
    p[27:31] = np.column_stack([np.full(4, cx), y_eye + np.array([0.0, 0.18, 0.36, 0.55]) * s])
    p[31:36] = np.column_stack(
        [cx + np.array([-0.2, -0.1, 0, 0.1, 0.2]) * s, np.full(5, y_eye + 0.62 * s)]
    )
    ang = np.deg2rad([180, 120, 60, 0, -60, -120])  # corner, upper, upper, corner, lower, lower
    hexagon = 0.12 * s * np.column_stack([np.cos(ang), -np.sin(ang)])
    p[36:42] = hexagon + np.array([cx - 0.4 * s, y_eye])
    # mirrored: inner corner, upper-inner, upper-outer, outer corner, lower-outer, lower-inner
    p[42:48] = (hexagon * [-1, 1])[[3, 2, 1, 0, 5, 4]] + np.array([cx + 0.4 * s, y_eye])
    ym = y_eye + 0.85 * s
    ux = np.array([-0.23, -0.1, 0.0, 0.1, 0.23]) * s
    p[48] = (cx - 0.35 * s, ym)
    p[49:54] = np.column_stack([cx + ux, np.full(5, ym - 0.1 * s)])
    p[54] = (cx + 0.35 * s, ym)
    p[55:60] = np.column_stack([cx + ux[::-1], np.full(5, ym + 0.12 * s)])
    p[60] = (cx - 0.25 * s, ym)
    p[61:64] = np.column_stack([cx + np.array([-0.1, 0, 0.1]) * s, np.full(3, ym - opening / 2)])
    p[64] = (cx + 0.25 * s, ym)
    p[65:68] = np.column_stack([cx + np.array([0.1, 0, -0.1]) * s, np.full(3, ym + opening / 2)])
    return p


def similarity(points: np.ndarray, scale: float, degrees: float, shift) -> np.ndarray:
    t = np.deg2rad(degrees)
    r = scale * np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    return points @ r.T + np.asarray(shift, float)


# ------------------------------------------------------------------------------ geometry
def test_lip_openings_and_face_size_are_exact_and_similarity_invariant():
    p = synthetic_face(s=100.0, opening=12.5)
    assert fl.inner_lip_opening(p) == pytest.approx(12.5, abs=1e-12)
    assert fl.outer_lip_opening(p) == pytest.approx(22.0, abs=1e-12)
    size = fl.face_size(p)
    assert size.interocular == pytest.approx(80.0, abs=1e-9)
    assert size.height == pytest.approx(155.0, abs=1e-9)
    assert size.width == pytest.approx(200.0, abs=1e-9)
    q = similarity(p, 0.5, 23.0, (-40.0, 71.0))
    assert fl.inner_lip_opening(q) == pytest.approx(6.25, abs=1e-12)
    assert fl.outer_lip_opening(q) == pytest.approx(11.0, abs=1e-12)
    assert fl.face_size(q).interocular == pytest.approx(40.0, abs=1e-9)
    assert fl.inner_lip_opening(synthetic_face(opening=0.0)) == 0.0


def test_lower_face_polygon_ground_truth():
    s, y_eye = 100.0, 200.0
    p = synthetic_face(s=s, y_eye=y_eye)
    poly = fl.lower_face_polygon(p, top=0.5, margin=0.0)
    # top edge: horizontal line halfway from the eyes (y_eye) to the nose tip (y_eye + 0.55 s)
    y_top = y_eye + 0.5 * 0.55 * s
    np.testing.assert_allclose(poly[[0, -1], 1], y_top, atol=1e-9)
    # jaw points 2..14 lie below it (1 and 15 do not: sin(pi/16) * 1.2 s < 0.275 s)
    np.testing.assert_allclose(poly[1:-1], p[2:15], atol=1e-12)
    # the cut points lie on the jaw segments 1-2 and 14-15
    for cut, (a, b) in ((poly[0], (p[1], p[2])), (poly[-1], (p[15], p[14]))):
        t = (cut - a) @ (b - a) / np.sum((b - a) ** 2)
        assert 0 < t < 1
        np.testing.assert_allclose(a + t * (b - a), cut, atol=1e-9)
    path = MplPath(poly)
    assert path.contains_points(p[[*fl.GROUPS["outer_lip"], fl.NOSE_TIP]]).all()
    assert not path.contains_points(p[list(fl.GROUPS["right_eye"] + fl.GROUPS["left_eye"])]).any()


def test_lower_face_polygon_margin_and_rotation():
    p = synthetic_face()
    base = fl.lower_face_polygon(p, margin=0.0)
    iod = fl.face_size(p).interocular
    for m in (0.15, -0.1):
        grown = fl.lower_face_polygon(p, margin=m)
        out = base - base.mean(0)
        expect = base + m * iod * out / np.linalg.norm(out, axis=1, keepdims=True)
        np.testing.assert_allclose(grown, expect, atol=1e-9)
    # equivariant: rotating and scaling the face rotates and scales the polygon
    q = similarity(p, 1.7, -31.0, (12.0, -5.0))
    np.testing.assert_allclose(
        fl.lower_face_polygon(q, margin=0.1),
        similarity(fl.lower_face_polygon(p, margin=0.1), 1.7, -31.0, (12.0, -5.0)),
        atol=1e-9,
    )


def test_lower_face_polygon_top_above_the_jaw_ends():
    p = synthetic_face(y_eye=200.0)
    poly = fl.lower_face_polygon(p, top=-0.2, margin=0.0)  # above the eyes: jaw ends below it
    assert len(poly) == 19
    y_top = 200.0 - 0.2 * 0.55 * 100.0
    np.testing.assert_allclose(poly[[0, -1], 1], y_top, atol=1e-9)
    np.testing.assert_allclose(poly[[0, -1], 0], p[[0, 16], 0], atol=1e-9)
    np.testing.assert_allclose(poly[1:-1], p[0:17], atol=1e-12)


def test_lower_face_polygon_bad_input():
    with pytest.raises(LandmarkInputError, match="chin is not below"):
        fl.lower_face_polygon(synthetic_face(), top=3.0)
    with pytest.raises(LandmarkInputError, match=r"shape \(68, 2\)"):
        fl.lower_face_polygon(np.zeros((67, 2)))
    with pytest.raises(LandmarkInputError, match="None"):
        fl.face_size(None)
    bad = synthetic_face()
    bad[3, 0] = np.nan
    with pytest.raises(LandmarkInputError, match="finite"):
        fl.inner_lip_opening(bad)


def test_piecewise_affine_map_recovers_an_affine_map_exactly(rng):
    src = synthetic_face()
    a, b = np.array([[1.1, 0.2], [-0.15, 0.9]]), np.array([30.0, -12.0])
    dst = src @ a.T + b
    m = fl.piecewise_affine_map(src, dst)
    lo, hi = src.min(0), src.max(0)
    pts = rng.uniform(lo - 100, hi + 100, (500, 2))  # inside and outside the hull
    np.testing.assert_allclose(m(pts), pts @ a.T + b, atol=1e-9)
    np.testing.assert_allclose(m(src), dst, atol=1e-9)


def test_piecewise_affine_map_known_warp_inside_and_outside(rng):
    # a jittered grid, one interior vertex moved: inside each triangle the map is the
    # barycentric combination of the destination corners; outside, the nearest triangle's
    gx, gy = np.meshgrid(np.arange(5.0), np.arange(4.0))
    src = np.column_stack([gx.ravel(), gy.ravel()]) * 40 + rng.uniform(-6, 6, (20, 2))
    dst = src.copy()
    dst[6] += (9.0, -7.0)
    dst[13] += (-5.0, 4.0)
    m = fl.piecewise_affine_map(src, dst)
    tri = Delaunay(src)
    k = rng.integers(0, len(tri.simplices), 300)
    w = rng.dirichlet(np.ones(3), 300)
    pts = np.einsum("mk,mkd->md", w, src[tri.simplices[k]])
    np.testing.assert_allclose(m(pts), np.einsum("mk,mkd->md", w, dst[tri.simplices[k]]), atol=1e-9)
    # a point 15 px outside the middle of a hull edge gets the affine map of that edge's triangle
    hull = tri.convex_hull
    for e in hull[:4]:
        (owner,) = [t for t in tri.simplices if set(e) <= set(t)]
        mid = src[e].mean(0)
        d = src[e[1]] - src[e[0]]
        normal = np.array([d[1], -d[0]]) / np.hypot(*d)
        if tri.find_simplex(mid + normal) >= 0:
            normal = -normal
        x = mid + 15 * normal
        a = np.linalg.solve(np.column_stack([src[owner], np.ones(3)]), dst[owner])  # (3, 2)
        np.testing.assert_allclose(m(x[None]), np.append(x, 1.0)[None] @ a, atol=1e-9)


def test_piecewise_affine_map_closed_mouth_and_subsets():
    # closed mouth: inner-lip pairs coincide; the map is still finite and exact on the rest
    src = synthetic_face(opening=0.0)
    dst = similarity(src, 1.2, 5.0, (3.0, 4.0))
    dst[list(fl.GROUPS["outer_lip"])] += (0.0, 6.0)  # and the mouth moves
    m = fl.piecewise_affine_map(src, dst)
    keep = [i for i in range(68) if i not in (61, 62, 63, 65, 66, 67)]
    np.testing.assert_allclose(m(src[keep]), dst[keep], atol=1e-9)
    assert np.isfinite(m(src)).all()
    # Landmarks input and an index subset
    lm_s, lm_d = fl.Landmarks(src), fl.Landmarks(dst)
    rigid = list(fl.GROUPS["nose"] + fl.GROUPS["right_eye"] + fl.GROUPS["left_eye"])
    mr = fl.piecewise_affine_map(lm_s, lm_d, indices=rigid)
    np.testing.assert_allclose(
        mr(src[fl.CHIN][None]), similarity(src[[fl.CHIN]], 1.2, 5.0, (3.0, 4.0)), atol=1e-9
    )


@pytest.mark.parametrize(
    ("src", "dst", "match"),
    [
        (np.zeros((5, 2)), np.zeros((4, 2)), "correspond point for point"),
        (np.zeros((2, 2)), np.zeros((2, 2)), ">= 3 points"),
        (np.column_stack([np.arange(6.0), 2 * np.arange(6.0)]), np.zeros((6, 2)), "triangulated"),
        (np.full((4, 2), np.nan), np.zeros((4, 2)), "finite"),
        (None, np.zeros((4, 2)), "None"),
    ],
)
def test_piecewise_affine_map_bad_input(src, dst, match):
    with pytest.raises(LandmarkInputError, match=match):
        fl.piecewise_affine_map(src, dst)


def test_landmarks_result_is_frozen_and_checked():
    p = synthetic_face()
    lm = fl.Landmarks(p)
    assert lm.box == pytest.approx((p[:, 0].min(), p[:, 1].min(), np.ptp(p[:, 0]), np.ptp(p[:, 1])))
    assert lm.score is None and lm.detected and lm.mesh is None
    np.testing.assert_array_equal(lm.group("inner_lip"), p[60:68])
    assert set(lm.groups) >= {"jaw", "nose", "outer_lip", "inner_lip", "left_eye", "right_eye"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        lm.score = 1.0
    with pytest.raises(ValueError, match="read-only"):
        lm.points[0, 0] = 0.0
    with pytest.raises(LandmarkInputError, match="unknown landmark group 'mouth'"):
        lm.group("mouth")
    with pytest.raises(LandmarkInputError, match=r"shape \(68, 2\)"):
        fl.Landmarks(p[:10])
    with pytest.raises(LandmarkInputError, match="mesh"):
        fl.Landmarks(p, mesh=np.zeros((100, 2)))


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"refine": 1}, "refine"),
        ({"min_detection_confidence": 1.5}, "min_detection_confidence"),
        ({"min_tracking_confidence": -0.1}, "min_tracking_confidence"),
        ({"max_faces": 0}, "max_faces"),
    ],
)
def test_params_are_checked(kw, match):
    with pytest.raises(LandmarkInputError, match=match):
        fl.LandmarkParams(**kw)


def test_mesh_to_68_is_a_valid_index_set():
    assert fl.MESH_TO_68.shape == (68,)
    assert len(set(fl.MESH_TO_68.tolist())) == 68
    assert 0 <= fl.MESH_TO_68.min() and fl.MESH_TO_68.max() < 468  # also valid without refine


# ----------------------------------------------------------------------- missing backend
@pytest.fixture
def fresh_backend_cache():
    fl._solution.cache_clear()
    fl._static_graph.cache_clear()
    yield
    fl._solution.cache_clear()
    fl._static_graph.cache_clear()


def test_missing_backend_names_the_install_command(monkeypatch, tmp_path, fresh_backend_cache):
    monkeypatch.setattr(fl, "_mediapipe_root", lambda: None)
    monkeypatch.setenv("FACEDYN_LANDMARKS_ENGINE", "mediapipe")  # litert may be installed
    assert fl.available() is False
    img = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(LandmarkBackendMissingError, match="make landmarks-install"):
        fl.detect_landmarks(img)
    with pytest.raises(ImportError, match="not installed"):
        fl.LandmarkTracker().update(img)
    # a mediapipe release without the model files (>= 0.10.15)
    monkeypatch.setattr(fl, "_mediapipe_root", lambda: tmp_path)
    fl._solution.cache_clear()
    assert fl.available() is False
    with pytest.raises(LandmarkBackendMissingError, match=r"only mediapipe 0\.10\.14"):
        fl.detect_landmarks(img)


_MESH_IMPORTS = """
import importlib.metadata, json, sys
import numpy as np
from facedyn.tracking import landmarks as fl
fl.detect_landmarks(np.full((96, 96, 3), 128, np.uint8))  # builds and runs the face mesh
before = sorted(m for m in ("matplotlib", "mediapipe.python.solutions") if m in sys.modules)
import mediapipe
print(json.dumps({
    "before": before,
    "version": mediapipe.__version__ == importlib.metadata.version("mediapipe"),
    "graph": mediapipe.solutions.face_mesh._BINARYPB_FILE_PATH == fl._solution()[1],
}))
"""


def test_the_face_mesh_runs_without_mediapipe_top_level():
    """The mediapipe face mesh runs without mediapipe's __init__, which imports every
    solution and matplotlib.pyplot (0.75 s of each tracking process's start-up); mediapipe's
    top level is all there when used afterwards, and names the graph facedyn runs."""
    if not fl._mediapipe_ready():
        pytest.skip("the mediapipe engine is not installed")
    env = {**os.environ, "FACEDYN_LANDMARKS_ENGINE": "mediapipe"}
    proc = subprocess.run(
        [sys.executable, "-c", _MESH_IMPORTS], capture_output=True, text=True, env=env
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got == {"before": [], "version": True, "graph": True}, got


# ------------------------------------------------------------------------ the detector
@pytest.fixture(scope="module")
def backend():
    # whichever engine is installed (mediapipe on CPython <= 3.12, litert on 3.13 and later)
    if not fl.available():
        pytest.skip(f"no facial-landmark engine is installed: {fl.install_hint()}")
    return fl


@pytest.fixture(scope="module")
def astronaut():
    from skimage import data

    return data.astronaut()


def test_astronaut_face_anatomy(backend, astronaut):
    lm = backend.detect_landmarks(astronaut)
    assert lm is not None and lm.detected
    assert lm.score > 0.8
    assert lm.mesh.shape == (478, 2)
    np.testing.assert_array_equal(lm.points, lm.mesh[fl.MESH_TO_68])
    x, y, w, h = lm.box
    assert 0 <= x and 0 <= y and x + w <= 512 and y + h <= 512
    p = lm.points
    brows = p[17:27, 1].mean()
    eyes = p[36:48, 1].mean()
    assert brows < eyes < p[fl.NOSE_TIP, 1] < p[48:60, 1].mean() < p[fl.CHIN, 1]
    assert (
        p[36:42, 0].mean() < p[27:36, 0].mean() < p[42:48, 0].mean()
    )  # subject's right on the left
    assert p[48, 0] < p[54, 0] and p[60, 0] < p[64, 0]
    size = fl.face_size(lm)
    assert 30 < size.interocular < 60  # the face is ~100 px tall in the 512x512 photograph
    assert 1.5 < size.height / size.interocular < 2.5
    assert fl.inner_lip_opening(lm) < fl.outer_lip_opening(lm)
    poly = fl.lower_face_polygon(lm)
    path = MplPath(poly)
    assert path.contains_points(p[[*fl.GROUPS["outer_lip"], fl.NOSE_TIP]]).all()
    assert not path.contains_points(p[36:48]).any()


def test_detect_is_deterministic_and_accepts_gray(backend, astronaut):
    a, b = backend.detect_landmarks(astronaut), backend.detect_landmarks(astronaut)
    np.testing.assert_array_equal(a.points, b.points)
    g = backend.detect_landmarks(cv2.cvtColor(astronaut, cv2.COLOR_RGB2GRAY))
    assert g is not None
    assert (
        np.sqrt(np.mean(np.sum((g.points - a.points) ** 2, 1))) < 0.1 * fl.face_size(a).interocular
    )


def test_no_face_and_bad_images(backend, rng):
    assert backend.detect_landmarks(np.full((240, 320, 3), 128, np.uint8)) is None
    assert backend.detect_landmarks(rng.integers(0, 256, (240, 320, 3), dtype=np.uint8)) is None
    for bad, match in [
        (np.zeros((64, 64, 3), np.float32), "uint8"),
        (np.zeros((64, 64, 4), np.uint8), r"\(height, width, 3\)"),
        (np.zeros((8, 8, 3), np.uint8), "too small"),
    ]:
        with pytest.raises(LandmarkInputError, match=match):
            backend.detect_landmarks(bad)


def _warp(image: np.ndarray, m: np.ndarray) -> np.ndarray:
    return cv2.warpAffine(image, m, image.shape[1::-1], borderMode=cv2.BORDER_REPLICATE)


def test_registration_into_a_moved_and_zoomed_copy(backend, astronaut, rng):
    """The map between two frames' landmarks carries lower-face points to their true place."""
    l0 = backend.detect_landmarks(astronaut)
    poly = fl.lower_face_polygon(l0, margin=-0.1)
    pts = rng.uniform(poly.min(0), poly.max(0), (3000, 2))
    pts = pts[MplPath(poly).contains_points(pts)][:300]
    iod = fl.face_size(l0).interocular
    for scale, degrees, shift in ((0.8, 8.0, (20.0, -10.0)), (1.3, -5.0, (-60.0, -40.0))):
        m = cv2.getRotationMatrix2D((256, 256), degrees, scale)
        m[:, 2] += shift
        l1 = backend.detect_landmarks(_warp(astronaut, m))
        err = np.linalg.norm(
            fl.piecewise_affine_map(l0, l1)(pts) - (pts @ m[:2, :2].T + m[:, 2]), axis=1
        )
        # measured 0.65 px median, 1.3-1.7 px p95 in source pixels (inter-ocular 44 px)
        assert np.median(err / scale) < 0.05 * iod
        assert np.percentile(err / scale, 95) < 0.1 * iod


def test_small_faces_are_found_in_windows_and_followed(backend, astronaut):
    m = cv2.getRotationMatrix2D((256, 256), 0.0, 0.4)  # face ~42 px tall in 512 px: 8 %
    small = _warp(astronaut, m)
    lm = backend.detect_landmarks(small)
    assert lm is not None
    iod = fl.face_size(backend.detect_landmarks(astronaut)).interocular
    assert fl.face_size(lm).interocular == pytest.approx(0.4 * iod, rel=0.1)
    frames = [np.roll(small, (2 * k, 3 * k), axis=(0, 1)) for k in range(6)]
    with backend.LandmarkTracker() as tracker:
        out = [tracker.update(f) for f in frames]
    assert all(o is not None for o in out)
    nose = np.array([o.points[fl.NOSE_TIP] - (3 * k, 2 * k) for k, o in enumerate(out)])
    assert np.ptp(nose, axis=0).max() < 0.1 * 0.4 * iod


@pytest.fixture(scope="module")
def demo_clip(tmp_path_factory):
    from facedyn.data import demo

    clip = demo.make_demo(tmp_path_factory.mktemp("demo"), seed=0, seconds=4.0)
    return clip, demo.load_truth(clip.truth)


def test_demo_clip_lip_opening_follows_the_true_mouth(backend, demo_clip):
    from facedyn.data import demo
    from facedyn.io.media import iter_frames

    clip, truth = demo_clip
    lms = list(backend.track_landmarks(iter_frames(clip.video)))
    assert all(lm is not None for lm in lms)
    assert lms[0].detected and sum(lm.detected for lm in lms) <= 3
    c = demo._lip_curves(np.array([0.3, 0.5, 0.7]))
    up = np.column_stack([c["x"], c["upper_inner"]])
    lo = np.column_stack([c["x"], c["lower_inner"]])
    tr = demo.project_points(truth, np.vstack([up, lo]))
    true_open = np.linalg.norm(tr[:, 3:] - tr[:, :3], axis=2).mean(1)
    opening = np.array([fl.inner_lip_opening(lm) for lm in lms])
    # measured r = 0.978 on 10 s of this clip (bench/landmarks.py)
    assert np.corrcoef(opening, true_open)[0, 1] > 0.9
    slope = np.polyfit(true_open, opening, 1)[0]
    assert 0.6 < slope < 1.6
    # the nose tip moves < 2 px in the demo (upper_lip_raise); its landmark stays within 5 px
    nose = np.array([lm.points[fl.NOSE_TIP] for lm in lms])
    assert np.abs(nose - nose.mean(0)).max() < 5.0


def test_demo_clip_registration_follows_the_true_mesh(backend, demo_clip):
    """Frame 0 points mapped into frame t by the landmark maps, against the true motion."""
    from facedyn.data import demo
    from facedyn.io.media import iter_frames

    clip, truth = demo_clip
    frames = list(itertools.islice(iter_frames(clip.video), 0, None, 6))
    lms = [backend.detect_landmarks(f) for f in frames]
    poly = fl.lower_face_polygon(lms[0], margin=-0.1)
    v0 = truth.vertices[0]
    inside = MplPath(poly).contains_points(v0) & ~truth.border
    true = demo.project_points(truth, v0[inside])[::6]
    err = np.concatenate(
        [
            np.linalg.norm(fl.piecewise_affine_map(lms[0], lm)(v0[inside]) - t, axis=1)
            for lm, t in zip(lms, true, strict=True)
        ]
    )
    still = np.concatenate([np.linalg.norm(v0[inside] - t, axis=1) for t in true])
    # measured (10 s clip, every 5th frame): p95 4.3 px against 13.4 px for no map
    assert np.percentile(err, 95) < 0.5 * np.percentile(still, 95)
    assert np.median(err) < 3.0


# ------------------------------------------------------------------------ real videos
TALKING = {
    # file: frames to leave out (jump cuts near 67 and 432)
    "anchor_de_20s.mp4": (),
    "kitchen_vertical_20s.mp4": (*range(62, 73), *range(427, 438)),
    "hdtf_katiehill_8s.mp4": (),
}


@pytest.fixture(scope="module")
def talking_dir():
    # as tests/conftest.py finds ../shared (imported by name, "conftest" may be another one)
    shared = Path(os.environ.get("FACEDYN_SHARED", Path(__file__).resolve().parents[2] / "shared"))
    d = shared / "data" / "talking"
    if not d.is_dir():
        pytest.skip(f"real talking videos not found at {d}")
    return d


#: {video path: the landmarks of its every frame}, tracked once for this module's tests.
_TRACKED: dict[str, list] = {}


def _tracked_landmarks(backend, path: Path) -> list:
    from facedyn.io.media import iter_frames

    if str(path) not in _TRACKED:
        _TRACKED[str(path)] = list(backend.track_landmarks(iter_frames(path)))
    return _TRACKED[str(path)]


@pytest.mark.data
@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(TALKING))
def test_real_videos_face_found_and_lip_range(backend, talking_dir, name):
    lms = _tracked_landmarks(backend, talking_dir / name)
    keep = np.setdiff1d(np.arange(len(lms)), TALKING[name])
    found = np.array([lms[i] is not None for i in keep])
    assert found.mean() >= 0.95, f"{name}: face on {found.mean():.1%} of frames"
    rel = np.array(
        [fl.inner_lip_opening(lm) / fl.face_size(lm).interocular for lm in lms if lm is not None]
    )
    # measured p5 0.001-0.003, p95 0.10-0.29 on the three videos
    assert 0.0 <= np.percentile(rel, 5) < 0.05
    assert 0.05 < np.percentile(rel, 95) < 0.6
    assert rel.max() < 1.0


@pytest.mark.data
@pytest.mark.slow
def test_kitchen_tracker_follows_the_jump_cuts(backend, talking_dir):
    """On the frames right after the cuts the tracked landmarks agree with a fresh detection.

    At the cut before frame 432 the face jumps by 0.29 inter-ocular distances (measured with
    detect_landmarks); the tracker must follow it, not stay behind.
    """
    from facedyn.io.media import iter_frames

    path = talking_dir / "kitchen_vertical_20s.mp4"
    # the tracker's landmarks of every frame (it only looks back: a frame's landmarks are the
    # same whether the run stops there or goes on), shared with the test above
    lms = _tracked_landmarks(backend, path)
    cut = (67, 68, 432, 433)
    frames = {i: f for i, f in enumerate(iter_frames(path, 0, cut[-1] + 1)) if i in cut}
    for i in cut:
        lm = lms[i]
        ref = backend.detect_landmarks(frames[i])
        iod = fl.face_size(ref).interocular
        off = np.sqrt(np.mean(np.sum((lm.points - ref.points) ** 2, 1))) / iod
        # measured 0.04-0.045; on ordinary frames track and detect differ by 0.03-0.05
        assert off < 0.08, f"frame {i}: {off:.3f} IOD from a fresh detection"
        if i == 432:
            step = np.sqrt(np.mean(np.sum((lm.points - lms[i - 1].points) ** 2, 1))) / iod
            assert step > 0.2, f"frame 432 moved only {step:.3f} IOD"


@pytest.mark.data
def test_grid_clips_face_found(backend, grid_dir):
    from facedyn.io.media import iter_frames

    for path in sorted(grid_dir.glob("*.mpg"))[:3]:
        lms = list(backend.track_landmarks(iter_frames(path)))
        assert np.mean([lm is not None for lm in lms]) >= 0.95, path.name
        rel = [fl.inner_lip_opening(lm) / fl.face_size(lm).interocular for lm in lms if lm]
        assert 0.02 < np.percentile(rel, 95) < 0.6, path.name
