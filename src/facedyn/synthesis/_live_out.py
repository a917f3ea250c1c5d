"""Outputs of :mod:`facedyn.synthesis.live`: the display stream, the MP4, the trajectories, the
latency log.

- :class:`Y4MWriter`: YUV4MPEG2 frames written by a thread of their own through a bounded queue,
  so a slow consumer never stalls the engine (the drop policy is stated in
  :mod:`facedyn.synthesis.live`).
- :class:`Mp4Stream`: H.264 + AAC written as the frames and the sound arrive, to a temporary
  name renamed on success (:func:`facedyn._atomic.atomic_path`).
- :class:`TrajectorySpool`: per-frame u, y and points appended to raw files on disk, saved at the
  end in the format of ``facedyn synthesize --trajectories`` (memory stays flat).
- :class:`LatencyLog`: per-frame latency folded into a fixed histogram and per-second rows.
"""

from __future__ import annotations

import collections
import contextlib
import math
import os
import shutil
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from typing import BinaryIO

import av
import cv2
import numpy as np
from numpy.typing import NDArray

from facedyn.io.media import _add_h264, _AudioFeeder, _check_encoder, _video_rate
from facedyn.synthesis.synthesizer import Trajectories

# ------------------------------------------------------------------------------ latency log
_BINS_PER_DECADE = 100
_LO, _HI = -5, 2  # histogram of 10 us ... 100 s


class _Series:
    """Count, mean, max and a log-spaced histogram (about 2.3 % resolution) of one quantity."""

    def __init__(self) -> None:
        self.hist = np.zeros((_HI - _LO) * _BINS_PER_DECADE + 2, np.int64)
        self.n, self.total, self.max = 0, 0.0, -math.inf

    def add(self, seconds: float) -> None:
        v = max(float(seconds), 1e-12)
        b = math.floor((math.log10(v) - _LO) * _BINS_PER_DECADE) + 1
        self.hist[min(max(b, 0), self.hist.size - 1)] += 1
        self.n += 1
        self.total += v
        self.max = max(self.max, v)

    def quantile(self, q: float) -> float:
        """Upper edge of the histogram bin holding quantile ``q`` (seconds)."""
        if self.n == 0:
            return math.nan
        b = int(np.searchsorted(np.cumsum(self.hist), q * self.n, side="left"))
        return min(10.0 ** (_LO + b / _BINS_PER_DECADE), self.max)

    def summary(self) -> dict[str, float]:
        """Milliseconds: mean, p50, p95, p99, max (NaN when empty) and the count."""
        ms = 1e3
        if self.n == 0:
            return {"n": 0}
        return {
            "n": self.n,
            "mean_ms": self.total / self.n * ms,
            "p50_ms": self.quantile(0.5) * ms,
            "p95_ms": self.quantile(0.95) * ms,
            "p99_ms": self.quantile(0.99) * ms,
            "max_ms": self.max * ms,
        }


class LatencyLog:
    """Per-frame timings, thread-safe, in bounded memory per second of stream.

    Four series: ``latency`` (arrival of the last sample a frame needs -> frame written),
    ``delay`` (the frame's window centre spoken -> frame written), ``compute`` (features + step
    + render of the frame) and ``encode`` (MP4 encoding of the frame). ``per_second`` holds one
    row per second of the sound: frames written, mean and max latency and delay (ms), drops.
    """

    def __init__(self, fps: float) -> None:
        self.fps = float(fps)
        self.latency, self.delay = _Series(), _Series()
        self.compute, self.encode = _Series(), _Series()
        self.dropped_late = self.dropped_queue = 0
        self._rows: dict[int, list[float]] = {}
        self._lock = threading.Lock()

    def _row(self, frame: int) -> list[float]:
        # frames, sum latency, max latency, sum delay, max delay, drops
        return self._rows.setdefault(int(frame / self.fps), [0, 0.0, 0.0, 0.0, 0.0, 0])

    def written(self, frame: int, latency: float, delay: float) -> None:
        with self._lock:
            self.latency.add(latency)
            self.delay.add(delay)
            r = self._row(frame)
            r[0] += 1
            r[1] += latency
            r[2] = max(r[2], latency)
            r[3] += delay
            r[4] = max(r[4], delay)

    def dropped(self, frame: int, late: bool) -> None:
        with self._lock:
            if late:
                self.dropped_late += 1
            else:
                self.dropped_queue += 1
            self._row(frame)[5] += 1

    def per_second(self) -> list[dict[str, float]]:
        with self._lock:
            rows = sorted(self._rows.items())
        out = []
        for sec, (n, sl, ml, sd, md, dr) in rows:
            out.append(
                {
                    "second": sec,
                    "frames": int(n),
                    "latency_mean_ms": sl / n * 1e3 if n else math.nan,
                    "latency_max_ms": ml * 1e3,
                    "delay_mean_ms": sd / n * 1e3 if n else math.nan,
                    "delay_max_ms": md * 1e3,
                    "dropped": int(dr),
                }
            )
        return out


