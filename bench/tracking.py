"""Benchmark of facedyn.tracking on the demo clip and on real recordings, against plain LK.

Usage::

    .venv/bin/python bench/tracking.py                 # everything (GRID: all 240 s1 clips)
    .venv/bin/python bench/tracking.py --grid 40       # GRID: the first 40 clips only
    .venv/bin/python bench/tracking.py --only speed demo

Every part prints its table; ``--out FILE`` also writes them as Markdown. One thread
(``cv2.setNumThreads(1)``). The named peer is **plain pyramidal Lucas-Kanade**: the same
Shi-Tomasi points, frame-to-frame ``calcOpticalFlowPyrLK`` with the same window, a point
dropped at its first forward-backward error above 1 px (the textbook tracker, and what the
issue measured: it keeps 22-69 of 200 points on real faces).

Parts
-----
speed
    decode + track of a 640x480, 60 fps H.264 clip of a moving texture (10 s, 200 points,
    polygon mask; it moves by 0.1-0.3 px a frame, interpolated, so no two frames repeat),
    facedyn against plain LK, best of 5; and decode + track of the vertical 1080x1920 HEVC
    talking video (decode alone given for scale). With ``--against SRC`` (the ``src`` folder
    of another facedyn, e.g. a ``git worktree`` of an older commit) the speed clip is also
    tracked by this tree's and that tree's facedyn in fresh processes, alternating, best of
    5, with a hash of each one's tracks: a change that should not change the tracks is seen
    to keep them, in the same run as its timing.
startup
    ``python -m facedyn --help`` (best of 5), and ``python -m facedyn track`` on a 1 s demo
    clip from process start to the first frame with points and to the first frame tracked
    from the one before (best of 5, clocked by the parent; default landmarks), with the
    imports that cost most (``-X importtime``) and the engine log lines on its stderr
    (TensorFlow Lite / absl; there should be none).
demo
    the synthetic demo clip (ground truth): per point per frame error, measured and filled
    samples together and apart.
real
    each video of ``../shared/data/talking`` with the defaults: points, usable points,
    frames in segments, cuts, filled fraction, jitter (RMS frame-to-frame motion of the
    nose-side and chin-side points during silence, head motion removed), and the lip opening
    from the tracked points against the landmark detector's inner-lip opening (correlation;
    needs ``make landmarks-install``); plain LK: points it keeps to the end.
grid
    GRID s1: one point set for the speaker (the first clip is the reference, every other clip
    registered to it): per clip usable points, filled fraction, lip correlation, jitter in
    the aligned silences (``sil`` in the .align files).
null
    how far the ``real`` figures move under changes that mean nothing: the same videos
    tracked with the Lucas-Kanade crops (``facedyn.tracking._lk``) widened by 0 to
    ``--null-px`` px. A crop only has to hold the pyramid's reach, but the pyramid of a
    different crop differs at its borders, so the tracks differ by a little, and the figures
    by as much as that little moves them: a change to the tracker is judged against this
    spread, not against one run.

"Silence" in the talking videos, where people hardly pause, is declared once for all of them:
the quietest tenth of the frames (40 ms audio RMS). GRID uses its word alignments (``sil``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import av
import cv2
import numpy as np

from facedyn.io import media
from facedyn.tracking.params import TrackingParams, Tracks
from facedyn.tracking.tracker import track

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FACEDYN_SHARED", REPO.parent / "shared"))
TALKING = ("anchor_de_20s.mp4", "kitchen_vertical_20s.mp4", "hdtf_katiehill_8s.mp4")
OUT: list[str] = []


def say(line: str = "") -> None:
    print(line, flush=True)
    OUT.append(line)


# ------------------------------------------------------------------------------ the peer
def plain_lk(video, params: TrackingParams | None = None, fb_max: float = 1.0) -> dict:
    """Plain pyramidal LK with facedyn's points and window: drop at the first FB > fb_max."""
    frames = media.iter_frames(video) if isinstance(video, str | os.PathLike) else iter(video)
    first = next(frames)
    g0 = cv2.cvtColor(first, cv2.COLOR_RGB2GRAY)
    params = params or TrackingParams()
    probe = track([first, first], params, fps=25.0)
    win = int(probe.stats["resolved"]["win_size"])
    pts = probe.reference_points.astype(np.float32).reshape(-1, 1, 2)
    alive = np.ones(len(pts), bool)
    prev = g0
    n = 1
    t0 = time.perf_counter()
    for f in frames:
        g = cv2.cvtColor(f, cv2.COLOR_RGB2GRAY)
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(prev, g, pts, None, winSize=(win, win), maxLevel=3)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(g, prev, nxt, None, winSize=(win, win), maxLevel=3)
        fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
        alive &= st.ravel().astype(bool) & st2.ravel().astype(bool) & (fb <= fb_max)
        pts, prev = nxt, g
        n += 1
    return {"n": len(alive), "kept": int(alive.sum()), "frames": n, "s": time.perf_counter() - t0}


