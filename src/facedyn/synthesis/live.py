"""``facedyn live``: a talking face that follows speech as it arrives, with measured latency.

The identified model (eq. 3) is causal and costs the same for every frame, so it can run on a
live stream. For every video frame, as soon as the sound its analysis window needs has arrived,
the engine computes u(t) from that window (:class:`facedyn.speech.features.StreamingPeriodogram`),
steps the
model one frame (:meth:`facedyn.synthesis.synthesizer.Synthesizer.step_frames`, full /
deterministic /
Gaussian innovations, seeded) and renders the textured face
(:meth:`facedyn.render.texture.TextureRenderer.render`, section 5 of the paper). The motion is the
batch
path's: the same seed and the same sound give the trajectories of ``facedyn synthesize``.

Sources
    Raw PCM on standard input (``--rate``, ``--channels``, ``--format s16le|f32le``), e.g. from
    ``ffmpeg ... -f s16le -`` or ``arecord -t raw``; or a sound file (``--audio FILE``, anything
    :func:`facedyn.io.media.read_audio` reads), released at real time in ``--chunk-ms`` pieces, or
    as fast as the engine takes it (``--no-pace``, for tests and benchmarks).

Outputs
    YUV4MPEG2 on standard output (``--y4m``, for ``| ffplay -``); an MP4 with the sound
    (``--out``); the trajectories (``--trajectories``, the format of ``facedyn synthesize
    --trajectories``); a JSON latency report (``--latency-json``).

Latency
    Per frame: from the arrival of the last sample the frame needs (its window, and the audio
    covering the frame's period, as the batch path's frame count) until the frame is written
    (handed to standard output; without ``--y4m``, to the MP4 encoder / trajectory file). The
    *delay* is measured from the moment the frame's window centre was spoken (for a paced file,
    its real-time instant; for a pipe, the arrival of the bytes that hold it). A summary goes to
    standard error at the end of the stream.

Drop / repeat policy (``--display drop``, the default)
    Frames are never repeated. The MP4 and the trajectories get every frame exactly once, so
    they stay in sync with the sound. The display is allowed to drop frames so that its latency
    stays bounded:

    1. at most ``--queue`` frames (default 2) wait for standard output; a newer frame pushes the
       oldest waiting one out (a slow consumer);
    2. without ``--out``, a frame that is already more than one frame period late when its turn
       to render comes, while a newer frame is ready, is not rendered (a slow machine).

    Both kinds are counted and reported. ``--display wait`` shows every frame instead, and a
    slow consumer then slows the engine down (use it when piping into an encoder, not a player).

Stopping and bad input
    Outputs are written under temporary names and renamed at the end. A stream that stops
    normally (end of input, the consumer of standard output closing the pipe, Ctrl-C) is
    finalised: the MP4 and the trajectories hold the frames made so far (a closed pipe exits
    with status 0, Ctrl-C with 130). An error (bad PCM bytes, NaN samples, a model from another
    version) removes every output of the run and exits with status 2; frames already sent to
    standard output cannot be taken back.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import queue
import signal
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import numpy as np
from numpy.typing import NDArray

from facedyn._atomic import atomic_path
from facedyn._validation import int_in_range, positive
from facedyn._version import __version__
from facedyn.errors import (
    AudioTooShortError,
    ConfigError,
    InvalidSamplesError,
    PcmFormatError,
    RenderError,
)

if TYPE_CHECKING:  # the engine's modules are imported when it runs (`facedyn --help` stays fast)
    from facedyn.io.media import Audio
    from facedyn.synthesis.synthesizer import FaceModel, StreamFrames

__all__ = [
    "PCM_FORMATS",
    "FileSource",
    "LiveParams",
    "LiveSummary",
    "PcmSource",
    "check_pcm_args",
    "run_live",
]

#: Raw sample formats read from standard input: name -> (numpy dtype, bytes per sample).
PCM_FORMATS = {"s16le": ("<i2", 2), "f32le": ("<f4", 4)}
_MAX_RATE = 768_000
_MAX_CHANNELS = 64
# f32le samples are in [-1, 1]; values beyond this are integer PCM read as float.
_F32_LIMIT = 16.0
_EOF = object()


# --------------------------------------------------------------------------------- sources
@dataclass(frozen=True)
class _Chunk:
    samples: NDArray[np.float32]  # mono, [-1, 1]
    arrival: float  # time.perf_counter() when the samples reached the engine's reader
    origin: float | None  # paced file: perf_counter at which sample 0 was spoken


class _Source:
    """A thread that reads sound into a bounded queue, stamping each chunk's arrival."""

    rate: int
    name: str

    def __init__(self, max_queued: int = 256) -> None:
        self._q: queue.Queue[Any] = queue.Queue(maxsize=max_queued)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def _produce(self) -> Iterator[_Chunk]:
        raise NotImplementedError

    def _run(self) -> None:
        try:
            for chunk in self._produce():
                if self._stop.is_set():
                    return
                self._q.put(chunk)
            self._q.put(_EOF)
        except BaseException as exc:  # handed to the engine, which raises it
            self._q.put(exc)

    #: Read ahead in a thread (a live source); False: read when the engine asks (unpaced).
    threaded = True

    def chunks(self, stop: threading.Event | None = None) -> Iterator[_Chunk]:
        """The chunks in order, until the end of the sound or until ``stop`` is set."""
        stop = threading.Event() if stop is None else stop
        if not self.threaded:
            for chunk in self._produce():
                if stop.is_set():
                    return
                yield chunk
            return
        self._thread = threading.Thread(target=self._run, name="facedyn-source", daemon=True)
        self._thread.start()
        while not stop.is_set():
            try:
                item = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            if item is _EOF:
                return
            if isinstance(item, BaseException):
                raise item
            yield item

    def __iter__(self) -> Iterator[_Chunk]:
        return self.chunks()

    def close(self) -> None:
        """Stop reading (the thread ends at its next chunk)."""
        self._stop.set()
        with contextlib.suppress(queue.Empty):
            while True:
                self._q.get_nowait()


