"""Benchmark of ``facedyn live``: compute per frame, end-to-end latency, a long stream's endurance.

Usage: .venv/bin/python bench/live.py [--minutes 10] [--skip-long] [--out MD]

Needs ``make demo`` first (results/demo_half/model.npz, data/demo/demo.wav). Four parts, all in
one run, each next to its named peer, the batch path ``facedyn synthesize``:

1. **Compute per frame** (features + step + render) at 640x480 with 200 points: a timing model
   fitted on synthetic 200-point tracks (the mesh of bench/render.py, textures from its texture
   generator), and the demo model (its own point count). Live:
   :func:`facedyn.synthesis.live.run_live`
   unpaced (the engine's own per-frame clock; MP4 encoding is timed separately). Peer:
   ``Synthesizer.synthesize`` + ``TextureRenderer.render`` of every frame, per frame.
2. **End-to-end latency**: the demo's 10 s of speech through ``facedyn live --audio WAV`` paced at
   real time, ``--y4m`` piped into a reader that discards the frames (a player that keeps up),
   with and without ``--out``/``--trajectories``. Delay: from the instant the frame's window
   centre is spoken to the frame written; goal <= half the window + one frame period. Peer: the
   batch path can show frame 0 only after the whole utterance has arrived and been processed.
3. **Endurance**: ``--minutes`` of synthetic speech (facedyn.data._speech) paced at real time, with
   Y4M, MP4 and trajectories; the live process's RSS is sampled every 5 s; latency and delay per
   minute from the ``--latency-json`` rows; A/V sync: the MP4's video vs sound duration, and the
   drift of the delay (slope, ms per minute). Peer: ``facedyn synthesize --out --trajectories``
   on the same sound, wall time and peak RSS (``/usr/bin/time -v``).

Wall-clock numbers come from a shared 2-core machine: the load average is printed with them.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from facedyn._atomic import atomic_path

REPO = Path(__file__).resolve().parents[1]
PY = sys.executable
ENV = {**os.environ, "OMP_NUM_THREADS": "1"}
DEMO_MODEL = REPO / "results/demo_half/model.npz"
DEMO_WAV = REPO / "data/demo/demo.wav"


def load() -> str:
    a, b, c = os.getloadavg()
    return f"load average {a:.2f} {b:.2f} {c:.2f}"


# ------------------------------------------------------------------------- timing model
def timing_model(tmp: Path) -> Path:
    """640x480, 200 points: tracks driven by speech energy through two filters, fitted."""
    sys.path.insert(0, str(REPO / "bench"))
    from render import mesh, texture  # bench/render.py: the 200-point mesh and the textures
    from scipy.signal import lfilter

    from facedyn.data._speech import synthesize_speech
    from facedyn.io.media import Audio
    from facedyn.render.texture import TextureRenderer
    from facedyn.speech.features import AudioParams, frame_periodograms
    from facedyn.synthesis.synthesizer import FitParams, TrainingClip, fit_face_model
    from facedyn.tracking.params import Tracks

    rng = np.random.default_rng(0)
    fps, rate, T = 60.0, 16000, 1800
    x = synthesize_speech(T / fps + 0.1, rate, rng).samples
    P = frame_periodograms(x, rate, fps, T)
    e = P.mean(axis=1)
    drive = (e - e.mean()) / e.std()
    y1 = lfilter([0.4], [1, -0.8], drive) + lfilter([1], [1, -0.9], 0.2 * rng.laplace(size=T))
    y2 = lfilter([0.3, 0.2], [1, -0.5], drive) + 0.2 * rng.laplace(size=T)
    rest = mesh(rng)
    b1, b2 = rng.standard_normal((200, 2)) * 2, rng.standard_normal((200, 2)) * 2
    pts = rest + y1[:, None, None] * b1 + y2[:, None, None] * b2
    tracks = Tracks(
        points=pts.astype(np.float32),
        fps=fps,
        frame_size=(640, 480),
        reference_frame=np.zeros((480, 640, 3), np.uint8),
        reference_points=pts[0].astype(np.float64),
        point_ids=np.arange(200),
        fb_error=np.zeros(200, np.float32),
        mask_polygon=np.zeros((0, 2)),
    )
    model = fit_face_model(
        [TrainingClip(tracks, Audio(x, rate), (0, T // 2))],
        AudioParams(lead_ms=0.0),
        FitParams(textures=False, seed=0),
    )
    k = np.linspace(0, T // 2 - 1, 100).round().astype(int)
    renderer = TextureRenderer(triangles=model.triangles).fit(
        pts[k], [texture(rng) for _ in range(k.size)]
    )
    path = tmp / "timing_model.npz"
    dataclasses.replace(model, renderer=renderer).save(path)
    return path


# ----------------------------------------------------------------------- 1. compute per frame
def compute_per_frame(model_path: Path, wav: Path, tmp: Path) -> dict[str, float]:
    """Per frame, ms: the engine's wall clock, and CPU time (thread) of live and batch paths."""
    from facedyn.io.media import read_audio
    from facedyn.synthesis.live import FileSource, LiveParams, run_live
    from facedyn.synthesis.synthesizer import Synthesizer, load_face_model

    model = load_face_model(model_path)
    summary = run_live(
        model,
        FileSource(wav, paced=False),
        LiveParams(),
        out=tmp / "compute.mp4",
        trajectories=tmp / "compute.npz",
    )
    audio = read_audio(wav)
    x, chunk = audio.samples, round(0.010 * audio.rate)
    # live path, CPU time: 10 ms chunks through step_frames, each new frame rendered
    s = Synthesizer(model)
    s.start(audio.rate)
    cpu_step = cpu_render = 0.0
    n_live = 0
    s_points: list[np.ndarray] = []
    for i in range(0, x.size, chunk):
        c0 = time.thread_time()
        fr = s.step_frames(x[i : i + chunk])
        cpu_step += time.thread_time() - c0
        for p in fr.points:
            c0 = time.thread_time()
            model.renderer.render(p)
            cpu_render += time.thread_time() - c0
            n_live += 1
            s_points.append(p)
    # the warp alone (one texture, no nearest-frame search or JPEG decode), as bench/render.py
    from facedyn.render.texture import warp_piecewise_affine

    r = model.renderer
    k = r.nearest(model.shape.mean_)
    tex = r.texture(k)
    c0 = time.thread_time()
    for p in s_points:
        warp_piecewise_affine(tex, r.shapes_[k], p, r.triangles_, feather_px=r.feather_px)
    cpu_warp = (time.thread_time() - c0) / len(s_points)
    # batch path (facedyn synthesize): the whole sound, then every frame rendered
    w0, c0 = time.perf_counter(), time.thread_time()
    traj = Synthesizer(model).synthesize(audio)
    c1 = time.thread_time()
    for p in traj.points[0]:
        model.renderer.render(p)
    w2, c2 = time.perf_counter(), time.thread_time()
    n = traj.points.shape[1]
    return {
        "points": model.n_points,
        "size": "x".join(map(str, model.frame_size)),
        "frames": summary.frames,
        "live_mean": summary.compute["mean_ms"],
        "live_p50": summary.compute["p50_ms"],
        "live_p99": summary.compute["p99_ms"],
        "live_cpu_step": cpu_step / n_live * 1e3,
        "live_cpu_render": cpu_render / n_live * 1e3,
        "cpu_warp": cpu_warp * 1e3,
        "encode_mean": summary.encode["mean_ms"],
        "batch_wall": (w2 - w0) / n * 1e3,
        "batch_cpu_step": (c1 - c0) / n * 1e3,
        "batch_cpu_render": (c2 - c1) / n * 1e3,
    }


