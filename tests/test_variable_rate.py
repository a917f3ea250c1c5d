"""Variable-rate video (phones that lower their rate in low light, recorders that drop frames)
is read on a constant-rate grid: frame ``k`` is the stored frame shown nearest ``k / fps``, so
that frame times match the sound track's; a stream whose timestamps only jitter is read as
decoded. Each stored frame carries its number in binary, so what was read can be checked."""

from __future__ import annotations

import itertools
from fractions import Fraction

import av
import cv2
import numpy as np
import pytest
from hazard_clips import write_timed

from facedyn.io import media

SIZE = 64


def _pattern(j: int) -> np.ndarray:
    img = np.zeros((SIZE, SIZE, 3), np.uint8)
    for b in range(8):  # one 8-px column per bit of the stored frame's number
        if (j >> b) & 1:
            img[:, b * 8 : (b + 1) * 8] = 255
    return img


def _number(img: np.ndarray) -> int:
    return sum(1 << b for b in range(8) if img[:, b * 8 : (b + 1) * 8].mean() > 127)


def _write(path, times_ms: list[int], rate: int = 25, frames=None) -> None:
    """An H.264 MP4 whose frame j is shown at times_ms[j] (a millisecond time base)."""
    if frames is None:
        frames = [_pattern(j) for j in range(len(times_ms))]
    write_timed(frames, path, times_ms, fps=rate)


def _stored_times(path) -> list[Fraction]:
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        return [Fraction(f.pts) * f.time_base for f in c.decode(s)]


def _nearest(times: list[Fraction], n: int, fps: float) -> list[int]:
    """The stored frame shown nearest each grid time k / fps after the first (ties: earlier)."""
    rate = Fraction(fps).limit_denominator(1001)
    return [
        min(range(len(times)), key=lambda j: (abs(times[j] - times[0] - k / rate), j))
        for k in range(n)
    ]


def test_dropped_frames_are_read_on_the_constant_rate_grid(tmp_path):
    # 25 fps with every 5th frame dropped: 80 stored frames over 3.96 s; read as decoded, they
    # would be 80 frames at 20.2 fps, up to 0.6 of a frame off their times
    path = tmp_path / "dropped.mp4"
    _write(path, [i * 40 for i in range(100) if i % 5 != 4])
    info = media.probe_video(path)
    assert (info.fps, info.n_frames, info.decoded_frames) == (25.0, 99, 80)
    assert info.duration == pytest.approx(99 / 25)
    frames, _ = media.read_video(path)
    got = [_number(f) for f in frames]
    assert got == _nearest(_stored_times(path), 99, 25.0)
    assert got[:10] == [0, 1, 2, 3, 3, 4, 5, 6, 7, 7]  # a dropped frame: the one before again
    # a range reads the same frames; a stored frame shown twice is the same array twice
    part = list(media.iter_frames(path, start=3, stop=20))
    assert [_number(f) for f in part] == got[3:20]
    assert part[1] is part[0] and part[2] is not part[1]


def test_a_rate_that_halves_is_read_at_its_usual_rate(tmp_path):
    # 2 s at 30 fps, then 2 s at 15 fps (a phone in low light): read as decoded, the 90 frames
    # would run at 22.5 fps, and frame 60, shown at 2.0 s, would be taken for 2.67 s
    path = tmp_path / "halves.mp4"
    times = [round(i * 1000 / 30) for i in range(60)] + [
        2000 + round(i * 1000 / 15) for i in range(30)
    ]
    _write(path, times, rate=30)
    info = media.probe_video(path)
    assert (info.fps, info.decoded_frames) == (30.0, 90)
    assert info.n_frames == 119  # 0 to 3.933 s at 30 fps
    got = [_number(f) for f in media.read_video(path)[0]]
    assert got == _nearest(_stored_times(path), 119, 30.0)
    # every grid frame shows a stored frame within half the stored interval of its time (1 ms
    # for the millisecond time base): 1/60 s at 30 fps, 1/30 s at 15
    stored = _stored_times(path)
    err = [abs(stored[j] - Fraction(k, 30)) for k, j in enumerate(got)]
    ms = Fraction(1, 1000)
    assert max(err[:60]) <= Fraction(1, 60) + ms and max(err) <= Fraction(1, 30) + ms
    assert got[60:64] == [60, 60, 61, 61]


def test_timestamps_that_only_jitter_are_read_as_decoded(tmp_path):
    # +-7 ms around a 40-ms grid: within half a frame, the frames as decoded, as before
    path = tmp_path / "jitter.mp4"
    _write(path, [i * 40 + (7 if i % 2 else -7) + 7 for i in range(60)])
    info = media.probe_video(path)
    assert (info.fps, info.n_frames, info.decoded_frames) == (25.0, 60, None)
    assert [_number(f) for f in media.iter_frames(path)] == list(range(60))