def _in_range(value: Any, hi: int) -> bool:
    ok = isinstance(value, int | np.integer) and not isinstance(value, bool)
    return ok and 0 < int(value) <= hi


def check_pcm_args(rate: Any, channels: Any, fmt: str) -> tuple[int, int]:
    if not _in_range(rate, _MAX_RATE):
        raise ConfigError(
            f"--rate {rate!r} is not a sample rate: give the producer's rate in Hz, an integer "
            f"in 1..{_MAX_RATE} (e.g. --rate 16000 for `ffmpeg ... -ar 16000 -f s16le -`)."
        )
    if not _in_range(channels, _MAX_CHANNELS):
        raise ConfigError(
            f"--channels {channels!r} is not a channel count: give the producer's number of "
            f"interleaved channels, an integer in 1..{_MAX_CHANNELS} (e.g. -ac 1 -> --channels 1)."
        )
    if fmt not in PCM_FORMATS:
        raise ConfigError(
            f"--format {fmt!r} is unknown; use one of {', '.join(PCM_FORMATS)} "
            "(ffmpeg's -f s16le or -f f32le)."
        )
    return int(rate), int(channels)


class PcmSource(_Source):
    """Raw interleaved PCM from a file descriptor (standard input), as it arrives.

    Parameters
    ----------
    fd : int
        File descriptor to read (0: standard input).
    rate : int
        Sample rate, Hz.
    channels : int
        Interleaved channels (averaged to mono as :func:`facedyn.io.media.read_audio` does).
    fmt : {"s16le", "f32le"}
        Little-endian signed 16-bit integers (scaled by 1/32768) or 32-bit floats in [-1, 1].
    name : str
        What the messages call the stream.

    Raises
    ------
    PcmFormatError
        A bad rate, channel count or format; a stream whose length is not a whole number of
        sample frames; float samples far outside [-1, 1] (integer PCM declared as f32le).
    InvalidSamplesError
        NaN or Inf float samples.
    """

    def __init__(
        self, fd: int, rate: int, channels: int = 1, fmt: str = "s16le", name: str = "stdin"
    ) -> None:
        super().__init__()
        self.rate, self.channels = check_pcm_args(rate, channels, fmt)
        self.fd, self.fmt, self.name = int(fd), fmt, name
        self.dtype, width = PCM_FORMATS[fmt]
        self.frame_bytes = width * self.channels
        self.bytes_read = 0

    def _convert(self, raw: bytes, first: int) -> NDArray[np.float32]:
        x = np.frombuffer(raw, dtype=self.dtype).reshape(-1, self.channels)
        if self.fmt == "s16le":
            x = x.astype(np.float32) / np.float32(32768.0)
        else:
            with np.errstate(invalid="ignore"):
                big = (np.abs(x) > _F32_LIMIT).any(axis=1)  # Inf too; NaN compares False
            if big.any():
                i = int(np.argmax(big))
                raise PcmFormatError(
                    f"{self.name}: sample {first + i} is {float(np.abs(x[i]).max()):.3g}, far "
                    "outside the [-1, 1] of float audio: the stream is not f32le; for 16-bit "
                    "integer PCM give --format s16le."
                )
            bad = ~np.isfinite(x).all(axis=1)
            if bad.any():
                i = first + int(np.argmax(bad))
                raise InvalidSamplesError(
                    f"{self.name}: sample {i} ({i / self.rate:.3f} s) is NaN; the float stream "
                    "is damaged (or is not f32le: check --format)."
                )
        mono = x[:, 0].copy() if self.channels == 1 else x.mean(axis=1, dtype=np.float32)
        np.clip(mono, -1.0, 1.0, out=mono)
        return mono

    def _produce(self) -> Iterator[_Chunk]:
        rest = b""
        frames = 0
        block = max(self.frame_bytes, 1 << 14)
        while not self._stop.is_set():
            data = os.read(self.fd, block)
            now = time.perf_counter()
            if not data:
                break
            self.bytes_read += len(data)
            data = rest + data
            cut = len(data) - len(data) % self.frame_bytes
            rest = data[cut:]
            if cut:
                x = self._convert(data[:cut], frames)
                frames += x.size
                yield _Chunk(x, now, None)
        if rest:
            raise PcmFormatError(
                f"{self.name} ended after {self.bytes_read} bytes, which is not a whole number "
                f"of {self.fmt} {self.channels}-channel sample frames ({self.frame_bytes} bytes "
                f"each): {len(rest)} stray byte(s). Check that --format and --channels match "
                "what the producer writes (e.g. `ffmpeg -i IN -f s16le -ac 1 -ar 16000 -`)."
            )
        if frames == 0:
            raise PcmFormatError(
                f"{self.name} ended without a single sample; pipe raw PCM into `facedyn live` "
                "(e.g. `ffmpeg -i speech.wav -f s16le -ac 1 -ar 16000 - | facedyn live --rate "
                "16000 ...`) or give --audio FILE."
            )