# ------------------------------------------------------------------ live runs (CLI, paced)
class _Drain(threading.Thread):
    """Reads a pipe to its end as fast as it can (a player that keeps up)."""

    def __init__(self, stream) -> None:
        super().__init__(daemon=True)
        self.stream, self.bytes = stream, 0

    def run(self) -> None:
        while True:
            b = self.stream.read(1 << 20)
            if not b:
                return
            self.bytes += len(b)


def rss_mib(pid: int) -> float | None:
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return None
    m = re.search(r"VmRSS:\s+(\d+) kB", text)
    return int(m.group(1)) / 1024 if m else None


def live_run(model: Path, wav: Path, tmp: Path, name: str, files: bool, sample_every=5.0):
    """``facedyn live --audio WAV --y4m [...]`` paced; returns the latency JSON and RSS samples."""
    lat = tmp / f"{name}.json"
    cmd = [PY, "-m", "facedyn.cli", "live", "--model", str(model), "--audio", str(wav)]
    cmd += ["--y4m", "--latency-json", str(lat)]
    if files:
        cmd += ["--out", str(tmp / f"{name}.mp4"), "--trajectories", str(tmp / f"{name}.npz")]
    t0 = time.perf_counter()
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=ENV) as proc:
        drain = _Drain(proc.stdout)
        drain.start()
        err_chunks: list[bytes] = []
        errs = threading.Thread(target=lambda: err_chunks.append(proc.stderr.read()), daemon=True)
        errs.start()
        rss = []
        while proc.poll() is None:
            r = rss_mib(proc.pid)
            if r is not None:
                rss.append((time.perf_counter() - t0, r))
            time.sleep(sample_every)
        drain.join()
        errs.join()
    err = b"".join(err_chunks).decode()
    if proc.returncode != 0:
        raise SystemExit(f"facedyn live failed ({proc.returncode}):\n{err}")
    doc = json.loads(lat.read_text())
    doc["rss"] = rss
    doc["stderr"] = err
    doc["y4m_bytes"] = drain.bytes
    return doc