def test_tracking_a_video_that_stalled_keeps_one_segment(tmp_path, grid_dir):
    """A real face whose recorder dropped 4 frames in a row and every 9th: the grid shows the
    stored frame before a gap three times, which is not a frozen picture; the repeats carry
    the points of the frame they repeat and the tracks say how many there were."""
    from facedyn.tracking.tracker import track

    frames, _ = media.read_video(grid_dir / "bbaf3s.mpg")
    keep = [i for i in range(frames.shape[0]) if not (28 <= i <= 31 or i % 9 == 8)]
    path = tmp_path / "stalled.mp4"
    _write(path, [i * 40 for i in keep], frames=frames[keep])
    tr = track(path)
    assert tr.n_frames == keep[-1] + 1 == 75 and tr.fps == 25.0
    st = tr.stats
    assert st["stored_frames"] == len(keep) and st["repeated_frames"] == 75 - len(keep)
    assert st["untrusted_frames"]["frozen"] == 0 and tr.segments.tolist() == [[0, 75]]
    shown = _nearest(_stored_times(path), 75, 25.0)
    repeats = [k for k in range(1, 75) if shown[k] == shown[k - 1]]
    assert len(repeats) == st["repeated_frames"]
    for k in repeats:
        assert np.array_equal(tr.points[k], tr.points[k - 1])
    # the stall shows one stored frame on three grid frames in a row: what the frozen-picture
    # rule (three repeats) would have taken for a frozen recording
    runs = [len(list(g)) for _, g in itertools.groupby(shown)]
    assert max(runs) == 3


def _with_sound(path, video_start_s: float, audio_start_s: float, rate: int = 16000) -> None:
    """75 frames at 25 fps from ``video_start_s`` and a sound track from ``audio_start_s`` with
    a click when the video's frame 25 is shown."""
    x = np.zeros(int(3.5 * rate), np.float32)
    click = round((video_start_s + 1.0 - audio_start_s) * rate)
    x[click : click + 80] = 0.9
    first = round(video_start_s * 25)
    frames = [_pattern(j) for j in range(75)]
    pts = [first + j for j in range(75)]
    write_timed(
        frames, path, pts, Fraction(1, 25), audio=media.Audio(x, rate), audio_start=audio_start_s
    )


@pytest.mark.parametrize(
    ("video_start", "audio_start"), [(0.0, 0.0), (0.0, 0.2), (0.12, 0.0), (0.2, 0.08)]
)
def test_a_video_sound_track_is_read_from_the_first_frame(
    tmp_path, logged, video_start, audio_start
):
    """A sound track that starts after the picture (or a picture after the sound) is read so
    that its sample ``t * rate`` plays with the frame at ``t`` s: the click heard with frame 25
    is at 1.0 s of the read sound, whatever the two streams' start times."""
    path = tmp_path / "offset.mp4"
    _with_sound(path, video_start, audio_start)
    with logged("facedyn.media") as said:
        sound = media.read_audio(path)
    # the log says so when the two streams start apart
    assert len(said) == (video_start != audio_start), said
    assert all("its sound track starts" in m and str(path) in m for m in said), said
    click = int(np.argmax(sound.samples > 0.3))
    assert click == pytest.approx(sound.rate * 1.0, abs=sound.rate * 0.002), click / sound.rate
    assert media.probe_video(path).n_frames == 75


def _combing(img: np.ndarray) -> float:
    """Mean |row - mean of its neighbours| of the grey image: large where two fields of
    different moments are woven into one frame."""
    g = img.astype(np.float64).mean(axis=2)
    return float(np.abs(g[1:-1] - 0.5 * (g[:-2] + g[2:])).mean())


def test_an_interlaced_stream_is_deinterlaced_and_a_progressive_one_is_not(tmp_path):
    """Frames whose two fields were shot a field period apart (a texture that moves 6 px
    between them), encoded interlaced, come back without the combing; the same frames
    encoded progressive come back as decoded (the combing stays: nothing says they are
    interlaced)."""
    rng = np.random.default_rng(0)
    big = cv2.GaussianBlur(rng.uniform(0, 255, (160, 400)), (0, 0), 3)
    frames = []
    for j in range(12):
        top, bottom = big[16:144, 8 * j : 8 * j + 128], big[16:144, 8 * j + 6 : 8 * j + 134]
        woven = top.copy()
        woven[1::2] = bottom[1::2]
        frames.append(np.repeat(np.clip(woven, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2))
    combed = np.mean([_combing(f) for f in frames])
    for name, params in (("inter.mp4", "interlaced=1:tff=1"), ("prog.mp4", None)):
        path = tmp_path / name
        write_timed(frames, path, range(12), Fraction(1, 25), x264_params=params)
        read = list(media.iter_frames(path))
        info = media.probe_video(path)
        assert len(read) == 12 == info.n_frames and info.interlaced is bool(params)
        left = np.mean([_combing(f) for f in read[1:-1]])
        if params:
            assert left < 0.4 * combed, (left, combed)
        else:
            assert left > 0.8 * combed, (left, combed)
