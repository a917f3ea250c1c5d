"""The hazard-clip builders (tests/hazard_clips.py) do what they claim, on short real clips."""

from __future__ import annotations

import itertools
import os
from pathlib import Path

import av
import numpy as np
import pytest
from hazard_clips import (
    GREY,
    Piece,
    anchor_pieces,
    blackout,
    broken_start,
    cover_mouth,
    crop_vertical,
    cut_video,
    false_start,
    frozen,
    grid_pieces,
    mpeg_open_gop,
    rotated,
)

from facedyn.io import media

SHARED = Path(os.environ.get("FACEDYN_SHARED", Path(__file__).resolve().parents[2] / "shared"))
pytestmark = pytest.mark.data


@pytest.fixture(scope="module")
def talking() -> Path:
    d = SHARED / "data" / "talking"
    if not (d / "anchor_de_20s.mp4").is_file():
        pytest.skip(f"talking videos not found at {d} (CI has them; a user's machine may not)")
    return d


@pytest.fixture(scope="module")
def anchor(talking: Path) -> Path:
    return talking / "anchor_de_20s.mp4"


def frames(path: Path) -> np.ndarray:
    return np.stack(list(media.iter_frames(path))).astype(np.int16)


def frames_of(path: Path, n: int, start: int = 0) -> np.ndarray:
    return np.stack(list(media.iter_frames(path, start, start + n))).astype(np.int16)


def grey_share(f: np.ndarray) -> float:
    return float(np.mean(np.all(np.abs(f - GREY) < 8, axis=2)))


def mad(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).mean())


def test_broken_start_is_grey_then_the_source(anchor, tmp_path, seed):
    h = broken_start(anchor, tmp_path / "b.mp4", n_garbage=6, seed=seed, length=12)
    again = broken_start(anchor, tmp_path / "b2.mp4", n_garbage=6, seed=seed, length=12)
    assert h.path.read_bytes() == again.path.read_bytes()
    assert h.garbage == tuple(range(6)) and h.returns == (6,) and h.first_clean == 6
    got, src = frames(h.path), frames_of(anchor, 12)
    shares = [grey_share(f) for f in got[:6]]
    assert shares[0] > 0.8
    assert all(a > b for a, b in itertools.pairwise(shares))
    assert mad(got[0], src[0]) > 20
    assert mad(got[6], src[6]) < 3
    assert grey_share(got[6]) < 0.05


def test_false_start_shows_a_moved_face_then_the_source(anchor, tmp_path, seed):
    h = false_start(anchor, tmp_path / "f.mp4", n_garbage=5, seed=seed, length=10, donor=8)
    got, src = frames(h.path), frames_of(anchor, 10)
    assert h.garbage == tuple(range(5)) and h.returns == (5,)
    assert 0.25 < grey_share(got[0]) < 0.55  # 60 % of the blocks show the moved donor
    assert mad(got[0], src[0]) > 20
    assert mad(got[5], src[5]) < 3


@pytest.mark.parametrize("value", [0, 128])
def test_blackout_replaces_exactly_the_range(anchor, tmp_path, value):
    h = blackout(anchor, tmp_path / "k.mp4", start=4, length=3, value=value, clip_length=10)
    got, src = frames(h.path), frames_of(anchor, 10)
    assert h.garbage == (4, 5, 6) and h.returns == (7,)
    for t in range(10):
        if t in h.garbage:
            assert np.abs(got[t] - value).max() <= 3
        else:
            assert mad(got[t], src[t]) < 3


def test_cover_mouth_greys_the_mouth_box_only(anchor, tmp_path):
    h = cover_mouth(anchor, tmp_path / "c.mp4", start=3, length=3, clip_length=8)
    got, src = frames(h.path), frames_of(anchor, 8)
    x, y, w, hh = h.info["box"]
    assert 40 < w < 300 and 20 < hh < 200 and 150 < y < 450  # a mouth in a 512x512 anchor
    inside = np.s_[y + 4 : y + hh - 4, x + 4 : x + w - 4]
    for t in (3, 4, 5):
        assert grey_share(got[t][inside]) > 0.95
        outside = got[t].copy()
        outside[y : y + hh, x : x + w] = src[t][y : y + hh, x : x + w]
        assert mad(outside, src[t]) < 3
    assert grey_share(got[6][inside]) < 0.2