# ---------------------------------------------------------------------------- Y4M display
@dataclass
class _Item:
    frame: int
    image: NDArray[np.uint8]
    arrival: float  # perf_counter of the last sample the frame needs
    spoken: float  # perf_counter at which the frame's window centre was spoken


class Y4MWriter:
    """YUV4MPEG2 (4:2:0, BT.601 limited range) on a binary stream, from a writer thread.

    Parameters
    ----------
    stream : binary file object
        Usually ``sys.stdout.buffer``.
    width, height : int
        Frame size (both even).
    fps : float
    log : LatencyLog
        Each frame's latency is recorded when its bytes have been handed to the stream.
    queue : int
        Frames that may wait for the stream.
    drop : bool
        When ``queue`` frames wait already: ``True`` discards the oldest waiting frame (counted
        in ``log``), ``False`` makes :meth:`put` wait until the consumer catches up.
    """

    def __init__(
        self,
        stream: BinaryIO,
        width: int,
        height: int,
        fps: float,
        log: LatencyLog,
        queue: int = 2,
        drop: bool = True,
    ) -> None:
        self.stream, self.log = stream, log
        self.queue, self.drop = int(queue), bool(drop)
        rate = _video_rate(float(fps))
        self.header = (
            f"YUV4MPEG2 W{width} H{height} F{rate.numerator}:{rate.denominator} Ip A1:1 "
            "C420jpeg XYSCSS=420JPEG\n"
        ).encode("ascii")
        self.frames_written = 0
        self.broken: BaseException | None = None  # the error that closed the stream
        self._q: collections.deque[_Item | None] = collections.deque()
        self._cv = threading.Condition()
        self._thread = threading.Thread(target=self._run, name="facedyn-y4m", daemon=True)
        self._thread.start()

    def put(self, item: _Item, stop: threading.Event | None = None) -> None:
        """Queue a frame for display (see the drop policy above).

        Without dropping, waits for room until the consumer reads or ``stop`` is set (the frame
        is then dropped).
        """
        with self._cv:
            if self.broken is not None:
                return
            if self.drop:
                while len(self._q) >= self.queue:
                    old = self._q.popleft()
                    if old is not None:
                        self.log.dropped(old.frame, late=False)
            else:
                while len(self._q) >= self.queue and self.broken is None:
                    if stop is not None and stop.is_set():
                        self.log.dropped(item.frame, late=False)
                        return
                    self._cv.wait(timeout=0.1)
            self._q.append(item)
            self._cv.notify_all()

    def close(self, timeout: float | None = None) -> None:
        """Write what is queued, then stop the thread (give up after ``timeout`` seconds)."""
        with self._cv:
            self._q.append(None)
            self._cv.notify_all()
        self._thread.join(timeout)

    def _write(self, data: bytes | memoryview) -> None:
        self.stream.write(data)

    def _run(self) -> None:
        try:
            self._write(self.header)
            self.stream.flush()
            while True:
                with self._cv:
                    while not self._q:
                        self._cv.wait()
                    item = self._q.popleft()
                    self._cv.notify_all()
                if item is None:
                    return
                yuv = cv2.cvtColor(item.image, cv2.COLOR_RGB2YUV_I420)
                self._write(b"FRAME\n")
                self._write(memoryview(yuv).cast("B"))
                self.stream.flush()
                now = time.perf_counter()
                self.frames_written += 1
                self.log.written(item.frame, now - item.arrival, now - item.spoken)
        except (BrokenPipeError, ConnectionResetError, ValueError, OSError) as exc:
            with self._cv:
                self.broken = exc
                self._q.clear()
                self._cv.notify_all()
            _silence(self.stream)


def _silence(stream: BinaryIO) -> None:
    """Point a closed pipe's file descriptor at /dev/null (no error at interpreter exit)."""
    with contextlib.suppress(AttributeError, OSError, ValueError):
        fd = stream.fileno()
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, fd)
        os.close(null)
    if stream is getattr(sys.stdout, "buffer", None):
        with contextlib.suppress(OSError, ValueError):
            sys.stdout = open(os.devnull, "w")