class FileSource(_Source):
    """A sound file (or a video's sound track), released as a live source would release it.

    Parameters
    ----------
    path : path-like
        Read with :func:`facedyn.io.media.read_audio` (the function ``facedyn synthesize`` uses,
        so both paths see the same samples).
    paced : bool, default True
        Release each chunk at the real-time instant its last sample is spoken; ``False``
        releases the chunks as fast as the engine takes them.
    chunk_ms : float, default 10
        Length of a released chunk.
    """

    def __init__(self, path: str | os.PathLike[str], paced: bool = True, chunk_ms: float = 10.0):
        super().__init__()
        positive(chunk_ms, "--chunk-ms", error=ConfigError)
        from facedyn.io.media import read_audio

        self.audio: Audio = read_audio(path)
        self.rate = self.audio.rate
        self.name = str(path)
        self.paced = self.threaded = bool(paced)
        self.chunk = max(1, round(chunk_ms * 1e-3 * self.rate))

    def _produce(self) -> Iterator[_Chunk]:
        x = self.audio.samples
        origin = time.perf_counter()
        for a in range(0, x.size, self.chunk):
            b = min(x.size, a + self.chunk)
            if self.paced:
                wait = origin + b / self.rate - time.perf_counter()
                if wait > 0:
                    time.sleep(wait)
            yield _Chunk(x[a:b], time.perf_counter(), origin if self.paced else None)