def test_frozen_repeats_the_frame_before(anchor, tmp_path):
    h = frozen(anchor, tmp_path / "z.mp4", start=3, length=4, clip_length=10)
    got, src = frames(h.path), frames_of(anchor, 10)
    assert h.frozen == (3, 4, 5, 6) and h.returns == (7,) and h.garbage == ()
    for t in h.frozen:
        assert mad(got[t], got[2]) < 1.5
    assert mad(got[7], src[7]) < 3 and mad(got[6], src[6]) > mad(got[6], src[2])


def _diffs(path: Path) -> np.ndarray:
    f = frames(path)
    return np.abs(np.diff(f, axis=0)).mean(axis=(1, 2, 3))


def test_cut_video_changes_picture_exactly_at_the_cuts(anchor, tmp_path):
    pieces = anchor_pieces(anchor, length=6, gap=20)
    h = cut_video(pieces, tmp_path / "cuts.mp4")
    assert h.cuts == (6, 12, 18) and h.n_frames == 24
    d = _diffs(h.path)  # d[t - 1]: frame t against frame t - 1
    at = d[np.array(h.cuts) - 1]
    rest = np.delete(d, np.array(h.cuts) - 1)
    assert at.min() > 3 * rest.max()
    # a zoomed piece: the first frame of piece 2 is the source frame 20 zoomed 1.3x
    z = frames_of(h.path, 1, start=6)[0]
    src = frames_of(anchor, 1, start=20)[0]
    assert mad(z, src) > 5


def test_cut_video_of_grid_clips(grid_dir, tmp_path):
    h = cut_video(grid_pieces(grid_dir, n=3, length=8), tmp_path / "g.mp4")
    assert h.cuts == (8, 16) and h.n_frames == 24
    d = _diffs(h.path)
    at = d[np.array(h.cuts) - 1]
    assert at.min() > np.delete(d, np.array(h.cuts) - 1).max()


def test_cut_video_piece_is_placed_by_zoom_and_shift(anchor, tmp_path):
    h = cut_video([Piece(anchor, 0, 2, zoom=1.0, shift=(16.0, 0.0))], tmp_path / "s.mp4")
    got, src = frames(h.path), frames_of(anchor, 2)
    assert h.cuts == ()
    assert mad(got[0][:, 16:], src[0][:, :-16]) < 3


def test_rotated_file_carries_a_display_matrix(talking, tmp_path):
    src = talking / "kitchen_vertical_20s.mp4"
    h = rotated(src, tmp_path / "r.mp4", quarter_turns=1, length=3, source_cuts=(2, 67))
    assert h.info["display_rotation"] == -90 and h.info["stored_size"] == (1920, 1080)
    assert h.cuts == (2,)
    with av.open(str(h.path)) as c:
        s = c.streams.video[0]
        assert (s.codec_context.width, s.codec_context.height) == (1920, 1080)
        f = next(c.decode(s))
        assert f.rotation == -90
        stored = f.to_ndarray(format="rgb24").astype(np.int16)
    with av.open(str(src)) as c:
        upright = next(c.decode(video=0)).to_ndarray(format="rgb24").astype(np.int16)
    assert mad(np.rot90(stored, f.rotation // 90), upright) < 4


def test_mpeg_open_gop_decoder_drops_the_broken_start(anchor, tmp_path):
    h = mpeg_open_gop(
        anchor, tmp_path / "g.ts", length=40, gop=30, drop=5, showall_out=tmp_path / "all.mp4"
    )
    assert h.info["first_source_frame"] == 30
    assert h.n_frames == 10 and h.info["dropped_by_decoder"] == 25
    s = h.info["showall"]
    # the B frames that lean on the missing I frame are dropped even then
    assert 5 <= h.info["showall_first_source_frame"] < 10 and s.n_frames > 30
    assert h.info["showall_grey_fraction"][0] > 0.8
    assert s.garbage[0] == 0 and s.returns and s.returns[0] >= 20


def test_crop_vertical_is_a_tall_hevc_clip(anchor, tmp_path):
    h = crop_vertical(anchor, tmp_path / "v.mp4", length=3)
    with av.open(str(h.path)) as c:
        cc = c.streams.video[0].codec_context
        assert (cc.width, cc.height) == (1080, 1920)
        want = "hevc" if h.info["codec"] == "libx265" else "h264"
        assert cc.name == want
    assert h.info["crop"] == (112, 0, 288, 512)
