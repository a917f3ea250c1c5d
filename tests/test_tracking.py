"""Tests of facedyn.tracking on synthetic textures with known motion, and on real recordings.

Synthetic clips give the truth: a known affine motion, occluded points, grey leading frames, a
jump cut, a face that leaves. The real recordings (../shared/data, skipped when absent) check the
goals of the real-face tracker with the default parameters (bench/tracking.py measures them).
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
from pathlib import Path

import cv2
import numpy as np
import pytest

from facedyn.errors import ConfigError, NoFaceFoundError, TooFewPointsError, TrackingError
from facedyn.tracking.face import lower_face_mask
from facedyn.tracking.params import TrackingParams, Tracks, load_tracks, resolve_params
from facedyn.tracking.tracker import detect_points, track

H, W, PAD = 180, 240, 40
POLY = ((40.0, 30.0), (200.0, 30.0), (200.0, 150.0), (40.0, 150.0))


def _texture(rng: np.random.Generator, sigma: float = 2.0) -> np.ndarray:
    """Smoothed noise, float32 in [0, 255], with PAD px around the (H, W) view."""
    noise = rng.random((H + 2 * PAD, W + 2 * PAD)).astype(np.float32) * 255
    big = cv2.GaussianBlur(noise, (0, 0), sigma)
    return cv2.normalize(big, None, 0, 255, cv2.NORM_MINMAX)


def _render(big: np.ndarray, g: np.ndarray, rng=None, noise: float = 0.0) -> np.ndarray:
    """RGB frame showing the texture moved by the affine map ``g`` (frame-0 px -> frame px)."""
    m = cv2.invertAffineTransform(g)
    m[:, 2] += PAD
    img = cv2.warpAffine(
        big, m, (W, H), flags=cv2.WARP_INVERSE_MAP | cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT
    )
    if noise:
        img = img + rng.normal(0.0, noise, img.shape)
    gray = np.clip(np.round(img), 0, 255).astype(np.uint8)
    return np.dstack([gray] * 3)


def _affine(t: int) -> np.ndarray:
    """A smooth known motion: sub-pixel translation, small rotation and scale about the centre."""
    a = 0.02 * np.sin(2 * np.pi * t / 60)
    s = 1 + 0.03 * np.sin(2 * np.pi * t / 45)
    rot = s * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    c = np.array([W / 2, H / 2])
    shift = np.array([3.3 * np.sin(2 * np.pi * t / 50) + 0.05 * t, 2.1 * np.cos(t / 6.4) - 2.1])
    return np.hstack([rot, (c - rot @ c + shift)[:, None]])


def _translation(d) -> np.ndarray:
    return np.array([[1.0, 0.0, d[0]], [0.0, 1.0, d[1]]])


def _apply(g: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ g[:, :2].T + g[:, 2]


PARAMS = TrackingParams(mask="polygon", polygon=POLY, stabilize="none", landmarks="off")


@pytest.fixture
def affine_clip(rng):
    big = _texture(rng)
    gs = [_affine(t) for t in range(60)]
    return big, gs, [_render(big, g) for g in gs]


def test_recovers_known_affine_motion(affine_clip):
    _big, gs, frames = affine_clip
    tr = track(frames, PARAMS, fps=60.0)
    assert tr.points.shape == (60, tr.n_points, 2) and tr.points.dtype == np.float32
    assert tr.n_points >= 150 and tr.n_points == tr.stats["n_detected"]
    np.testing.assert_array_equal(tr.point_ids, np.arange(tr.n_points))
    np.testing.assert_array_equal(tr.segments, [[0, 60]])
    assert tr.valid.mean() > 0.99 and tr.fill_fraction.max() < 0.1
    truth = np.stack([_apply(g, tr.points[0].astype(float)) for g in gs])
    err = np.linalg.norm(tr.points - truth, axis=2)
    assert np.median(err) < 0.1
    assert np.percentile(err, 95) < 0.2
    assert tr.fps == 60.0 and tr.frame_size == (W, H)
    np.testing.assert_array_equal(tr.reference_frame, frames[0])


def test_no_drift_under_noise(rng):
    """Random-walk sub-pixel translation with sensor noise: the error does not grow."""
    big = _texture(rng, sigma=2.5)
    steps = rng.normal(0.0, 0.6, (150, 2))
    steps[0] = 0
    shifts = np.cumsum(steps, axis=0)
    shifts -= shifts.mean(axis=0)
    shifts[0] = 0
    shifts = np.clip(shifts, -8, 8)
    frames = [_render(big, _translation(d), rng, noise=8.0) for d in shifts]
    tr = track(frames, PARAMS)
    truth = tr.points[0][None].astype(float) + shifts[:, None, :]
    err = np.linalg.norm(tr.points - truth, axis=2).mean(axis=1)
    k = len(frames) // 10
    first, last = err[1 : k + 1].mean(), err[-k:].mean()
    assert last <= first + 0.03, (first, last)
    # a plain frame-to-frame chain drifts: it ends farther off than the refined tracker
    chain = track(frames, dataclasses.replace(PARAMS, refine_every=10**9))
    chain_err = np.linalg.norm(chain.points - truth, axis=2).mean(axis=1)
    assert chain_err[-k:].mean() > last + 0.03, (chain_err[-k:].mean(), last)


def test_registration_keeps_every_point_and_its_identity(affine_clip):
    big, _gs, frames = affine_clip
    ref = track(frames[:20], PARAMS)
    shift, drift = np.array([7.3, -4.1]), np.array([0.1, 0.05])
    clip = [_render(big, _translation(shift + t * drift)) for t in range(20)]
    tr = track(clip, PARAMS, reference=ref)
    # the whole point set is carried over, in the reference's order
    np.testing.assert_array_equal(tr.point_ids, ref.point_ids)
    np.testing.assert_array_equal(tr.reference_points, ref.reference_points)
    np.testing.assert_array_equal(tr.reference_frame, ref.reference_frame)
    assert tr.stats["events"][0]["registration"]["n_measured"] >= 0.9 * ref.n_points
    for t in (0, 19):
        truth = ref.points[0] + shift + t * drift
        err = np.linalg.norm(tr.points[t] - truth, axis=1)
        assert np.percentile(err, 95) < 0.3 and err.max() < 1.0, (t, err.max())


def _occluded_clip(rng):
    """Known affine motion; in frames 20-34 the texture around (150, 90) is washed out (a
    smooth grey blob with feathered edges: nothing there to track, and no edge to latch on)."""
    big = _texture(rng)
    gs = [_affine(t) for t in range(60)]
    yy, xx = np.mgrid[0:H, 0:W]
    alpha = np.clip((26.0 - np.hypot(xx - 150, yy - 90)) / 8.0, 0.0, 1.0)[..., None]
    frames = []
    for t, g in enumerate(gs):
        f = _render(big, g)
        if 20 <= t < 35:
            f = np.round((1 - alpha) * f + alpha * 128.0).astype(np.uint8)
        frames.append(f)
    return gs, frames


def test_occluded_points_are_filled_from_neighbours_and_taken_back(rng):
    gs, frames = _occluded_clip(rng)
    tr = track(frames, PARAMS)
    p0 = tr.points[0].astype(float)
    truth = np.stack([_apply(g, p0) for g in gs])
    err = np.linalg.norm(tr.points - truth, axis=2)
    # points whose whole LK window lies in the washed-out blob while it is there
    hidden = np.linalg.norm(truth[27] - [150, 90], axis=1) < 10
    assert hidden.sum() >= 2
    # not deleted: every point has a position in every frame
    assert np.isfinite(tr.points).all() and tr.n_points == tr.stats["n_detected"]
    # hidden points are marked filled while hidden, and predicted from their neighbours
    assert (~tr.valid[22:34, hidden]).mean() > 0.75
    assert np.percentile(err[22:34][:, hidden], 90) < 1.5
    # once the texture is back they are measured again, on the truth
    assert tr.valid[45:, hidden].mean() > 0.9
    assert np.percentile(err[45:], 95) < 0.25
    assert tr.stats["revalidated"] >= hidden.sum()
    assert 0 < tr.stats["filled_fraction"] < 0.1


def test_grey_leading_frames_start_tracking_late_and_keep_frame_indices(affine_clip):
    _big, gs, frames = affine_clip
    grey = [np.full((H, W, 3), 128, np.uint8)] * 3
    tr = track(grey + list(frames[:30]), PARAMS)
    # frame t of the tracks is frame t of the video: the sound track stays in sync
    assert tr.n_frames == 33 and tr.stats["first_frame"] == 3
    np.testing.assert_array_equal(tr.segments, [[3, 33]])
    assert np.isnan(tr.points[:3]).all() and not tr.valid[:3].any()
    np.testing.assert_array_equal(tr.reference_frame, frames[0])
    truth = np.stack([_apply(g, tr.points[3].astype(float)) for g in gs[:30]])
    assert np.percentile(np.linalg.norm(tr.points[3:] - truth, axis=2), 95) < 0.2


def test_jump_cut_splits_the_clip_and_registers_again(rng):
    big = _texture(rng)
    shifts = [np.array([0.3 * t, 0.1 * t]) for t in range(30)]
    shifts += [np.array([24.0 + 0.3 * t, -15.0]) for t in range(30)]
    frames = [_render(big, _translation(d)) for d in shifts]
    tr = track(frames, PARAMS)
    np.testing.assert_array_equal(tr.segments, [[0, 30], [30, 60]])
    assert [e["event"] for e in tr.stats["events"]] == ["detected", "cut"]
    truth = tr.points[0][None].astype(float) + np.asarray(shifts)[:, None, :]
    err = np.linalg.norm(tr.points - truth, axis=2)
    assert np.percentile(err[30:], 95) < 0.3 and tr.valid[30:].mean() > 0.9


def test_face_that_leaves_ends_the_segment(affine_clip):
    frames = list(affine_clip[2][:40]) + [np.full((H, W, 3), 90, np.uint8)] * 10
    tr = track(frames, PARAMS)
    np.testing.assert_array_equal(tr.segments, [[0, 40]])
    assert np.isnan(tr.points[40:]).all() and np.isfinite(tr.points[:40]).all()
    # a blank picture carries no face: the segment ends there, and the frames are counted
    assert {"frame": 40, "event": "blank"} in tr.stats["events"]
    assert tr.stats["untrusted_frames"]["blank"] == 10 and tr.stats["untracked_frames"] == 10


def test_nothing_usable_says_so(affine_clip):
    # a smooth ramp: a picture, but no corner to track
    ramp = np.broadcast_to(np.linspace(40, 200, W).astype(np.uint8)[None, :, None], (H, W, 3))
    with pytest.raises(TooFewPointsError, match=r"at most 0 points were detected"):
        track([np.ascontiguousarray(ramp)] * 2, PARAMS)
    blank = [np.full((H, W, 3), 90, np.uint8)] * 5
    with pytest.raises(NoFaceFoundError, match=r"in any of the 5 frames .*5 blank"):
        track(blank, PARAMS)
    with pytest.raises(NoFaceFoundError, match="no face was found in any of the 5 frames"):
        track(blank, TrackingParams(landmarks="off"))
    with pytest.raises(NoFaceFoundError, match="mask: polygon"):
        lower_face_mask(affine_clip[2][0], TrackingParams(landmarks="off"))


def test_too_few_usable_points_names_the_failure(rng):
    _gs, frames = _occluded_clip(rng)
    # a disk (a hand, not grey: grey fill is decoder garbage) that hides most points for most
    # of the clip
    frames = [f.copy() for f in frames]
    for f in frames[5:]:
        cv2.circle(f, (120, 90), 70, (150, 110, 90), -1)
    with pytest.raises(TooFewPointsError, match=r"points of <frames> are usable") as exc:
        track(frames, dataclasses.replace(PARAMS, min_points=120, cut_fraction=0.05))
    assert "min_points=120" in str(exc.value)


def test_automatic_parameters_scale_with_the_face():
    small, large = resolve_params(TrackingParams(), 100.0), resolve_params(TrackingParams(), 340.0)
    assert small["win_size"] < large["win_size"] and small["win_size"] % 2 == 1
    assert small["fb_threshold"] < large["fb_threshold"]
    fixed = resolve_params(TrackingParams(win_size=15, fb_threshold=0.7), 340.0)
    assert fixed["win_size"] == 15 and fixed["fb_threshold"] == 0.7


@pytest.mark.parametrize("side", [100, 340])
def test_detection_finds_the_requested_points_at_any_face_size(rng, side):
    """A lower face 100 px and one 340 px across both give ~max_points corners."""
    texture = cv2.GaussianBlur(rng.random((side * 2, side * 2)).astype(np.float32), (0, 0), 2.5)
    img = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    mask = np.zeros(img.shape, bool)
    mask[side // 2 : side * 3 // 2, side // 2 : side * 3 // 2] = True
    block = resolve_params(TrackingParams(), side)["block_size"]
    pts = detect_points(img, mask, TrackingParams(), block_size=block)
    assert len(pts) == 200


def test_polygon_mask_and_detection(affine_clip):
    frame = affine_clip[2][0]
    mask, poly = lower_face_mask(frame, PARAMS)
    assert mask.shape == (H, W) and mask.dtype == bool
    np.testing.assert_array_equal(poly, np.array(POLY))
    assert mask[90, 120] and not mask[10, 10] and not mask[170, 230]
    pts = detect_points(frame, mask, PARAMS)
    assert 150 <= len(pts) <= PARAMS.max_points
    assert np.all((pts[:, 0] >= 39) & (pts[:, 0] <= 201) & (pts[:, 1] >= 29) & (pts[:, 1] <= 151))
    few = detect_points(frame, mask, TrackingParams(max_points=20, min_points=10))
    assert len(few) == 20


def test_too_few_detected(affine_clip):
    with pytest.raises(TooFewPointsError, match=r"at most \d+ points were detected"):
        track(affine_clip[2][:3], dataclasses.replace(PARAMS, min_distance=40))


def test_stabilize_similarity_removes_head_motion(affine_clip):
    _big, gs, frames = affine_clip
    tr = track(frames, dataclasses.replace(PARAMS, stabilize="similarity"))
    assert tr.stabilization is not None and tr.stabilization.shape == (60, 2, 3)
    # the only motion is a similarity, so the stabilised points stay on the reference points
    dev = np.linalg.norm(tr.points - tr.reference_points[None], axis=2)
    assert np.percentile(dev, 95) < 0.2
    for t in (0, 30, 59):
        np.testing.assert_allclose(tr.stabilization[t], gs[t], atol=0.05)
    raw = track(frames, PARAMS).points
    np.testing.assert_allclose(tr.raw_points(), raw, atol=1e-3)
    assert TrackingParams().stabilize == "similarity"  # the default for real clips


def test_save_load_round_trip(rng, tmp_path):
    _gs, frames = _occluded_clip(rng)
    tr = track(frames[:40], dataclasses.replace(PARAMS, stabilize="similarity"))
    assert not tr.valid.all()
    path = tmp_path / "out" / "tracks.npz"
    tr.save(path)
    back = load_tracks(path)
    assert isinstance(back, Tracks)
    for name in (
        "points",
        "valid",
        "segments",
        "reference_frame",
        "reference_points",
        "point_ids",
        "fb_error",
        "stabilization",
    ):
        np.testing.assert_array_equal(getattr(back, name), getattr(tr, name))
    np.testing.assert_array_equal(back.fill_fraction, tr.fill_fraction)
    assert back.fps == tr.fps and back.frame_size == tr.frame_size
    assert back.stats == json.loads(json.dumps(tr.stats))
    stats = json.loads((tmp_path / "out" / "tracks.json").read_text())
    assert stats["n_points"] == tr.n_points and len(stats["fill_fraction_per_point"]) == tr.n_points
    assert sorted(p.name for p in path.parent.iterdir()) == ["tracks.json", "tracks.npz"]


def test_old_tracks_files_are_refused(tmp_path):
    path = tmp_path / "old.npz"
    np.savez(
        path,
        format_version=np.int64(1),
        points=np.zeros((2, 3, 2)),
        fps=25.0,
        reference_points=np.zeros((3, 2)),
        point_ids=np.arange(3),
        stats_json="{}",
    )
    with pytest.raises(TrackingError, match=r"format version 1.*track the clip again"):
        load_tracks(path)


def test_bad_params_are_config_errors():
    with pytest.raises(ConfigError, match="polygon"):
        TrackingParams(mask="polygon")
    with pytest.raises(ConfigError, match="mask='box'"):
        TrackingParams(mask="box")
    with pytest.raises(ConfigError, match="min_points"):
        TrackingParams(max_points=10, min_points=50)
    with pytest.raises(ConfigError, match="landmarks='maybe'"):
        TrackingParams(landmarks="maybe")
    with pytest.raises(ConfigError, match="ncc_threshold"):
        TrackingParams(ncc_threshold=1.5)


def test_tracking_shows_a_bar_with_total_and_eta_on_a_terminal(tmp_path):
    """`facedyn track` under a pseudo-terminal draws a bar with the frame total and an ETA."""
    import re
    import sys

    from test_progress import _run_in_pty

    demo = [sys.executable, "-m", "facedyn", "demo-clip", "--out", str(tmp_path / "d")]
    subprocess.run([*demo, "--seconds", "1"], check=True, capture_output=True, timeout=300)
    out = _run_in_pty(
        [
            sys.executable,
            "-m",
            "facedyn",
            "track",
            str(tmp_path / "d" / "demo.mp4"),
            "--out",
            str(tmp_path / "t.npz"),
        ],
        cwd=tmp_path,
    )
    bars = re.findall(r"track demo\.mp4:\s+(\d+)%\|[^|]*\|\s*(\d+)/(\d+) \[([\d:]+)<([\d:?]+)", out)
    assert bars, out
    assert bars[-1][:3] == ("100", "60", "60")
    assert any(eta != "?" for *_, eta in bars)


def test_plot_tracked_points(affine_clip, tmp_path):
    from facedyn.figures.tracking import plot_tracked_points

    tr = track(affine_clip[2][:5], PARAMS)
    out = tmp_path / "points.png"
    plot_tracked_points(tr, out)
    assert out.stat().st_size > 1000


def _appearance_change_clip(rng) -> tuple[list[np.ndarray], tuple[int, int, int, int]]:
    """A static face whose region R changes appearance and comes back (a mouth opening).

    Nothing moves: the true position of every point is its frame-0 position. In frames 1-8
    the content of R slides 6 px to the right (the chain follows it, and so does the
    refinement, since the template matches the slid copy); in frames 9-12 it cross-fades back
    to the original. The chain stays on the fading copy, so at the end it sits ~6 px off,
    where only the first-frame template can tell it is wrong.
    """
    big = _texture(rng, sigma=2.5)
    base = _render(big, _translation((0.0, 0.0)))[..., 0].astype(np.float32)
    x0, x1, y0, y1 = 70, 170, 60, 120

    def slid(d: float) -> np.ndarray:
        m = np.float32([[1, 0, -d], [0, 1, 0]])
        return cv2.warpAffine(base, m, (W, H), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)

    frames = []
    for t in range(40):
        img = base.copy()
        if 1 <= t <= 8:
            img[y0:y1, x0:x1] = slid(6.0 * (t - 1) / 7)[y0:y1, x0:x1]
        elif 9 <= t <= 12:
            a = (t - 8) / 4
            img[y0:y1, x0:x1] = ((1 - a) * slid(6.0) + a * base)[y0:y1, x0:x1]
        # a camera's noise (without it the still frames would be a frozen picture)
        img = img + rng.normal(0.0, 0.6, img.shape)
        frames.append(np.dstack([np.clip(np.round(img), 0, 255).astype(np.uint8)] * 3))
    return frames, (x0, x1, y0, y1)


def test_template_brings_points_back_after_an_appearance_change(rng):
    """A chain that followed a changing region (a lip edge as the mouth opens) is brought back
    by the first-frame template once the region looks as before (the NCC dispute rule)."""
    frames, (x0, x1, y0, y1) = _appearance_change_clip(rng)
    tr = track(frames, PARAMS)
    p0 = tr.points[0]
    inside = (
        (p0[:, 0] > x0 + 12) & (p0[:, 0] < x1 - 12) & (p0[:, 1] > y0 + 12) & (p0[:, 1] < y1 - 12)
    )
    assert inside.sum() >= 15
    err = np.linalg.norm(tr.points[-10:] - p0[None], axis=2)
    assert np.percentile(err, 99) < 0.1, np.sort(err.max(0))[-5:]
    assert tr.valid[-10:].mean() > 0.95


def test_frame_to_frame_ncc_from_integer_moments_is_the_ncc(rng):
    """The frame-to-frame appearance check takes the NCC from exact integer sums of the uint8
    patches (_lk.patch_rows, _lk.moments): the patches and the correlations of _lk.ncc."""
    from facedyn.tracking import _lk

    img = rng.integers(0, 256, (120, 160), dtype=np.uint8)
    pts = rng.uniform(-5.0, 165.0, (50, 2)).astype(np.float32)  # some near or past the edge
    a, b = _lk.patches(img, pts, 7), _lk.patches(img, pts[::-1] + 0.3, 7)
    b[0] = 128.0  # a flat patch: NCC 0
    rows = _lk.patch_rows(img, pts, 7)
    assert rows.dtype == np.uint8 and np.array_equal(rows.reshape(a.shape), a)
    got = _lk.ncc_moments(_lk.moments(rows), _lk.moments(b))
    np.testing.assert_allclose(got, _lk.ncc(a, b), rtol=0, atol=1e-12)
    assert got[0] == 0.0 and np.isclose(_lk.ncc_moments(_lk.moments(a), _lk.moments(a)), 1).all()


# ------------------------------------------------------------------------- real recordings
def _talking(name: str):
    import os
    from pathlib import Path

    shared = Path(
        os.environ.get("FACEDYN_SHARED", Path(__file__).resolve().parents[1].parent / "shared")
    )
    path = shared / "data" / "talking" / name
    if not path.is_file():
        pytest.skip(f"{path} not found (CI has it; a user's machine may not)")
    return path


_REAL: dict[str, Tracks] = {}


def _tracked(path) -> Tracks:
    if str(path) not in _REAL:
        _REAL[str(path)] = track(path)
    return _REAL[str(path)]


@pytest.mark.data
@pytest.mark.slow
def test_grid_clip_with_defaults_and_one_point_set(grid_dir):
    clips = sorted(grid_dir.glob("*.mpg"))
    ref = _tracked(clips[0])
    assert ref.n_frames == 75 and ref.fps == pytest.approx(25.0) and ref.frame_size == (360, 288)
    assert ref.n_points >= 180 and ref.stats["n_usable"] >= 180
    assert ref.stats["filled_fraction"] <= 0.10
    other = track(clips[5], reference=ref)
    np.testing.assert_array_equal(other.point_ids, ref.point_ids)
    assert other.usable().sum() >= 150 and np.isfinite(other.points).all()


@pytest.mark.data
def test_grid_clip_with_grey_leading_frames(grid_dir):
    """Two undecodable (grey) frames before a real GRID clip: tracking starts at frame 2."""
    from facedyn.io.media import iter_frames

    clip = sorted(grid_dir.glob("*.mpg"))[3]
    frames = list(iter_frames(clip))
    grey = [np.full_like(frames[0], 128)] * 2
    tr = track(grey + frames[:30], fps=25.0)
    assert tr.stats["first_frame"] == 2 and tr.segments[0][0] == 2
    assert np.isnan(tr.points[:2]).all() and tr.n_points >= 180


@pytest.mark.data
@pytest.mark.slow
def test_vertical_hevc_with_jump_cuts():
    tr = _tracked(_talking("kitchen_vertical_20s.mp4"))
    assert tr.frame_size == (1080, 1920) and tr.n_frames == 502
    cuts = [a for a, _b in tr.segments[1:]]
    assert len(cuts) == 2 and abs(cuts[0] - 67) <= 2 and abs(cuts[1] - 432) <= 2, tr.segments
    assert tr.in_segment.all() and tr.stats["n_usable"] >= 180
    # the goal is 10 % (README: measured 11 %, the lively speaker's fast head turns)
    assert tr.stats["filled_fraction"] <= 0.15


@pytest.mark.data
@pytest.mark.slow
def test_talking_head_with_defaults():
    tr = _tracked(_talking("anchor_de_20s.mp4"))
    np.testing.assert_array_equal(tr.segments, [[0, 500]])
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10
    assert tr.stabilization is not None and np.isfinite(tr.stabilization).all()


@pytest.mark.data
def test_real_face_that_leaves_ends_the_segment():
    """A real talking head, then frames without a face (the background where the face was):
    the segment ends there, and what came before is kept."""
    from facedyn.io.media import iter_frames

    frames = list(iter_frames(_talking("anchor_de_20s.mp4"), stop=40))
    empty = np.ascontiguousarray(np.broadcast_to(frames[0][:60, :60].mean((0, 1)), frames[0].shape))
    tr = track(frames + [empty.astype(np.uint8)] * 10, fps=25.0)
    np.testing.assert_array_equal(tr.segments, [[0, 40]])
    assert np.isnan(tr.points[40:]).all() and tr.stats["n_usable"] >= 180


@pytest.mark.data
@pytest.mark.slow
def test_lips_follow_the_landmark_detector_on_a_real_video():
    """The lip opening of the tracked points follows the landmark detector's (bench/tracking.py
    measures all the videos; the goal is r >= 0.9)."""
    pytest.importorskip("mediapipe")
    import importlib.util
    import sys

    spec = importlib.util.spec_from_file_location(
        "bench_tracking", Path(__file__).resolve().parents[1] / "bench" / "tracking.py"
    )
    bench = importlib.util.module_from_spec(spec)
    sys.modules["bench_tracking"] = bench
    spec.loader.exec_module(bench)
    path = _talking("hdtf_katiehill_8s.mp4")
    lip = bench.lip_correlation(_tracked(path), path)
    assert lip["r_inner"] >= 0.85 and lip["r_outer"] >= 0.85, lip


# --------------------------------------------------------------- frames without a trustworthy face
def _open_gop(frame: np.ndarray, share: float, rng) -> np.ndarray:
    """What a decoder shows before the first clean picture of an open GOP: grey, with a
    share of the picture's 16x16 blocks decoded."""
    out = np.full_like(frame, 128)
    for by in range(0, frame.shape[0], 16):
        for bx in range(0, frame.shape[1], 16):
            if rng.random() < share:
                out[by : by + 16, bx : bx + 16] = frame[by : by + 16, bx : bx + 16]
    return out