# ---------------------------------------------------------------------------------- engine
@dataclass(frozen=True)
class LiveParams:
    """How ``facedyn live`` runs (the ``facedyn live`` options of the same names).

    Parameters
    ----------
    mode : {"full", "deterministic", "gaussian"}
        Innovations of the model (see :class:`facedyn.synthesis.synthesizer.Synthesizer`).
    seed : int
        Seed of the innovations (sample 0 of ``facedyn synthesize --seed``).
    display : {"drop", "wait"}
        Policy towards a slow consumer of the display stream (see the module docstring).
    queue : int
        Frames that may wait for standard output.
    crf : int
        x264 constant rate factor of the MP4.
    preset : str
        x264 preset of the MP4 (``veryfast``: about 3 ms a 640x480 frame).
    """

    mode: str = "full"
    seed: int = 0
    display: str = "drop"
    queue: int = 2
    crf: int = 18
    preset: str = "veryfast"

    def __post_init__(self) -> None:
        from facedyn.synthesis.synthesizer import MODES

        if self.mode not in MODES:
            raise ConfigError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}.")
        if self.display not in ("drop", "wait"):
            raise ConfigError(f"display must be 'drop' or 'wait', got {self.display!r}.")
        int_in_range(self.queue, "queue", 1, error=ConfigError, hint="frames")


@dataclass(frozen=True)
class LiveSummary:
    """What a live run did and how fast (times in milliseconds).

    Attributes
    ----------
    frames : int
        Frames computed (the trajectories and the MP4 hold all of them).
    displayed : int
        Frames written to standard output (0 without ``--y4m``).
    dropped_queue, dropped_late : int
        Display frames dropped by the policy: the consumer was slow / the frame was late.
    samples, rate : int
        Sound received.
    fps : float
    stopped : str
        ``"end of input"``, ``"consumer closed the pipe"`` or ``"interrupted"``.
    latency, delay, compute, encode : dict
        ``n``, ``mean_ms``, ``p50_ms``, ``p95_ms``, ``p99_ms``, ``max_ms`` of the latency (last
        sample a frame needs -> written), the delay (window centre spoken -> written), the
        compute per frame (features + step + render) and the MP4 encoding per frame.
    delay_goal_ms : float
        Half the analysis window plus one frame period.
    lookahead_ms : float
        The model's look-ahead ``L`` (``FaceModel.lead_ms``): frame ``t`` needs the speech up
        to ``t + L``, so the face lags the voice by ``L`` plus the delay.
    per_second : list of dict
        One row per second of sound (frames, mean/max latency and delay, drops).
    wall_seconds : float
    """

    frames: int
    displayed: int
    dropped_queue: int
    dropped_late: int
    samples: int
    rate: int
    fps: float
    stopped: str
    latency: dict[str, float]
    delay: dict[str, float]
    compute: dict[str, float]
    encode: dict[str, float]
    delay_goal_ms: float
    wall_seconds: float
    per_second: list[dict[str, float]] = field(default_factory=list)
    lookahead_ms: float = 0.0

    def lines(self) -> list[str]:
        """The summary printed on standard error."""

        def fmt(s: dict[str, float]) -> str:
            if not s.get("n"):
                return "-"
            return (
                f"median {s['p50_ms']:.1f}, p95 {s['p95_ms']:.1f}, p99 {s['p99_ms']:.1f}, "
                f"max {s['max_ms']:.1f} ms"
            )

        dur = self.samples / self.rate if self.rate else 0.0
        out = [
            f"{self.frames} frames from {dur:.2f} s of sound at {self.rate} Hz ({self.fps:g} fps),"
            f" stopped: {self.stopped}; displayed {self.displayed}, dropped "
            f"{self.dropped_queue + self.dropped_late} ({self.dropped_queue} consumer slow, "
            f"{self.dropped_late} late), repeated 0",
            f"  latency (last needed sample -> written): {fmt(self.latency)}",
            f"  delay (window centre spoken -> written): {fmt(self.delay)}; goal <= "
            f"{self.delay_goal_ms:.1f} ms (half window + one frame)",
            f"  compute per frame (features + step + render): {fmt(self.compute)}",
            f"  look-ahead of the model: {self.lookahead_ms:.0f} ms (frame t waits for the "
            f"speech up to t + {self.lookahead_ms:.0f} ms: the face lags the voice by the "
            f"look-ahead plus the delay, median {self.lookahead_ms + _p50(self.delay):.1f} ms)",
        ]
        if self.encode.get("n"):
            out.append(f"  MP4 encoding per frame: {fmt(self.encode)}")
        return out


