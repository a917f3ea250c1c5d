"""Read and write video and audio.

Video is decoded with PyAV (FFmpeg); frames come back as ``uint8`` RGB arrays of shape
``(height, width, 3)`` whatever the stored pixel format (gray, RGBA, YUV ...). Audio comes back
as mono ``float32`` in ``[-1, 1]`` at its native rate: audio files (wav, flac, ogg, mp3 ...)
through soundfile, the sound track of a video container through PyAV. Videos are written as
MP4 (H.264 ``yuv420p`` + AAC), streamed frame by frame so long clips never sit in memory,
and atomically (see :func:`facedyn._atomic.atomic_path`).

PyAV was chosen over OpenCV's ``VideoCapture`` by measurement (one core, frames to RGB, best
of 3-7 runs on a shared 2-core machine, so ranges): GRID clip (360x288 MPEG-1) PyAV 2160-2590
fps vs OpenCV 1600-3620 fps; 640x480 60 fps H.264 clip PyAV 520-950 fps vs OpenCV 420-890 fps.
Neither is consistently faster and both are far faster than real time; PyAV also gives exact
stream metadata (rate, frame count, sound track), the audio, and typed errors.
"""

from __future__ import annotations

import itertools
import logging
import math
import os
import queue
import threading
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import av
import av.filter
import numpy as np
import soundfile as sf

from facedyn._atomic import atomic_path
from facedyn._validation import check_finite, int_in_range, positive
from facedyn.errors import (
    EmptyMediaError,
    InvalidSamplesError,
    MediaArgumentError,
    MediaNotFoundError,
    NoAudioStreamError,
    NotAMediaFileError,
    NoVideoStreamError,
)

__all__ = [
    "Audio",
    "VideoInfo",
    "iter_frames",
    "probe_video",
    "read_audio",
    "read_video",
    "write_video",
]

#: Suffixes read with soundfile (libsndfile); anything else goes through PyAV.
SOUNDFILE_SUFFIXES = frozenset(
    {".wav", ".flac", ".ogg", ".oga", ".mp3", ".aif", ".aiff", ".au", ".w64", ".caf", ".rf64"}
)
#: Sample rates the AAC encoder accepts (ISO/IEC 14496-3 sampling frequency index).
AAC_RATES = frozenset(
    {96000, 88200, 64000, 48000, 44100, 32000, 24000, 22050, 16000, 12000, 11025, 8000, 7350}
)
X264_PRESETS = (
    "ultrafast",
    "superfast",
    "veryfast",
    "faster",
    "fast",
    "medium",
    "slow",
    "slower",
    "veryslow",
    "placebo",
)
_FIX = "check the file plays (e.g. `ffprobe FILE`) and re-encode or re-download it"


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Audio:
    """Mono audio signal.

    Parameters
    ----------
    samples : ndarray of shape (n_samples,)
        ``float32`` samples in ``[-1, 1]`` (other float/int arrays are converted to
        ``float32``; values must be finite).
    rate : int
        Sample rate in Hz (> 0).

    Raises
    ------
    MediaArgumentError
        If ``samples`` is not 1-D, not finite, or ``rate`` is not a positive integer.
    """

    samples: np.ndarray
    rate: int

    def __post_init__(self) -> None:
        x = np.ascontiguousarray(self.samples, dtype=np.float32)
        if x.ndim != 1:
            raise MediaArgumentError(
                f"Audio samples must be mono, shape (n_samples,), got shape {x.shape}; "
                "downmix first (e.g. samples.mean(axis=1))."
            )
        check_finite(
            x,
            "Audio samples",
            error=MediaArgumentError,
            at=("sample",),
            fix="clean the signal first",
        )
        rate = self.rate
        if isinstance(rate, float) and rate.is_integer():
            rate = int(rate)
        rate = int_in_range(rate, "Audio rate", 1, error=MediaArgumentError, hint="in Hz")
        object.__setattr__(self, "samples", x)
        object.__setattr__(self, "rate", rate)

    @property
    def duration(self) -> float:
        """Duration in seconds (``n_samples / rate``)."""
        return self.samples.shape[0] / self.rate


@dataclass(frozen=True)
class VideoInfo:
    """What :func:`probe_video` learns about a video file.

    Attributes
    ----------
    path : Path
        The file.
    fps : float
        Frame rate of the video stream (average rate, frames per second; for a variable-rate
        stream its usual rate, see ``decoded_frames``).
    n_frames : int
        Exact number of decodable frames.
    width, height : int
        Frame size in pixels as displayed: a file that stores its picture turned and asks the
        player to turn it back (a phone's display matrix) gives the turned-back size.
    duration : float
        Duration of the video stream in seconds, ``n_frames / fps``.
    has_audio : bool
        Whether the container holds a sound track.
    rotation : int
        Quarter-turn rotation in degrees (0, 90, 180, 270, counter-clockwise) the file's
        display matrix asks for; frames from :func:`iter_frames` are already turned by it.
    decoded_frames : int or None
        None for a constant-rate stream. For a variable-rate one (a phone that lowered its
        rate in low light, a recorder that dropped frames), the frames the stream holds:
        ``fps`` is then its usual rate (the median frame interval) and ``n_frames`` the frames
        of that constant rate from its first frame to its last, each the stored frame shown
        nearest to its time (see :func:`iter_frames`), so that frame ``t`` is at ``t / fps``
        seconds, as the sound track is.
    interlaced : bool
        Whether the decoder flags the stream's frames as interlaced (two fields a field period
        apart): :func:`iter_frames` then deinterlaces them.
    """

    path: Path
    fps: float
    n_frames: int
    width: int
    height: int
    duration: float
    has_audio: bool
    rotation: int = 0
    decoded_frames: int | None = None
    interlaced: bool = False


