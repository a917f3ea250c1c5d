"""Tests of facedyn.io.media: round trips with known content, the GRID clips, every named error."""

from __future__ import annotations

import hashlib
import tracemalloc
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest
import soundfile as sf
from scipy.signal import correlate

from facedyn.errors import (
    EmptyMediaError,
    MediaArgumentError,
    MediaNotFoundError,
    NoAudioStreamError,
    NotAMediaFileError,
    NoVideoStreamError,
)
from facedyn.io.media import (
    Audio,
    VideoInfo,
    iter_frames,
    probe_video,
    read_audio,
    read_video,
    write_video,
)

FPS = 25


# --------------------------------------------------------------------------- helpers
def moving_frames(n: int, h: int = 96, w: int = 128) -> np.ndarray:
    """Smooth moving colour gradients (what a face video looks like to a codec)."""
    yy, xx = np.mgrid[0:h, 0:w]
    out = np.empty((n, h, w, 3), np.uint8)
    for t in range(n):
        out[t, ..., 0] = (xx + 3 * t) % 256
        out[t, ..., 1] = (yy + 2 * t) % 256
        out[t, ..., 2] = (xx // 2 + yy // 2 + 5 * t) % 256
    return out


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    mse = np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)
    return float(10 * np.log10(255.0**2 / mse))


def click_track(n: int, rate: int, at: int, rng: np.random.Generator) -> np.ndarray:
    """Quiet noise plus one loud click at sample ``at``."""
    x = (0.01 * rng.standard_normal(n)).astype(np.float32)
    x[at] = 0.9
    return x


def lag_seconds(ref: np.ndarray, ref_rate: int, got: np.ndarray, got_rate: int) -> float:
    """Lag of ``got`` behind ``ref`` by cross-correlation (after bringing ref to got's rate)."""
    if ref_rate != got_rate:
        t = np.arange(round(len(ref) * got_rate / ref_rate)) / got_rate
        ref = np.interp(t, np.arange(len(ref)) / ref_rate, ref)
    n = min(len(ref), len(got))
    xc = correlate(got[:n].astype(np.float64), ref[:n].astype(np.float64), method="fft")
    return (int(np.argmax(np.abs(xc))) - (n - 1)) / got_rate


def write_with_pyav(path: Path, frames: np.ndarray, codec: str, pix_fmt: str, fmt: str) -> None:
    """Write frames with PyAV directly (to make files facedyn itself does not write)."""
    with av.open(str(path), "w", format=fmt) as c:
        vs = c.add_stream(codec, rate=FPS)
        vs.width, vs.height, vs.pix_fmt = frames.shape[2], frames.shape[1], pix_fmt
        src = "gray" if frames.ndim == 3 else ("rgba" if frames.shape[3] == 4 else "rgb24")
        c.start_encoding()  # write the header even when there are no frames
        for f in frames:
            for p in vs.encode(av.VideoFrame.from_ndarray(f, format=src)):
                c.mux(p)
        for p in vs.encode():
            c.mux(p)


# --------------------------------------------------------------------------- mp4 round trip
@pytest.mark.parametrize("rate", [16000, 22050, 44100, 48000])
def test_mp4_round_trip_frames_and_audio(tmp_path, rng, rate):
    n_frames = 40
    frames = moving_frames(n_frames)
    n = n_frames * rate // FPS - 357  # not a multiple of the 1024-sample AAC frame
    click = n // 3
    audio = Audio(click_track(n, rate, click, rng), rate)
    out = tmp_path / "rt.mp4"
    write_video(out, frames, FPS, audio=audio)

    got, info = read_video(out)
    assert info == VideoInfo(out, 25.0, n_frames, 128, 96, n_frames / 25.0, True)
    assert got.shape == frames.shape and got.dtype == np.uint8
    assert psnr(got, frames) > 35.0  # crf 18 on smooth content measures ~39.6 dB

    back = read_audio(out)
    assert back.rate == rate  # every tested rate is native to AAC: no resampling
    assert back.samples.dtype == np.float32 and back.samples.ndim == 1
    assert abs(back.duration - audio.duration) <= 1 / FPS
    assert back.samples.shape == audio.samples.shape  # priming skipped, end padding cut
    assert abs(lag_seconds(audio.samples, rate, back.samples, back.rate)) <= 1e-3
    assert abs(int(np.argmax(np.abs(back.samples))) - click) <= rate // 1000