def av_sync(mp4: Path, fps: float) -> dict[str, float]:
    from facedyn.io.media import probe_video, read_audio

    info = probe_video(mp4)
    sound = read_audio(mp4)
    return {
        "video_s": info.n_frames / fps,
        "audio_s": sound.duration,
        "diff_ms": (info.n_frames / fps - sound.duration) * 1e3,
    }


def batch_peer(model: Path, wav: Path, tmp: Path) -> dict[str, float]:
    cmd = ["/usr/bin/time", "-v", PY, "-m", "facedyn.cli", "synthesize", "--model", str(model)]
    cmd += ["--audio", str(wav), "--out", str(tmp / "batch.mp4")]
    cmd += ["--trajectories", str(tmp / "batch.npz")]
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=ENV)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"facedyn synthesize failed:\n{proc.stderr[-3000:]}")
    m = re.search(r"Maximum resident set size \(kbytes\): (\d+)", proc.stderr)
    return {"seconds": wall, "rss_mib": int(m.group(1)) / 1024 if m else float("nan")}


def per_minute(doc: dict) -> list[dict[str, float]]:
    rows = doc["per_second"]
    out = []
    for minute in range(int(max(r["second"] for r in rows)) // 60 + 1):
        sel = [r for r in rows if r["second"] // 60 == minute and r["frames"]]
        if not sel:
            continue
        n = sum(r["frames"] for r in sel)
        out.append(
            {
                "minute": minute + 1,
                "frames": n,
                "latency_mean": sum(r["latency_mean_ms"] * r["frames"] for r in sel) / n,
                "latency_max": max(r["latency_max_ms"] for r in sel),
                "delay_mean": sum(r["delay_mean_ms"] * r["frames"] for r in sel) / n,
                "delay_max": max(r["delay_max_ms"] for r in sel),
                "dropped": sum(r["dropped"] for r in sel),
            }
        )
    return out


def slope(xs, ys) -> float:
    if len(xs) < 2:
        return float("nan")
    return float(np.polyfit(np.asarray(xs, float), np.asarray(ys, float), 1)[0])


def fmt_stats(s: dict) -> str:
    return f"{s['p50_ms']:.1f} / {s['p95_ms']:.1f} / {s['p99_ms']:.1f} / {s['max_ms']:.1f}"


# ------------------------------------------------------------------------------------ main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0, help="length of the endurance run")
    ap.add_argument("--skip-long", action="store_true", help="no endurance run")
    ap.add_argument("--out", type=Path, default=REPO / "bench/results/live.md")
    args = ap.parse_args()
    for p in (DEMO_MODEL, DEMO_WAV):
        if not p.is_file():
            raise SystemExit(f"{p} is missing: run `make demo` first.")
    import soundfile as sf

    from facedyn.data._speech import synthesize_speech
    from facedyn.synthesis.synthesizer import load_face_model

    demo = load_face_model(DEMO_MODEL)
    lines: list[str] = []

    def say(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    with tempfile.TemporaryDirectory(prefix="facedyn_live_bench_") as d:
        tmp = Path(d)
        say("# facedyn live: compute, latency, endurance")
        say()
        say(
            f"Command: `{Path(PY).name} bench/live.py --minutes {args.minutes:g}"
            f"{' --skip-long' if args.skip_long else ''}` ({load()} at the start; 2 cores "
            "shared with other jobs: wall-clock figures are indicative)."
        )
        # 1. compute
        say()
        say("## Compute per frame (features + step + render), unpaced")
        say()
        say(
            "Milliseconds per frame. Live wall: the engine's own per-frame clock in an unpaced "
            "run (MP4 encoding, x264 veryfast, timed apart). CPU: thread CPU time of the same "
            "work in a loop (10 ms chunks through `step_frames`, each new frame rendered), the "
            "measure a loaded machine disturbs least. Batch: `Synthesizer.synthesize` of the "
            "whole sound, then `render` of every frame (the path of `facedyn synthesize`), per "
            "frame. Sound: the demo's 10 s (44.1 kHz)."
        )
        say()
        say(
            "| model | frame | points | live wall mean / p50 / p99 | live CPU features+step "
            "/ render / total | batch wall total | batch CPU features+step / render / total | "
            "warp alone CPU | live MP4 encode wall | goal <= 5 ms |"
        )
        say("|---|---|---|---|---|---|---|---|---|---|")
        timing = timing_model(tmp)
        for name, path in (("timing model", timing), ("demo model", DEMO_MODEL)):
            r = compute_per_frame(path, DEMO_WAV, tmp)
            live_cpu = r["live_cpu_step"] + r["live_cpu_render"]
            batch_cpu = r["batch_cpu_step"] + r["batch_cpu_render"]
            ok = (
                f"wall mean {'met' if r['live_mean'] <= 5.0 else 'NOT met'}, "
                f"CPU {'met' if live_cpu <= 5.0 else 'NOT met'}"
            )
            say(
                f"| {name} | {r['size']} | {r['points']} | {r['live_mean']:.2f} / "
                f"{r['live_p50']:.2f} / {r['live_p99']:.2f} | {r['live_cpu_step']:.2f} / "
                f"{r['live_cpu_render']:.2f} / {live_cpu:.2f} | {r['batch_wall']:.2f} | "
                f"{r['batch_cpu_step']:.2f} / {r['batch_cpu_render']:.2f} / {batch_cpu:.2f} | "
                f"{r['cpu_warp']:.2f} | {r['encode_mean']:.2f} | {ok} |"
            )
        # 2. latency (demo, paced)
        say()
        say("## End-to-end latency, demo model, 10 s of speech paced at real time (10 ms chunks)")
        say()
        goal = demo.audio_params.window_ms / 2 + 1e3 / demo.fps
        say(
            f"Goal for the delay: half the window + one frame = {goal:.1f} ms. Latency: last "
            "sample a frame needs -> written; delay: the frame's window centre spoken -> "
            "written (median / p95 / p99 / max, ms). Y4M read by a consumer that keeps up."
        )
        say()
        say(
            "| run | frames | shown | dropped | latency | delay | compute | "
            "median delay <= goal | batch peer: first frame after |"
        )
        say("|---|---|---|---|---|---|---|---|---|")
        batch_first = None
        for name, files in (("--y4m", False), ("--y4m --out --trajectories", True)):
            doc = live_run(DEMO_MODEL, DEMO_WAV, tmp, f"demo_{int(files)}", files, 1.0)
            if batch_first is None:
                t0 = time.perf_counter()
                r = subprocess.run(
                    [
                        PY,
                        "-m",
                        "facedyn.cli",
                        "synthesize",
                        "--model",
                        str(DEMO_MODEL),
                        "--audio",
                        str(DEMO_WAV),
                        "--trajectories",
                        str(tmp / "b.npz"),
                    ],
                    capture_output=True,
                    env=ENV,
                    check=True,
                )
                del r
                # the batch path needs the whole utterance (10 s) before it can compute
                batch_first = 10.0 + (time.perf_counter() - t0)
            ok = "yes" if doc["delay"]["p50_ms"] <= goal else "no"
            say(
                f"| `{name}` | {doc['frames']} | {doc['displayed']} | "
                f"{doc['dropped_queue'] + doc['dropped_late']} | {fmt_stats(doc['latency'])} | "
                f"{fmt_stats(doc['delay'])} | {fmt_stats(doc['compute'])} | {ok} "
                f"(p95 {'<=' if doc['delay']['p95_ms'] <= goal else '>'} goal) | "
                f"{batch_first:.1f} s (10 s of sound + synthesize) |"
            )
        say()
        say(f"({load()} after the latency runs.)")
        if args.skip_long:
            write(args.out, lines)
            return
        # 3. endurance
        seconds = 60.0 * args.minutes
        wav = tmp / "long.wav"
        rng = np.random.default_rng(1)
        parts = [synthesize_speech(60.0, 44100, rng).samples for _ in range(int(args.minutes))]
        rest = seconds - 60.0 * len(parts)
        if rest > 0:
            parts.append(synthesize_speech(rest, 44100, rng).samples)
        sf.write(wav, np.concatenate(parts), 44100)
        del parts
        say()
        say(
            f"## Endurance: {args.minutes:g} min of speech (44.1 kHz) paced at real time, "
            "demo model, Y4M + MP4 + trajectories"
        )
        say()
        doc = live_run(DEMO_MODEL, wav, tmp, "long", True, 5.0)
        rows = per_minute(doc)
        rss = doc["rss"]
        say("| minute | frames | latency mean / max ms | delay mean / max ms | dropped | RSS MiB |")
        say("|---|---|---|---|---|---|")
        for row in rows:
            at = [r for t, r in rss if row["minute"] - 1 <= t / 60 < row["minute"]]
            say(
                f"| {row['minute']} | {row['frames']} | {row['latency_mean']:.1f} / "
                f"{row['latency_max']:.1f} | {row['delay_mean']:.1f} / {row['delay_max']:.1f} | "
                f"{row['dropped']} | {(at[-1] if at else float('nan')):.0f} |"
            )
        # the stream: from minute 1 until its sound ends (then the trajectories are written)
        after1 = [(t / 60, r) for t, r in rss if 60 <= t <= seconds]
        rss_slope = slope([a for a, _ in after1], [b for _, b in after1])
        tail = [r for t, r in rss if t > seconds]
        secs = [r for r in doc["per_second"] if r["frames"]]
        drift = slope([r["second"] / 60 for r in secs], [r["delay_mean_ms"] for r in secs])
        lat_drift = slope([r["second"] / 60 for r in secs], [r["latency_mean_ms"] for r in secs])
        sync = av_sync(tmp / "long.mp4", demo.fps)
        peak = max(r for _, r in rss)
        say()
        say(
            f"- whole run: {doc['frames']} frames, shown {doc['displayed']}, dropped "
            f"{doc['dropped_queue'] + doc['dropped_late']}; latency {fmt_stats(doc['latency'])}"
            f" ms; delay {fmt_stats(doc['delay'])} ms (median / p95 / p99 / max); compute "
            f"{fmt_stats(doc['compute'])} ms; MP4 encode {fmt_stats(doc['encode'])} ms"
        )
        say(
            f"- memory (RSS of the live process, sampled every 5 s): {after1[0][1]:.0f} MiB after"
            f" 1 min, {after1[-1][1]:.0f} MiB when the sound ends, slope over minutes 1 to "
            f"{args.minutes:g}: {rss_slope:+.2f} MiB/min; then writing the trajectories file "
            f"peaks at {max(tail, default=float('nan')):.0f} MiB (whole-run peak {peak:.0f} MiB)"
        )
        say(
            f"- latency drift (slope of the per-second mean): {lat_drift:+.3f} ms/min; delay "
            f"drift: {drift:+.3f} ms/min"
        )
        say(
            f"- A/V sync of the MP4: video {sync['video_s']:.3f} s, sound {sync['audio_s']:.3f}"
            f" s, difference {sync['diff_ms']:+.1f} ms (one frame = {1e3 / demo.fps:.1f} ms)"
        )
        say(f"- wall time {doc['wall_seconds']:.1f} s for {seconds:.0f} s of sound ({load()})")
        peer = batch_peer(DEMO_MODEL, wav, tmp)
        say(
            f"- batch peer `facedyn synthesize --out --trajectories` on the same sound: "
            f"{peer['seconds']:.0f} s wall, peak RSS {peer['rss_mib']:.0f} MiB; its first "
            f"frame exists only after the {seconds:.0f} s of sound and that run"
        )
    write(args.out, lines)


def write(out: Path, lines: list[str]) -> None:
    with atomic_path(out) as tmp:
        tmp.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