# --------------------------------------------------------------------------- helpers
def _check_file(path: str | os.PathLike[str]) -> Path:
    p = Path(path)
    if p.is_dir():
        raise MediaNotFoundError(
            f"{p} is a directory, not a media file; give the path of a video or audio file in it."
        )
    if not p.exists():
        raise MediaNotFoundError(
            f"media file {p} does not exist; check the path (cwd {Path.cwd()})."
        )
    if p.stat().st_size == 0:
        raise NotAMediaFileError(f"{p} is an empty file (0 bytes); {_FIX}.")
    return p


def _open(p: Path) -> av.container.InputContainer:
    try:
        # metadata in a legacy encoding (or damaged) must not make a playable file unreadable
        return av.open(os.fspath(p), mode="r", metadata_errors="replace")
    except av.FFmpegError as e:
        raise NotAMediaFileError(
            f"{p} is not a readable media file, or it is corrupt or truncated ({e}); {_FIX}."
        ) from e


def _video_stream(c: av.container.InputContainer, p: Path) -> av.VideoStream:
    streams = [
        s
        for s in c.streams.video
        if not (int(s.disposition) & int(av.stream.Disposition.attached_pic))
    ]
    if not streams:
        n_audio = len(c.streams.audio)
        raise NoVideoStreamError(
            f"{p} has no video stream ({n_audio} audio stream(s), format {c.format.name}); "
            "give a video file (mp4, mov, mkv, avi, mpg, webm)."
        )
    return streams[0]


def _codec(s: av.stream.Stream, p: Path) -> av.CodecContext:
    """The stream's decoder; NotAMediaFileError when FFmpeg has none for its codec."""
    cc = s.codec_context
    if cc is None:
        raise NotAMediaFileError(
            f"{p}: its {s.type} stream uses a codec this FFmpeg cannot decode (or the header "
            f"is damaged); {_FIX}."
        )
    return cc


def _stream_fps(s: av.VideoStream, p: Path) -> Fraction:
    for rate in (s.average_rate, s.guessed_rate, s.base_rate):
        if rate is not None and rate > 0:
            return Fraction(rate)
    raise NotAMediaFileError(
        f"{p}: the video stream declares no frame rate; re-encode it with one."
    )


def _index_truncated(s: av.VideoStream, size: int) -> bool:
    """True if the container index points past the end of the file."""
    try:
        entries = s.index_entries
        n = len(entries)
        if n == 0:
            return False
        last = entries[n - 1]
        return last.pos + last.size > size
    except (AttributeError, TypeError):
        return False


def _truncated_error(p: Path, declared: int, got: int, cause: Exception | None = None) -> Exception:
    why = f" ({cause})" if cause is not None else ""
    return NotAMediaFileError(
        f"{p} is truncated or corrupt: the container declares {declared} frames but only {got} "
        f"could be read{why}; {_FIX}."
    )


def _quarter_turns(frame: av.VideoFrame) -> int:
    """Counter-clockwise quarter turns the frame's display matrix asks for (0-3).

    Phones store a portrait recording as a landscape picture with a display matrix that turns
    it upright; players apply it, so must we, or the face lies on its side. Rotations that are
    not a multiple of 90 degrees are rounded to the nearest quarter turn."""
    try:
        deg = float(frame.rotation or 0.0)
    except (AttributeError, ValueError):  # pragma: no cover - no side data API
        return 0
    return round(deg / 90.0) % 4


def _rgb(frame: av.VideoFrame, width: int, height: int, turns: int = 0) -> np.ndarray:
    if frame.width != width or frame.height != height:
        rgb = frame.to_ndarray(format="rgb24", width=width, height=height)
    else:
        rgb = frame.to_ndarray(format="rgb24")
    if turns:
        rgb = np.ascontiguousarray(np.rot90(rgb, turns))
    return rgb


def _first_frame(c: av.container.InputContainer, s: av.VideoStream) -> tuple[int, bool]:
    """Quarter turns of the stream and whether it is interlaced, read from its first decoded
    frame."""
    try:
        for frame in c.decode(s):
            return _quarter_turns(frame), bool(frame.interlaced_frame)
    except av.FFmpegError:
        pass
    return 0, False


# --------------------------------------------------------------------------- frame timing
#: A stream whose frames all lie within this fraction of a frame of one constant-rate grid is
#: read as decoded (a timing jitter of the recorder); beyond it, frames are put on a grid.
_VFR_TOLERANCE = 0.5
#: Frame rates a variable-rate stream's usual rate is rounded to (within 1 %).
_STANDARD_RATES = tuple(
    Fraction(r) for r in "24000/1001 24 25 30000/1001 30 48 50 60000/1001 60 90 100 120 240".split()
)


@dataclass(frozen=True)
class _Grid:
    """A variable-rate stream read at a constant ``rate``: frame ``k`` of the ``n`` is the
    stored frame (of the ``decoded``) shown nearest ``k / rate`` seconds after the first one
    (ties to the earlier one)."""

    rate: Fraction
    n: int
    decoded: int


def _packet_ticks(s: av.VideoStream, c: av.container.InputContainer) -> list[int] | None:
    """Presentation timestamps of the stream's packets in ``time_base`` ticks, sorted (one
    demux pass); None when a packet carries none."""
    out = []
    for packet in c.demux(s):
        if packet.size:
            if packet.pts is None:
                return None
            out.append(int(packet.pts))
    return sorted(out)


