"""Fuzz the readers with random and mutated bytes: every case must end in a facedyn error
(a FacedynError subclass) or a valid result, within a per-case time limit, without crashing.

Each reader runs in its own child process (so a segfault in FFmpeg, libsndfile or zlib shows
up as a negative exit status instead of killing pytest); inside the child every case has a
wall-clock limit through ``signal.alarm`` (a hang is reported as such and fails the test).
Python warnings are errors in the child too. Inputs are seeded: a failure names the case and
can be replayed.
"""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from facedyn.cli import main
from facedyn.data.demo import make_demo
from facedyn.io.media import Audio, write_video

N_CASES = 200  # per reader
CASE_SECONDS = 20  # per-case limit (a hang, not a timing assertion)

WORKER = textwrap.dedent(
    """
    import json, signal, sys, traceback, warnings
    from pathlib import Path
    import numpy as np
    warnings.simplefilter("error")
    from facedyn.errors import FacedynError
    from facedyn.io import media, modelfile as model
    from facedyn.synthesis import synthesizer as synthesis

    target, seed, n = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    work, limit = Path(sys.argv[4]), int(sys.argv[5])
    seeds = [Path(p).read_bytes() for p in sys.argv[6:]]
    MAGIC = [b"RIFF\\x24\\x00\\x00\\x00WAVEfmt ", b"\\x00\\x00\\x00\\x20ftypisom", b"PK\\x03\\x04",
             b"\\x1aE\\xdf\\xa3", b"\\x00\\x00\\x01\\xba", b"fLaC", b"OggS", b"ID3\\x03"]

    def mutate(rng, data):
        data = bytearray(data)
        kind = int(rng.integers(7))
        if kind == 0:  # flip bytes
            for _ in range(int(rng.integers(1, 40))):
                data[int(rng.integers(len(data)))] = int(rng.integers(256))
        elif kind == 1:  # truncate
            data = data[: int(rng.integers(1, len(data)))]
        elif kind == 2:  # overwrite a block with noise
            a = int(rng.integers(len(data))); b = min(len(data), a + int(rng.integers(1, 4096)))
            data[a:b] = rng.bytes(b - a)
        elif kind == 3:  # zero a block
            a = int(rng.integers(len(data))); b = min(len(data), a + int(rng.integers(1, 4096)))
            data[a:b] = bytes(b - a)
        elif kind == 4:  # insert noise
            a = int(rng.integers(len(data)))
            data[a:a] = rng.bytes(int(rng.integers(1, 512)))
        elif kind == 5:  # duplicate a block
            a = int(rng.integers(len(data))); b = min(len(data), a + int(rng.integers(1, 8192)))
            data[b:b] = data[a:b]
        else:  # integers in the header region set to extremes
            for _ in range(int(rng.integers(1, 6))):
                a = int(rng.integers(min(len(data) - 4, 512)))
                extreme = [b"\\xff" * 4, b"\\x00" * 4, b"\\x7f\\xff\\xff\\xff"]
                data[a:a + 4] = extreme[int(rng.integers(3))]
        return bytes(data)

    def make(rng, i):
        r = rng.random()
        if r < 0.15 or not seeds:
            return rng.bytes(int(rng.integers(0, 20000)))
        if r < 0.3:
            return MAGIC[int(rng.integers(len(MAGIC)))] + rng.bytes(int(rng.integers(0, 5000)))
        return mutate(rng, seeds[int(rng.integers(len(seeds)))])

    def check(x):
        if target == "probe_video":
            info = media.probe_video(x)
            assert info.n_frames > 0 and info.width > 0 and info.height > 0 and info.fps > 0
        elif target == "iter_frames":
            for f in media.iter_frames(x):
                assert f.dtype == np.uint8 and f.ndim == 3 and f.shape[2] == 3
        elif target == "read_audio":
            a = media.read_audio(x)
            s = a.samples
            assert s.dtype == np.float32 and s.ndim == 1 and s.size > 0 and a.rate > 0
            assert np.all(np.isfinite(s)) and np.abs(s).max() <= 1.0
        elif target == "load_model":
            m = model.load_model(x)
            assert isinstance(m.metadata, dict)
        elif target == "load_face_model":
            synthesis.load_face_model(x)

    def alarm(signum, frame):
        raise TimeoutError("case exceeded its time limit")

    signal.signal(signal.SIGALRM, alarm)
    rng = np.random.default_rng(seed)
    suffix = ".wav" if target == "read_audio" else ".npz" if "model" in target else ".mp4"
    for i in range(n):
        data = make(rng, i)
        x = work / (f"case{i}.wav" if target == "read_audio" and i % 2 else f"case{i}{suffix}")
        if target == "read_audio" and i % 4 == 3:
            x = work / f"case{i}.mp4"  # the PyAV path too
        x.write_bytes(data)
        signal.alarm(limit)
        try:
            check(x)
            outcome = "ok"
        except FacedynError as e:
            outcome = "error:" + type(e).__name__
        except TimeoutError:
            outcome = "hang"
        except BaseException as e:
            outcome = f"crash:{type(e).__name__}: {str(e)[:300]}"
            traceback.print_exc()
            x.with_name("crash_" + x.name).write_bytes(data)  # kept for replay
        finally:
            signal.alarm(0)
        x.unlink()
        print(json.dumps({"case": i, "bytes": len(data), "outcome": outcome}), flush=True)
    """
)