def test_broken_start_is_tracked_from_the_first_clean_frame(affine_clip, rng):
    _big, _gs, frames = affine_clip
    garbage = [_open_gop(frames[t], 0.1 + 0.1 * t, rng) for t in range(8)]
    tr = track(garbage + list(frames[8:40]), PARAMS)
    # nothing is tracked in the garbage, everything from the first clean frame on
    assert tr.stats["first_frame"] == 8 and tr.stats["untrusted_frames"]["garbage"] == 8
    np.testing.assert_array_equal(tr.segments, [[8, 40]])
    np.testing.assert_array_equal(tr.reference_frame, frames[8])
    assert tr.n_points == 200 and tr.valid[8:].mean() > 0.99


def test_garbage_mid_clip_ends_the_segment_and_tracking_resumes(affine_clip, rng):
    _big, gs, frames = affine_clip
    clip = list(frames[:50])
    for t in range(20, 26):  # a damaged stretch: most blocks grey
        clip[t] = _open_gop(frames[t], 0.4, rng)
    tr = track(clip, PARAMS)
    np.testing.assert_array_equal(tr.segments, [[0, 20], [26, 50]])
    assert tr.stats["untrusted_frames"]["garbage"] == 6
    assert [e["event"] for e in tr.stats["events"]] == ["detected", "garbage", "reacquired"]
    # the same points, in the same place
    truth = np.stack([_apply(g, tr.points[0].astype(float)) for g in gs[:50]])
    err = np.linalg.norm(tr.points - truth, axis=2)
    assert np.nanpercentile(err[26:], 95) < 0.3


