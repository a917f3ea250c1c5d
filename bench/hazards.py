"""Benchmark of facedyn.tracking on hazard recordings built from the shared real clips.

Usage::

    OMP_NUM_THREADS=1 PYTHONPATH=src .venv/bin/python bench/hazards.py \
        --out bench/results/hazards.md
    OMP_NUM_THREADS=1 PYTHONPATH=src .venv/bin/python bench/hazards.py --only broken_start

Every case builds one hazard clip with ``tests/hazard_clips.py`` (ground truth: which frames are
garbage, where the face comes back, where the cuts are) into a temporary folder and tracks it
with the defaults (``reference=None``), except ``broken_start_ref``: the broken-start clip
tracked with ``reference=`` the Tracks of its clean clip. One thread (``cv2.setNumThreads(1)``).
A tracker error (no face, too few points) is written in the row instead of the scores.

Columns
-------
garbage
    frames of garbage in the clip (truth), as ``count (first-last)``.
tracked
    frames inside a segment.
first tracked / clean
    first frame in a segment against the first frame that is not garbage; latency = their
    difference, in frames and seconds (negative: tracking started inside the garbage).
in garbage
    frames inside a segment that are garbage (should be 0; frozen frames are not garbage).
resume
    after a blackout / covered mouth / freeze: the first frame in a segment at or after the
    face's return, minus the return (frames).
segments / cuts
    segment starts after the first, against the true cuts.
kept, usable, filled
    points measured in the last frame; ``stats["n_usable"]``; ``stats["filled_fraction"]``
    (over the tracked frames).
lip r / clean r
    ``lip_correlation`` (bench/tracking.py) of the tracked lip opening with the landmark
    detector's inner / outer lip opening, on the hazard clip and on the clean clip of the same
    source frames (encoded the same way). For the cut videos: over the whole video, then the
    mean over its shots of each shot's r; the clean r is that mean with every shot tracked as
    its own clip (no cut). Needs the landmark detector. ``n/a``: the landmark
    detector found no face on the tracker's reference frame (or no lip stand-ins).
"""

from __future__ import annotations

import argparse
import collections
import importlib.util
import itertools
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np

from facedyn.tracking.params import Tracks
from facedyn.tracking.tracker import track

REPO = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("FACEDYN_SHARED", REPO.parent / "shared"))
TALKING = SHARED / "data" / "talking"
GRID = SHARED / "data" / "grid" / "s1"
sys.path.insert(0, str(REPO / "tests"))
import hazard_clips as hc  # noqa: E402


