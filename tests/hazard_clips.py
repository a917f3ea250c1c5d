"""Hazard recordings built from real clips, with the ground truth of what was done to them.

Every builder reads a frame range of a source video (``facedyn.io.media.iter_frames``), damages it
in one known way, writes the result (H.264 ``yuv420p`` unless said otherwise, one encoder
thread, so the bytes are the same on every run) and returns a :class:`Hazard`: the path and,
in frame numbers of the written clip, which frames are garbage, which are frozen, where the
clean face comes back and where the cuts are. Randomness comes from ``seed`` only.

Used by ``tests/test_hazard_clips.py`` (which checks the builders do what they claim) and by
``bench/hazards.py`` (which scores the tracker on them). Not a test module.

Frame numbers in a :class:`Hazard` are those of the written clip (0 = its first frame), not
of the source.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path
from typing import Any

import av
import cv2
import numpy as np

from facedyn.io import media

PathLike = str | os.PathLike[str]
#: Side of the blocks a broken MPEG/H.264 decode shows (macroblocks).
BLOCK = 16
GREY = 128
#: Shot changes of ../shared/data/talking/kitchen_vertical_20s.mp4 (first frame of each new shot).
KITCHEN_CUTS = (67, 432)


@dataclass(frozen=True)
class Hazard:
    """A written hazard clip and its ground truth (frame numbers of the written clip).

    Attributes
    ----------
    path : Path
    kind : str
        The builder that made it.
    n_frames : int
    fps : float
    garbage : tuple of int
        Frames that do not show the true picture of their time (grey / black / blocks / a box
        over the mouth): a tracker should measure nothing there.
    frozen : tuple of int
        Frames that repeat an earlier frame (a true picture, but stale).
    returns : tuple of int
        First clean frame after each run of garbage (the face is back).
    cuts : tuple of int
        First frame of each new shot.
    info : dict
        Builder-specific facts (seed, box, rotation, decoder behaviour ...).
    """

    path: Path
    kind: str
    n_frames: int
    fps: float
    garbage: tuple[int, ...] = ()
    frozen: tuple[int, ...] = ()
    returns: tuple[int, ...] = ()
    cuts: tuple[int, ...] = ()
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def first_clean(self) -> int:
        """First frame that is not garbage."""
        bad = set(self.garbage)
        return next((t for t in range(self.n_frames) if t not in bad), self.n_frames)


@dataclass(frozen=True)
class Piece:
    """A piece of a cut video: frames ``start <= t < stop`` of ``src``, zoomed about the centre
    by ``zoom`` (1.3: the centre 1/1.3 of the picture fills the frame) and shifted by ``shift``
    pixels (x, y) in the output."""

    src: PathLike
    start: int
    stop: int
    zoom: float = 1.0
    shift: tuple[float, float] = (0.0, 0.0)


# ------------------------------------------------------------------------------ I/O
def _fps(src: PathLike) -> float:
    return float(media.probe_video(src).fps)


def _frames(src: PathLike, start: int, length: int | None) -> Iterator[np.ndarray]:
    return media.iter_frames(src, start, None if length is None else start + length)


def _encoder(c: av.container.OutputContainer, codec: str, fps: float, w: int, h: int):
    s = c.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
    s.width, s.height, s.pix_fmt = w, h, "yuv420p"
    s.codec_context.thread_count = 1
    if codec == "libx264":
        s.options = {"crf": "16", "preset": "veryfast", "threads": "1"}
    elif codec == "libx265":
        s.options = {
            "crf": "20",
            "preset": "ultrafast",
            "x265-params": "log-level=error:pools=none:frame-threads=1",
        }
    else:
        s.bit_rate = 6_000_000
    return s


def write_clip(
    frames: Iterable[np.ndarray],
    out: PathLike,
    fps: float,
    codec: str = "libx264",
    rotation: int | None = None,
) -> int:
    """Encode RGB frames to ``out`` (``rotation``: display-matrix degrees, counter-clockwise,
    set with ``VideoStream.set_display_rotation``); returns the number of frames written."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    n = 0
    with av.open(str(out), "w") as c:
        s = None
        for f in frames:
            if s is None:
                s = _encoder(c, codec, fps, f.shape[1], f.shape[0])
                if rotation:
                    s.set_display_rotation(rotation)
            for p in s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(f), "rgb24")):
                c.mux(p)
            n += 1
        if s is not None:
            for p in s.encode():
                c.mux(p)
    return n


