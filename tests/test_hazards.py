"""The tracker on the hazards of users' own recordings, built from shared real clips at test time.

Each case is made by ``tests/hazard_clips.py`` (which knows its ground truth: garbage frames,
the face's return, cuts) and tracked with the defaults. Every test checks what a user gets:
where tracking starts and resumes, points usable, samples filled, and the lip opening from the
tracked points against the landmark detector's (``bench/tracking.py``'s ``lip_correlation``,
outer lip), next to the same clip without the hazard where there is one. The figures of the
full-length cases are in ``bench/results/hazards.md`` (``bench/hazards.py``).
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import numpy as np
import pytest
from hazard_clips import (
    Piece,
    blackout,
    broken_start,
    clean,
    crop_vertical,
    cut_video,
    false_start,
    frozen,
    grid_pieces,
    mpeg_open_gop,
    rotated,
)

from facedyn.tracking import landmarks
from facedyn.tracking.params import Tracks
from facedyn.tracking.tracker import track

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FACEDYN_SHARED", REPO.parent / "shared"))
TALKING = SHARED / "data" / "talking"


def _bench_tracking():
    spec = importlib.util.spec_from_file_location("bench_tracking", REPO / "bench" / "tracking.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def lip_r(tr: Tracks, path: Path, like: Tracks | None = None) -> float:
    """Outer-lip opening correlation of the tracks with the landmarks, over the frames
    tracked in ``tr`` (and, with ``like``, also in ``like``: the same frames for a fair
    comparison); NaN without a landmark detector."""
    if not landmarks.available():
        return float("nan")
    got = _bench_tracking().lip_correlation(tr, path, series=True)
    if not got:
        return float("nan")
    ours, _inner, outer = got["series"]
    keep = np.ones(ours.size, bool) if like is None else like.in_segment[got["frames"]]
    return float(np.corrcoef(ours[keep], outer[keep])[0, 1])


def check_lips(r: float, floor: float) -> None:
    if landmarks.available():
        assert r >= floor, r


def same_as_clean_start(tr: Tracks, path: Path, first: int, tmp: Path) -> None:
    """The tracks of a clip with a broken start, from its first clean frame on, are those of
    the same decoded frames tracked on their own (the hazard costs nothing), points and lips."""
    from facedyn.io import media

    tail = list(media.iter_frames(path))[first:]
    alone = track(tail)
    n = len(tail)
    assert tr.segments[0][0] == first and alone.segments[0][0] == 0
    d = np.linalg.norm(tr.raw_points()[first:] - alone.raw_points()[:n], axis=2)
    assert np.nanmedian(d) < 0.05, np.nanmedian(d)
    if landmarks.available():
        # both against the detector's lips on the same frames from the same start: the tail
        # alone, and the tail after black frames where the broken start was (the detector
        # finds no face there and starts afresh, as on the tail alone)
        lossless, padded = tmp / "tail.mp4", tmp / "padded.mp4"
        media.write_video(lossless, np.stack(tail), tr.fps, crf=0, preset="ultrafast")
        black = np.zeros((first, *tail[0].shape), tail[0].dtype)
        media.write_video(padded, np.concatenate([black, tail]), tr.fps, crf=0, preset="ultrafast")
        r_alone = lip_r(alone, lossless)
        assert lip_r(tr, padded) >= r_alone - 0.02


@pytest.fixture(scope="module")
def grid_clip(grid_dir) -> Path:
    return sorted(grid_dir.glob("*.mpg"))[0]


def _talking(name: str) -> Path:
    path = TALKING / name
    if not path.is_file():
        pytest.skip(f"{path} not found (CI has it; a user's machine may not)")
    return path


@pytest.fixture(scope="module")
def grid_clean(grid_clip, tmp_path_factory):
    """The same 75 frames without a hazard, and the lip agreement over given frames."""
    h = clean(grid_clip, tmp_path_factory.mktemp("clean") / "clean.mp4", 0, 75)
    tr = track(h.path)
    return tr, lambda like: lip_r(tr, h.path, like)


def test_broken_start_is_tracked_from_the_first_clean_frame(grid_clip, tmp_path):
    h = broken_start(grid_clip, tmp_path / "bs.mp4", n_garbage=12, seed=0, length=75)
    tr = track(h.path)
    inside = tr.in_segment
    assert not inside[list(h.garbage)].any()  # nothing tracked in the garbage
    assert tr.stats["first_frame"] == h.first_clean == 12
    assert tr.stats["untrusted_frames"]["garbage"] >= 1
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10
    same_as_clean_start(tr, h.path, 12, tmp_path)


def test_broken_start_with_the_dataset_reference(grid_clip, grid_clean, tmp_path):
    h = broken_start(grid_clip, tmp_path / "bs.mp4", n_garbage=12, seed=1, length=75)
    tr = track(h.path, reference=grid_clean[0])
    assert tr.stats["first_frame"] == 12 and not tr.in_segment[:12].any()
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10


def test_false_start_is_not_believed(grid_clip, tmp_path):
    # blocks of another frame, moved: something face-like before the true picture
    h = false_start(grid_clip, tmp_path / "fs.mp4", n_garbage=20, seed=0, length=75)
    tr = track(h.path)
    assert not tr.in_segment[:20].any()
    assert tr.stats["first_frame"] - h.first_clean <= round(0.5 * tr.fps)
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10
    same_as_clean_start(tr, h.path, tr.stats["first_frame"], tmp_path)


def test_real_open_gop_decode_starts_at_the_first_clean_frame(tmp_path):
    # an MPEG-2 stream cut inside a GOP, decoded as a player that shows everything does:
    # grey with blocks until the next I frame
    anchor = _talking("anchor_de_20s.mp4")
    h = mpeg_open_gop(anchor, tmp_path / "gop.ts", length=80, showall_out=tmp_path / "all.mp4")
    shown = h.info["showall"]
    assert len(shown.garbage) >= 20  # the decoder really gave a broken start
    tr = track(shown.path)
    assert not tr.in_segment[list(shown.garbage)].any()
    assert tr.stats["first_frame"] - shown.first_clean <= round(0.5 * tr.fps)
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10
    same_as_clean_start(tr, shown.path, tr.stats["first_frame"], tmp_path)


@pytest.mark.parametrize("what", ["black", "frozen"])
def test_tracking_resumes_when_the_face_returns(grid_clip, grid_clean, tmp_path, what):
    if what == "black":
        h = blackout(grid_clip, tmp_path / "b.mp4", 30, 15, clip_length=75)
    else:
        h = frozen(grid_clip, tmp_path / "f.mp4", 30, 15, clip_length=75)
    tr = track(h.path)
    back = h.returns[0]
    # the black stretch is untracked; a frozen one once the encoder stops refining it
    # (within 4 frames)
    assert not tr.in_segment[30 if what == "black" else 34 : back].any()
    resumed = int(np.flatnonzero(tr.in_segment[back:])[0])
    assert resumed <= round(0.5 * tr.fps)
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10
    assert tr.stats["untracked_frames"] >= (15 if what == "black" else 10)
    # no worse than the clean clip on the same frames
    check_lips(lip_r(tr, h.path), grid_clean[1](tr) - 0.05)


def test_cuts_register_the_point_set_again(grid_dir, tmp_path):
    h = cut_video(grid_pieces(grid_dir, n=3, length=40), tmp_path / "cuts.mp4")
    tr = track(h.path)
    # a new segment at every cut: the shape model never sees the jump as motion
    assert [int(a) for a, _ in tr.segments[1:]] == list(h.cuts)
    assert tr.in_segment.all()
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10
    check_lips(lip_r(tr, h.path), 0.85)


def test_cut_with_a_zoom_step(tmp_path):
    anchor = _talking("anchor_de_20s.mp4")
    pieces = [Piece(anchor, 0, 40), Piece(anchor, 100, 140, zoom=1.3, shift=(20.0, -12.0))]
    h = cut_video(pieces, tmp_path / "zoom.mp4")
    tr = track(h.path)
    assert [int(a) for a, _ in tr.segments[1:]] == [40]
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10
    check_lips(lip_r(tr, h.path), 0.85)


def test_phone_video_stored_turned(tmp_path):
    # the kitchen video's picture stored landscape with a display matrix, as phones do
    kitchen = _talking("kitchen_vertical_20s.mp4")
    h = rotated(kitchen, tmp_path / "rot.mp4", quarter_turns=1, length=60)
    tr = track(h.path)
    assert tr.frame_size == (1080, 1920)  # upright, as a player shows it
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10
    check_lips(lip_r(tr, h.path), 0.85)


def test_close_up_portrait_video(tmp_path):
    # a 9:16 crop of a square video scaled to 1080x1920 (HEVC): a face of ~950 px
    anchor = _talking("anchor_de_20s.mp4")
    h = crop_vertical(anchor, tmp_path / "cv.mp4", length=60)
    tr = track(h.path)
    assert tr.stats["work_scale"] < 0.5
    assert tr.stats["n_usable"] >= 180 and tr.stats["filled_fraction"] <= 0.10
    check_lips(lip_r(tr, h.path), 0.85)