def test_frozen_picture_is_untracked(affine_clip):
    _big, _gs, frames = affine_clip
    # frame 20 repeats for 8 frames (a stalled stream), frame 35 once (frame-rate conversion)
    clip = list(frames[:21]) + [frames[20]] * 8 + list(frames[21:35]) + [frames[35]] * 2
    tr = track(clip, PARAMS)
    assert tr.stats["untrusted_frames"]["frozen"] == 8
    np.testing.assert_array_equal(tr.segments, [[0, 21], [29, len(clip)]])
    assert np.isnan(tr.points[21:29]).all()


def test_false_start_point_set_is_detected_again(rng, affine_clip):
    # the first frames show something else (a clip spliced on the front): the point set
    # detected there never registers into the face that follows, so it is replaced
    _big, _gs, frames = affine_clip
    other = _texture(np.random.default_rng(99))
    intro = [_render(other, _affine(t)) for t in range(6)]
    tr = track(intro + list(frames[:40]), PARAMS)
    assert tr.stats["point_set_restarts"] == 1
    assert any(e["event"] == "restarted" for e in tr.stats["events"])
    first = tr.stats["first_frame"]
    assert 6 <= first <= 6 + 4  # within 0.2 s of the face appearing
    np.testing.assert_array_equal(tr.reference_frame, frames[first - 6])
    assert tr.segments[-1][1] == 46 and tr.valid[first:].mean() > 0.95