# ------------------------------------------------------------------------------------- MP4
class Mp4Stream:
    """H.264 + AAC written as frames and sound arrive (``path`` is the temporary name).

    The sound is interleaved as :func:`facedyn.io.media.write_video` does it: after video frame
    ``i``, the samples before ``(i + 1) / fps`` are encoded; :meth:`close` with
    ``all_audio=True`` encodes the rest (the file then holds the whole sound, as the batch
    path's), with ``False`` the sound stops with the last frame (a stopped stream).
    """

    def __init__(
        self, path: Path, width: int, height: int, fps: float, rate: int, crf: int, preset: str
    ) -> None:
        _check_encoder(fps, crf, preset)
        self.rate = _video_rate(float(fps))
        self.audio_rate = int(rate)
        self.c = av.open(os.fspath(path), mode="w", format="mp4", options={"fflags": "+bitexact"})
        self.vs = _add_h264(self.c, width, height, self.rate, crf, preset, avx512=False)
        self.feeder = _AudioFeeder(self.c, None, rate=self.audio_rate)
        self._pending: collections.deque[np.ndarray] = collections.deque()
        self._received = 0
        self.frames = 0
        self._closed = False

    def push_audio(self, x: np.ndarray) -> None:
        """Samples that arrived (float32 mono); encoded as the video reaches them."""
        if x.size:
            self._pending.append(x)
            self._received += x.size

    def _feed_to(self, n: int) -> None:
        while self._pending and self.feeder.pos < n:
            x = self._pending[0]
            take = min(x.size, n - self.feeder.pos)
            self.feeder.feed(x[:take])
            if take == x.size:
                self._pending.popleft()
            else:
                self._pending[0] = x[take:]

    def write(self, image: NDArray[np.uint8]) -> None:
        vf = av.VideoFrame.from_ndarray(image, format="rgb24")
        vf.pts = self.frames
        vf.time_base = Fraction(1) / self.rate
        for packet in self.vs.encode(vf):
            self.c.mux(packet)
        self.frames += 1
        self._feed_to(round(self.frames / self.rate * self.audio_rate))

    def close(self, all_audio: bool) -> None:
        """Flush the encoders and close the file."""
        if self._closed:
            return
        self._closed = True
        try:
            for packet in self.vs.encode(None):
                self.c.mux(packet)
            self._feed_to(self._received if all_audio else self.feeder.pos)
            self._pending.clear()
            self.feeder.finish()
        finally:
            self.c.close()

    def abort(self) -> None:
        """Close the file without flushing (it is about to be removed)."""
        if not self._closed:
            self._closed = True
            with contextlib.suppress(Exception):
                self.c.close()


# ---------------------------------------------------------------------------- trajectories
class TrajectorySpool:
    """u, y and points of every frame, appended to raw files in a temporary folder.

    :meth:`save` writes them with :meth:`facedyn.synthesis.synthesizer.Trajectories.save` (the
    format of
    ``facedyn synthesize --trajectories``, one sample); :meth:`discard` removes the folder.
    """

    def __init__(self, final: Path, fps: float, mode: str, seed: int) -> None:
        final.parent.mkdir(parents=True, exist_ok=True)
        self.dir = Path(
            tempfile.mkdtemp(prefix=f".{final.stem}.", suffix=".spool", dir=final.parent)
        )
        self.final, self.fps, self.mode, self.seed = final, float(fps), mode, int(seed)
        # points are saved as float32 (as Trajectories.save does), so they are spooled so
        self._dtypes = {"u": np.float64, "y": np.float64, "points": np.float32}
        self._files = {k: open(self.dir / f"{k}.raw", "wb") for k in self._dtypes}
        self._shapes: dict[str, tuple[int, ...]] = {}
        self.frames = 0

    def append(self, u: np.ndarray, y: np.ndarray, points: np.ndarray) -> None:
        for k, a in (("u", u), ("y", y), ("points", points)):
            a = np.ascontiguousarray(a, dtype=self._dtypes[k])
            self._shapes[k] = a.shape[1:]
            self._files[k].write(a.tobytes())
        self.frames += u.shape[0]

    def _close_files(self) -> None:
        for fh in self._files.values():
            fh.close()

    def save(self) -> None:
        self._close_files()
        try:
            arrays = {}
            for k, shape in self._shapes.items():
                arrays[k] = np.memmap(
                    self.dir / f"{k}.raw", self._dtypes[k], "r", shape=(self.frames, *shape)
                )
            Trajectories(
                points=arrays["points"][None],
                y=arrays["y"][None],
                u=np.asarray(arrays["u"]),
                fps=self.fps,
                mode=self.mode,
                seed=self.seed,
            ).save(self.final)
            del arrays
        finally:
            self.discard()

    def discard(self) -> None:
        with contextlib.suppress(ValueError):
            self._close_files()
        shutil.rmtree(self.dir, ignore_errors=True)