def _off_grid(t: np.ndarray) -> bool:
    """Whether some of the sorted frame times ``t`` lie farther than _VFR_TOLERANCE of a frame
    from the constant-rate grid through the first and the last."""
    step = (t[-1] - t[0]) / (t.size - 1)
    return bool(np.max(np.abs(t - t[0] - step * np.arange(t.size))) > _VFR_TOLERANCE * step)


def _grid(p: Path, n_frames: int) -> _Grid | None:
    """None for a constant-rate stream (its frames within _VFR_TOLERANCE of a frame of one
    grid: read as decoded); else the constant-rate grid it is read on, at the rate of its
    median frame interval, from its first frame's presentation time to its last's.

    The container index, when it lists every frame, answers the first question without a
    pass over the file (its decode times are evenly spaced in a constant-rate stream whatever
    the frame reordering); otherwise, and for the grid itself, the packets' presentation
    times are read (one demux pass)."""
    if n_frames < 3:
        return None
    try:
        with _open(p) as c:
            s = _video_stream(c, p)
            tb = s.time_base
            declared = [Fraction(r) for r in (s.guessed_rate, s.average_rate) if r and r > 0]
            entries = getattr(s, "index_entries", None)
            if entries is not None and len(entries) == n_frames:
                dts = np.sort(np.array([int(e.timestamp) for e in entries], np.float64))
                if dts[-1] <= dts[0] or not _off_grid(dts):
                    return None
            ticks = _packet_ticks(s, c)
    except av.FFmpegError:
        return None  # unreadable timing: the frames as decoded (decoding reports the damage)
    if not tb or ticks is None or len(ticks) != n_frames or ticks[-1] <= ticks[0]:
        return None
    t = np.asarray(ticks, np.float64)
    if not _off_grid(t):
        return None
    gaps = np.diff(t)
    median = float(np.median(gaps))
    if median <= 0:
        return None
    # the usual rate: the mean of the intervals near the median (a recorder's timestamps
    # jitter by a tick or a millisecond), as the stream's declared rate or a standard one when
    # within 1 %
    near = gaps[(gaps > 0.75 * median) & (gaps < 1.25 * median)]
    if near.size == 0:
        return None  # no usual interval (two very different ones, as often each)
    estimate = 1.0 / (float(near.mean()) * float(tb))
    for cand in [*declared, *_STANDARD_RATES]:
        if abs(float(cand) - estimate) <= 0.01 * estimate:
            rate = cand
            break
    else:
        rate = Fraction(estimate).limit_denominator(1001)
    n = round(float(Fraction(ticks[-1] - ticks[0]) * Fraction(tb) * rate)) + 1
    return _Grid(rate=rate, n=int(n), decoded=n_frames)


def _grid_of(info: VideoInfo) -> _Grid | None:
    """The grid :func:`probe_video` put a variable-rate stream on (None: constant rate)."""
    if info.decoded_frames is None:
        return None
    return _Grid(Fraction(info.fps).limit_denominator(1001), info.n_frames, info.decoded_frames)


# --------------------------------------------------------------------------- video reading
def probe_video(path: str | os.PathLike[str]) -> VideoInfo:
    """Describe a video file: frame rate, exact frame count, size, sound track.

    Parameters
    ----------
    path : str or path-like
        Video file (any container/codec FFmpeg reads: mp4, mov, mkv, avi, mpg, webm ...).

    Returns
    -------
    VideoInfo

    Raises
    ------
    MediaNotFoundError
        ``path`` does not exist or is a directory.
    NotAMediaFileError
        Empty, random, corrupt or truncated file.
    NoVideoStreamError
        The file has no video stream (e.g. a wav file).
    EmptyMediaError
        The video stream decodes to zero frames.

    Notes
    -----
    The frame count stored in the container header is trusted only when the container index
    agrees with it and lies inside the file; otherwise the packets are counted and, if that
    disagrees with the header, the frames are decoded and counted (exact, slower).
    """
    p = _check_file(path)
    size = p.stat().st_size
    with _open(p) as c:
        s = _video_stream(c, p)
        fps = _stream_fps(s, p)
        cc = _codec(s, p)
        width, height = int(cc.width), int(cc.height)
        has_audio = len(c.streams.audio) > 0
        declared = int(s.frames or 0)
        truncated = _index_truncated(s, size)
        n_index = len(s.index_entries) if hasattr(s, "index_entries") else 0
        if declared > 0 and n_index == declared and not truncated:
            n_frames = declared
        else:
            n_frames = _count_frames(c, s, p, declared, truncated)
    if n_frames == 0:
        raise EmptyMediaError(f"{p} has a video stream but it holds zero frames; {_FIX}.")
    if width <= 0 or height <= 0:
        raise NotAMediaFileError(f"{p}: the video stream has no frame size; {_FIX}.")
    with _open(p) as c:  # a fresh open: the display matrix comes with the first frame
        turns, interlaced = _first_frame(c, _video_stream(c, p))
    if turns % 2:
        width, height = height, width
    grid = _grid(p, n_frames)
    if grid is not None:
        fps, decoded, n_frames = grid.rate, grid.decoded, grid.n
    else:
        decoded = None
    return VideoInfo(
        path=p,
        fps=float(fps),
        n_frames=n_frames,
        width=width,
        height=height,
        duration=n_frames / float(fps),
        has_audio=has_audio,
        rotation=90 * turns,
        decoded_frames=decoded,
        interlaced=interlaced,
    )