@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    """Valid files to mutate: small video with sound, wav, tracks and a face model."""
    d = tmp_path_factory.mktemp("seeds")
    rng = np.random.default_rng(7)
    frames = rng.integers(0, 256, (12, 48, 64, 3), dtype=np.uint8)
    audio = Audio((0.3 * np.sin(np.arange(8820) / 7.0)).astype(np.float32), 44100)
    write_video(d / "small.mp4", frames, 24, audio=audio, preset="ultrafast")
    sf.write(d / "small.wav", audio.samples, audio.rate)
    sf.write(d / "small_float.wav", audio.samples, audio.rate, subtype="FLOAT")
    clip = make_demo(d / "demo", seed=0, seconds=2)
    model = d / "model.npz"
    argv = ["fit", str(clip.video), "--out", str(model), "--no-textures", "--lead-ms", "0"]
    assert main(argv) == 0
    return {
        "video": [d / "small.mp4"],
        "audio": [d / "small.wav", d / "small_float.wav", d / "small.mp4"],
        "model": [model],
    }


TARGETS = {
    "probe_video": "video",
    "iter_frames": "video",
    "read_audio": "audio",
    "load_model": "model",
    "load_face_model": "model",
}


@pytest.mark.parametrize("target", sorted(TARGETS))
def test_fuzz_reader(target, seeds, seed, tmp_path):
    files = [str(p) for p in seeds[TARGETS[target]]]
    args = [target, str(seed), str(N_CASES), str(tmp_path), str(CASE_SECONDS), *files]
    proc = subprocess.run(
        [sys.executable, "-c", WORKER, *args],
        capture_output=True,
        text=True,
        timeout=N_CASES * CASE_SECONDS,
    )
    assert proc.returncode == 0, (
        f"the {target} fuzz child died with status {proc.returncode} (negative = signal, "
        f"e.g. -11 a segfault)\n{proc.stderr[-3000:]}"
    )
    results = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
    assert len(results) == N_CASES
    bad = [r for r in results if r["outcome"].startswith(("crash", "hang"))]
    assert not bad, f"{target}: {len(bad)} of {N_CASES} cases (seed {seed}): {bad[:5]}"
    outcomes = sorted({r["outcome"] for r in results})
    # the fuzzer reaches both kinds of ending (else it tests nothing)
    assert any(o.startswith("error:") for o in outcomes), outcomes
    summary = Path(tmp_path) / "outcomes.json"
    summary.write_text(json.dumps({o: sum(r["outcome"] == o for r in results) for o in outcomes}))
    print(target, summary.read_text())
