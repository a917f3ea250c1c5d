"""Tests of facedyn.data.demo: the synthetic clip's ground truth is what the video shows."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from facedyn.data._speech import synthesize_speech
from facedyn.data.demo import DemoTruth, load_truth, make_demo, project_points
from facedyn.errors import DemoError, PointOutsideMeshError
from facedyn.io.media import read_audio, read_video
from facedyn.render.texture import rasterize_mesh, warp_piecewise_affine

_CACHE: dict[tuple, tuple] = {}
PSNR_BOUND_DB = 30.0  # H.264 (crf 18) + one bilinear resampling of the decoded frame 0


def _clip(tmp_path_factory, seed: int, seconds: float, size: tuple[int, int]):
    key = (seed, seconds, size)
    if key not in _CACHE:
        d = tmp_path_factory.mktemp(f"demo_{seed}_{size[0]}")
        clip = make_demo(d, seed=seed, seconds=seconds, size=size)
        _CACHE[key] = (clip, load_truth(clip.truth))
    return _CACHE[key]


@pytest.fixture
def full(tmp_path_factory, seed):
    """Full-size 640x480 clip, 1.5 s at 60 fps."""
    return _clip(tmp_path_factory, seed, 1.5, (640, 480))


@pytest.fixture
def small(tmp_path_factory, seed):
    return _clip(tmp_path_factory, seed, 1.0, (320, 240))


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(float) - b.astype(float)) ** 2)
    return float(10 * np.log10(255.0**2 / mse))


def test_determinism(tmp_path, small, seed):
    clip, truth = small
    again = make_demo(tmp_path / "again", seed=seed, seconds=1.0, size=(320, 240))
    other = make_demo(tmp_path / "other", seed=seed + 1, seconds=1.0, size=(320, 240))
    t2, t3 = load_truth(again.truth), load_truth(other.truth)
    with np.load(clip.truth) as z1, np.load(again.truth) as z2:
        assert z1.files == z2.files
        for k in z1.files:
            np.testing.assert_array_equal(z1[k], z2[k], err_msg=k)
    assert clip.wav.read_bytes() == again.wav.read_bytes()
    assert clip.wav.read_bytes() != other.wav.read_bytes()
    assert not np.allclose(truth.vertices, t3.vertices)
    assert not np.allclose(truth.A_d, t3.A_d)
    assert t2.seed == seed and t3.seed == seed + 1


def test_truth_contract_decoded_video(full):
    """Warping decoded frame 0 by the true mesh reproduces decoded frame t inside the mesh."""
    clip, truth = full
    frames, info = read_video(clip.video)
    assert (info.width, info.height, info.n_frames) == (640, 480, truth.n_frames)
    assert info.fps == pytest.approx(60.0)
    disp = np.abs(truth.vertices - truth.rest).max(axis=(1, 2))
    ts = np.argsort(disp)[-3:]  # the three frames that move most
    assert disp[ts].min() > 5.0  # the check is about real motion
    for t in ts:
        warped = warp_piecewise_affine(
            frames[0], truth.vertices[0], truth.vertices[t], truth.triangles
        )
        r = rasterize_mesh(truth.vertices[t], truth.triangles, frames[0].shape)
        mask = np.zeros(frames[0].shape[:2], bool)
        lab = r.labels > 0
        mask[r.y0 : r.y0 + lab.shape[0], r.x0 : r.x0 + lab.shape[1]] = lab
        mask = cv2.erode(mask.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
        good = _psnr(warped[mask], frames[t][mask])
        static = _psnr(frames[0][mask], frames[t][mask])
        assert good >= PSNR_BOUND_DB, (t, good)
        assert good > static + 6.0, (t, good, static)  # the motion is real and it is this one


def test_vertices_follow_eq3_and_stay_valid(full):
    _, tr = full
    # rest frame, fixed border, stable dynamics, stochastic part smaller than deterministic
    np.testing.assert_array_equal(tr.vertices[0], tr.rest)
    np.testing.assert_array_equal(
        tr.vertices[:, tr.border],
        np.broadcast_to(tr.rest[tr.border], tr.vertices[:, tr.border].shape),
    )
    assert np.abs(np.linalg.eigvals(tr.A_d)).max() < 0.95
    assert np.abs(np.linalg.eigvals(tr.A_s)).max() < 0.95
    assert 0.0 < tr.variance_ratio < 0.5
    np.testing.assert_array_equal(tr.u[0], 0.0)
    # re-simulate eq. (3) from the stored matrices
    xd, xs = np.zeros(tr.A_d.shape[0]), np.zeros(tr.A_s.shape[0])
    y = np.empty_like(tr.y)
    for t in range(tr.n_frames):
        y[t] = tr.C_d @ xd + tr.C_s @ xs + tr.D_d @ tr.u[t] + tr.e[t]
        xd = tr.A_d @ xd + tr.B_d @ tr.u[t]
        xs = tr.A_s @ xs + tr.K_s @ tr.e[t]
    np.testing.assert_allclose(y, tr.y, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(tr.e, tr.v @ tr.D.T, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(tr.y, tr.y_d + tr.y_s, rtol=1e-12, atol=1e-12)
    # mesh = rest + basis-weighted soft-limited outputs; no triangle flips
    np.testing.assert_allclose(
        tr.vertices, tr.rest + np.einsum("tp,pkd->tkd", tr.shape_coef, tr.basis), atol=1e-9
    )
    assert np.all(tr.shape_coef >= tr.limits[:, 0]) and np.all(tr.shape_coef <= tr.limits[:, 1])
    small_y = (np.abs(tr.y) < 0.5 * np.abs(tr.limits).min(axis=1)) & ~tr.guarded[:, None]
    np.testing.assert_allclose(tr.shape_coef[small_y], tr.y[small_y])  # identity below knee
    p = tr.vertices[:, tr.triangles]  # (T, M, 3, 2)
    d1, d2 = p[:, :, 1] - p[:, :, 0], p[:, :, 2] - p[:, :, 0]
    area = d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0]
    assert np.all(area > 0)
    assert (area / area[0]).min() >= 0.15 - 1e-9
    assert (area / area[0]).min() == pytest.approx(tr.min_area_ratio)
    # the mouth opens with loudness, by up to ~15-20 px
    assert np.corrcoef(tr.y[:, 0], tr.u[:, 0])[0, 1] > 0.6
    assert 40 <= tr.rest.shape[0] <= 60 and tr.basis.shape == (8, tr.rest.shape[0], 2)


def test_project_points(full):
    _, tr = full
    out = project_points(tr, tr.rest)
    np.testing.assert_allclose(out, tr.vertices, atol=1e-9)
    cent = tr.rest[tr.triangles].mean(axis=1)
    np.testing.assert_allclose(
        project_points(tr, cent), tr.vertices[:, tr.triangles].mean(axis=2), atol=1e-9
    )
    far = np.array([[5.0, 5.0], *cent[:2]])
    with pytest.raises(PointOutsideMeshError, match=r"1 of 3 points lie outside"):
        project_points(tr, far)
    st = project_points(tr, far, outside="static")
    np.testing.assert_array_equal(st[:, 0], np.broadcast_to(far[0], st[:, 0].shape))
    assert np.isnan(project_points(tr, far, outside="nan")[:, 0]).all()
    with pytest.raises(DemoError, match=r"\(l, 2\)"):
        project_points(tr, np.zeros((3, 3)))


def test_face_detectable_and_trackable(full):
    """Haar finds the face on decoded frame 0; Shi-Tomasi finds >= 200 lower-face corners."""
    clip, tr = full
    frames, _ = read_video(clip.video, 0, 1)
    gray = cv2.cvtColor(frames[0], cv2.COLOR_RGB2GRAY)
    cascade = cv2.CascadeClassifier(cv2.data.haarcascades + "haarcascade_frontalface_default.xml")
    boxes = cascade.detectMultiScale(gray)
    assert len(boxes) >= 1
    x, y, w, h = max(boxes, key=lambda b: b[2] * b[3])
    assert 180 <= w <= 240
    np.testing.assert_allclose([x, y, w, h], tr.face_box, atol=12)
    mask = np.zeros_like(gray)
    mask[int(y + 0.55 * h) : y + h, x : x + w] = 255
    pts = cv2.goodFeaturesToTrack(gray, 2000, 0.01, 7, mask=mask)
    assert pts is not None and len(pts) >= 200


def test_audio_speech_like(full, seed):
    clip, tr = full
    back = read_audio(clip.wav)
    assert back.rate == tr.audio_rate == 44100
    assert back.samples.size == round(1.5 * 44100)
    sp = synthesize_speech(10.0, 44100, np.random.default_rng(seed))
    x = sp.samples
    assert x.dtype == np.float32 and np.abs(x).max() <= 1.0
    hop = 441  # 100 Hz envelope
    env = np.sqrt(np.convolve(x.astype(float) ** 2, np.ones(hop) / hop, "same")[::hop])
    spec = np.abs(np.fft.rfft((env - env.mean()) * np.hanning(env.size), 4096))
    f = np.fft.rfftfreq(4096, 1 / 100)
    band = (f > 0.5) & (f < 20)
    assert 3.0 <= f[band][np.argmax(spec[band])] <= 6.0
    f0 = sp.f0[sp.f0 > 0]
    assert 95 <= f0.min() and f0.max() <= 145
    assert 3.0 <= len(sp.syllable_onsets) / 10.0 <= 6.0


def test_bad_inputs(tmp_path):
    with pytest.raises(DemoError, match="even"):
        make_demo(tmp_path, size=(641, 480), seconds=0.1)
    with pytest.raises(DemoError, match="at least one frame"):
        make_demo(tmp_path, seconds=0.0)
    with pytest.raises(DemoError, match="does not exist"):
        load_truth(tmp_path / "nope.npz")
    np.savez(tmp_path / "t.npz", vertices=np.zeros((2, 3, 2)))
    with pytest.raises(DemoError, match="lacks keys"):
        load_truth(tmp_path / "t.npz")
    assert not list(tmp_path.glob("demo.*"))
    assert DemoTruth.__dataclass_params__.frozen
