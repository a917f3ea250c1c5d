"""Benchmark of the two engines of facedyn.tracking.landmarks on the talking videos, side by side.

Usage (both engines installed: ``make install landmarks-litert`` on CPython <= 3.12)::

    OMP_NUM_THREADS=1 taskset -c 0 python bench/landmarks_engines.py [--out FILE.md] [--stop N]

Engines, each run through :class:`facedyn.tracking.landmarks.LandmarkTracker` (video mode) on every
frame of ``../shared/data/talking/{anchor_de_20s,kitchen_vertical_20s,hdtf_katiehill_8s}.mp4``
(frames read with :func:`facedyn.io.media.iter_frames`, once per engine; times exclude decoding):

- ``mediapipe`` (the reference): MediaPipe 0.10.14's graph with the attention mesh
  (``refine=True``, 478 points), as the tracker uses it;
- ``litert``: the litert engine (``engine="litert"``) with the same attention mesh;
- ``mediapipe-plain`` and ``litert-plain``: both engines with the plain mesh
  (``refine=False``, 468 points), the model the litert engine could run without the custom
  ops.

Per video and engine: frames with a face, the Pearson correlation with the reference of the
inner-lip opening (:func:`~facedyn.tracking.landmarks.inner_lip_opening`) and of the outer-lip
opening
(:func:`~facedyn.tracking.landmarks.outer_lip_opening`) over the frames where both found a face, the
median distance of the 68 points from the reference's in units of the reference's
inter-ocular distance (IOD), the mean lip openings in IOD, wall and CPU milliseconds per
frame after the first (the litert interpreters use one thread; MediaPipe's graph chooses its
own threads, so its CPU time is the comparable cost; ``taskset -c 0`` pins the process to one
core), and the time of the first frame (model loading). Then both engines on the same mesh
model against each other. Install size: the files of each engine's packages
(``importlib.metadata``) plus, for litert, its model folder.
"""

from __future__ import annotations

import argparse
import importlib.metadata as md
import platform
import sys
import time
from pathlib import Path

import numpy as np

from facedyn.io.media import iter_frames
from facedyn.tracking import _litert_mesh
from facedyn.tracking import landmarks as fl

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "talking"
VIDEOS = ("anchor_de_20s.mp4", "kitchen_vertical_20s.mp4", "hdtf_katiehill_8s.mp4")
ENGINES = {
    "mediapipe": fl.LandmarkParams(engine="mediapipe"),
    "litert": fl.LandmarkParams(engine="litert"),
    "mediapipe-plain": fl.LandmarkParams(engine="mediapipe", refine=False),
    "litert-plain": fl.LandmarkParams(engine="litert", refine=False),
}
PACKAGES = {
    "mediapipe": ("mediapipe", "absl-py", "flatbuffers", "protobuf"),
    "litert": ("ai-edge-litert", "flatbuffers"),
}


def dist_size(name: str) -> float:
    """Bytes of an installed distribution's files (0 when it is not installed)."""
    try:
        dist = md.distribution(name)
    except md.PackageNotFoundError:
        return 0.0
    total = 0
    for f in dist.files or ():
        p = Path(dist.locate_file(f))
        if p.is_file():
            total += p.stat().st_size
    return float(total)


def install_mb(kind: str) -> float:
    size = sum(dist_size(n) for n in PACKAGES[kind])
    if kind == "litert":
        size += sum(p.stat().st_size for p in _litert_mesh.models_dir().glob("*") if p.is_file())
    return size / 1e6


def run(path: Path, params: fl.LandmarkParams, stop: int | None) -> dict:
    """Landmarks of every frame (NaN where none) and the time per frame."""
    pts, wall, cpu, first = [], 0.0, 0.0, 0.0
    with fl.LandmarkTracker(params) as tracker:
        for frame in iter_frames(path, stop=stop):
            t0, c0 = time.perf_counter(), time.process_time()
            lm = tracker.update(frame)
            if not pts:
                first = time.perf_counter() - t0
            else:
                wall += time.perf_counter() - t0
                cpu += time.process_time() - c0
            pts.append(np.full((68, 2), np.nan) if lm is None else lm.points)
    n = len(pts) - 1
    return {"points": np.array(pts), "ms": 1e3 * wall / n, "cpu_ms": 1e3 * cpu / n, "first": first}