def test_mp4_resamples_rate_aac_lacks(tmp_path, rng):
    rate = 37800  # not an AAC sampling frequency: resampled to 48 kHz
    n = 30 * rate // FPS
    audio = Audio(click_track(n, rate, n // 2, rng), rate)
    out = tmp_path / "rs.mp4"
    write_video(out, moving_frames(30, 48, 64), FPS, audio=audio)
    back = read_audio(out)
    assert back.rate == 48000
    assert abs(back.duration - audio.duration) <= 1 / FPS
    assert abs(lag_seconds(audio.samples, rate, back.samples, back.rate)) <= 1e-3


def test_mp4_audio_longer_than_video_is_kept(tmp_path, rng):
    rate = 16000
    audio = Audio(click_track(3 * rate, rate, 2 * rate + 100, rng), rate)  # 3 s vs 1 s video
    out = tmp_path / "long.mp4"
    write_video(out, moving_frames(25, 48, 64), FPS, audio=audio)
    back = read_audio(out)
    assert abs(back.duration - 3.0) <= 1 / FPS
    assert abs(int(np.argmax(np.abs(back.samples))) - (2 * rate + 100)) <= rate // 1000


def test_write_video_is_deterministic(tmp_path, rng):
    frames = moving_frames(20, 48, 64)
    audio = Audio(click_track(20 * 16000 // FPS, 16000, 1000, rng), 16000)
    a, b = tmp_path / "a.mp4", tmp_path / "b.mp4"
    write_video(a, frames, FPS, audio=audio)
    write_video(b, (f for f in frames), FPS, audio=audio)  # array vs generator: same bytes
    assert hashlib.sha256(a.read_bytes()).digest() == hashlib.sha256(b.read_bytes()).digest()


def test_write_video_gray_and_rgba_frames_come_back_rgb(tmp_path):
    rgb = moving_frames(10, 48, 64)
    gray = rgb[..., 1].copy()
    out = tmp_path / "g.mp4"
    write_video(out, gray, FPS, crf=0)  # (T, H, W) array
    got, _ = read_video(out)
    assert got.shape == (10, 48, 64, 3)
    np.testing.assert_allclose(got.astype(int), np.repeat(gray[..., None], 3, 3), atol=3)

    rgba = np.concatenate([rgb, np.full((*rgb.shape[:3], 1), 7, np.uint8)], axis=3)
    write_video(out, iter(list(rgba)), FPS, crf=0)  # (H, W, 4) frames from an iterator
    got, _ = read_video(out)
    assert got.shape == rgb.shape
    assert psnr(got, rgb) > 40.0


def test_write_video_streams_frames(tmp_path):
    """Frames from a generator are encoded as they come: peak Python memory << all frames."""
    n, h, w = 150, 240, 320  # 34.6 MB of frames in total

    def gen():
        for t in range(n):
            yield np.full((h, w, 3), t % 256, np.uint8)

    tracemalloc.start()
    try:
        write_video(tmp_path / "s.mp4", gen(), FPS, preset="ultrafast")
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * h * w * 3  # a handful of frames at most
    assert probe_video(tmp_path / "s.mp4").n_frames == n


def test_write_video_ntsc_rate(tmp_path):
    out = tmp_path / "ntsc.mp4"
    write_video(out, moving_frames(12, 48, 64), 29.97)
    with av.open(str(out)) as c:
        assert c.streams.video[0].average_rate == Fraction(30000, 1001)
    assert probe_video(out).fps == pytest.approx(30000 / 1001)


@pytest.mark.parametrize(
    ("frames", "kwargs", "match"),
    [
        (np.zeros((3, 47, 64, 3), np.uint8), {}, "even"),
        (np.zeros((3, 48, 63, 3), np.uint8), {}, "even"),
        (np.zeros((3, 48, 64, 3), np.float32), {}, "uint8"),
        (np.zeros((3, 48, 64, 2), np.uint8), {}, "shape"),
        (np.zeros((48, 64), np.uint8), {}, "n_frames"),
        (np.zeros((3, 48, 64, 3), np.uint8), {"fps": 0}, "fps"),
        (np.zeros((3, 48, 64, 3), np.uint8), {"crf": 60}, "crf"),
        (np.zeros((3, 48, 64, 3), np.uint8), {"preset": "quick"}, "preset"),
    ],
)
def test_write_video_bad_arguments(tmp_path, frames, kwargs, match):
    out = tmp_path / "bad.mp4"
    args = {"fps": FPS} | kwargs
    with pytest.raises(MediaArgumentError, match=match):
        write_video(out, frames, **args)
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_write_video_failure_midway_leaves_nothing(tmp_path):
    frames = [np.zeros((48, 64, 3), np.uint8)] * 5 + [np.zeros((50, 64, 3), np.uint8)]
    out = tmp_path / "mid.mp4"
    with pytest.raises(MediaArgumentError, match="frame 5"):
        write_video(out, frames, FPS)
    assert list(tmp_path.iterdir()) == []


def _frames_threads() -> list[str]:
    import threading

    return [t.name for t in threading.enumerate() if t.name == "facedyn-frames"]


def test_write_video_generator_error_is_raised_and_nothing_is_left(tmp_path):
    """A generator's own exception reaches the caller with its type and message (it runs in
    write_video's worker thread), no file is left and the worker is gone."""
    made = []

    def gen():
        for t in range(6):
            if t == 4:
                raise KeyError("texture 4 is missing")
            made.append(t)
            yield np.full((48, 64, 3), 40 * t, np.uint8)

    out = tmp_path / "gen.mp4"
    with pytest.raises(KeyError, match="texture 4 is missing"):
        write_video(out, gen(), FPS, preset="ultrafast")
    assert made == [0, 1, 2, 3]
    assert list(tmp_path.iterdir()) == []
    assert _frames_threads() == []


def test_write_video_stops_and_closes_the_generator_when_encoding_fails(tmp_path):
    """A bad frame stops the writing: the generator is closed (its ``finally`` runs) without
    being run to its end, and the worker thread is gone."""
    state = {"made": 0, "closed": False}

    def gen():
        try:
            for t in range(1000):
                state["made"] += 1
                size = 50 if t == 3 else 48  # frame 3 has another size
                yield np.zeros((size, 64, 3), np.uint8)
        finally:
            state["closed"] = True

    with pytest.raises(MediaArgumentError, match="frame 3"):
        write_video(tmp_path / "bad.mp4", gen(), FPS, preset="ultrafast")
    assert state["closed"]
    assert state["made"] < 10  # at most a few frames made ahead, not the 1000
    assert list(tmp_path.iterdir()) == []
    assert _frames_threads() == []


def test_write_video_generator_frames_keep_their_order(tmp_path):
    """Frames made ahead in the worker come out in their order: each decoded frame's level is
    its index's, to the one level that the RGB -> YUV conversion rounds (frames are 5 apart)."""
    n = 40
    out = tmp_path / "order.mp4"
    write_video(out, (np.full((48, 64), 5 * t, np.uint8) for t in range(n)), FPS, crf=0)
    levels = np.array([np.median(f) for f in iter_frames(out)])
    assert levels.shape == (n,)
    assert np.abs(levels - 5 * np.arange(n)).max() <= 1


def test_prefetched_frames_end_once_and_stay_ended():
    """The worker's iterator: every item in order, then StopIteration on every later call
    (not a wait for an item that will never come); close() leaves no thread."""
    import threading

    from facedyn.io.media import _Prefetch

    it = _Prefetch(range(5))
    assert list(it) == [0, 1, 2, 3, 4]
    again: list[str] = []

    def call_again():
        try:
            next(it)
            again.append("an item")
        except StopIteration:
            again.append("StopIteration")

    caller = threading.Thread(target=call_again, daemon=True)
    caller.start()
    caller.join(timeout=10)  # a wrong iterator would wait for ever: fail, do not hang
    assert again == ["StopIteration"]
    it.close()
    assert _frames_threads() == []


def test_write_video_no_frames(tmp_path):
    with pytest.raises(EmptyMediaError, match="no frames"):
        write_video(tmp_path / "e.mp4", [], FPS)


# --------------------------------------------------------------------------- wav
@pytest.mark.parametrize("rate", [16000, 22050, 44100, 48000])
def test_wav_round_trip_bit_exact(tmp_path, rng, rate):
    k = rng.integers(-32768, 32768, size=rate // 10)
    k[:2] = (-32768, 32767)
    out = tmp_path / "a.wav"
    sf.write(out, k.astype(np.int16), rate, subtype="PCM_16")
    back = read_audio(out)
    assert back.rate == rate
    np.testing.assert_array_equal(back.samples, (k / 32768.0).astype(np.float32))


@pytest.mark.parametrize(("subtype", "bits"), [("PCM_24", 24), ("PCM_32", 32), ("FLOAT", None)])
def test_wav_other_subtypes(tmp_path, rng, subtype, bits):
    if bits is None:
        x = rng.uniform(-1, 1, 1000).astype(np.float32)
        data = x
    else:
        k = rng.integers(-(2 ** (bits - 1)), 2 ** (bits - 1), 1000)
        x = (k / 2.0 ** (bits - 1)).astype(np.float32)
        keep = np.float64(x) * 2.0 ** (bits - 1) % 1 == 0  # values float32 holds exactly
        x, data = x[keep], (k[keep] << (32 - bits)).astype(np.int32)
    out = tmp_path / "b.wav"
    sf.write(out, data, 8000, subtype=subtype)
    assert sf.info(str(out)).subtype == subtype
    np.testing.assert_array_equal(read_audio(out).samples, x)


# --------------------------------------------------------------------------- reading audio
@pytest.mark.parametrize("suffix", [".wav", ".flac"])
def test_read_audio_stereo_downmix_soundfile(tmp_path, rng, suffix):
    k = rng.integers(-32768, 32768, size=(4410, 2)).astype(np.int16)
    out = tmp_path / f"st{suffix}"
    sf.write(str(out), k, 44100, subtype="PCM_16")
    back = read_audio(out)
    assert back.rate == 44100
    np.testing.assert_allclose(back.samples, k.mean(axis=1) / 32768.0, atol=1e-7)


def test_read_audio_stereo_downmix_pyav(tmp_path, rng):
    """Packed int16 stereo PCM inside a video container: exact mean of the two channels."""
    rate, n = 22050, 22050
    k = rng.integers(-32768, 32768, size=(n, 2)).astype(np.int16)
    out = tmp_path / "pcm.mkv"
    with av.open(str(out), "w") as c:
        vs = c.add_stream("libx264", rate=FPS)
        vs.width, vs.height, vs.pix_fmt = 64, 48, "yuv420p"
        aus = c.add_stream("pcm_s16le", rate=rate, layout="stereo")
        for p in vs.encode(av.VideoFrame.from_ndarray(np.zeros((48, 64, 3), np.uint8), "rgb24")):
            c.mux(p)
        for p in vs.encode():
            c.mux(p)
        frame = av.AudioFrame.from_ndarray(k.reshape(1, -1), format="s16", layout="stereo")
        frame.sample_rate, frame.pts = rate, 0
        for p in aus.encode(frame):
            c.mux(p)
        for p in aus.encode(None):
            c.mux(p)
    back = read_audio(out)
    assert back.rate == rate
    np.testing.assert_allclose(back.samples, k.mean(axis=1) / 32768.0, atol=1e-7)


def test_audio_validates():
    assert Audio(np.zeros(8000, np.float64), 16000).samples.dtype == np.float32
    assert Audio(np.zeros(8000), 16000).duration == 0.5
    with pytest.raises(MediaArgumentError, match="mono"):
        Audio(np.zeros((10, 2), np.float32), 16000)
    with pytest.raises(MediaArgumentError, match="rate"):
        Audio(np.zeros(10, np.float32), 0)
    with pytest.raises(MediaArgumentError, match="NaN"):
        Audio(np.array([0.0, np.nan], np.float32), 8000)


# --------------------------------------------------------------------------- reading video
@pytest.mark.data
def test_grid_clip(grid_dir):
    clip = sorted(grid_dir.glob("*.mpg"))[0]
    info = probe_video(clip)
    assert (info.n_frames, info.fps, info.width, info.height) == (75, 25.0, 360, 288)
    assert info.has_audio and info.duration == pytest.approx(3.0)
    frames, info2 = read_video(clip)
    assert info2 == info
    assert frames.shape == (75, 288, 360, 3) and frames.dtype == np.uint8
    assert 20 < frames.mean() < 235 and frames.std() > 10  # a real picture, not blank
    part = np.stack(list(iter_frames(clip, start=10, stop=20)))
    np.testing.assert_array_equal(part, frames[10:20])
    audio = read_audio(clip)
    assert audio.rate == 44100
    assert audio.duration == pytest.approx(2.98, abs=0.02)
    assert audio.samples.dtype == np.float32 and np.abs(audio.samples).max() <= 1.0
    assert np.sqrt(np.mean(audio.samples**2)) > 1e-3  # speech, not silence


@pytest.mark.data
def test_all_grid_clips_probe(grid_dir):
    """GRID clips are 3 s at 25 fps (a few hold 74 frames, not 75): the probe says which."""
    clips = sorted(grid_dir.glob("*.mpg"))
    short = []
    for clip in clips:
        info = probe_video(clip)
        assert (info.fps, info.width, info.height) == (25.0, 360, 288), clip
        assert info.n_frames in (74, 75), clip
        if info.n_frames == 74:
            short.append(clip)
    # the frame count of the probe is the number of frames decoded
    for clip in [*short, clips[0]]:
        assert sum(1 for _ in iter_frames(clip)) == probe_video(clip).n_frames, clip


def test_read_gray_and_rgba_videos_as_rgb(tmp_path):
    rgb = moving_frames(6, 48, 64)
    gray = rgb[..., 0].copy()
    g = tmp_path / "gray.mkv"
    write_with_pyav(g, gray, "ffv1", "gray", "matroska")
    got, info = read_video(g)
    assert info.n_frames == 6 and got.shape == (6, 48, 64, 3)
    np.testing.assert_array_equal(got, np.repeat(gray[..., None], 3, axis=3))

    rgba = np.concatenate([rgb, np.full((*rgb.shape[:3], 1), 128, np.uint8)], axis=3)
    r = tmp_path / "rgba.mov"
    write_with_pyav(r, rgba, "png", "rgba", "mov")
    got, _ = read_video(r)
    np.testing.assert_array_equal(got, rgb)


def test_read_video_range(tmp_path):
    frames = moving_frames(12, 48, 64)
    out = tmp_path / "r.mp4"
    write_video(out, frames, FPS, crf=0)
    full, _ = read_video(out)
    part, info = read_video(out, start=4, stop=9)
    assert info.n_frames == 12
    np.testing.assert_array_equal(part, full[4:9])
    assert read_video(out, start=10, stop=100)[0].shape[0] == 2
    with pytest.raises(MediaArgumentError, match="beyond"):
        read_video(out, start=12)
    with pytest.raises(MediaArgumentError, match="start"):
        read_video(out, start=-1)
    with pytest.raises(MediaArgumentError, match="stop"):
        list(iter_frames(out, start=5, stop=2))


# --------------------------------------------------------------------------- errors
@pytest.fixture
def valid_mp4(tmp_path, rng) -> Path:
    out = tmp_path / "valid.mp4"
    audio = Audio(click_track(30 * 16000 // FPS, 16000, 100, rng), 16000)
    write_video(out, moving_frames(30, 48, 64), FPS, audio=audio)
    return out


READERS = [probe_video, read_video, read_audio, lambda p: list(iter_frames(p))]


@pytest.mark.parametrize("reader", READERS)
def test_random_bytes(tmp_path, rng, reader):
    bad = tmp_path / "noise.mp4"
    bad.write_bytes(rng.bytes(4096))
    with pytest.raises(NotAMediaFileError, match=r"noise\.mp4"):
        reader(bad)


@pytest.mark.parametrize("reader", READERS)
def test_empty_file(tmp_path, reader):
    bad = tmp_path / "empty.mp4"
    bad.touch()
    with pytest.raises(NotAMediaFileError, match=r"empty\.mp4 is an empty file"):
        reader(bad)


@pytest.mark.parametrize("reader", READERS)
def test_directory(tmp_path, reader):
    with pytest.raises(MediaNotFoundError, match=f"{tmp_path} is a directory"):
        reader(tmp_path)


@pytest.mark.parametrize("reader", READERS)
def test_missing_path(tmp_path, reader):
    with pytest.raises(MediaNotFoundError, match=r"nothing\.mp4 does not exist"):
        reader(tmp_path / "nothing.mp4")
    assert issubclass(MediaNotFoundError, FileNotFoundError)


def test_random_bytes_wav(tmp_path, rng):
    bad = tmp_path / "noise.wav"
    bad.write_bytes(rng.bytes(4096))
    with pytest.raises(NotAMediaFileError, match=r"noise\.wav"):
        read_audio(bad)


@pytest.mark.parametrize("reader", [probe_video, read_video, lambda p: list(iter_frames(p))])
def test_wav_given_as_video(tmp_path, reader):
    wav = tmp_path / "speech.wav"
    sf.write(wav, np.zeros(1600, np.float32), 16000)
    with pytest.raises(NoVideoStreamError, match=r"speech\.wav has no video stream"):
        reader(wav)


def test_video_without_audio(tmp_path):
    out = tmp_path / "silent.mp4"
    write_video(out, moving_frames(5, 48, 64), FPS)
    assert probe_video(out).has_audio is False
    with pytest.raises(NoAudioStreamError, match=r"silent\.mp4.*VIDEO:SOUND"):
        read_audio(out)


def test_zero_samples(tmp_path):
    out = tmp_path / "zero.wav"
    sf.write(out, np.zeros(0, np.float32), 16000)
    with pytest.raises(EmptyMediaError, match=r"zero\.wav"):
        read_audio(out)


def test_zero_frames(tmp_path):
    out = tmp_path / "noframes.avi"
    write_with_pyav(out, np.zeros((0, 48, 64, 3), np.uint8), "ffv1", "yuv420p", "avi")
    with pytest.raises(EmptyMediaError, match=r"noframes\.avi"):
        probe_video(out)


@pytest.mark.parametrize("reader", READERS)
def test_truncated_mp4(tmp_path, valid_mp4, reader):
    data = valid_mp4.read_bytes()
    half = tmp_path / "half.mp4"
    half.write_bytes(data[: len(data) // 2])
    with pytest.raises(NotAMediaFileError, match=r"half\.mp4"):
        reader(half)


@pytest.mark.parametrize("reader", [probe_video, read_video, lambda p: list(iter_frames(p))])
def test_truncated_faststart_mp4(tmp_path, reader):
    """Index at the front (faststart): the file opens, but the frames run out mid-way."""
    full = tmp_path / "fs.mp4"
    with av.open(str(full), "w", format="mp4", options={"movflags": "+faststart"}) as c:
        vs = c.add_stream("libx264", rate=FPS)
        vs.width, vs.height, vs.pix_fmt = 64, 48, "yuv420p"
        for f in moving_frames(30, 48, 64):
            for p in vs.encode(av.VideoFrame.from_ndarray(f, format="rgb24")):
                c.mux(p)
        for p in vs.encode():
            c.mux(p)
    data = full.read_bytes()
    half = tmp_path / "fshalf.mp4"
    half.write_bytes(data[: len(data) // 2])
    with pytest.raises(NotAMediaFileError, match=r"fshalf\.mp4 is (truncated|corrupt)"):
        reader(half)


def _rotated_file(path: Path, picture: np.ndarray, degrees: int, n: int = 4) -> None:
    """An H.264 file that stores ``picture`` as it is and asks the player (display matrix) to
    turn it ``degrees`` counter-clockwise, as a phone stores a portrait recording."""
    with av.open(str(path), "w") as out:
        s = out.add_stream("libx264", rate=FPS)
        s.height, s.width = picture.shape[:2]
        s.pix_fmt = "yuv420p"
        s.set_display_rotation(degrees)
        for _ in range(n):
            for p in s.encode(av.VideoFrame.from_ndarray(picture, format="rgb24")):
                out.mux(p)
        for p in s.encode():
            out.mux(p)


@pytest.mark.parametrize("degrees", [90, -90, 180, 0])
def test_display_matrix_turns_frames_upright(tmp_path, degrees):
    # a landscape picture with a white block in its top-left corner; the display matrix says
    # how a player shows it: frames and sizes must come out as shown, not as stored
    pic = np.zeros((64, 96, 3), np.uint8)
    pic[:24, :32] = 255
    path = tmp_path / f"rot{degrees}.mp4"
    _rotated_file(path, pic, degrees)
    turns = (degrees // 90) % 4
    shown = np.rot90(pic, turns)
    info = probe_video(path)
    assert info.rotation == 90 * turns
    assert (info.height, info.width) == shown.shape[:2]
    frames = list(iter_frames(path))
    assert len(frames) == 4
    assert frames[0].shape == shown.shape
    # the block is where a player shows it (compression blurs its edge by a few levels)
    assert np.mean(np.abs(frames[0].astype(float) - shown)) < 6.0


@pytest.mark.parametrize("cpu_has_avx512", [True, False])
def test_x264_leaves_out_its_avx512_code_only_where_asked_and_present(monkeypatch, cpu_has_avx512):
    """avx512=False caps x264's instruction sets below AVX-512 on a CPU that has it (x264's
    AVX-512 code gave different bytes of the same frames from run to run: bench/video_bytes.py),
    and changes nothing elsewhere; the default leaves x264's own choice."""
    import facedyn.io.media as media

    monkeypatch.setattr(media, "_cpu_has_avx512", lambda: cpu_has_avx512)
    base = {"crf": "18", "preset": "veryfast", "threads": "1"}
    assert media._x264_options(18, "veryfast") == base
    capped = media._x264_options(18, "veryfast", avx512=False)
    if cpu_has_avx512:
        sets = capped.pop("x264-params").removeprefix("asm=").split(",")
        assert "AVX2" in sets and not any(s.startswith("AVX512") for s in sets)
    assert capped == base


def test_video_without_avx512_code_is_written_and_read_back(tmp_path):
    """The capped encoder (the workflow's videos) writes a file FFmpeg reads back frame for
    frame, twice the same bytes; on this CPU or any other."""
    import facedyn.io.media as media

    frames = moving_frames(20, 48, 64)
    a, b = tmp_path / "a.mp4", tmp_path / "b.mp4"
    for path in (a, b):
        media.write_video(path, frames, FPS, preset="veryfast", avx512=False)
    assert a.read_bytes() == b.read_bytes()
    back = np.stack(list(iter_frames(a)))
    assert back.shape == frames.shape
    assert np.abs(back.astype(int) - frames).mean() < 3