def _count_frames(
    c: av.container.InputContainer, s: av.VideoStream, p: Path, declared: int, truncated: bool
) -> int:
    """Count packets; decode and count frames (in a fresh pass) when the header disagrees."""
    n_packets = 0
    try:
        for packet in c.demux(s):
            if packet.size:
                n_packets += 1
    except av.FFmpegError as e:
        raise _truncated_error(p, declared, n_packets, e) from e
    if declared > 0 and n_packets == declared and not truncated:
        return declared
    n = 0
    with _open(p) as c2:  # a fresh open: seeking back is inexact in some containers (MPEG-PS)
        s2 = c2.streams[s.index]
        try:
            for _ in c2.decode(s2):
                n += 1
        except av.FFmpegError as e:
            raise _truncated_error(p, declared or n_packets, n, e) from e
    if truncated and n < declared:
        raise _truncated_error(p, declared, n)
    return n


def _check_range(start: int, stop: int | None) -> None:
    int_in_range(start, "start", 0, error=MediaArgumentError, hint="the first frame to read")
    int_in_range(
        stop,
        "stop",
        start,
        error=MediaArgumentError,
        none=True,
        hint=f"the frame after the last one to read, at least start={start}",
    )


def iter_frames(
    path: str | os.PathLike[str], start: int = 0, stop: int | None = None
) -> Iterator[np.ndarray]:
    """Yield the frames ``start <= t < stop`` of a video one at a time.

    Parameters
    ----------
    path : str or path-like
        Video file.
    start : int, default 0
        Index of the first frame to yield.
    stop : int or None, default None
        One past the last frame (``None``: to the end).

    Yields
    ------
    ndarray of shape (height, width, 3), uint8
        RGB frame (gray, RGBA and YUV sources are converted).

    Raises
    ------
    MediaNotFoundError, NotAMediaFileError, NoVideoStreamError, MediaArgumentError
        As :func:`probe_video`; errors in the middle of the stream (corrupt or truncated
        data) are raised as :class:`NotAMediaFileError` when reached.

    Notes
    -----
    Memory use is one decoded frame at a time; frames before ``start`` are decoded and
    discarded (exact, no keyframe seeking).

    A variable-rate stream (:attr:`VideoInfo.decoded_frames`) is read at its usual rate, as
    a player shows it: frame ``t`` is the stored frame shown nearest ``t / fps`` seconds after
    the first one, so a stored frame after a dropped one is yielded again, as the same array
    (not a frozen picture: the tracker carries its points over).
    """
    _check_range(start, stop)
    p = _check_file(path)
    grid = _grid_of(probe_video(p))
    return _iter_frames(p, int(start), None if stop is None else int(stop), grid)


def _on_grid(frames: Iterator[av.VideoFrame], grid: _Grid) -> Iterator[tuple[int, av.VideoFrame]]:
    """(grid index, stored frame) of a variable-rate stream: for each time ``k / rate`` after
    the first frame the decoded frame shown nearest to it (ties to the earlier one, in exact
    arithmetic), so a stored frame may come twice (after a dropped one) or not at all (two
    within one grid step)."""

    def when(f: av.VideoFrame, before: Fraction) -> Fraction:
        # a frame without a time is taken as shown at once after the one before
        if f.pts is None or f.time_base is None:
            return before
        return Fraction(f.pts) * Fraction(f.time_base)

    cur = next(frames, None)
    if cur is None:
        return
    t0 = t_cur = when(cur, Fraction(0))
    ahead = next(frames, None)
    for k in range(grid.n):
        target = t0 + k / grid.rate
        while ahead is not None:
            t_ahead = when(ahead, t_cur)
            if abs(t_ahead - target) >= abs(t_cur - target):
                break
            cur, t_cur, ahead = ahead, t_ahead, next(frames, None)
        yield k, cur


def _progressive(frames: Iterator[av.VideoFrame], s: av.VideoStream) -> Iterator[av.VideoFrame]:
    """The decoded frames, deinterlaced when the stream is interlaced (its first frame says
    so: a camcorder's or a broadcast's 1080i, whose two fields are a field period apart and
    comb every edge that moves). FFmpeg's bwdif at the frame rate (one frame out per frame in,
    each at its own time) deinterlaces the frames flagged interlaced; a progressive stream's
    frames pass as decoded."""
    first = next(frames, None)
    if first is None:
        return
    if not first.interlaced_frame:
        yield first
        yield from frames
        return
    g = av.filter.Graph()
    src = g.add_buffer(template=s)
    bwdif = g.add("bwdif", "mode=send_frame:parity=auto:deint=interlaced")
    sink = g.add("buffersink")
    src.link_to(bwdif)
    bwdif.link_to(sink)
    g.configure()

    def ready() -> Iterator[av.VideoFrame]:
        while True:
            try:
                yield g.pull()
            except (av.BlockingIOError, av.EOFError):
                return

    for frame in itertools.chain([first], frames):
        g.push(frame)
        yield from ready()
    g.push(None)
    yield from ready()


def _iter_frames(
    p: Path, start: int, stop: int | None, grid: _Grid | None = None
) -> Iterator[np.ndarray]:
    c = _open(p)
    try:
        s = _video_stream(c, p)
        cc = _codec(s, p)
        width, height = int(cc.width), int(cc.height)
        i = 0
        turns = None
        try:
            decoded = _progressive(iter(c.decode(s)), s)
            if grid is None:
                for frame in decoded:
                    if stop is not None and i >= stop:
                        break
                    if turns is None:  # one orientation per stream, the first frame's
                        turns = _quarter_turns(frame)
                    if i >= start:
                        yield _rgb(frame, width, height, turns)
                    i += 1
            else:
                last: tuple[av.VideoFrame | None, np.ndarray | None] = (None, None)
                for k, frame in _on_grid(decoded, grid):
                    if stop is not None and k >= stop:
                        break
                    if turns is None:
                        turns = _quarter_turns(frame)
                    if k >= start:
                        if last[0] is not frame:  # a frame shown twice is converted once
                            last = (frame, _rgb(frame, width, height, turns))
                        yield last[1]
                    i = k + 1
        except av.FFmpegError as e:
            raise NotAMediaFileError(
                f"{p} is corrupt or truncated: decoding failed after {i} frames ({e}); {_FIX}."
            ) from e
        declared = int(s.frames or 0) if grid is None else grid.n
        if (stop is None or i < stop) and i < declared and _index_truncated(s, p.stat().st_size):
            raise _truncated_error(p, declared, i)
    finally:
        c.close()