def write_timed(
    frames: Sequence[np.ndarray],
    out: PathLike,
    pts: Sequence[int],
    time_base: Fraction = Fraction(1, 1000),
    *,
    fps: float = 25.0,
    x264_params: str | None = None,
    audio: media.Audio | None = None,
    audio_start: float = 0.0,
) -> None:
    """Encode RGB ``frames`` as H.264 (as :func:`write_clip`) with frame ``j`` shown at
    ``pts[j] * time_base`` seconds (a variable rate, a late start), ``x264_params`` for the
    encoder (``interlaced=1:tff=1``), and ``audio`` as a mono AAC track whose first sample is
    at ``audio_start`` seconds."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames[0].shape[:2]
    with av.open(str(out), "w") as c:
        s = _encoder(c, "libx264", fps, w, h)
        if x264_params:
            s.options = {**s.options, "x264-params": x264_params}
        s.time_base = time_base
        a = None
        if audio is not None:
            a = c.add_stream("aac", rate=audio.rate)
            a.layout = "mono"
        for img, t in zip(frames, pts, strict=True):
            f = av.VideoFrame.from_ndarray(np.ascontiguousarray(img), format="rgb24")
            f.pts, f.time_base = int(t), time_base
            for pk in s.encode(f):
                c.mux(pk)
        for pk in s.encode():
            c.mux(pk)
        if a is not None and audio is not None:
            x = np.asarray(audio.samples, np.float32)
            start, tb = round(audio_start * audio.rate), Fraction(1, audio.rate)
            for k in range(0, x.size, 1024):
                af = av.AudioFrame.from_ndarray(x[None, k : k + 1024], format="flt", layout="mono")
                af.sample_rate, af.pts, af.time_base = audio.rate, start + k, tb
                for pk in a.encode(af):
                    c.mux(pk)
            for pk in a.encode():
                c.mux(pk)


def _hazard(out: PathLike, kind: str, n: int, fps: float, **kw: Any) -> Hazard:
    return Hazard(path=Path(out), kind=kind, n_frames=n, fps=fps, **kw)


def clean(src: PathLike, out: PathLike, start: int = 0, length: int = 150) -> Hazard:
    """The source range re-encoded the way the hazard clips are (the comparison clip)."""
    fps = _fps(src)
    n = write_clip(_frames(src, start, length), out, fps)
    return _hazard(out, "clean", n, fps, info={"src": str(src), "start": start})


# ------------------------------------------------------------------------------ blocks
def _block_grid(h: int, w: int) -> list[tuple[slice, slice]]:
    return [
        (slice(y, min(y + BLOCK, h)), slice(x, min(x + BLOCK, w)))
        for y in range(0, h, BLOCK)
        for x in range(0, w, BLOCK)
    ]


def broken_start(
    src: PathLike,
    out: PathLike,
    n_garbage: int = 12,
    seed: int = 0,
    start: int = 0,
    length: int = 150,
    wrong_share: float = 0.1,
    wrong_offset: int = 40,
) -> Hazard:
    """The first ``n_garbage`` frames drawn the way an open-GOP decode shows them.

    Frame ``t < n_garbage`` is mid-grey except a growing share, ``0.9 (t + 1) / (n_garbage +
    1)``, of its 16x16 blocks (a random order, a block once shown stays shown), which show the
    true frame ``t``; ``wrong_share`` of the blocks show frame ``t + wrong_offset`` instead (a
    wrong reference). From ``n_garbage`` on the clean picture.

    Returns
    -------
    Hazard
        ``garbage = range(n_garbage)``, ``returns = (n_garbage,)``; ``info["shares"]``: the
        share of true-or-wrong blocks in each garbage frame.
    """
    fps = _fps(src)
    frames = list(_frames(src, start, length))
    h, w = frames[0].shape[:2]
    blocks = _block_grid(h, w)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(blocks))
    wrong = rng.random(len(blocks)) < wrong_share
    shares = [0.9 * (t + 1) / (n_garbage + 1) for t in range(n_garbage)]

    def gen() -> Iterator[np.ndarray]:
        for t, f in enumerate(frames):
            if t >= n_garbage:
                yield f
                continue
            g = np.full_like(f, GREY)
            other = frames[min(t + wrong_offset, len(frames) - 1)]
            for b in order[: round(shares[t] * len(blocks))]:
                ys, xs = blocks[b]
                g[ys, xs] = (other if wrong[b] else f)[ys, xs]
            yield g

    n = write_clip(gen(), out, fps)
    g = tuple(range(min(n_garbage, n)))
    info = {"seed": seed, "shares": shares, "wrong_share": wrong_share, "src": str(src)}
    return _hazard(out, "broken_start", n, fps, garbage=g, returns=(n_garbage,), info=info)


def false_start(
    src: PathLike,
    out: PathLike,
    n_garbage: int = 20,
    seed: int = 0,
    start: int = 0,
    length: int = 150,
    donor: int | None = None,
    share: float = 0.6,
    offset: tuple[int, int] = (48, 32),
) -> Hazard:
    """Garbage that looks like a face, then the clean picture.

    Frames ``t < n_garbage`` are mid-grey with ``share`` of their 16x16 blocks (a fresh random
    set each frame) taken from one other frame (``donor``, default the middle of the range)
    shifted by ``offset`` (x, y) pixels: a face-like picture in the wrong place that flickers.
    From ``n_garbage`` on the clean picture.

    Returns
    -------
    Hazard
        ``garbage = range(n_garbage)``, ``returns = (n_garbage,)``.
    """
    fps = _fps(src)
    frames = list(_frames(src, start, length))
    donor = len(frames) // 2 if donor is None else donor
    h, w = frames[0].shape[:2]
    m = np.float32([[1, 0, offset[0]], [0, 1, offset[1]]])
    moved = cv2.warpAffine(frames[donor], m, (w, h), borderMode=cv2.BORDER_REPLICATE)
    blocks = _block_grid(h, w)
    rng = np.random.default_rng(seed)

    def gen() -> Iterator[np.ndarray]:
        for t, f in enumerate(frames):
            if t >= n_garbage:
                yield f
                continue
            g = np.full_like(f, GREY)
            for b in np.flatnonzero(rng.random(len(blocks)) < share):
                ys, xs = blocks[b]
                g[ys, xs] = moved[ys, xs]
            yield g

    n = write_clip(gen(), out, fps)
    info = {"seed": seed, "donor": donor, "offset": offset, "share": share, "src": str(src)}
    g = tuple(range(min(n_garbage, n)))
    return _hazard(out, "false_start", n, fps, garbage=g, returns=(n_garbage,), info=info)


# ------------------------------------------------------------------------------ a real decoder
def _encode_long_gop(
    src: PathLike, out: Path, start: int, length: int, gop: int, codec: str, fmt: str
) -> float:
    fps = _fps(src)
    with av.open(str(out), "w", format=fmt) as c:
        s = None
        for f in _frames(src, start, length):
            if s is None:
                s = c.add_stream(codec, rate=Fraction(fps).limit_denominator(1001))
                s.width, s.height, s.pix_fmt = f.shape[1], f.shape[0], "yuv420p"
                s.codec_context.thread_count = 1
                s.gop_size = gop
                if codec == "libx264":
                    s.options = {
                        "x264-params": f"keyint={gop}:min-keyint={gop}:bframes=2:scenecut=0:"
                        "open-gop=1",
                        "crf": "16",
                        "threads": "1",
                    }
                else:
                    s.max_b_frames = 2
                    s.bit_rate = 6_000_000
            for p in s.encode(av.VideoFrame.from_ndarray(f, "rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return fps


def _decode(path: Path, showall: bool) -> list[tuple[int, np.ndarray]]:
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        if showall:
            s.codec_context.options = {"flags2": "+showall", "flags": "+output_corrupt"}
        return [(int(f.pts), f.to_ndarray(format="rgb24")) for f in c.decode(s)]


def mpeg_open_gop(
    src: PathLike,
    out: PathLike,
    start: int = 0,
    length: int = 100,
    gop: int = 60,
    drop: int = 10,
    codec: str = "mpeg2video",
    showall_out: PathLike | None = None,
    garbage_error: float = 3.0,
) -> Hazard:
    """An MPEG stream cut inside a GOP, the way a recording that starts mid-broadcast looks.

    The range is encoded with one I frame every ``gop`` frames and two B frames (MPEG-2 in
    MPEG-TS by default; ``codec="mpeg1video"`` writes MPEG-1 in an MPEG-PS ``.mpg`` like GRID,
    ``"libx264"`` open-GOP H.264 in MPEG-TS), then the first ``drop`` packets (the I frame and
    what follows it in decode order) are left out and the rest is remuxed unchanged to
    ``out``. The packets left reference a picture that is not there until the next I frame.

    FFmpeg's decoders (through PyAV, with default flags) **drop** those frames: the file
    decodes to its frames from the next I frame on, clean. Decoded with ``flags2=+showall``
    (what players with error concealment show) they come out as the broken start: grey
    with the intra-coded blocks filling in. With ``showall_out`` that decode is written there
    (H.264) as a clip of its own, described in ``info["showall"]`` (a :class:`Hazard` whose
    garbage are the frames whose mean error against the uncut decode exceeds
    ``garbage_error`` grey levels).

    Returns
    -------
    Hazard
        For ``out`` as PyAV decodes it: no garbage; ``info["first_source_frame"]``: which frame
        of the range its first frame is, ``info["dropped_by_decoder"]``: frames the packets
        held but the decoder did not output, ``info["packets_kept"]``.
    """
    out = Path(out)
    fmt = "mpeg" if codec == "mpeg1video" else "mpegts"
    full = out.with_name(out.stem + "_uncut" + out.suffix)
    fps = _encode_long_gop(src, full, start, length, gop, codec, fmt)
    with av.open(str(full)) as c:
        ist = c.streams.video[0]
        packets = [p for p in c.demux(ist) if p.size]
        with av.open(str(out), "w", format=fmt) as o:
            ost = o.add_stream_from_template(ist)
            for p in packets[drop:]:
                p.stream = ost
                o.mux(p)
    ref = _decode(full, showall=False)
    index = {pts: k for k, (pts, _) in enumerate(sorted(ref, key=lambda x: x[0]))}
    ref_by_pts = dict(ref)
    default = _decode(out, showall=False)
    showall = _decode(out, showall=True)
    n_kept = len(packets) - drop
    info: dict[str, Any] = {
        "codec": codec,
        "format": fmt,
        "gop": gop,
        "packets_kept": n_kept,
        "first_source_frame": index.get(default[0][0], -1) if default else -1,
        "dropped_by_decoder": n_kept - len(default),
        "showall_frames": len(showall),
        "showall_first_source_frame": index.get(showall[0][0], -1) if showall else -1,
        "uncut": str(full),
    }
    err = [
        float(np.abs(a.astype(np.int16) - ref_by_pts[pts]).mean()) if pts in ref_by_pts else 255.0
        for pts, a in showall
    ]
    grey = [
        float(np.mean(np.all(np.abs(a.astype(np.int16) - GREY) < 8, axis=2))) for _, a in showall
    ]
    info["showall_error"] = err
    info["showall_grey_fraction"] = grey
    if showall_out is not None:
        n = write_clip((a for _, a in showall), showall_out, fps)
        bad = tuple(t for t, e in enumerate(err) if e > garbage_error)
        back = tuple(t for t in range(1, n) if t - 1 in bad and t not in bad)
        info["showall"] = _hazard(
            showall_out, "mpeg_open_gop_showall", n, fps, garbage=bad, returns=back, info={}
        )
    return _hazard(out, "mpeg_open_gop", len(default), fps, info=info)


# ------------------------------------------------------------------------------ gaps
def blackout(
    src: PathLike,
    out: PathLike,
    start: int,
    length: int,
    value: int = 0,
    clip_start: int = 0,
    clip_length: int = 150,
) -> Hazard:
    """Frames ``start <= t < start + length`` replaced by a uniform picture (``value`` 0:
    black; 128: grey).

    Returns
    -------
    Hazard
        ``garbage`` the replaced frames, ``returns = (start + length,)``.
    """
    fps = _fps(src)

    def gen() -> Iterator[np.ndarray]:
        for t, f in enumerate(_frames(src, clip_start, clip_length)):
            yield np.full_like(f, value) if start <= t < start + length else f

    n = write_clip(gen(), out, fps)
    g = tuple(range(start, min(start + length, n)))
    kind = "blackout" if value == 0 else "greyout"
    return _hazard(out, kind, n, fps, garbage=g, returns=(start + length,), info={"value": value})


def mouth_box(frame: np.ndarray, margin: float = 0.35) -> tuple[int, int, int, int]:
    """(x, y, w, h) of the mouth: the box of landmarks 48-67 grown by ``margin`` of its width
    on every side when the landmark detector is installed, else the lower third and middle
    half of OpenCV's Haar face box."""
    from facedyn.tracking import landmarks as lmk

    if lmk.available():
        lm = lmk.detect_landmarks(frame)
        if lm is not None:
            p = lm.points[48:68]
            lo, hi = p.min(0), p.max(0)
            m = margin * (hi[0] - lo[0])
            lo, hi = lo - m, hi + m
            return int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1])
    cascade = cv2.CascadeClassifier(
        os.path.join(cv2.data.haarcascades, "haarcascade_frontalface_default.xml")
    )
    gray = cv2.equalizeHist(cv2.cvtColor(frame, cv2.COLOR_RGB2GRAY))
    faces = cascade.detectMultiScale(gray, 1.1, 5, minSize=(min(gray.shape) // 8,) * 2)
    if len(faces) == 0:
        raise ValueError("no face found to cover the mouth of; pass box=(x, y, w, h)")
    x, y, w, h = max(faces, key=lambda f: int(f[2]) * int(f[3]))
    return int(x + w / 4), int(y + 2 * h / 3), int(w / 2), int(h / 3)


def cover_mouth(
    src: PathLike,
    out: PathLike,
    start: int,
    length: int,
    box: tuple[int, int, int, int] | None = None,
    clip_start: int = 0,
    clip_length: int = 150,
) -> Hazard:
    """A mid-grey box over the mouth in frames ``start <= t < start + length`` (a hand in
    front of the mouth). ``box`` (x, y, w, h); default the union of :func:`mouth_box` over
    every fifth covered frame (so the mouth stays covered as it moves).

    Returns
    -------
    Hazard
        ``garbage`` the covered frames, ``returns = (start + length,)``, ``info["box"]``.
    """
    fps = _fps(src)
    frames = list(_frames(src, clip_start, clip_length))
    if box is None:
        boxes = np.array([mouth_box(frames[t]) for t in range(start, start + length, 5)])
        lo = boxes[:, :2].min(0)
        hi = (boxes[:, :2] + boxes[:, 2:]).max(0)
        box = (int(lo[0]), int(lo[1]), int(hi[0] - lo[0]), int(hi[1] - lo[1]))
    x, y, w, h = box

    def gen() -> Iterator[np.ndarray]:
        for t, f in enumerate(frames):
            if start <= t < start + length:
                f = f.copy()
                f[max(0, y) : y + h, max(0, x) : x + w] = GREY
            yield f

    n = write_clip(gen(), out, fps)
    g = tuple(range(start, min(start + length, n)))
    return _hazard(
        out, "cover_mouth", n, fps, garbage=g, returns=(start + length,), info={"box": box}
    )


def frozen(
    src: PathLike,
    out: PathLike,
    start: int,
    length: int,
    clip_start: int = 0,
    clip_length: int = 150,
) -> Hazard:
    """Frame ``start - 1`` repeated in place of frames ``start <= t < start + length`` (a
    stalled camera or a dropped-frame filler).

    Returns
    -------
    Hazard
        ``frozen`` the repeated frames, ``returns = (start + length,)`` (motion resumes).
    """
    fps = _fps(src)

    def gen() -> Iterator[np.ndarray]:
        held = None
        for t, f in enumerate(_frames(src, clip_start, clip_length)):
            if t == start - 1:
                held = f
            yield held if start <= t < start + length and held is not None else f

    n = write_clip(gen(), out, fps)
    fz = tuple(range(start, min(start + length, n)))
    return _hazard(out, "frozen", n, fps, frozen=fz, returns=(start + length,))


# ------------------------------------------------------------------------------ cuts
def _place(f: np.ndarray, zoom: float, shift: tuple[float, float], size: tuple[int, int]):
    h, w = f.shape[:2]
    ow, oh = size
    sx, sy = ow / w * zoom, oh / h * zoom
    m = np.float32(
        [
            [sx, 0, ow / 2 - sx * w / 2 + shift[0]],
            [0, sy, oh / 2 - sy * h / 2 + shift[1]],
        ]
    )
    return cv2.warpAffine(f, m, (ow, oh), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def cut_video(
    pieces: Sequence[Piece], out: PathLike, size: tuple[int, int] | None = None
) -> Hazard:
    """Pieces of one speaker joined end to end: a cut at every join.

    Each :class:`Piece` is zoomed and shifted (border replicated) into the output ``size``
    (width, height; default the first piece's frame size).

    Returns
    -------
    Hazard
        ``cuts``: the first frame of every piece after the first; ``info["pieces"]``.
    """
    fps = _fps(pieces[0].src)
    cuts: list[int] = []
    state = {"size": size, "n": 0}

    def gen() -> Iterator[np.ndarray]:
        for k, pc in enumerate(pieces):
            if k:
                cuts.append(state["n"])
            for f in _frames(pc.src, pc.start, pc.stop - pc.start):
                if state["size"] is None:
                    state["size"] = (f.shape[1], f.shape[0])
                state["n"] += 1
                yield _place(f, pc.zoom, pc.shift, state["size"])

    n = write_clip(gen(), out, fps)
    info = {"pieces": [(str(p.src), p.start, p.stop, p.zoom, p.shift) for p in pieces]}
    return _hazard(out, "cut_video", n, fps, cuts=tuple(cuts), info=info)


def anchor_pieces(src: PathLike, length: int = 50, gap: int = 100) -> list[Piece]:
    """Four pieces of the anchor clip, starting ``gap`` frames apart: plain, zoomed 1.3x,
    shifted by (40, -24) px, zoomed 1.3x and shifted by (-30, 20) px."""
    return [
        Piece(src, 0, length),
        Piece(src, gap, gap + length, zoom=1.3),
        Piece(src, 2 * gap, 2 * gap + length, shift=(40.0, -24.0)),
        Piece(src, 3 * gap, 3 * gap + length, zoom=1.3, shift=(-30.0, 20.0)),
    ]


def grid_pieces(folder: PathLike, n: int = 3, length: int = 50) -> list[Piece]:
    """The first ``length`` frames of the first ``n`` GRID clips (sorted) of one speaker."""
    clips = sorted(Path(folder).glob("*.mpg"))[:n]
    return [Piece(c, 0, length) for c in clips]


# ------------------------------------------------------------------------------ orientation
def rotated(
    src: PathLike,
    out: PathLike,
    quarter_turns: int = 1,
    start: int = 0,
    length: int = 200,
    source_cuts: Sequence[int] = (),
) -> Hazard:
    """The picture stored turned by ``quarter_turns`` counter-clockwise quarter turns
    (``np.rot90``), with a display matrix that turns it back (``-90 * quarter_turns``
    degrees counter-clockwise), the way phones store a portrait recording as a landscape
    picture. ``source_cuts``: the source's own shot changes (source frame numbers, e.g.
    :data:`KITCHEN_CUTS`), carried into ``cuts``.

    Returns
    -------
    Hazard
        ``cuts``: the source cuts inside the range; ``info["display_rotation"]``: the
        degrees written (what ``VideoFrame.rotation`` reads back); the upright picture is
        ``np.rot90(stored, display_rotation // 90)``; ``info["stored_size"]`` (width, height).
    """
    fps = _fps(src)
    k = quarter_turns % 4
    deg = ((-90 * k + 180) % 360) - 180
    size: list[tuple[int, int]] = []

    def gen() -> Iterator[np.ndarray]:
        for f in _frames(src, start, length):
            g = np.ascontiguousarray(np.rot90(f, k))
            if not size:
                size.append((g.shape[1], g.shape[0]))
            yield g

    n = write_clip(gen(), out, fps, rotation=deg or None)
    info = {"quarter_turns": k, "display_rotation": deg, "stored_size": size[0]}
    cuts = tuple(c - start for c in source_cuts if start < c < start + n)
    return _hazard(out, "rotated", n, fps, cuts=cuts, info=info)


def crop_vertical(
    src: PathLike,
    out: PathLike,
    start: int = 0,
    length: int = 150,
    size: tuple[int, int] = (1080, 1920),
) -> Hazard:
    """A centred 9:16 crop of the source scaled up to ``size`` (width, height), HEVC
    (libx265) when FFmpeg has it, else H.264.

    Returns
    -------
    Hazard
        ``info["crop"]`` (x, y, w, h in source pixels), ``info["scale"]``, ``info["codec"]``.
    """
    fps = _fps(src)
    codec = "libx265" if "libx265" in av.codecs_available else "libx264"
    crop: list[tuple[int, int, int, int]] = []

    def gen() -> Iterator[np.ndarray]:
        for f in _frames(src, start, length):
            h, w = f.shape[:2]
            cw = min(w, round(h * size[0] / size[1]) // 2 * 2)
            ch = min(h, round(cw * size[1] / size[0]))
            x0, y0 = (w - cw) // 2, (h - ch) // 2
            if not crop:
                crop.append((x0, y0, cw, ch))
            yield cv2.resize(f[y0 : y0 + ch, x0 : x0 + cw], size, interpolation=cv2.INTER_CUBIC)

    n = write_clip(gen(), out, fps, codec=codec)
    info = {"crop": crop[0], "scale": size[0] / crop[0][2], "codec": codec}
    return _hazard(out, "crop_vertical", n, fps, info=info)