def _p50(s: dict[str, float]) -> float:
    return float(s.get("p50_ms", 0.0)) if s.get("n") else 0.0


class _Arrivals:
    """When each received sample arrived (and was spoken), for the chunks still needed."""

    def __init__(self, rate: int) -> None:
        self.rate = rate
        self.received = 0
        self._chunks: deque[tuple[int, float, float | None]] = deque()  # (end, arrival, origin)
        self.eof: float | None = None

    def add(self, c: _Chunk) -> None:
        self.received += c.samples.size
        self._chunks.append((self.received, c.arrival, c.origin))

    def _find(self, s: int) -> tuple[int, float, float | None] | None:
        for entry in self._chunks:
            if entry[0] > s:
                return entry
        return None

    def arrival(self, s: int) -> float:
        """Arrival time of sample ``s`` (the end of the stream for samples beyond it)."""
        e = self._find(s)
        return e[1] if e is not None else float(self.eof)

    def spoken(self, s: int) -> float:
        """When sample ``s`` was spoken: paced sources know; otherwise its arrival."""
        e = self._find(min(max(s, 0), max(self.received - 1, 0)))
        if e is None:
            return float(self.eof)
        if e[2] is not None:
            return e[2] + (min(s, self.received - 1) + 1) / self.rate
        return e[1]

    def forget_before(self, s: int) -> None:
        while len(self._chunks) > 1 and self._chunks[0][0] <= s:
            self._chunks.popleft()


def _check_model(model: FaceModel, model_path: str, needs_images: bool) -> tuple[int, int]:
    if not needs_images:
        return 0, 0
    if model.renderer is None:
        raise RenderError(
            f"{model_path} was fitted without textures (FitParams(textures=False)), so it cannot "
            "render a face; refit it with textures, or write only --trajectories."
        )
    h, w = model.renderer.frame_shape_[:2]
    if h % 2 or w % 2:
        raise RenderError(
            f"{model_path} renders {w}x{h} frames, but YUV 4:2:0 (Y4M and H.264) needs even "
            "sizes; fit the model on a video with an even width and height."
        )
    return w, h


def run_live(
    model: FaceModel,
    source: _Source,
    params: LiveParams | None = None,
    *,
    y4m: BinaryIO | None = None,
    out: str | os.PathLike[str] | None = None,
    trajectories: str | os.PathLike[str] | None = None,
    latency_json: str | os.PathLike[str] | None = None,
    model_path: str = "the model",
) -> LiveSummary:
    """Run the live engine on ``source`` until it ends; write the outputs; return the summary.

    Parameters
    ----------
    model : FaceModel
    source : PcmSource or FileSource
    params : LiveParams, optional
        Default ``LiveParams()``.
    y4m : binary file object, optional
        Display stream (YUV4MPEG2), usually ``sys.stdout.buffer``.
    out : path-like, optional
        MP4 (H.264 + AAC) of every frame with the sound, written atomically.
    trajectories : path-like, optional
        Every frame's points, y and u (``facedyn synthesize --trajectories`` format).
    latency_json : path-like, optional
        The :class:`LiveSummary` as JSON, with the per-second rows.
    model_path : str
        Named in error messages.

    Returns
    -------
    LiveSummary

    Raises
    ------
    ConfigError
        Nothing to write.
    RenderError
        Video requested from a model without textures (or with an odd frame size).
    PcmFormatError, InvalidSamplesError, AudioTooShortError
        Bad sound (every output of the run is removed).
    """
    params = LiveParams() if params is None else params
    if y4m is None and out is None and trajectories is None:
        raise ConfigError(
            "nothing to write: give --y4m (pipe it into `ffplay -`), --out VIDEO.mp4 and/or "
            "--trajectories T.npz."
        )
    size = _check_model(model, model_path, y4m is not None or out is not None)
    with contextlib.ExitStack() as stack:
        engine = _Engine(model, source, params, stack)
        engine.open(size, y4m, out, trajectories)
        with _graceful_sigint(engine.stop_requested):
            engine.stream()
        summary = engine.finalise()
        if latency_json is not None:
            doc = {"facedyn_version": __version__, "params": asdict(params), **asdict(summary)}
            with atomic_path(latency_json) as tmp_json:
                tmp_json.write_text(json.dumps(_jsonable(doc), indent=1, allow_nan=False))
    return summary