def read_video(
    path: str | os.PathLike[str], start: int = 0, stop: int | None = None
) -> tuple[np.ndarray, VideoInfo]:
    """Read the frames ``start <= t < stop`` of a video into memory.

    Parameters
    ----------
    path : str or path-like
        Video file.
    start, stop : int, int or None
        Frame range as in :func:`iter_frames`.

    Returns
    -------
    frames : ndarray of shape (n_frames, height, width, 3), uint8
        RGB frames, time on axis 0.
    info : VideoInfo
        Description of the whole file (not only the range).

    Raises
    ------
    MediaNotFoundError, NotAMediaFileError, NoVideoStreamError, EmptyMediaError
        As :func:`probe_video`.
    MediaArgumentError
        ``start`` beyond the last frame, or a bad range.
    """
    _check_range(start, stop)
    info = probe_video(path)
    end = info.n_frames if stop is None else min(int(stop), info.n_frames)
    if start >= info.n_frames:
        raise MediaArgumentError(
            f"start={start} is beyond the last frame of {info.path} ({info.n_frames} frames); "
            f"give start < {info.n_frames}."
        )
    out = np.empty((end - start, info.height, info.width, 3), dtype=np.uint8)
    n = 0
    for n, frame in enumerate(_iter_frames(info.path, start, end, _grid_of(info)), start=1):
        out[n - 1] = frame
    if n < out.shape[0]:
        raise _truncated_error(info.path, info.n_frames, start + n)
    return out, info


# --------------------------------------------------------------------------- audio reading
def read_audio(path: str | os.PathLike[str]) -> Audio:
    """Read a sound file, or the sound track of a video, as mono ``float32``.

    Parameters
    ----------
    path : str or path-like
        Audio file (wav, flac, ogg, mp3 ... read with soundfile) or a video container
        (mp4, mov, mkv, avi, mpg, webm ... read with PyAV; the first audio stream).

    Returns
    -------
    Audio
        Samples at the native rate, channels averaged, integer formats scaled to
        ``[-1, 1]`` (``int16 / 32768`` etc.), values clipped to ``[-1, 1]``.

    Raises
    ------
    MediaNotFoundError
        Missing path or a directory.
    NotAMediaFileError
        Empty, random, corrupt or truncated file.
    InvalidSamplesError
        Some samples are NaN or Inf (a damaged float file).
    NoAudioStreamError
        A video without a sound track.
    EmptyMediaError
        The sound track holds zero samples.

    Notes
    -----
    AAC in MP4/MOV: the encoder's priming samples are skipped by the decoder through the
    file's edit list, and the padding of the last AAC frame is cut at the end of the last
    packet in the sample table (exact to the sample; the edit list's own duration is only
    stored to 1 ms), so a file written by :func:`write_video` gives back as many samples as
    were written.
    """
    p = _check_file(path)
    if p.suffix.lower() in SOUNDFILE_SUFFIXES:
        try:
            data, rate = sf.read(os.fspath(p), dtype="float32", always_2d=True)
        except (sf.LibsndfileError, RuntimeError, TypeError, ValueError):
            pass  # let FFmpeg try (and name the problem if it cannot read it either)
        else:
            _check_finite(data, int(rate), p)  # before the down-mix (inf - inf warns)
            return _make_audio(data.mean(axis=1, dtype=np.float32), int(rate), p)
    return _read_audio_av(p)


def _check_finite(x: np.ndarray, rate: int, p: Path) -> None:
    """InvalidSamplesError naming the file if any sample (of any channel) is NaN or Inf."""
    bad = ~np.isfinite(x)
    if bad.any():
        bad = bad.reshape(x.shape[0], -1).any(axis=1)
        first = int(np.argmax(bad))
        raise InvalidSamplesError(
            f"{p}: {int(bad.sum())} of {x.shape[0]} samples are NaN or Inf (the first at "
            f"sample {first}, {first / rate:.3f} s); the recording is damaged: re-export it "
            "as PCM (integer) wav or replace the bad samples."
        )


def _make_audio(x: np.ndarray, rate: int, p: Path) -> Audio:
    if x.shape[0] == 0:
        raise EmptyMediaError(f"{p} has a sound track but it holds zero samples; {_FIX}.")
    _check_finite(x, rate, p)
    np.clip(x, -1.0, 1.0, out=x)
    return Audio(samples=x, rate=rate)


_INT_SCALE = {"u8": 128.0, "s16": 32768.0, "s32": 2.0**31, "s64": 2.0**63}


def _frame_to_mono(frame: av.AudioFrame) -> np.ndarray:
    a = frame.to_ndarray()
    fmt = frame.format
    nch = frame.layout.nb_channels
    if not fmt.is_planar:
        a = a.reshape(-1, nch).T  # packed: (1, samples*channels) -> (channels, samples)
    base = fmt.name.rstrip("p") if fmt.name not in ("s16", "s32", "s64") else fmt.name
    if base == "u8":
        x = (a.astype(np.float32) - 128.0) / 128.0
    elif base in _INT_SCALE:
        x = (a.astype(np.float64) / _INT_SCALE[base]).astype(np.float32)
    else:
        x = a.astype(np.float32)
    if nch == 1:
        return x[0]
    with np.errstate(invalid="ignore", over="ignore"):  # NaN/Inf are reported by _make_audio
        return x.mean(axis=0, dtype=np.float32)


