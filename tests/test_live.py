"""``facedyn live``: streaming equals batch, the outputs, the drop policy and bad input.

The command-line tests run the real console entry point in a child process
(``python -m facedyn.cli live ...``) with the sound on its standard input, as a user pipes it.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
import warnings
from pathlib import Path

import av
import cv2
import numpy as np
import pytest
import soundfile as sf
from test_model import _rewrite
from test_synthesis import FPS, _dataset, _speech

from facedyn import errors
from facedyn.cli import main
from facedyn.io.media import Audio, probe_video, read_audio
from facedyn.render.texture import TextureRenderer
from facedyn.speech.features import StreamingPeriodogram
from facedyn.synthesis._live_out import LatencyLog, _Series
from facedyn.synthesis.live import FileSource, LiveParams, PcmSource, run_live
from facedyn.synthesis.synthesizer import FitParams, Synthesizer, TrainingClip, fit_face_model

ENV = {**os.environ, "OMP_NUM_THREADS": "1"}


# ------------------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """A small fitted model (24 points, 400x400 frames) with textures, saved to disk."""
    from facedyn.speech.features import AudioParams

    rng = np.random.default_rng(7)
    tracks, audio = _dataset(rng, T=900)
    with warnings.catch_warnings():
        # 600 frames: the output-error refinement stops at max_iter (it warns, and records
        # converged=False); these tests are about the live path, not the identification
        warnings.filterwarnings(
            "ignore", "oe_refine stopped at max_iter", errors.FacedynConvergenceWarning
        )
        model = fit_face_model(
            [TrainingClip(tracks, audio, (0, 600))],
            AudioParams(lead_ms=25.0),
            FitParams(textures=False, seed=1),
        )
    # textures: smooth random images (even size, as YUV 4:2:0 needs)
    frames = [
        cv2.GaussianBlur(rng.integers(0, 256, (400, 400, 3), dtype=np.uint8), (0, 0), 3)
        for _ in range(6)
    ]
    renderer = TextureRenderer(triangles=model.triangles).fit(tracks.points[:6], frames)
    model = dataclasses.replace(model, renderer=renderer)
    path = tmp_path_factory.mktemp("live") / "model.npz"
    model.save(path)
    return model, path


@pytest.fixture(scope="module")
def speech():
    """3 s of speech-like noise syllables at 44.1 kHz, stereo int16 (two different channels)."""
    rng = np.random.default_rng(3)
    left = _speech(rng, 3.0, 44100)
    right = np.roll(left, 300) * 0.5
    return np.round(np.stack([left, right], axis=1) * 32767).astype(np.int16)


def live_cli(args, stdin: bytes | None = None, **kw) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "facedyn.cli", "live", *map(str, args)]
    return subprocess.run(cmd, input=stdin, capture_output=True, env=ENV, timeout=300, **kw)


def synth_cli(args) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "facedyn.cli", "synthesize", *map(str, args)]
    return subprocess.run(cmd, capture_output=True, env=ENV, timeout=300)


def assert_nothing_written(folder: Path, *paths: Path) -> None:
    for p in paths:
        assert not p.exists(), f"{p} was written although the run failed"
    left = [p.name for p in folder.iterdir() if p.name.startswith(".")]
    assert not left, f"temporary files left behind: {left}"


# ------------------------------------------------------- the streaming API live relies on
@pytest.mark.parametrize("rate", [16000, 44100, 48000])
@pytest.mark.parametrize("lead_ms", [0.0, 80.0, -30.0])
def test_samples_needed_is_exactly_when_push_emits_the_frame(rate, lead_ms):
    s = StreamingPeriodogram(rate, FPS, 40.0, 256, True, lead_ms)
    for t in (0, 1, 7, 59, 60, 133):
        n = s.samples_needed(t)
        a = StreamingPeriodogram(rate, FPS, 40.0, 256, True, lead_ms)
        a.push(np.zeros(n - 1))
        assert a.frames_emitted <= t, (t, n)
        a.push(np.zeros(1))
        assert a.frames_emitted == t + 1, (t, n)
    with pytest.raises(errors.AudioFeatureError, match="frame=-1"):
        s.samples_needed(-1)


def test_step_frames_gives_the_batch_u_and_y(model_file):
    model, _ = model_file
    x = _speech(np.random.default_rng(1), 2.0, 16000)
    batch = Synthesizer(model, mode="gaussian", seed=4).synthesize(Audio(x, 16000))
    s = Synthesizer(model, mode="gaussian", seed=4)
    s.start(16000)
    parts = [s.step_frames(x[i : i + 333]) for i in range(0, x.size, 333)]
    parts.append(s.finish_frames())
    for key, ref in (("u", batch.u), ("y", batch.y[0]), ("points", batch.points[0])):
        got = np.concatenate([getattr(p, key) for p in parts])
        assert got.shape == ref.shape, key
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9, err_msg=key)


def test_latency_histogram_quantiles():
    s = _Series()
    values = np.linspace(0.001, 0.100, 1000)  # 1 ... 100 ms
    for v in values:
        s.add(v)
    summ = s.summary()
    assert summ["n"] == 1000
    assert summ["max_ms"] == pytest.approx(100.0)
    assert summ["mean_ms"] == pytest.approx(values.mean() * 1e3)
    # bin edges are 10**(1/100) apart: quantiles within 2.4 % above the exact ones
    for q, key in ((0.5, "p50_ms"), (0.95, "p95_ms"), (0.99, "p99_ms")):
        exact = np.quantile(values, q) * 1e3
        assert exact * 0.995 <= summ[key] <= exact * 1.024, (key, summ[key], exact)
    assert _Series().summary() == {"n": 0}


# --------------------------------------------------------------------- equivalence (CLI)
@pytest.mark.parametrize(
    ("mode", "fmt", "channels"), [("full", "s16le", 2), ("gaussian", "f32le", 1)]
)
def test_live_from_a_pipe_equals_synthesize_from_the_file(
    model_file, speech, tmp_path, mode, fmt, channels
):
    _, model = model_file
    if fmt == "s16le":
        data = speech[:, :channels]
        wav = tmp_path / "speech.wav"
        sf.write(wav, data, 44100, subtype="PCM_16")
        raw = data.astype("<i2").tobytes()
    else:
        data = (speech[:, :channels].astype(np.float32) / 32768 * 0.9).astype(np.float32)
        wav = tmp_path / "speech.wav"
        sf.write(wav, data, 44100, subtype="FLOAT")
        raw = data.astype("<f4").tobytes()
    live_t, batch_t = tmp_path / "live.npz", tmp_path / "batch.npz"
    args = ["--model", model, "--rate", 44100, "--channels", channels, "--format", fmt]
    args += ["--mode", mode, "--seed", 9, "--trajectories", live_t]
    run = live_cli(args, stdin=raw)
    assert run.returncode == 0, run.stderr.decode()
    err = run.stderr.decode()
    assert "latency (last needed sample -> written)" in err and "dropped 0" in err
    b = synth_cli(["--model", model, "--audio", wav, "--mode", mode, "--seed", 9])
    assert b.returncode == 2  # nothing to write without outputs: the same rule as live
    b = synth_cli(["--model", model, "--audio", wav, "--mode", mode, "--seed", 9,
                   "--trajectories", batch_t])  # fmt: skip
    assert b.returncode == 0, b.stderr.decode()
    with np.load(live_t) as lv, np.load(batch_t) as bt:
        assert sorted(lv.files) == sorted(bt.files)
        assert lv["points"].shape == bt["points"].shape == (1, 180, 24, 2)
        for key in ("fps", "mode", "seed", "facedyn_version"):
            assert lv[key] == bt[key], key
        # identical up to the rounding of the streaming periodogram (about 1e-13): u and y in
        # float64, the points stored as float32 (1 ulp at 300 px is 3e-5 px)
        np.testing.assert_allclose(lv["u"], bt["u"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(lv["y"], bt["y"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(lv["points"], bt["points"], rtol=0, atol=1e-4)


# --------------------------------------------------------------------- outputs (in process)
class _SlowStream(io.BytesIO):
    """A consumer that takes ``delay`` seconds per frame (the header is instant)."""

    def __init__(self, delay: float) -> None:
        super().__init__()
        self.delay = delay

    def write(self, b) -> int:
        if bytes(b[:5]) == b"FRAME":
            time.sleep(self.delay)
        return super().write(b)


def _y4m_frames(data: bytes) -> tuple[str, list[np.ndarray]]:
    header, _, rest = data.partition(b"\n")
    w = int(header.split(b" W")[1].split()[0])
    h = int(header.split(b" H")[1].split()[0])
    size = w * h * 3 // 2
    frames = []
    while rest:
        assert rest[:6] == b"FRAME\n"
        frames.append(np.frombuffer(rest[6 : 6 + size], np.uint8).reshape(h * 3 // 2, w))
        rest = rest[6 + size :]
    return header.decode(), frames


def test_y4m_mp4_and_trajectories_hold_every_frame_in_sync(model_file, tmp_path):
    model, path = model_file
    x = _speech(np.random.default_rng(5), 2.0, 16000)
    wav = tmp_path / "s.wav"
    sf.write(wav, x, 16000, subtype="FLOAT")
    stream = io.BytesIO()
    out, traj, lat = tmp_path / "live.mp4", tmp_path / "t.npz", tmp_path / "lat.json"
    summary = run_live(
        model,
        FileSource(wav, paced=False),
        LiveParams(seed=2, display="wait"),
        y4m=stream,
        out=out,
        trajectories=traj,
        latency_json=lat,
    )
    n = int(2.0 * FPS)
    assert summary.frames == summary.displayed == n and summary.stopped == "end of input"
    header, frames = _y4m_frames(stream.getvalue())
    assert header == "YUV4MPEG2 W400 H400 F60:1 Ip A1:1 C420jpeg XYSCSS=420JPEG"
    assert len(frames) == n
    # the display shows the rendered shapes of the trajectories, frame by frame
    with np.load(traj) as t:
        pts = t["points"][0].astype(np.float64)
    for i in (0, n // 2, n - 1):
        want = cv2.cvtColor(model.renderer.render(pts[i]), cv2.COLOR_RGB2YUV_I420)
        assert np.abs(frames[i].astype(int) - want).max() <= 1, i  # float32 storage of pts
    # FFmpeg reads the stream as YUV4MPEG2
    stream.seek(0)
    with av.open(stream, format="yuv4mpegpipe") as c:
        assert c.streams.video[0].format.name == "yuv420p"
        decoded = [f.to_ndarray() for f in c.decode(video=0)]  # planar I420, (H * 3/2, W)
    assert len(decoded) == n
    np.testing.assert_array_equal(decoded[3], frames[3])
    # the MP4: every frame, the whole sound, same duration as the batch path's
    info = probe_video(out)
    assert (info.n_frames, info.width, info.height) == (n, 400, 400)
    sound = read_audio(out)
    assert sound.rate == 16000 and abs(sound.samples.size - x.size) <= 1
    doc = json.loads(lat.read_text())
    assert doc["frames"] == n and doc["params"]["seed"] == 2
    assert sum(r["frames"] for r in doc["per_second"]) == n
    assert doc["delay_goal_ms"] == pytest.approx(20 + 1000 / FPS)
    # the look-ahead is the model's and is part of the reported lag of the face
    assert doc["lookahead_ms"] == pytest.approx(model.lead_ms)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    del path


@pytest.mark.parametrize("display", ["drop", "wait"])
def test_a_slow_consumer_drops_display_frames_not_motion(model_file, tmp_path, display):
    model, _ = model_file
    x = _speech(np.random.default_rng(6), 1.0, 16000)
    wav = tmp_path / "s.wav"
    sf.write(wav, x, 16000, subtype="FLOAT")
    traj = tmp_path / "t.npz"
    slow = _SlowStream(0.05)  # 20 frames/s for a 60 frames/s stream, fed as fast as possible
    summary = run_live(
        model,
        FileSource(wav, paced=False),
        LiveParams(display=display, queue=2),
        y4m=slow,
        trajectories=traj,
    )
    _, frames = _y4m_frames(slow.getvalue())
    assert summary.frames == 60 and len(frames) == summary.displayed
    dropped = summary.dropped_queue + summary.dropped_late
    assert summary.displayed + dropped == 60
    if display == "drop":
        # the engine never waits: at most the queue (2) and the frame being written get out
        # before the stream ends, and the last frame shown is the newest one
        assert dropped > 0 and summary.dropped_queue > 0
        assert summary.displayed < 60
    else:
        assert dropped == 0 and summary.displayed == 60
    with np.load(traj) as t:
        assert t["points"].shape[1] == 60  # the motion has every frame either way


def test_paced_file_source_releases_at_real_time(tmp_path):
    x = np.zeros(4000, np.float32)  # 0.25 s at 16 kHz
    wav = tmp_path / "s.wav"
    sf.write(wav, x, 16000, subtype="FLOAT")
    src = FileSource(wav, paced=True, chunk_ms=50)
    chunks = list(src)
    assert [c.samples.size for c in chunks] == [800] * 5
    t0 = chunks[0].origin
    for k, c in enumerate(chunks):
        # never released before its last sample is spoken
        assert c.arrival >= t0 + (k + 1) * 800 / 16000
        assert c.origin == t0


# ----------------------------------------------------------------------- closed pipe / SIGINT
def test_consumer_closing_the_pipe_is_a_clean_stop(model_file, tmp_path):
    _, model = model_file
    x = _speech(np.random.default_rng(8), 20.0, 16000)
    wav = tmp_path / "s.wav"
    sf.write(wav, x, 16000, subtype="PCM_16")
    out, traj = tmp_path / "live.mp4", tmp_path / "t.npz"
    cmd = [sys.executable, "-m", "facedyn.cli", "live", "--model", str(model), "--audio"]
    cmd += [str(wav), "--y4m", "--out", str(out), "--trajectories", str(traj)]
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV) as proc:
        proc.stdout.readline()  # the header
        proc.stdout.read(5 * (6 + 400 * 400 * 3 // 2))  # five frames, then the player goes away
        proc.stdout.close()
        err = proc.stderr.read().decode()
        assert proc.wait(timeout=120) == 0, err
    assert "closed the pipe" in err and "stopped cleanly" in err
    assert "Traceback" not in err and "Exception ignored" not in err
    # policy: the outputs are finalised with the frames made so far, video and sound together
    with np.load(traj) as t:
        n = t["points"].shape[1]
    assert 5 <= n < 20 * FPS
    assert probe_video(out).n_frames == n
    assert abs(read_audio(out).duration - n / FPS) <= 1.5 / FPS
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_ctrl_c_finalises_the_outputs_and_exits_130(model_file, tmp_path):
    _, model = model_file
    x = _speech(np.random.default_rng(9), 20.0, 16000)
    wav = tmp_path / "s.wav"
    sf.write(wav, x, 16000, subtype="PCM_16")
    out = tmp_path / "live.mp4"
    cmd = [sys.executable, "-m", "facedyn.cli", "live", "--model", str(model), "--audio"]
    cmd += [str(wav), "--y4m", "--out", str(out)]
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV) as proc:
        proc.stdout.readline()
        proc.stdout.read(3 * (6 + 400 * 400 * 3 // 2))
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
        err = err.decode()
        assert proc.returncode == 130, err
    assert "stopped: interrupted" in err and "Traceback" not in err
    n = probe_video(out).n_frames
    assert 3 <= n < 20 * FPS


# --------------------------------------------------------------------------- bad input (CLI)
def test_stream_that_is_not_a_whole_number_of_sample_frames(model_file, tmp_path):
    _, model = model_file
    out, traj = tmp_path / "o.mp4", tmp_path / "t.npz"
    raw = np.zeros((16000, 2), "<i2").tobytes() + b"\x01"  # 1 s of stereo s16le + 1 byte
    run = live_cli(
        ["--model", model, "--rate", 16000, "--channels", 2, "--out", out, "--trajectories", traj],
        stdin=raw,
    )
    err = run.stderr.decode()
    assert run.returncode == 3, err
    assert "PcmFormatError" not in err and "Traceback" not in err
    assert "stdin ended after 64001 bytes" in err and "4 bytes each" in err
    assert "1 stray byte" in err and "--format and --channels" in err
    assert_nothing_written(tmp_path, out, traj)


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--rate", 0], ["--rate 0", "integer in 1..768000"]),
        (["--rate", -16000], ["--rate -16000"]),
        (["--rate", 16000, "--channels", 0], ["--channels 0", "channel count"]),
        ([], ["give --rate"]),
        (["--rate", 16000, "--no-pace"], ["--no-pace applies to --audio"]),
        (["--rate", 16000, "--queue", 0], ["queue=0 must be an integer >= 1"]),
    ],
)
def test_invalid_rate_and_channels(model_file, tmp_path, capsys, args, words):
    _, model = model_file
    traj = tmp_path / "t.npz"
    code = main(["live", "--model", str(model), *map(str, args), "--trajectories", str(traj)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("facedyn live: error: ") and "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert_nothing_written(tmp_path, traj)


def test_rate_option_with_a_sound_file_is_refused(model_file, tmp_path):
    _, model = model_file
    wav = tmp_path / "s.wav"
    sf.write(wav, np.zeros(1600, np.float32), 16000)
    run = live_cli(["--model", model, "--audio", wav, "--rate", 16000, "--trajectories", "t.npz"])
    assert run.returncode == 2 and "carries its own" in run.stderr.decode()


def test_integer_pcm_declared_as_float_is_named(model_file, tmp_path):
    _, model = model_file
    speechy = np.round(_speech(np.random.default_rng(2), 1.0, 16000) * 30000).astype("<i2")
    traj = tmp_path / "t.npz"
    run = live_cli(
        ["--model", model, "--rate", 16000, "--format", "f32le", "--trajectories", traj],
        stdin=speechy.tobytes(),
    )
    err = run.stderr.decode()
    assert run.returncode == 3, err
    assert "not f32le" in err and "--format s16le" in err
    assert_nothing_written(tmp_path, traj)


def test_nan_float_samples_and_empty_input(model_file, tmp_path):
    model, _ = model_file
    x = np.zeros(8000, "<f4")
    x[5000] = np.nan
    r, w = os.pipe()
    os.write(w, x.tobytes())
    os.close(w)
    with pytest.raises(errors.InvalidSamplesError, match=r"sample 5000 \(0\.312 s\) is NaN"):
        run_live(model, PcmSource(r, 16000, fmt="f32le"), trajectories=tmp_path / "t.npz")
    os.close(r)
    r, w = os.pipe()
    os.close(w)
    with pytest.raises(errors.PcmFormatError, match="without a single sample"):
        run_live(model, PcmSource(r, 16000), trajectories=tmp_path / "t.npz")
    os.close(r)
    r, w = os.pipe()
    os.write(w, np.zeros(100, "<i2").tobytes())  # 6 ms: less than a frame
    os.close(w)
    with pytest.raises(errors.AudioTooShortError, match="less than one video frame"):
        run_live(model, PcmSource(r, 16000), trajectories=tmp_path / "t.npz")
    os.close(r)
    assert_nothing_written(tmp_path, tmp_path / "t.npz")


def test_model_file_from_another_version(model_file, tmp_path):
    _, model = model_file
    header: dict = {}

    def newer(h: dict, entries: dict) -> None:
        h["format_version"] += 1
        header.update(h)

    bad = _rewrite(model, tmp_path / "future.npz", newer)
    out, traj = tmp_path / "o.mp4", tmp_path / "t.npz"
    run = live_cli(
        ["--model", bad, "--rate", 16000, "--out", out, "--trajectories", traj],
        stdin=np.zeros(16000, "<i2").tobytes(),
    )
    err = run.stderr.decode()
    assert run.returncode == 3, err
    assert str(bad) in err and f"format_version {header['format_version']}" in err
    assert "upgrade facedyn" in err and "Traceback" not in err
    assert_nothing_written(tmp_path, out, traj)


def test_outputs_that_need_textures_or_a_target(model_file, tmp_path):
    model, _ = model_file
    bare = dataclasses.replace(model, renderer=None)
    wav = tmp_path / "s.wav"
    sf.write(wav, np.zeros(1600, np.float32), 16000)
    with pytest.raises(errors.RenderError, match="fitted without textures"):
        run_live(bare, FileSource(wav, paced=False), out=tmp_path / "o.mp4")
    with pytest.raises(errors.ConfigError, match="nothing to write"):
        run_live(model, FileSource(wav, paced=False))
    with pytest.raises(errors.ConfigError, match="display must be"):
        LiveParams(display="skip")
    with pytest.raises(errors.ConfigError, match="queue=0 must be an integer >= 1"):
        LiveParams(queue=0)
    assert_nothing_written(tmp_path, tmp_path / "o.mp4")


def test_error_mid_stream_removes_every_output(model_file, tmp_path):
    model, _ = model_file
    # 2 s of good sound, then a stray byte: frames were made, then the stream proves bad
    raw = np.zeros(32000, "<i2").tobytes() + b"\x00"
    r, w = os.pipe()
    writer = threading.Thread(target=lambda: (os.write(w, raw), os.close(w)))
    writer.start()
    out, traj, lat = tmp_path / "o.mp4", tmp_path / "t.npz", tmp_path / "l.json"
    with pytest.raises(errors.PcmFormatError, match="stray byte"):
        run_live(model, PcmSource(r, 16000), out=out, trajectories=traj, latency_json=lat)
    writer.join()
    os.close(r)
    assert_nothing_written(tmp_path, out, traj, lat)


def test_latency_log_counts_drops_per_second():
    log = LatencyLog(fps=60.0)
    log.written(0, 0.002, 0.030)
    log.written(61, 0.004, 0.020)
    log.dropped(62, late=False)
    log.dropped(63, late=True)
    rows = log.per_second()
    assert [r["second"] for r in rows] == [0, 1]
    assert rows[1]["frames"] == 1 and rows[1]["dropped"] == 2
    assert rows[1]["latency_mean_ms"] == pytest.approx(4.0)
    assert log.dropped_late == log.dropped_queue == 1