# ------------------------------------------------------------------------------ speed
def _texture_clip(path: Path, seconds: float, fps: int = 60) -> None:
    """A blurred noise texture that moves smoothly (sub-pixel, bilinear): every frame differs
    from the one before, as a camera's do. (Until 2026-12, nearest-neighbour warping made it
    move in whole-pixel steps: 74 % of its frames repeated the one before exactly, the
    tracker, since it recognises frozen pictures, left 502 of its 600 frames untracked and
    registered the point set again 113 times, so the table timed that, not tracking.)"""
    rng = np.random.default_rng(0)
    noise = rng.random((600, 800)).astype(np.float32) * 255
    big = cv2.normalize(cv2.GaussianBlur(noise, (0, 0), 2.5), None, 0, 255, cv2.NORM_MINMAX)
    with av.open(str(path), "w") as out:
        s = out.add_stream("libx264", rate=fps)
        s.width, s.height, s.pix_fmt = 640, 480, "yuv420p"
        s.options = {"crf": "18"}
        for t in range(int(seconds * fps)):
            m = np.float32([[1, 0, 80 + 6 * np.sin(t / 20)], [0, 1, 60 + 4 * np.cos(t / 31)]])
            g = cv2.warpAffine(big, m, (640, 480), flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP)
            rgb = np.dstack([np.clip(g, 0, 255).astype(np.uint8)] * 3)
            for pkt in s.encode(av.VideoFrame.from_ndarray(rgb, format="rgb24")):
                out.mux(pkt)
        for pkt in s.encode():
            out.mux(pkt)


#: Run as ``python -c`` (with a PYTHONPATH naming the facedyn to time), arguments: the clip
#: and the polygon as JSON. Prints the decode + track frames/s and a hash of the tracks.
_TIME_ONE = r"""
import hashlib, json, sys, time
import cv2
cv2.setNumThreads(1)
import facedyn
from facedyn.tracking.params import TrackingParams
from facedyn.tracking.tracker import track
poly = tuple(map(tuple, json.loads(sys.argv[2])))
params = TrackingParams(mask="polygon", polygon=poly, stabilize="none", landmarks="off")
t0 = time.perf_counter()
tr = track(sys.argv[1], params)
fps = tr.n_frames / (time.perf_counter() - t0)
digest = hashlib.sha256(tr.points.tobytes() + tr.valid.tobytes()).hexdigest()[:16]
print(json.dumps({"fps": fps, "tracks": digest, "package": facedyn.__file__}))
"""


def _against(clip: Path, poly, other: Path, repeats: int = 5) -> None:
    """This tree's facedyn and the one in ``other`` timed alternately on ``clip``."""
    trees = {"this tree": REPO / "src", f"--against {other}": other}
    runs: dict[str, list[dict]] = {name: [] for name in trees}
    for _ in range(repeats):
        for name, src in trees.items():
            res = subprocess.run(
                [sys.executable, "-c", _TIME_ONE, str(clip), json.dumps(poly)],
                env=_child_env(PYTHONPATH=str(src)),
                capture_output=True,
                text=True,
            )
            if res.returncode != 0:
                sys.exit(f"--against: {name} failed:\n{res.stderr[-3000:]}")
            runs[name].append(json.loads(res.stdout.strip().splitlines()[-1]))
    say(f"| facedyn | decode + track, best of {repeats} (alternating) | every run | tracks |")
    say("|---|---|---|---|")
    for name, got in runs.items():
        fps = [g["fps"] for g in got]
        digests = sorted({g["tracks"] for g in got})
        say(
            f"| {name} | {max(fps):.1f} fps | {' '.join(f'{f:.0f}' for f in fps)} | "
            f"{', '.join(digests)} |"
        )
    same = len({g["tracks"] for got in runs.values() for g in got}) == 1
    say(f"(the tracks are {'the same' if same else 'NOT the same'} bit for bit)")
    say()