def _read_audio_av(p: Path) -> Audio:
    with _open(p) as c:
        if not c.streams.audio:
            raise NoAudioStreamError(
                f"{p} has no audio stream (format {c.format.name}); give a separate audio file "
                "as VIDEO:SOUND (e.g. clip.mp4:clip.wav)."
            )
        s = c.streams.audio[0]
        rate = int(_codec(s, p).sample_rate or s.rate or 0)
        chunks: list[np.ndarray] = []
        end_pts: int | None = None  # end of the last packet, from the container's sample table
        first_pts: int | None = None
        try:
            for packet in c.demux(s):
                if packet.pts is not None and packet.duration:
                    end = packet.pts + packet.duration
                    end_pts = end if end_pts is None else max(end_pts, end)
                for frame in packet.decode():
                    if first_pts is None and frame.pts is not None:
                        first_pts = frame.pts
                    chunks.append(_frame_to_mono(frame))
                    rate = rate or int(frame.sample_rate)
        except av.FFmpegError as e:
            n = sum(len(x) for x in chunks)
            raise NotAMediaFileError(
                f"{p}: the sound track is corrupt or truncated (decoding failed after {n} "
                f"samples: {e}); {_FIX}."
            ) from e
        x = np.concatenate(chunks) if chunks else np.zeros(0, np.float32)
        # MP4/MOV: the decoder drops the AAC priming samples (edit list) but returns the last
        # frame whole; cut it where the sample table says the stream ends.
        if "mov" in c.format.name.split(",") and end_pts is not None and s.time_base:
            n_keep = round((end_pts - (first_pts or 0)) * s.time_base * rate)
            if 0 < n_keep < x.shape[0]:
                x = x[:n_keep]
        audio_start = None if first_pts is None or not s.time_base else first_pts * s.time_base
        has_video = bool(c.streams.video)
    if rate <= 0:
        raise NotAMediaFileError(f"{p}: the sound track declares no sample rate; {_FIX}.")
    if has_video and audio_start is not None:
        x = _from_first_frame(x, rate, Fraction(audio_start), p)
    return _make_audio(np.ascontiguousarray(x), rate, p)


def _video_start(p: Path) -> Fraction | None:
    """Presentation time (s) of the video stream's first frame, None when it has none."""
    try:
        with _open(p) as c:
            for frame in c.decode(c.streams.video[0]):
                if frame.pts is None or frame.time_base is None:
                    return None
                return Fraction(frame.pts) * Fraction(frame.time_base)
    except (av.FFmpegError, IndexError):
        return None
    return None


def _from_first_frame(x: np.ndarray, rate: int, audio_start: Fraction, p: Path) -> np.ndarray:
    """The sound track as it plays against the picture: sample 0 at the first video frame's
    time (frame ``t`` is at ``t / fps`` s from it). A track that starts later is preceded by
    silence, one that starts earlier loses what comes before the picture."""
    video_start = _video_start(p)
    if video_start is None:
        return x
    shift = round((audio_start - video_start) * rate)
    if shift:
        logging.getLogger("facedyn.media").info(
            "facedyn: %s: its sound track starts %+.3f s from its first frame: read from the "
            "first frame's time",
            p,
            float(audio_start - video_start),
        )
    if shift > 0:
        return np.concatenate([np.zeros(shift, x.dtype), x])
    if shift < 0 and -shift < x.shape[0]:
        return x[-shift:]
    return x


# --------------------------------------------------------------------------- writing
def _frame_rgb(frame: object, index: int) -> np.ndarray:
    a = np.asarray(frame)
    if a.dtype != np.uint8:
        raise MediaArgumentError(
            f"frame {index} has dtype {a.dtype}; frames must be uint8 "
            "(convert with np.clip(x * 255, 0, 255).astype(np.uint8) for floats in [0, 1])."
        )
    if a.ndim == 3 and a.shape[2] == 1:
        a = a[:, :, 0]
    if a.ndim == 2:
        return np.repeat(a[:, :, None], 3, axis=2)
    if a.ndim == 3 and a.shape[2] in (3, 4):
        return np.ascontiguousarray(a[:, :, :3])
    raise MediaArgumentError(
        f"frame {index} has shape {a.shape}; give (H, W), (H, W, 1), (H, W, 3) or (H, W, 4)."
    )