def openings(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inner and outer lip opening and the IOD per frame (NaN where no face)."""
    out = np.full((len(points), 3), np.nan)
    for t, p in enumerate(points):
        if np.isfinite(p).all():
            out[t] = fl.inner_lip_opening(p), fl.outer_lip_opening(p), fl.face_size(p).interocular
    return out[:, 0], out[:, 1], out[:, 2]


def corr(a: np.ndarray, b: np.ndarray) -> float:
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1]) if ok.sum() > 2 else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    here = Path(__file__).resolve().parent
    ap.add_argument("--out", type=Path, default=here / "results" / "landmarks_engines.md")
    ap.add_argument("--stop", type=int, default=None, help="frames per video (default: all)")
    ap.add_argument(
        "--command",
        default="OMP_NUM_THREADS=1 taskset -c 0 .venv/bin/python bench/landmarks_engines.py",
        help="the command line to record in the table's header",
    )
    args = ap.parse_args()
    engines = {k: p for k, p in ENGINES.items() if fl.available(p)}
    if "mediapipe" not in engines or "litert" not in engines:
        sys.exit(f"both engines are needed (installed: {list(engines)}); see the docstring")
    rows, same = [], []
    for video in VIDEOS:
        path = SHARED / video
        res = {k: run(path, p, args.stop) for k, p in engines.items()}
        ref_in, ref_out, ref_iod = openings(res["mediapipe"]["points"])
        for k, r in res.items():
            inner, outer, _ = openings(r["points"])
            both = np.isfinite(ref_in) & np.isfinite(inner)
            d = np.linalg.norm(r["points"][both] - res["mediapipe"]["points"][both], axis=2)
            rows.append(
                (
                    video,
                    fl.engine(engines[k]),
                    f"{int(np.isfinite(inner).sum())} / {len(inner)}",
                    "ref" if k == "mediapipe" else f"{corr(inner, ref_in):.3f}",
                    "ref" if k == "mediapipe" else f"{corr(outer, ref_out):.3f}",
                    "ref" if k == "mediapipe" else f"{np.median(d / ref_iod[both, None]):.4f}",
                    f"{np.nanmean(inner / ref_iod):.3f}",
                    f"{np.nanmean(outer / ref_iod):.3f}",
                    f"{r['ms']:.1f}",
                    f"{r['cpu_ms']:.1f}",
                    f"{r['first']:.2f}",
                )
            )
            print(" | ".join(rows[-1]), flush=True)
        for lt, mp in (("litert", "mediapipe"), ("litert-plain", "mediapipe-plain")):
            a, b = res[lt]["points"], res[mp]["points"]  # the same model in both engines
            ia, oa, _ = openings(a)
            ib, ob, _ = openings(b)
            both = np.isfinite(ia) & np.isfinite(ib) & np.isfinite(ref_iod)
            d = np.linalg.norm(a[both] - b[both], axis=2) / ref_iod[both, None]
            same.append(
                (
                    video,
                    "attention" if lt == "litert" else "plain",
                    f"{corr(ia, ib):.4f}",
                    f"{corr(oa, ob):.4f}",
                    f"{np.median(d):.5f}",
                    f"{np.percentile(d, 95):.5f}",
                    f"{np.max(d):.4f}",
                )
            )
    head = (
        "video",
        "engine",
        "frames with a face",
        "r inner lip",
        "r outer lip",
        "median 68-pt dist (IOD)",
        "mean inner (IOD)",
        "mean outer (IOD)",
        "ms/frame",
        "CPU ms/frame",
        "first frame (s)",
    )
    lines = [
        "# facedyn.tracking.landmarks: the two engines on the talking videos",
        "",
        f"`{args.command}` on CPython {platform.python_version()}, "
        f"{platform.machine()}; mediapipe {md.version('mediapipe')}, "
        f"ai-edge-litert {md.version('ai-edge-litert')}. Reference: the mediapipe engine "
        "(attention mesh); r = Pearson correlation with it over frames where both found the face; "
        "distances and openings in units of the reference's inter-ocular distance (IOD). "
        "Times exclude decoding and the first frame; the first frame's time includes loading "
        "the models on the first video only (they are kept per process after that). The "
        "machine is shared, so times vary by ~20 % between runs.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
        *("| " + " | ".join(r) + " |" for r in rows),
        "",
        "The litert engine against MediaPipe's graph running the same mesh model: the"
        " engine's own error, apart from the model's (68 points, distances in IOD):",
        "",
        "| video | mesh | r inner lip | r outer lip | median dist | p95 dist | max dist |",
        "|---|---|---|---|---|---|---|",
        *("| " + " | ".join(r) + " |" for r in same),
        "",
        "Install size (files of the packages; litert: + the three models):",
        "",
        "| engine | packages | MB |",
        "|---|---|---|",
        *(
            f"| {k} | {', '.join(PACKAGES[k])}{' + models' if k == 'litert' else ''} | "
            f"{install_mb(k):.1f} |"
            for k in PACKAGES
        ),
        "",
    ]
    text = "\n".join(lines)
    print(text)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)


if __name__ == "__main__":
    main()