def bench_speed(tmp: Path, against: Path | None = None) -> None:
    clip = tmp / "speed640.mp4"
    _texture_clip(clip, 10.0)
    poly = ((200.0, 150.0), (440.0, 150.0), (440.0, 330.0), (200.0, 330.0))
    params = TrackingParams(mask="polygon", polygon=poly, stabilize="none", landmarks="off")
    best, best_lk, best_dec = 0.0, 0.0, 0.0
    for _ in range(5):
        t0 = time.perf_counter()
        n = sum(1 for _ in media.iter_frames(clip))
        best_dec = max(best_dec, n / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        tr = track(clip, params)
        best = max(best, tr.n_frames / (time.perf_counter() - t0))
        t0 = time.perf_counter()
        lk = plain_lk(clip, params)
        best_lk = max(best_lk, lk["frames"] / (time.perf_counter() - t0))
    say("## Speed (one thread, best of 5)")
    say()
    say("| clip | decode only | facedyn decode + track | plain LK decode + track |")
    say("|---|---|---|---|")
    say(
        f"| 640x480 H.264, {tr.n_points} points, {tr.n_frames} frames | {best_dec:.0f} fps | "
        f"**{best:.0f} fps** | {best_lk:.0f} fps ({lk['kept']} of {lk['n']} points kept) |"
    )
    if tr.stats["untracked_frames"]:
        why = tr.stats["untrusted_frames"]
        say(f"(facedyn left {tr.stats['untracked_frames']} frames untracked: {why})")
    kitchen = SHARED / "data" / "talking" / "kitchen_vertical_20s.mp4"
    if kitchen.is_file():
        t0 = time.perf_counter()
        n = sum(1 for _ in media.iter_frames(kitchen))
        dec = n / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        tr = track(kitchen)
        fps = tr.n_frames / (time.perf_counter() - t0)
        t0 = time.perf_counter()
        lk = plain_lk(kitchen)
        say(
            f"| 1080x1920 HEVC (kitchen), {tr.n_points} points, {tr.n_frames} frames, "
            f"landmarks {'on' if tr.stats['landmarks'] else 'off'} | {dec:.0f} fps | "
            f"**{fps:.0f} fps** | {lk['frames'] / (time.perf_counter() - t0):.0f} fps |"
        )
    say()
    if against is not None:
        _against(clip, poly, against)


# ------------------------------------------------------------------------------ start-up
#: Run as ``python -c`` with the arguments of ``facedyn``: runs ``python -m facedyn`` and
#: prints (stderr) the monotonic clock at the first frame with points and at the first frame
#: tracked from the one before. (facedyn.tracking is imported first to hook the tracker; the
#: command imports it anyway, so the modules loaded and their cost are the same.)
_FIRST_FRAME = r"""
import runpy, sys, time
import facedyn.tracking.tracker as T
feed, marks = T._Tracker.feed, []
def timed(self, t, frame):
    feed(self, t, frame)
    if self.pos[t] is not None and len(marks) < 2:
        marks.append(time.monotonic())
        if len(marks) == 2:
            print("FIRST-FRAME", *map(repr, marks), file=sys.stderr, flush=True)
T._Tracker.feed = timed
sys.argv = ["facedyn", *sys.argv[1:]]
runpy.run_module("facedyn", run_name="__main__", alter_sys=True)
"""


#: The log lines of the landmark engines' native libraries (TensorFlow Lite, absl).
_ENGINE_LOG = re.compile(
    r"^(INFO: Created TensorFlow Lite|WARNING: All log messages before absl::InitializeLog"
    r"|[IWEF]\d{4} \d\d:\d\d:[\d.]+ +\d+ \S+:\d+\])"
)


def _child_env(**extra: str) -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", **extra}


def _top_imports(stderr: str, n: int = 8) -> list[tuple[str, float]]:
    """The ``n`` costliest imports at the outermost level of ``-X importtime`` output (s)."""
    rows = []
    for line in stderr.splitlines():
        m = re.match(r"import time:\s+\d+ \|\s+(\d+) \| (\S.*)$", line)
        if m:  # outermost level: the name is not indented
            rows.append((m.group(2), int(m.group(1)) / 1e6))
    return sorted(rows, key=lambda r: -r[1])[:n]


def bench_startup(tmp: Path, repeats: int = 5) -> None:
    from facedyn.data import demo
    from facedyn.tracking import landmarks as lmk

    py = sys.executable
    help_s = []
    for _ in range(repeats):
        t0 = time.monotonic()
        subprocess.run([py, "-m", "facedyn", "--help"], check=True, capture_output=True)
        help_s.append(time.monotonic() - t0)
    clip = demo.make_demo(tmp / "startup", seed=0, seconds=1)
    engines = [None] + [
        e for e in lmk.ENGINES if lmk.engine_name(lmk.LandmarkParams(engine=e)) == e
    ]
    say("## Start-up (one thread, best of 5, wall clock from process start)")
    say()
    say(f"`python -m facedyn --help`: **{min(help_s):.2f} s** (median {np.median(help_s):.2f} s)")
    say()
    say(
        "| `python -m facedyn track` (1 s demo clip, 60 frames) | landmarks | first frame "
        "with points | first frame tracked | whole command | engine log lines on stderr | "
        "facedyn's line on stderr |"
    )
    say("|---|---|---|---|---|---|---|")
    for eng in engines:
        env = _child_env(**({lmk.ENGINE_ENV: eng} if eng else {}))
        argv = ["track", str(clip.video), "--out", str(tmp / "startup" / "t.npz")]
        if eng is None:
            argv += ["--landmarks", "off"]
        firsts, totals, leaked, own = [], [], 0, True
        for _ in range(repeats):
            t0 = time.monotonic()
            r = subprocess.run(
                [py, "-c", _FIRST_FRAME, *argv], capture_output=True, text=True, env=env
            )
            totals.append(time.monotonic() - t0)
            if r.returncode:
                raise RuntimeError(f"facedyn track failed:\n{r.stderr}")
            lines = r.stderr.splitlines()
            mark = next(ln for ln in lines if ln.startswith("FIRST-FRAME"))
            firsts.append([float(v) - t0 for v in mark.split()[1:]])
            leaked = max(leaked, sum(bool(_ENGINE_LOG.match(ln)) for ln in lines))
            own &= any(re.match(r"track demo\.mp4: 60/60 frame", ln) for ln in lines)
        first = np.min(np.asarray(firsts), axis=0)
        say(
            f"| | {eng or 'off'} | **{first[0]:.2f} s** | {first[1]:.2f} s | "
            f"{min(totals):.2f} s | {leaked} | {'yes' if own else 'MISSING'} |"
        )
    say()
    r = subprocess.run(
        [
            py,
            "-X",
            "importtime",
            "-c",
            _FIRST_FRAME,
            "track",
            str(clip.video),
            "--out",
            str(tmp / "startup" / "t.npz"),
        ],
        capture_output=True,
        text=True,
        env=_child_env(),
    )
    top = ", ".join(f"{name} {sec:.2f} s" for name, sec in _top_imports(r.stderr))
    say(f"Costliest imports of `facedyn track` (default landmarks; `-X importtime`): {top}.")
    say()


# ------------------------------------------------------------------------------ demo
def bench_demo(tmp: Path, demo_dir: Path | None) -> None:
    from facedyn.data import demo

    if demo_dir is not None and (demo_dir / "demo.mp4").is_file():
        video, truth_path = demo_dir / "demo.mp4", demo_dir / "truth.npz"
    else:
        clip = demo.make_demo(tmp / "demo", seed=0, seconds=10)
        video, truth_path = clip.video, clip.truth
    truth = demo.load_truth(truth_path)
    say("## Demo clip against its ground truth (10 s, 600 frames, defaults, stabilize: none)")
    say()
    say("| tracker | points | filled | error median | p95 | p99 | measured p95 | filled p95 |")
    say("|---|---|---|---|---|---|---|---|")
    for label, params in [
        ("facedyn (defaults)", TrackingParams(stabilize="none")),
        (
            "facedyn, chain only (no drift correction)",
            TrackingParams(stabilize="none", refine_every=10**9),
        ),
    ]:
        tr = track(video, params)
        gt = demo.project_points(truth, tr.points[0], outside="static")
        err = np.linalg.norm(tr.points - gt, axis=2)
        v = tr.valid
        fp95 = f"{np.percentile(err[~v], 95):.2f}" if (~v).any() else "-"
        say(
            f"| {label} | {tr.n_points} | {1 - v.mean():.2%} | {np.median(err):.3f} px | "
            f"{np.percentile(err, 95):.3f} | {np.percentile(err, 99):.3f} | "
            f"{np.percentile(err[v], 95):.3f} | {fp95} |"
        )
    say()


# ------------------------------------------------------------------------------ real clips
def _silent_frames(audio: media.Audio, fps: float, n: int) -> np.ndarray:
    """The quietest tenth of the frames (40 ms RMS of the sound around each frame)."""
    hop = audio.rate / fps
    half = int(0.02 * audio.rate)
    x = audio.samples
    rms = np.empty(n)
    for t in range(n):
        c = round(t * hop)
        seg = x[max(0, c - half) : c + half]
        rms[t] = np.sqrt(np.mean(seg**2)) if seg.size else 0.0
    return rms <= np.percentile(rms, 10)


def _align_silence(align: Path, n: int) -> np.ndarray:
    sil = np.zeros(n, bool)
    for line in align.read_text().split("\n"):
        parts = line.split()
        if len(parts) == 3 and parts[2] == "sil":
            a, b = int(parts[0]) // 1000, int(parts[1]) // 1000
            sil[a : min(b, n)] = True
    return sil


def jitter(tr: Tracks, silent: np.ndarray) -> tuple[float, float]:
    """RMS frame-to-frame motion (px, stabilised) of the top and bottom 15 % of the points in
    consecutive silent frames inside one segment, measured samples only."""
    ref_y = tr.reference_points[:, 1]
    lo, hi = np.percentile(ref_y, [15, 85])
    out = []
    inside = tr.in_segment
    for sel in (ref_y <= lo, ref_y >= hi):
        d2 = []
        for t in range(1, tr.n_frames):
            if silent[t] and silent[t - 1] and inside[t] and inside[t - 1]:
                ok = sel & tr.valid[t] & tr.valid[t - 1]
                if ok.any():
                    d = tr.points[t, ok] - tr.points[t - 1, ok]
                    d2.append(np.sum(d**2, axis=1))
        out.append(float(np.sqrt(np.mean(np.concatenate(d2)))) if d2 else float("nan"))
    return out[0], out[1]


#: Lip landmarks whose nearest tracked points stand in for the lips (the middle of each lip,
#: outer and inner contour): lower 56-58 and 65-67, upper 50-52 and 61-63 (68-point layout).
LOWER_LIP = (56, 57, 58, 65, 66, 67)
UPPER_LIP = (50, 51, 52, 61, 62, 63)


#: The landmark detector's frames of each video lip_correlation has seen, by path.
_LANDMARKS: dict[str, list] = {}


def lip_correlation(tr: Tracks, frames_path, series: bool = False) -> dict:
    """Lip opening from the tracked points against the landmark detector's lip openings.

    The tracked points nearest (within 0.15 inter-ocular distances, on the reference frame)
    to the middle lip landmarks stand in for the lips; the tracked opening is the mean height
    of the lower stand-ins minus that of the upper ones, in frame pixels along the face's
    vertical axis (the roll of the stabilisation removed). ``r_inner`` / ``r_outer``: its
    correlation with the landmarks' inner / outer lip opening over the tracked frames, every
    sample; ``r_measured``: over the frames where at least half of each lip's stand-ins were
    measured (``measured_frames`` of them). Needs the landmark detector. ``series=True`` also
    returns the per-frame ``series``: (tracked, inner, outer) openings over those ``frames``.
    """
    from facedyn.tracking import landmarks as lmk

    if not lmk.available():
        return {}
    key = str(frames_path)
    if key not in _LANDMARKS:  # the detector's series does not depend on the tracking
        with lmk.LandmarkTracker() as tracker:
            _LANDMARKS[key] = [tracker.update(f) for f in media.iter_frames(frames_path)]
    lms = _LANDMARKS[key]
    ref = lmk.detect_landmarks(tr.reference_frame)
    if ref is None:
        return {}
    iod = lmk.face_size(ref).interocular
    p = tr.reference_points

    def standins(idx):
        out: list[int] = []
        for k in idx:
            d = np.linalg.norm(p - ref.points[k], axis=1)
            i = int(np.argmin(d))
            if d[i] <= 0.15 * iod and i not in out:
                out.append(i)
        return np.asarray(out, np.intp)

    lo, up = standins(LOWER_LIP), standins(UPPER_LIP)
    if lo.size == 0 or up.size == 0:
        return {}
    raw = tr.raw_points()
    s = tr.stabilization
    ours, inner, outer, meas, frames = [], [], [], [], []
    for t in range(tr.n_frames):
        if lms[t] is None or not tr.in_segment[t]:
            continue
        frames.append(t)
        ang = float(np.arctan2(s[t, 1, 0], s[t, 0, 0])) if s is not None else 0.0
        c, sn = np.cos(-ang), np.sin(-ang)
        height = sn * raw[t, :, 0] + c * raw[t, :, 1]
        ours.append(height[lo].mean() - height[up].mean())
        inner.append(lmk.inner_lip_opening(lms[t]))
        outer.append(lmk.outer_lip_opening(lms[t]))
        v = tr.valid[t]
        meas.append(v[lo].sum() >= max(1, lo.size // 2) and v[up].sum() >= max(1, up.size // 2))
    ours, inner, outer, meas = map(np.asarray, (ours, inner, outer, meas))
    return {
        "r_inner": float(np.corrcoef(ours, inner)[0, 1]),
        "r_outer": float(np.corrcoef(ours, outer)[0, 1]),
        "r_measured": float(np.corrcoef(ours[meas], inner[meas])[0, 1])
        if meas.sum() > 10
        else float("nan"),
        "measured_frames": float(meas.mean()),
        "landmarks_inner_outer": float(np.corrcoef(inner, outer)[0, 1]),
        "standins": (int(lo.size), int(up.size)),
    } | ({"series": (ours, inner, outer), "frames": np.asarray(frames)} if series else {})


def _real_run(path: Path):
    """One video tracked with the defaults: (tracks, decode + track frames/s, its silent
    frames, jitter (nose, chin), lip_correlation)."""
    t0 = time.perf_counter()
    tr = track(path)
    fps = tr.n_frames / (time.perf_counter() - t0)
    silent = _silent_frames(media.read_audio(path), tr.fps, tr.n_frames)
    return tr, fps, silent, jitter(tr, silent), lip_correlation(tr, path)


def bench_real() -> None:
    folder = SHARED / "data" / "talking"
    if not folder.is_dir():
        say(f"real: {folder} not found, skipped")
        return
    say("## Real talking-head videos, defaults")
    say()
    say(
        "| video | points | usable | frames in segments | cuts | filled | jitter nose / chin "
        "(px, quietest tenth) | lip opening r: inner / outer (measured) | plain LK kept | fps |"
    )
    say("|---|---|---|---|---|---|---|---|---|---|")
    for name in TALKING:
        path = folder / name
        tr, fps, silent, (jn, jc), lip = _real_run(path)
        lk = plain_lk(path)
        cuts = [int(a) for a, _ in tr.segments[1:]]
        lips = (
            f"{lip['r_inner']:.3f} / {lip['r_outer']:.3f} ({lip['r_measured']:.3f} on "
            f"{lip['measured_frames']:.0%} of frames)"
            if lip
            else "n/a (no landmark detector)"
        )
        say(
            f"| {name} | {tr.n_points} | {tr.stats['n_usable']} | "
            f"{tr.in_segment.sum()}/{tr.n_frames} | {cuts or '-'} | "
            f"{tr.stats['filled_fraction']:.1%} | {jn:.2f} / {jc:.2f} ({silent.sum()} frames) | "
            f"{lips} | {lk['kept']} of {lk['n']} | {fps:.0f} |"
        )
    say()


def _real_figures(path: Path) -> dict[str, float]:
    """The ``real`` part's figures of one video (defaults)."""
    tr, _fps, _silent, (jn, jc), lip = _real_run(path)
    return {
        "usable points": tr.stats["n_usable"],
        "cuts": len(tr.segments) - 1,
        "filled %": 100 * tr.stats["filled_fraction"],
        "jitter nose px": jn,
        "jitter chin px": jc,
        **({"lip r inner": lip["r_inner"], "lip r outer": lip["r_outer"]} if lip else {}),
    }


def bench_null(max_px: int) -> None:
    from facedyn.tracking import _lk

    folder = SHARED / "data" / "talking"
    if not folder.is_dir():
        say(f"null: {folder} not found, skipped")
        return
    crop = _lk._crop_rect
    runs: dict[str, list[dict[str, float]]] = {name: [] for name in TALKING}
    try:
        for extra in range(max_px + 1):
            _lk._crop_rect = lambda pts, margin, shape, e=extra: crop(pts, margin + e, shape)
            for name in TALKING:
                runs[name].append(_real_figures(folder / name))
    finally:
        _lk._crop_rect = crop
    say(f"## Null runs: the real videos with the LK crops widened by 0..{max_px} px")
    say()
    say(f"| video | figure | {' | '.join(f'+{e} px' for e in range(max_px + 1))} | spread |")
    say(f"|---|---|{'---|' * (max_px + 2)}")
    for name, figs in runs.items():
        for key in figs[0]:
            vals = [f[key] for f in figs]
            cells = " | ".join(f"{v:.3f}" if isinstance(v, float) else str(v) for v in vals)
            say(f"| {name} | {key} | {cells} | {max(vals) - min(vals):.3g} |")
    say()


def bench_grid(n_clips: int | None) -> None:
    folder = SHARED / "data" / "grid" / "s1"
    if not folder.is_dir():
        say(f"grid: {folder} not found, skipped")
        return
    clips = sorted(folder.glob("*.mpg"))[:n_clips]
    t0 = time.perf_counter()
    ref = track(clips[0])
    rows = []
    for k, clip in enumerate(clips):
        tr = ref if k == 0 else track(clip, reference=ref)
        sil = _align_silence(clip.with_suffix(".align"), tr.n_frames)
        jn, jc = jitter(tr, sil)
        lip = lip_correlation(tr, clip) if k < 40 else {}
        r = lip.get("r_inner", float("nan"))
        reg = tr.stats["events"][0].get("registration", {}).get("n_measured", tr.n_points)
        rows.append(
            (
                tr.stats["n_usable"],
                tr.stats["filled_fraction"],
                reg,
                jn,
                jc,
                r,
                tr.in_segment.mean(),
            )
        )
        if (k + 1) % 40 == 0:
            print(f"  grid: {k + 1}/{len(clips)} clips", file=sys.stderr, flush=True)
    a = np.array(rows, float)
    dt = time.perf_counter() - t0
    say(f"## GRID s1: one point set over {len(clips)} clips (reference {clips[0].name})")
    say()
    say("| measure | min | median | max |")
    say("|---|---|---|---|")
    names = [
        f"points present in every frame (of {ref.n_points})",
        "usable points (filled in at most 50 %)",
        "filled fraction",
        "points matched to the reference at registration",
        "jitter, nose side (px, silence)",
        "jitter, chin side (px, silence)",
        "lip corr. with the landmark inner-lip opening (first 40 clips)",
    ]
    present = ref.n_points * (a[:, 6] >= 1.0)
    cols = [present, a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4], a[:, 5]]
    for name, c in zip(names, cols, strict=True):
        c = c[np.isfinite(c)]
        if c.size:
            say(f"| {name} | {c.min():.3g} | {np.median(c):.3g} | {c.max():.3g} |")
    say()
    say(f"({dt:.0f} s for {len(clips)} clips, {dt / len(clips):.2f} s per clip)")
    say()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=["speed", "startup", "demo", "real", "grid"])
    ap.add_argument("--grid", type=int, default=None, help="GRID clips (default all)")
    ap.add_argument("--demo-dir", type=Path, default=None)
    ap.add_argument("--null-px", type=int, default=3, help="null: widest crop change (px)")
    ap.add_argument(
        "--against", type=Path, default=None, help="speed: also time the facedyn in this src/"
    )
    ap.add_argument("--out", type=Path, default=None, help="also write the tables here")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if "speed" in args.only:
            bench_speed(tmp, args.against)
        if "startup" in args.only:
            bench_startup(tmp)
        if "demo" in args.only:
            bench_demo(tmp, args.demo_dir)
        if "real" in args.only:
            bench_real()
        if "grid" in args.only:
            bench_grid(args.grid)
        if "null" in args.only:
            bench_null(args.null_px)
    if args.out:
        args.out.write_text("\n".join(OUT) + "\n")


if __name__ == "__main__":
    main()