class _Prefetch:
    """The items of an iterable, made by a worker thread a few ahead of their consumer.

    The encoder releases the GIL, so a generator that warps or decodes frames (the demo clip,
    the side-by-side videos) runs beside it instead of between its calls; the frames and their
    order are the same, so the file is the same bytes. At most ``depth`` items wait, so memory
    stays bounded. An exception of the iterable is raised by ``next`` where its item would have
    come. ``close`` stops the worker, closes the iterable (a generator's ``finally`` runs) and
    waits for it, whether the iterable was used up or not.
    """

    def __init__(self, items: Iterable[object], depth: int = 2) -> None:
        self._queue: queue.Queue[tuple[bool | None, object]] = queue.Queue(maxsize=depth)
        self._stop = threading.Event()
        self._done = False  # the end or the iterable's exception was handed out
        self._worker = threading.Thread(
            target=self._run, args=(iter(items),), name="facedyn-frames", daemon=True
        )
        self._worker.start()

    def _put(self, entry: tuple[bool | None, object]) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(entry, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _run(self, it: Iterator[object]) -> None:
        try:
            for item in it:
                if not self._put((True, item)):
                    return
            self._put((False, None))
        except BaseException as exc:  # handed to the consumer, raised there
            self._put((None, exc))
        finally:
            close = getattr(it, "close", None)
            if close is not None:
                close()

    def __iter__(self) -> _Prefetch:
        return self

    def __next__(self) -> object:
        if self._done:  # an iterator that has ended stays ended
            raise StopIteration
        ok, item = self._queue.get()
        if ok:
            return item
        self._done = True
        if ok is False:
            raise StopIteration
        raise item  # type: ignore[misc]  (the iterable's exception)

    def close(self) -> None:
        self._stop.set()
        self._worker.join()


def _aac_rate(rate: int) -> int:
    if rate in AAC_RATES:
        return rate
    return 44100 if rate % 11025 == 0 else 48000


def _video_rate(fps: float) -> Fraction:
    for den in (1001,):  # NTSC-style rates (29.97, 59.94, 23.976) given as floats
        num = round(fps * den / 1000) * 1000
        if num > 0 and abs(num / den - fps) < 1e-3 and abs(round(fps) - fps) > 1e-3:
            return Fraction(num, den)
    return Fraction(fps).limit_denominator(1000)


class _AudioFeeder:
    """Feed mono samples into an AAC stream in pieces, resampling if needed.

    Either from a whole :class:`Audio` (:meth:`feed_until`) or as they arrive (:meth:`feed`,
    with ``audio=None`` and the sample ``rate``).
    """

    CHUNK = 1 << 16

    def __init__(
        self,
        container: av.container.OutputContainer,
        audio: Audio | None,
        rate: int | None = None,
    ) -> None:
        self.container = container
        self.audio = audio
        self.in_rate = int(audio.rate if audio is not None else rate)
        self.rate = _aac_rate(self.in_rate)
        self.stream = container.add_stream("aac", rate=self.rate, layout="mono")
        self.stream.bit_rate = 128000
        self.resampler = (
            av.AudioResampler(format="fltp", layout="mono", rate=self.rate)
            if self.rate != self.in_rate
            else None
        )
        self.pos = 0

    def _encode(self, frame: av.AudioFrame | None) -> None:
        for packet in self.stream.encode(frame):
            self.container.mux(packet)

    def feed(self, x: np.ndarray) -> None:
        """Encode the next samples, ``float32`` of shape (n,), after those already fed."""
        if x.shape[0] == 0:
            return
        frame = av.AudioFrame.from_ndarray(
            np.ascontiguousarray(x, np.float32)[None], format="fltp", layout="mono"
        )
        frame.sample_rate = self.in_rate
        frame.pts = self.pos
        frame.time_base = Fraction(1, self.in_rate)
        self.pos += x.shape[0]
        if self.resampler is None:
            self._encode(frame)
        else:
            for f in self.resampler.resample(frame):
                self._encode(f)

    def feed_until(self, t: float) -> None:
        """Encode the samples of ``audio`` before time ``t`` seconds (all of them for ``inf``)."""
        x = self.audio.samples if self.audio is not None else np.zeros(0, np.float32)
        n = x.shape[0] if math.isinf(t) else min(x.shape[0], round(t * self.in_rate))
        while self.pos < n:
            self.feed(x[self.pos : min(n, self.pos + self.CHUNK)])

    def finish(self) -> None:
        self.feed_until(math.inf)
        if self.resampler is not None:
            for f in self.resampler.resample(None):
                self._encode(f)
        self._encode(None)


#: x264's instruction sets on a CPU with AVX-512, but that one (every AVX-512 CPU has them
#: all). With its AVX-512 code, x264 made different bytes of the same frames from one run to
#: the next: a side-by-side GRID video (720x288, 75 frames, preset veryfast, one thread)
#: encoded 16 times gave 2 files, whose decoded frames differed by up to 4 levels in one
#: macroblock; with these sets, and with x264's assembly off altogether, 1 file each (and
#: with these, the same bytes as the more frequent of the 2).
_X264_BELOW_AVX512 = "MMX2,SSE,SSE2,SSE2Fast,SSE3,SSSE3,SSE4.1,SSE4.2,LZCNT,AVX,FMA3,BMI1,BMI2,AVX2"


def _cpu_has_avx512() -> bool:
    """True when this CPU runs AVX-512 (NumPy's own detection of it)."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:  # another NumPy layout: x264 detects for itself
        return False
    return bool(__cpu_features__.get("AVX512F"))


def _x264_options(crf: int, preset: str, avx512: bool = True) -> dict[str, str]:
    """libx264's options: one thread; with ``avx512`` False, on an AVX-512 CPU, the
    instruction sets below it (see :func:`write_video`)."""
    options = {"crf": str(int(crf)), "preset": preset, "threads": "1"}
    if not avx512 and _cpu_has_avx512():
        options["x264-params"] = f"asm={_X264_BELOW_AVX512}"
    return options


def _add_h264(
    c: av.container.OutputContainer,
    width: int,
    height: int,
    rate: Fraction,
    crf: int,
    preset: str,
    avx512: bool = True,
) -> av.VideoStream:
    """An H.264 yuv420p stream, single-threaded (and without x264's AVX-512 code when
    ``avx512`` is False: deterministic bytes)."""
    vs = c.add_stream("libx264", rate=rate, options=_x264_options(crf, preset, avx512))
    vs.width, vs.height, vs.pix_fmt = width, height, "yuv420p"
    vs.thread_count = 1
    return vs


def _check_encoder(fps: float, crf: int, preset: str) -> None:
    """MediaArgumentError for a bad ``fps``, ``crf`` or ``preset`` of the H.264 writer."""
    positive(fps, "fps", error=MediaArgumentError)
    int_in_range(crf, "crf", 0, 51, error=MediaArgumentError)
    if preset not in X264_PRESETS:
        raise MediaArgumentError(f"preset {preset!r} is unknown; use one of {X264_PRESETS}.")


def write_video(
    path: str | os.PathLike[str],
    frames: np.ndarray | Iterable[np.ndarray],
    fps: float,
    audio: Audio | None = None,
    crf: int = 18,
    preset: str = "medium",
    avx512: bool = True,
) -> None:
    """Write frames (and optionally a sound track) as an H.264 + AAC MP4 file.

    Parameters
    ----------
    path : str or path-like
        Output file (MP4 whatever the suffix; written atomically).
    frames : ndarray of shape (n_frames, H, W[, C]) or iterable of ndarray of shape (H, W[, C])
        ``uint8`` frames, RGB (C = 3), gray (no C or C = 1) or RGBA (C = 4, alpha dropped).
        An iterable is consumed one frame at a time (memory stays bounded). ``H`` and ``W``
        must be even (``yuv420p``); every frame must have the same size.
    fps : float
        Frame rate (> 0). NTSC rates given as floats (29.97) are stored as 30000/1001.
    audio : Audio or None
        Sound track, encoded as AAC 128 kb/s at its own rate when AAC supports it, else
        resampled to 44.1 kHz (multiples of 11025 Hz) or 48 kHz.
    crf : int, default 18
        x264 constant rate factor, 0 (lossless luma/chroma) to 51.
    preset : str, default "medium"
        x264 preset (``ultrafast`` ... ``placebo``).
    avx512 : bool, default True
        Let x264 use its AVX-512 code where the CPU has it. False leaves that code out, and
        only then do equal frames give equal bytes on such a CPU: with it, the same
        side-by-side video (720x288, 75 frames, preset ``veryfast``) encoded 16 times gave
        2 different files, decoded 4 levels apart in one macroblock. The workflow's videos
        (:func:`facedyn.render.texture.render_video`, the live MP4) are written with False.
        The default keeps the bytes of the files written before: the demo clip's, whose
        every figure follows from them (its encoding gave the same bytes in every run here).

    Raises
    ------
    MediaArgumentError
        Bad frame shape or dtype, odd or changing frame size, bad ``fps``/``crf``/``preset``.
    EmptyMediaError
        ``frames`` is empty.

    Notes
    -----
    Encoding is single-threaded (``threads=1``) and the muxer runs with ``+bitexact``
    (no encoder-version or creation-time tags), so equal input gives byte-identical files
    with a given FFmpeg/x264 build. An iterable's frames are made in a worker thread, at most
    two ahead of the encoder: a generator that warps or decodes runs beside the encoding, and
    is closed when writing stops, an error included. Audio is interleaved with the video as
    it is written.
    """
    _check_encoder(fps, crf, preset)
    if audio is not None and not isinstance(audio, Audio):
        raise MediaArgumentError(
            f"audio must be a facedyn.io.media.Audio, got {type(audio).__name__}."
        )
    if isinstance(frames, np.ndarray) and frames.ndim not in (3, 4):
        raise MediaArgumentError(
            f"frames array has shape {frames.shape}; give (n_frames, H, W) or (n_frames, H, W, C)."
        )
    # an array's frames are at hand; an iterable's are made in a worker thread, ahead of the
    # encoder (which releases the GIL), in the same order
    it = iter(frames) if isinstance(frames, np.ndarray) else _Prefetch(frames)
    try:
        _write_frames(path, it, fps, audio, crf, preset, avx512)
    finally:
        if isinstance(it, _Prefetch):
            it.close()


def _write_frames(
    path: str | os.PathLike[str],
    it: Iterator[np.ndarray],
    fps: float,
    audio: Audio | None,
    crf: int,
    preset: str,
    avx512: bool = True,
) -> None:
    """write_video's encoding of the frames of ``it`` (arguments checked)."""
    try:
        first = _frame_rgb(next(it), 0)
    except StopIteration:
        raise EmptyMediaError(f"no frames given to write to {path}; give at least one.") from None
    height, width = first.shape[:2]
    if height % 2 or width % 2:
        raise MediaArgumentError(
            f"frames are {width}x{height} (W x H) but H.264 yuv420p needs even sizes; crop or pad "
            f"them, e.g. frames[:, :{height // 2 * 2}, :{width // 2 * 2}], before writing {path}."
        )
    rate = _video_rate(float(fps))
    with atomic_path(path) as tmp:
        c = av.open(os.fspath(tmp), mode="w", format="mp4", options={"fflags": "+bitexact"})
        try:
            vs = _add_h264(c, width, height, rate, crf, preset, avx512)
            feeder = _AudioFeeder(c, audio) if audio is not None else None
            i, frame = 0, first
            while True:
                vf = av.VideoFrame.from_ndarray(frame, format="rgb24")
                vf.pts = i
                vf.time_base = 1 / rate
                for packet in vs.encode(vf):
                    c.mux(packet)
                i += 1
                if feeder is not None:
                    feeder.feed_until(float(i / rate))
                try:
                    frame = _frame_rgb(next(it), i)
                except StopIteration:
                    break
                if frame.shape[:2] != (height, width):
                    raise MediaArgumentError(
                        f"frame {i} is {frame.shape[1]}x{frame.shape[0]} but frame 0 is "
                        f"{width}x{height}; all frames written to {path} must have one size."
                    )
            for packet in vs.encode(None):
                c.mux(packet)
            if feeder is not None:
                feeder.finish()
        finally:
            c.close()