@contextlib.contextmanager
def _graceful_sigint(event: threading.Event) -> Iterator[None]:
    """First Ctrl-C: stop at the next chunk and finalise; a second one aborts (KeyboardInterrupt).

    Only the main thread can own the handler; elsewhere Ctrl-C keeps its default effect.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: Any) -> None:
        if event.is_set():
            raise KeyboardInterrupt
        event.set()

    previous = signal.signal(signal.SIGINT, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class _Engine:
    """One live run: the model stepped frame by frame, its outputs, its measurements."""

    def __init__(
        self, model: FaceModel, source: _Source, params: LiveParams, stack: contextlib.ExitStack
    ) -> None:
        from facedyn.speech.features import StreamingPeriodogram
        from facedyn.synthesis._live_out import LatencyLog
        from facedyn.synthesis.synthesizer import Synthesizer

        self.model, self.source, self.params, self.stack = model, source, params, stack
        self.fps = float(model.fps)
        self.rate = int(source.rate)
        self.log = LatencyLog(self.fps)
        self.synth = Synthesizer(model, mode=params.mode, seed=params.seed)
        ap = model.audio_params
        self.needed = StreamingPeriodogram(
            self.rate, self.fps, ap.window_ms, ap.n_coeffs, ap.log_power, model.lead_ms
        ).samples_needed
        self.arrivals = _Arrivals(self.rate)
        self.lead_s = float(model.lead_ms) * 1e-3
        self.drop = params.display == "drop"
        self.stop_requested = threading.Event()
        self.stopped = "end of input"
        self.frames = 0
        self.carry = 0.0  # compute of chunks that completed no frame, charged to the next one
        self.mp4 = self.spool = self.writer = None
        self.t_wall = time.perf_counter()

    def open(
        self,
        size: tuple[int, int],
        y4m: BinaryIO | None,
        out: str | os.PathLike[str] | None,
        trajectories: str | os.PathLike[str] | None,
    ) -> None:
        """Open the outputs (temporary names, removed by ``stack`` on error)."""
        from facedyn.synthesis._live_out import Mp4Stream, TrajectorySpool, Y4MWriter

        p, stack = self.params, self.stack
        if y4m is not None or out is not None:
            # warm up before the first sample: the k-d tree, a decoded texture, scratch buffers
            self.model.renderer.render(self.model.shape.mean_)
        if out is not None:
            tmp = stack.enter_context(atomic_path(out))
            self.mp4 = Mp4Stream(tmp, *size, self.fps, self.rate, p.crf, p.preset)
            stack.callback(self.mp4.abort)  # runs first on error; a no-op once closed
        if trajectories is not None:
            self.spool = TrajectorySpool(Path(trajectories), self.fps, p.mode, p.seed)
            stack.callback(self.spool.discard)
        if y4m is not None:
            self.writer = Y4MWriter(y4m, *size, self.fps, self.log, p.queue, self.drop)
            stack.callback(self.writer.close)
        stack.callback(self.source.close)
        self.synth.start(self.rate)

    def _frame(self, fr: StreamFrames, j: int, compute: float, newer_ready: bool) -> None:
        from facedyn.synthesis._live_out import _Item

        t, log = self.frames, self.log
        arrival = self.arrivals.arrival(self.needed(t) - 1)
        spoken = self.arrivals.spoken(round((t / self.fps + self.lead_s) * self.rate))
        if self.spool is not None:
            self.spool.append(fr.u[j : j + 1], fr.y[j : j + 1], fr.points[j : j + 1])
        t0 = time.perf_counter()
        late = self.drop and self.mp4 is None and newer_ready and t0 - arrival > 1.0 / self.fps
        image = None
        if self.writer is not None and late:
            log.dropped(t, late=True)
        elif self.mp4 is not None or self.writer is not None:
            image = self.model.renderer.render(fr.points[j])
        log.compute.add(compute + time.perf_counter() - t0)
        if self.writer is not None and image is not None:
            self.writer.put(_Item(t, image, arrival, spoken), self.stop_requested)
        if self.mp4 is not None:
            t1 = time.perf_counter()
            self.mp4.write(image)
            log.encode.add(time.perf_counter() - t1)
        if self.writer is None:
            now = time.perf_counter()
            log.written(t, now - arrival, now - spoken)
        self.frames += 1

    def _emit(self, fr: StreamFrames, step_seconds: float) -> None:
        n = fr.points.shape[0]
        if n == 0:
            self.carry += step_seconds
            return
        share = (step_seconds + self.carry) / n
        self.carry = 0.0
        for j in range(n):
            self._frame(fr, j, share, newer_ready=j < n - 1)
        centre_next = round((self.frames / self.fps + self.lead_s) * self.rate)
        self.arrivals.forget_before(min(centre_next, self.needed(self.frames) - 1))

    def stream(self) -> None:
        """Run until the source ends, the consumer leaves or a stop is requested."""
        for chunk in self.source.chunks(self.stop_requested):
            self.arrivals.add(chunk)
            if self.mp4 is not None:
                self.mp4.push_audio(chunk.samples)
            t0 = time.perf_counter()
            fr = self.synth.step_frames(chunk.samples)
            self._emit(fr, time.perf_counter() - t0)
            if self.writer is not None and self.writer.broken is not None:
                self.stopped = "consumer closed the pipe"
                return
            if self.stop_requested.is_set():
                break
        if self.stop_requested.is_set():
            self.stopped = "interrupted"
            return
        self.arrivals.eof = time.perf_counter()
        rate, fps = self.rate, self.fps
        if self.arrivals.received < rate / fps:
            raise AudioTooShortError(
                f"{self.source.name} holds {self.arrivals.received} samples "
                f"({self.arrivals.received / rate:.4f} s), less than one video frame "
                f"({1 / fps:.4f} s at {fps:g} fps): nothing to synthesize."
            )
        t0 = time.perf_counter()
        fr = self.synth.finish_frames()
        self._emit(fr, time.perf_counter() - t0)

    def finalise(self) -> LiveSummary:
        """Close the outputs under their final names; the summary."""
        if self.writer is not None:
            # a stopped stream does not wait long for a consumer that stopped reading
            self.writer.close(timeout=5.0 if self.stop_requested.is_set() else None)
            if self.writer.broken is not None and self.stopped == "end of input":
                self.stopped = "consumer closed the pipe"
        if self.frames == 0:
            raise AudioTooShortError(
                f"{self.source.name}: the stream stopped ({self.stopped}) before its first "
                "video frame; nothing was written."
            )
        if self.mp4 is not None:
            self.mp4.close(all_audio=self.stopped == "end of input")
        if self.spool is not None:
            self.spool.save()
        log = self.log
        return LiveSummary(
            frames=self.frames,
            displayed=self.writer.frames_written if self.writer is not None else 0,
            dropped_queue=log.dropped_queue,
            dropped_late=log.dropped_late,
            samples=self.arrivals.received,
            rate=self.rate,
            fps=self.fps,
            stopped=self.stopped,
            latency=log.latency.summary(),
            delay=log.delay.summary(),
            compute=log.compute.summary(),
            encode=log.encode.summary(),
            delay_goal_ms=(self.model.audio_params.window_ms / 2 + 1e3 / self.fps),
            wall_seconds=time.perf_counter() - self.t_wall,
            per_second=log.per_second(),
            lookahead_ms=float(self.model.lead_ms),
        )


def _jsonable(value: Any) -> Any:
    """NaN and infinities as null (JSON has neither)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value
