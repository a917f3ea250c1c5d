"""A phone that halves its frame rate for a while (low light), on a real talking face.

Usage::

    OMP_NUM_THREADS=1 .venv/bin/python bench/variable_rate.py

Built from ``../shared/data/talking/anchor_de_20s.mp4`` (25 fps, 500 frames, with its sound):
a constant-rate copy with every frame, and a variable-rate copy whose frames 125-374 (5 to
15 s) are stored at 12.5 fps, every other one dropped, each stored frame keeping its time
(375 stored frames), both encoded the same way with the sound track (``tests/hazard_clips.py``'s
``write_timed``: x264 crf 16). Three readings of it:

- ``clean``: the constant-rate copy, tracked with the defaults (the reference of the others);
- ``as decoded``: the variable-rate copy's stored frames one after another at their average
  rate (18.75 fps), which is how facedyn read every video before it looked at the frame
  times;
- ``on the grid``: the same file as facedyn reads it now (``facedyn.io.media.iter_frames``):
  25 fps, frame ``t`` the stored frame shown nearest ``t / 25`` s.

Then the same video interlaced (:func:`interlaced`).

Columns: the frames and rate each reading gives; how far each frame's time in the reading
(``t / fps``) is from the time its picture was shown (median and largest, ms); the tracked lip
opening (``facedyn.evaluate.metrics.lip_aperture`` on the lip points of the reference's
landmarks) against the clean copy's at the same time (Pearson r; the clean copy's opening at
the nearest of its frames); and the audio-visual offset of the opening against the speech
envelope (``av_offset``: lag in frames of that reading, and the peak correlation). The two
copies are tracked with the clean copy's point set, so every point is the same point.
"""

from __future__ import annotations

import sys
import tempfile
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

from facedyn.evaluate.metrics import audio_envelope, av_offset, lip_aperture, lip_points
from facedyn.io import media
from facedyn.pipeline._inputs import as_68
from facedyn.tracking.tracker import track

REPO = Path(__file__).resolve().parents[1]
SOURCE = REPO.parent / "shared/data/talking/anchor_de_20s.mp4"
SLOW = range(125, 375)  # frames stored at half the rate
sys.path.insert(0, str(REPO / "tests"))
import hazard_clips as hc  # noqa: E402


def _encode(path: Path, frames: np.ndarray, times_ms: list[int], audio: media.Audio) -> None:
    """H.264 at a millisecond time base, each frame at its time, and the AAC sound."""
    hc.write_timed(list(frames), path, times_ms, audio=audio)


def _stored(path: Path) -> tuple[list[np.ndarray], list[float]]:
    """The stored frames in presentation order and their times (s), as decoded."""
    frames, times = [], []
    with av.open(str(path)) as c:
        s = c.streams.video[0]
        for f in c.decode(s):
            frames.append(f.to_ndarray(format="rgb24"))
            times.append(float(f.pts * f.time_base))
    return frames, times


def _aperture(tr) -> np.ndarray:
    up, lo = lip_points(tr.reference_points, as_68(tr.reference_landmarks))
    return lip_aperture(tr.points, upper_idx=up, lower_idx=lo)


def main() -> None:
    if not SOURCE.is_file():
        sys.exit(f"{SOURCE} not found: this bench needs ../shared/data/talking")
    cv2.setNumThreads(1)
    frames, info = media.read_video(SOURCE)
    audio = media.read_audio(SOURCE)
    keep = [i for i in range(info.n_frames) if i not in SLOW or (i - SLOW.start) % 2 == 0]
    with tempfile.TemporaryDirectory() as tmp:
        clean_path, vfr_path = Path(tmp) / "clean.mp4", Path(tmp) / "vfr.mp4"
        _encode(clean_path, frames, [40 * i for i in range(info.n_frames)], audio)
        _encode(vfr_path, frames[keep], [40 * i for i in keep], audio)
        clean = track(clean_path)
        stored, shown_at = _stored(vfr_path)
        avg = len(stored) / (shown_at[-1] - shown_at[0] + 0.04)
        readings = {
            "clean": (clean, [40e-3 * i for i in range(info.n_frames)]),
            "as decoded": (track(stored, reference=clean, fps=avg), shown_at),
            "on the grid": (track(vfr_path, reference=clean), None),
        }
        grid = readings["on the grid"][0]
        # the grid's frame t shows the stored frame nearest t / 25 s (ties to the earlier)
        readings["on the grid"] = (
            grid,
            [
                min(shown_at, key=lambda s, t=t: (abs(s - t / grid.fps), s))
                for t in range(grid.n_frames)
            ],
        )
        ref_ap = _aperture(clean)
        print(
            "| reading | frames | fps | frame time off (median / max, ms) | lip opening r "
            "against the clean copy | audio-visual lag (frames), peak r |"
        )
        print("|---|---|---|---|---|---|")
        for name, (tr, picture_time) in readings.items():
            t = np.arange(tr.n_frames) / tr.fps
            off = np.abs(np.asarray(picture_time) - t) * 1000
            ap = _aperture(tr)
            clean_idx = np.clip(np.round(t * clean.fps).astype(int), 0, clean.n_frames - 1)
            ok = np.isfinite(ap) & np.isfinite(ref_ap[clean_idx])
            r = float(np.corrcoef(ap[ok], ref_ap[clean_idx][ok])[0, 1])
            env = audio_envelope(audio, tr.fps, tr.n_frames)
            fin = np.isfinite(ap)
            avo = av_offset(np.where(fin, ap, np.nanmean(ap)), env, tr.fps)
            print(
                f"| {name} | {tr.n_frames} | {tr.fps:.4g} | {np.median(off):.0f} / "
                f"{off.max():.0f} | {r:.3f} | {avo.lag_frames}, {avo.peak_correlation:.3f} |"
            )

    interlaced(frames)


def interlaced(frames: np.ndarray) -> None:
    """The anchor's first 200 frames woven into 100 interlaced ones (the even rows of frame
    2k, the odd rows of frame 2k + 1: two fields 40 ms apart), encoded interlaced (x264
    ``interlaced=1``), tracked as decoded (combed) and as facedyn reads it now (bwdif), with
    the point set of each field's own frames; the median and 95th percentile of the distance
    to those frames' tracks (px) and the filled share."""
    woven = []
    for k in range(0, 200, 2):
        f = frames[k].copy()
        f[1::2] = frames[k + 1][1::2]
        woven.append(f)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "interlaced.mp4"
        hc.write_timed(
            woven, path, range(len(woven)), Fraction(1, 25), x264_params="interlaced=1:tff=1"
        )
        combed, _ = _stored(path)
        read = list(media.iter_frames(path))
        print()
        print("| field the truth is shot at | reading | median px | p95 px | filled |")
        print("|---|---|---|---|---|")
        for field, first in (("even rows (frame 2k)", 0), ("odd rows (frame 2k + 1)", 1)):
            truth = track([frames[k] for k in range(first, 200, 2)], fps=25.0)
            for name, seq in (("as decoded (combed)", combed), ("deinterlaced (now)", read)):
                tr = track(seq, reference=truth, fps=25.0)
                d = np.linalg.norm(tr.points - truth.points, axis=2)
                print(
                    f"| {field} | {name} | {np.nanmedian(d):.3f} | "
                    f"{np.nanpercentile(d, 95):.2f} | {tr.stats['filled_fraction']:.1%} |"
                )


if __name__ == "__main__":
    main()