def _load_bench_tracking():
    spec = importlib.util.spec_from_file_location("bench_tracking", REPO / "bench" / "tracking.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


lip_correlation = _load_bench_tracking().lip_correlation
OUT: list[str] = []
ANCHOR = TALKING / "anchor_de_20s.mp4"
KITCHEN = TALKING / "kitchen_vertical_20s.mp4"
GRID_CLIP = GRID / "bbaf3s.mpg"


def say(line: str = "") -> None:
    print(line, flush=True)
    OUT.append(line)


# ------------------------------------------------------------------------------ cases
# name -> (builder(tmp) -> Hazard, clean source (src, start, length) or None, description)
def _open_gop(tmp: Path) -> hc.Hazard:
    return hc.mpeg_open_gop(ANCHOR, tmp / "gop.ts", length=100, showall_out=tmp / "gop_all.mp4")


def _open_gop_showall(tmp: Path) -> hc.Hazard:
    return _open_gop(tmp).info["showall"]


CASES: dict[str, tuple[Callable[[Path], hc.Hazard], tuple | None, str]] = {
    "clean": (
        lambda t: hc.clean(ANCHOR, t / "clean.mp4", 0, 150),
        (ANCHOR, 0, 150),
        "anchor 0-150 re-encoded (the comparison)",
    ),
    "broken_start": (
        lambda t: hc.broken_start(ANCHOR, t / "bs.mp4", n_garbage=12, seed=0),
        (ANCHOR, 0, 150),
        "anchor 0-150, 12 frames of grey + growing blocks",
    ),
    "broken_start_ref": (
        lambda t: hc.broken_start(ANCHOR, t / "bs.mp4", n_garbage=12, seed=0),
        (ANCHOR, 0, 150),
        "the same, reference = Tracks of the clean clip",
    ),
    "broken_start_grid": (
        lambda t: hc.broken_start(GRID_CLIP, t / "bsg.mp4", n_garbage=12, seed=0, length=75),
        (GRID_CLIP, 0, 75),
        "GRID bbaf3s, 12 frames of grey + growing blocks",
    ),
    "false_start": (
        lambda t: hc.false_start(ANCHOR, t / "fs.mp4", n_garbage=20, seed=0),
        (ANCHOR, 0, 150),
        "anchor 0-150, 20 frames of blocks of frame 75 moved by (48, 32) px",
    ),
    "open_gop": (
        _open_gop,
        (ANCHOR, 60, 40),
        "anchor 0-100 MPEG-2 (GOP 60, 2 B) cut after 10 packets, PyAV default decode",
    ),
    "open_gop_showall": (
        _open_gop_showall,
        (ANCHOR, 10, 90),
        "the same decoded with flags2=+showall (the real broken start), as H.264",
    ),
    "blackout": (
        lambda t: hc.blackout(ANCHOR, t / "bk.mp4", 60, 25),
        (ANCHOR, 0, 150),
        "anchor 0-150, frames 60-84 black",
    ),
    "greyout": (
        lambda t: hc.blackout(ANCHOR, t / "gy.mp4", 60, 25, value=hc.GREY),
        (ANCHOR, 0, 150),
        "anchor 0-150, frames 60-84 uniform grey",
    ),
    "cover_mouth": (
        lambda t: hc.cover_mouth(ANCHOR, t / "cm.mp4", 60, 25),
        (ANCHOR, 0, 150),
        "anchor 0-150, grey box over the mouth in frames 60-84",
    ),
    "frozen": (
        lambda t: hc.frozen(ANCHOR, t / "fz.mp4", 60, 25),
        (ANCHOR, 0, 150),
        "anchor 0-150, frame 59 repeated in 60-84",
    ),
    "cuts_anchor": (
        lambda t: hc.cut_video(hc.anchor_pieces(ANCHOR), t / "ca.mp4"),
        None,
        "anchor 0-50, 100-150 zoom 1.3, 200-250 shift (40,-24), 300-350 zoom + shift",
    ),
    "cuts_anchor_long": (
        lambda t: hc.cut_video(_long_pieces(), t / "cal.mp4"),
        None,
        "all of anchor (20 s) in 5 shots of 4 s: zoom 1.3, shift (40,-24), zoom 1.3 + shift "
        "(-30, 20), zoom 0.85",
    ),
    "cuts_grid": (
        lambda t: hc.cut_video(hc.grid_pieces(GRID), t / "cg.mp4"),
        None,
        "GRID s1: first 50 frames of 3 clips joined",
    ),
    "cuts_kitchen": (
        lambda t: hc.Hazard(KITCHEN, "original", 502, 25.0, cuts=hc.KITCHEN_CUTS),
        None,
        "the shared kitchen video as it is (HEVC 1080x1920, two jump cuts)",
    ),
    "rotated": (
        lambda t: hc.rotated(
            KITCHEN, t / "rot.mp4", quarter_turns=1, length=200, source_cuts=hc.KITCHEN_CUTS
        ),
        (KITCHEN, 0, 200),
        "kitchen 0-200 stored 1920x1080 with a -90 deg display matrix",
    ),
    "crop_vertical": (
        lambda t: hc.crop_vertical(ANCHOR, t / "cv.mp4"),
        (ANCHOR, 0, 150),
        "anchor 0-150, centre 288x512 crop scaled to 1080x1920 (HEVC)",
    ),
}


def _long_pieces() -> list[hc.Piece]:
    return [
        hc.Piece(ANCHOR, 0, 100),
        hc.Piece(ANCHOR, 100, 200, zoom=1.3),
        hc.Piece(ANCHOR, 200, 300, shift=(40.0, -24.0)),
        hc.Piece(ANCHOR, 300, 400, zoom=1.3, shift=(-30.0, 20.0)),
        hc.Piece(ANCHOR, 400, 500, zoom=0.85),
    ]


#: The cut videos' shots, each tracked as its own clip for the "clean r" column.
CUT_PIECES = {
    "cuts_anchor": lambda: hc.anchor_pieces(ANCHOR),
    "cuts_anchor_long": _long_pieces,
    "cuts_grid": lambda: hc.grid_pieces(GRID),
    "cuts_kitchen": lambda: [
        hc.Piece(KITCHEN, a, b)
        for a, b in zip((0, *hc.KITCHEN_CUTS), (*hc.KITCHEN_CUTS, 502), strict=True)
    ],
}


# ------------------------------------------------------------------------------ scoring
def _span(frames: tuple[int, ...]) -> str:
    return f"{len(frames)} ({frames[0]}-{frames[-1]})" if frames else "0"


def _lip(tr: Tracks | None, path: Path) -> str:
    """``inner / outer`` lip-opening correlation of the tracks with the landmarks."""
    if tr is None:
        return "-"
    try:
        r = lip_correlation(tr, path)
    except Exception as e:  # a score for a table: any failure is reported, not fatal
        return f"error ({type(e).__name__})"
    return f"{r['r_inner']:.3f} / {r['r_outer']:.3f}" if r else "n/a"


def _r(series: tuple[np.ndarray, ...]) -> tuple[float, float]:
    ours, inner, outer = series
    return float(np.corrcoef(ours, inner)[0, 1]), float(np.corrcoef(ours, outer)[0, 1])


def _pieces_lip(pieces: list[hc.Piece], tmp: Path) -> str:
    """The same correlations without the cuts: every piece its own clip, tracked on its own;
    the mean over the pieces of each piece's correlation."""
    rs = []
    for k, pc in enumerate(pieces):
        h = hc.cut_video([pc], tmp / f"piece{k}.mp4")
        tr, _err = _track(h.path)
        r = lip_correlation(tr, h.path, series=True) if tr is not None else {}
        if not r:
            return "n/a"
        rs.append(_r(r["series"]))
    inner, outer = np.mean(rs, axis=0)
    return f"{inner:.3f} / {outer:.3f} (mean of {len(rs)} shots)"


def _shots_lip(tr: Tracks | None, h: hc.Hazard) -> str:
    """Over the whole cut video, and the mean over its shots of each shot's correlation (the
    figure the clean r of a cut video compares with)."""
    if tr is None:
        return "-"
    r = lip_correlation(tr, h.path, series=True)
    if not r:
        return "n/a"
    bounds = (0, *h.cuts, h.n_frames)
    rs = []
    for a, b in itertools.pairwise(bounds):
        sel = (r["frames"] >= a) & (r["frames"] < b)
        if sel.sum() > 10:
            rs.append(_r(tuple(x[sel] for x in r["series"])))
    inner, outer = np.mean(rs, axis=0)
    return f"{r['r_inner']:.3f} / {r['r_outer']:.3f}; shots {inner:.3f} / {outer:.3f}"


def _track(path: Path, reference: Tracks | None = None) -> tuple[Tracks | None, str]:
    try:
        return track(path, reference=reference), ""
    except Exception as e:  # the table records which error the tracker raised
        msg = str(e).split(";")[0][:90].replace("|", "/").replace(str(path.parent) + "/", "")
        return None, f"{type(e).__name__}: {msg}"


def score(
    name: str, h: hc.Hazard, tr: Tracks | None, err: str, clean_r: str, lip: str | None = None
) -> str:
    desc = CASES[name][2]
    if tr is None:
        return f"| {name} | {desc} | {h.n_frames} | {_span(h.garbage)} | {err} |" + " |" * 10
    inside = tr.in_segment
    first = int(np.flatnonzero(inside)[0]) if inside.any() else -1
    clean = h.first_clean
    lat = first - clean
    in_garbage = int(inside[list(h.garbage)].sum()) if h.garbage else 0
    resume = []
    for r in h.returns:
        if r == clean or r >= tr.n_frames:
            continue
        after = np.flatnonzero(inside[r:])
        resume.append(str(int(after[0])) if after.size else "never")
    starts = [int(a) for a, _ in tr.segments[1:]]
    events = collections.Counter(str(e.get("event")) for e in tr.stats.get("events", []))
    ev = ", ".join(f"{k} {v}" for k, v in sorted(events.items()))
    kept = int(tr.valid[-1].sum()) if inside[-1] else 0
    return (
        f"| {name} | {desc} | {h.n_frames} | {_span(h.garbage)} | {int(inside.sum())} | "
        f"{first} / {clean} | "
        f"{lat} ({lat / h.fps:+.2f} s) | {in_garbage} | {', '.join(resume) or '-'} | "
        f"{starts or '-'} / {list(h.cuts) or '-'} | {ev or '-'} | {kept} | "
        f"{tr.stats['n_usable']} | {tr.stats['filled_fraction']:.1%} | "
        f"{_lip(tr, h.path) if lip is None else lip} / {clean_r} |"
    )


def run(names: list[str], tmp: Path) -> None:
    say(
        "| case | clip | frames | garbage (truth) | tracked | first tracked / clean | latency | "
        "in garbage | resume | segment starts / true cuts | events | kept | usable | filled | "
        "lip r / clean r |"
    )
    say("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    cleans: dict[tuple, tuple[Tracks | None, str]] = {}
    for name in names:
        build, src, _ = CASES[name]
        t0 = time.perf_counter()
        d = tmp / name
        d.mkdir()
        h = build(d)
        clean_tr, clean_r = None, "-"
        if src is not None:
            if src not in cleans:
                c = hc.clean(src[0], d / "clean_src.mp4", src[1], src[2])
                ctr, _ = _track(c.path)
                cleans[src] = (ctr, _lip(ctr, c.path))
            clean_tr, clean_r = cleans[src]
        elif name in CUT_PIECES:
            clean_r = _pieces_lip(CUT_PIECES[name](), d)
        ref = clean_tr if name == "broken_start_ref" else None
        if name == "broken_start_ref" and ref is None:
            say(f"| {name} | the clean clip could not be tracked |" + " |" * 13)
            continue
        if name == "clean":
            say(score(name, h, clean_tr, "not tracked", clean_r, lip=clean_r))
        else:
            tr, err = _track(h.path, reference=ref)
            lip = _shots_lip(tr, h) if name in CUT_PIECES else None
            say(score(name, h, tr, err, clean_r, lip=lip))
        print(f"  {name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)


def _code_state() -> str:
    import facedyn

    def git(*a: str) -> str:
        return subprocess.run(
            ["git", *a], cwd=REPO, capture_output=True, text=True, check=False
        ).stdout.strip()

    where = Path(facedyn.__file__).resolve().parent
    head = git("rev-parse", "--short", "HEAD")
    if where != REPO / "src" / "facedyn":
        return f"facedyn from `{where}` (not this repository's src/; its HEAD is {head})"
    dirty = git("status", "--porcelain", "--", "src/facedyn")
    return f"facedyn from src/ at HEAD {head}{' with local changes' if dirty else ''}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=list(CASES), choices=list(CASES))
    ap.add_argument("--out", type=Path, default=None, help="also write the table here")
    args = ap.parse_args()
    if not TALKING.is_dir() or not GRID.is_dir():
        sys.exit(f"needs {TALKING} and {GRID}")
    cv2.setNumThreads(1)
    cmd = " ".join(["bench/hazards.py", *sys.argv[1:]])
    pypath = os.environ.get("PYTHONPATH", "")
    say("# Tracking on hazard recordings (bench/hazards.py)")
    say()
    say(
        f"Command ({time.strftime('%Y-%m-%d')}): `OMP_NUM_THREADS=1 PYTHONPATH={pypath} "
        f".venv/bin/python {cmd}`. {_code_state()}."
    )
    say()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as d:
        run(args.only, Path(d))
    say()
    say(f"({time.perf_counter() - t0:.0f} s)")
    if args.out:
        args.out.write_text("\n".join(OUT) + "\n")


if __name__ == "__main__":
    main()
