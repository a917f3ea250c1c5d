"""Benchmark of facedyn.speech.features.

Default: feature-extraction speed as a multiple of real time for 60 s of 44.1 kHz audio at
60 fps on one core, and peak memory.

``--grid [DIR]``: the measurement behind the ``log_power`` default. On GRID s1 (40 clips,
30 train / 10 test) it fits the audio PCA on the training clips, regresses a mouth-motion
proxy (mean absolute central frame difference in the lower part of the Haar-detected face) on
``u(t)`` with +-2 frame lags (ridge), and prints the held-out R^2 and the variance kept by
4 PCs for log and linear power, plus the per-clip automatic lead estimates.

    .venv/bin/python bench/audio.py
    .venv/bin/python bench/audio.py --grid
"""

from __future__ import annotations

import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_v] = "1"

import argparse  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from facedyn.speech.features import (  # noqa: E402
    AudioParams,
    AudioPCA,
    estimate_lead,
    extract_features,
    frame_periodograms,
)


def bench_speed(seconds: float = 60.0, rate: int = 44100, fps: float = 60.0, reps: int = 5) -> None:
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    rng = np.random.default_rng(0)
    n = int(seconds * rate)
    t = np.arange(n) / rate
    # speech-like: noise bursts and harmonic tones under a syllable-rate envelope
    env = 0.5 * (1 + np.sin(2 * np.pi * 4 * t)) ** 2
    x = (env * (0.1 * rng.standard_normal(n) + 0.2 * np.sin(2 * np.pi * 180 * t))).astype(
        np.float32
    )
    n_frames = int(seconds * fps)
    params = AudioParams(lead_ms=0.0)
    extract_features((x, rate), fps, n_frames, params)  # warm-up
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        extract_features((x, rate), fps, n_frames, params)
        times.append(time.perf_counter() - t0)
    tracemalloc.start()
    extract_features((x, rate), fps, n_frames, params)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    best = min(times)
    print(
        f"input: {seconds:g} s of {rate} Hz mono float32 ({x.nbytes / 2**20:.1f} MiB), {fps:g} fps"
    )
    print(
        f"extract_features: best {best * 1e3:.1f} ms of {reps} "
        f"(median {np.median(times) * 1e3:.1f} ms)"
    )
    print(f"speed: {seconds / best:.0f}x real time on one core")
    print(f"peak traced memory during extraction: {peak / 2**20:.1f} MiB")
    print(f"process max RSS: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.1f} MiB")


def _read_grid_clip(path: Path):
    import av
    import cv2

    with av.open(str(path)) as c:
        frames = [f.to_ndarray(format="gray") for f in c.decode(video=0)]
    with av.open(str(path)) as c:
        chunks = [f.to_ndarray() for f in c.decode(audio=0)]
        rate = c.streams.audio[0].rate
    audio = np.concatenate(chunks, axis=1).astype(np.float32)  # (channels, n) planar fltp
    video = np.stack(frames)
    cascade = cv2.CascadeClassifier(cv2.data.haarcascades + "haarcascade_frontalface_default.xml")
    faces = cascade.detectMultiScale(video[len(video) // 2], 1.1, 5, minSize=(60, 60))
    if len(faces) == 0:
        return None
    x, y, w, h = max(faces, key=lambda f: f[2] * f[3])
    roi = video[:, y + int(0.62 * h) : y + int(1.05 * h), x + int(0.2 * w) : x + int(0.8 * w)]
    # central difference |I(t+1) - I(t-1)|: centred on frame t (a backward difference would
    # be centred on t - 1/2 and bias the lead by half a frame)
    r = roi.astype(np.float32)
    d = np.abs(r[2:] - r[:-2]).mean(axis=(1, 2))
    mouth = np.concatenate([[d[0]], d, [d[-1]]])
    return audio.T, rate, mouth


def _lagged(u: np.ndarray, lags: int) -> np.ndarray:
    T = len(u)
    pad = np.pad(u, ((lags, lags), (0, 0)), mode="edge")
    return np.hstack([pad[lags + L : lags + L + T] for L in range(-lags, lags + 1)])


def bench_grid(grid: Path) -> None:
    clips = sorted(grid.glob("*.mpg"))
    data = []
    for p in clips:
        r = _read_grid_clip(p)
        if r is not None:
            data.append(r)
    print(f"GRID clips with a detected face: {len(data)} of {len(clips)}")
    fps = 25.0
    leads = [estimate_lead(a, rate, fps, m, 200.0) for a, rate, m in data]
    print(
        f"estimate_lead per clip: median {np.median(leads):.0f} ms, IQR "
        f"{np.percentile(leads, 25):.0f}..{np.percentile(leads, 75):.0f} ms"
    )
    n_train = round(0.75 * len(data))
    for log_power in (True, False):
        P = [frame_periodograms(a, rate, fps, len(m), log_power=log_power) for a, rate, m in data]
        basis = AudioPCA(4).fit(np.vstack(P[:n_train]))
        feats = [_lagged(basis.transform(p), 2) for p in P]
        targets = [(m - m.mean()) / (m.std() + 1e-12) for _, _, m in data]
        X = np.vstack(feats[:n_train])
        mu, sd = X.mean(0), X.std(0) + 1e-12
        Xs = (X - mu) / sd
        yv = np.concatenate(targets[:n_train])
        beta = np.linalg.solve(Xs.T @ Xs + 1.0 * np.eye(Xs.shape[1]), Xs.T @ yv)
        Xt = (np.vstack(feats[n_train:]) - mu) / sd
        yt = np.concatenate(targets[n_train:])
        r2 = 1 - np.sum((yt - Xt @ beta) ** 2) / np.sum((yt - yt.mean()) ** 2)
        print(
            f"log_power={log_power!s:5}: held-out R^2 of mouth motion {r2:.2f}; "
            f"4 PCs keep {basis.explained_variance_ratio_.sum():.2f} of the variance"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grid", nargs="?", const="../shared/data/grid/s1", default=None)
    args = ap.parse_args(argv)
    if args.grid is not None:
        g = Path(args.grid)
        if not g.is_dir():
            print(f"GRID folder {g} not found", file=sys.stderr)
            return 1
        bench_grid(g)
    else:
        bench_speed()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
