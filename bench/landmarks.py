"""Benchmark of the facial-landmark candidates, side by side in one run.

Usage (both candidates installed; see bench/results/landmarks.md for the environment)::

    OMP_NUM_THREADS=1 python bench/landmarks.py [--grid-clips 20] [--out FILE.md]

Candidates (each model ships inside a registry package, nothing is downloaded at run time):

- ``dlib``: dlib-bin's HOG frontal face detector + the 68-point shape predictor of the
  ``face_recognition_models`` sdist (implemented here, class :class:`Dlib`).
- ``mediapipe`` / ``mediapipe-refine``: the face mesh of ``mediapipe`` 0.10.14 (BlazeFace
  short-range detector + face_landmark.tflite, or the attention mesh
  face_landmark_with_attention.tflite, inside the wheel), through facedyn.tracking.landmarks (the
  chosen one, ``refine=True``), reduced to the 68-point semantics (``MESH_TO_68``).

Environment: ``make install landmarks-install bench-install`` (dlib-bin and
face_recognition_models are in requirements-bench.lock).

Per video (frames read once with :func:`facedyn.io.media.iter_frames`; every candidate sees the
same frame; times exclude decoding), each candidate runs in two modes:

- ``detect``: a full-frame detection on every frame, then the landmarks;
- ``track``: the candidate's video mode (dlib: the previous frame's box, re-detected when the
  fit degrades, see :class:`Dlib`; mediapipe: facedyn.tracking.landmarks.LandmarkTracker).

Measured: the demo clip against its ground truth (inner-lip opening, lip and nose points);
per real video the face found per frame (both modes), frames/s (detect mode; track mode; and
landmark-only = track-mode frames on which no detector ran), CPU ms per track-mode frame, the
inner-lip opening over the inter-ocular distance (IOD) and its Pearson correlation between
candidates and modes, jitter of the nose tip (RMS frame-to-frame step and the white-noise
level sqrt(mean |second difference|^2 / 6) per coordinate, in px and % IOD; steps above 0.3
IOD, i.e. cuts, left out); equivariance under known similarity warps; install size, import
and model-load time.
"""

from __future__ import annotations

import argparse
import importlib.metadata as md
import importlib.util
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from facedyn.data import demo
from facedyn.io.media import iter_frames, probe_video
from facedyn.tracking import landmarks as fl

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
TALKING = ("anchor_de_20s.mp4", "kitchen_vertical_20s.mp4", "hdtf_katiehill_8s.mp4")

NOSE_TIP = fl.NOSE_TIP
_HOG_WINDOW = 80.0  # dlib's HOG face detector scans an 80x80 window over a pyramid
_ROI_BOX = 100.0  # box side (px) a region is resized to before it is re-detected


# ------------------------------------------------------------------------- candidates
class Mediapipe:
    """facedyn.tracking.landmarks (mediapipe 0.10.14 face mesh), with or without the attention
    mesh."""

    dists = ("mediapipe", "absl-py", "flatbuffers", "protobuf")

    def __init__(self, refine: bool) -> None:
        self.name = "mediapipe-refine" if refine else "mediapipe"
        self.params = fl.LandmarkParams(refine=refine)
        self.tracker = fl.LandmarkTracker(self.params)

    def reset(self) -> None:
        self.tracker.close()
        self.tracker = fl.LandmarkTracker(self.params)

    def detect(self, rgb: np.ndarray) -> np.ndarray | None:
        lm = fl.detect_landmarks(rgb, self.params)
        return None if lm is None else lm.points

    def track(self, rgb: np.ndarray) -> np.ndarray | None:
        lm = self.tracker.update(rgb)
        self.last_detected = lm is None or lm.detected
        return None if lm is None else lm.points


def _dlib_model() -> Path:
    """The 68-point model inside face_recognition_models, found without importing the package
    (its __init__ imports pkg_resources, which setuptools >= 81 no longer ships)."""
    spec = importlib.util.find_spec("face_recognition_models")
    return Path(next(iter(spec.submodule_search_locations))) / (
        "models/shape_predictor_68_face_landmarks.dat"
    )


class Dlib:
    """dlib-bin's HOG face detector + the 68-point shape predictor (face_recognition_models).

    ``detect``: HOG on the gray frame resized so that a face of 0.2 x the shorter side fills
    the 80 px window (GRID upscaled 1.39x, 1080x1920 downscaled 0.37x), largest box, then the
    predictor on the full-resolution frame. ``track``: the predictor in the box carried from
    the previous landmarks (same offset and scale relative to the eyes and nose as at the last
    detection); re-detected in a region 2x the box (resized to a 100 px box) every 5 frames,
    and at once when the eyes and nose leave the last detection's shape (similarity residual >
    0.15 IOD) or their 24x24 patch correlates < 0.5 with the previous frame's; full-frame
    detection when the region holds no face.
    """

    name = "dlib"
    dists = ("dlib-bin", "face_recognition_models")

    def __init__(self) -> None:
        import dlib

        self.dlib = dlib
        self.det = dlib.get_frontal_face_detector()
        self.sp = dlib.shape_predictor(str(_dlib_model()))
        self.reset()

    def reset(self) -> None:
        self.prev = None
        self.since = 0

    # -- helpers
    def _hog(self, g, s):
        g = (
            g
            if abs(s - 1) < 1e-3
            else cv2.resize(
                g, None, fx=s, fy=s, interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR
            )
        )
        rects, _, _ = self.det.run(g, 0, 0.0)
        if not rects:
            return None
        r = max(rects, key=lambda r: r.width() * r.height())
        return np.array([r.left(), r.top(), r.right() + 1, r.bottom() + 1], float) / s

    def _fit(self, g, box):
        x0, y0, x1, y1 = (round(float(v)) for v in box)
        shape = self.sp(g, self.dlib.rectangle(x0, y0, x1 - 1, y1 - 1))
        return np.array([(p.x, p.y) for p in shape.parts()], dtype=np.float64)

    def _full(self, g):
        return self._hog(g, _HOG_WINDOW / (0.2 * min(g.shape)))

    def _near(self, g, box):
        side = float(max(box[2:] - box[:2]))
        c, half = 0.5 * (box[:2] + box[2:]), side
        x0, y0 = (int(max(0, v)) for v in c - half)
        x1, y1 = int(min(g.shape[1], c[0] + half)), int(min(g.shape[0], c[1] + half))
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        b = self._hog(np.ascontiguousarray(g[y0:y1, x0:x1]), _ROI_BOX / side)
        return None if b is None else b + np.array([x0, y0, x0, y0], float)

    @staticmethod
    def _patch(g, p):
        r = p[RIGID]
        x0, y0 = np.floor(r.min(0)).astype(int)
        x1, y1 = np.ceil(r.max(0)).astype(int) + 1
        if x0 < 0 or y0 < 0 or x1 > g.shape[1] or y1 > g.shape[0]:
            return None
        q = cv2.resize(g[y0:y1, x0:x1], (24, 24), interpolation=cv2.INTER_AREA).astype(float)
        q -= q.mean()
        n = np.linalg.norm(q)
        return q / n if n > 1e-9 else None

    def _start(self, g, box):
        if box is None:
            self.reset()
            return None
        p = self._fit(g, box)
        d, ref = iod(p), p[RIGID].mean(0)
        c, wh = 0.5 * (box[:2] + box[2:]), box[2:] - box[:2]
        self.rel = np.concatenate([(c - ref) / d, wh / d])
        self.ref, self.since = p[RIGID], 0
        self.prev, self.patch = p, self._patch(g, p)
        return p

    # -- modes
    def detect(self, rgb: np.ndarray) -> np.ndarray | None:
        g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        box = self._full(g)
        return None if box is None else self._fit(g, box)

    def track(self, rgb: np.ndarray) -> np.ndarray | None:
        g = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
        self.last_detected = True
        if self.prev is None:
            return self._start(g, self._full(g))
        d, ref = iod(self.prev), self.prev[RIGID].mean(0)
        c, half = ref + self.rel[:2] * d, 0.5 * self.rel[2:] * d
        box = np.concatenate([c - half, c + half])
        p = self._fit(g, box)
        self.since += 1
        patch = self._patch(g, p)
        ok = (
            self.since < 5
            and procrustes_residual(self.ref, p[RIGID]) <= 0.15 * iod(p)
            and patch is not None
            and self.patch is not None
            and float(np.sum(patch * self.patch)) >= 0.5
        )
        if ok:
            self.prev, self.patch = p, patch
            self.last_detected = False
            return p
        found = self._near(g, box)
        return self._start(g, found if found is not None else self._full(g))


# --------------------------------------------------------------------------- measures
RIGID = np.array(fl.GROUPS["nose"] + fl.GROUPS["right_eye"] + fl.GROUPS["left_eye"])


def procrustes_residual(p: np.ndarray, q: np.ndarray) -> float:
    """RMS residual of the least-squares similarity that maps p onto q."""
    zp = (p - p.mean(0)) @ [1, 1j]
    zq = (q - q.mean(0)) @ [1, 1j]
    a = np.vdot(zp, zq) / max(np.vdot(zp, zp).real, 1e-12)
    return float(np.sqrt(np.mean(np.abs(a * zp - zq) ** 2)))


def iod(p: np.ndarray) -> float:
    return float(np.linalg.norm(p[42:48].mean(0) - p[36:42].mean(0)))


def inner_open(p: np.ndarray) -> float:
    return float(np.mean(np.linalg.norm(p[[61, 62, 63]] - p[[67, 66, 65]], axis=1)))


@dataclass
class Series:
    found: list[bool] = field(default_factory=list)
    lip: list[float] = field(default_factory=list)  # inner-lip opening / IOD, NaN if no face
    nose: list[tuple[float, float]] = field(default_factory=list)
    iod: list[float] = field(default_factory=list)
    wall: float = 0.0
    cpu: float = 0.0
    wall_lm: float = 0.0  # track-mode frames on which no detector ran
    n_lm: int = 0

    def add(self, p: np.ndarray | None, wall: float, cpu: float) -> None:
        self.wall += wall
        self.cpu += cpu
        self.found.append(p is not None)
        if p is None:
            self.lip.append(np.nan)
            self.nose.append((np.nan, np.nan))
            self.iod.append(np.nan)
        else:
            d = iod(p)
            self.lip.append(inner_open(p) / d)
            self.nose.append(tuple(p[NOSE_TIP]))
            self.iod.append(d)


def timed(fn, rgb):
    w0, c0 = time.perf_counter(), time.process_time()
    out = fn(rgb)
    return out, time.perf_counter() - w0, time.process_time() - c0


def jitter(s: Series) -> tuple[float, float, float]:
    """(RMS step px, noise px, noise % IOD) of the nose tip; steps > 0.3 IOD left out."""
    x = np.asarray(s.nose)
    d = np.asarray(s.iod)
    step = np.linalg.norm(np.diff(x, axis=0), axis=1)
    ok = np.isfinite(step) & (step < 0.3 * d[1:])
    rms_step = float(np.sqrt(np.mean(step[ok] ** 2))) if ok.any() else np.nan
    dd = x[2:] - 2 * x[1:-1] + x[:-2]
    ok2 = ok[1:] & ok[:-1]
    if not ok2.any():
        return rms_step, np.nan, np.nan
    noise = float(np.sqrt(np.mean(dd[ok2] ** 2) / 6.0))
    return rms_step, noise, 100 * noise / float(np.nanmedian(d))


def corr(a: list[float], b: list[float]) -> tuple[float, int]:
    a, b = np.asarray(a), np.asarray(b)
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 3:
        return np.nan, int(ok.sum())
    return float(np.corrcoef(a[ok], b[ok])[0, 1]), int(ok.sum())


def similarity(shape: tuple[int, ...], scale: float, degrees: float) -> np.ndarray:
    """2x3 similarity about the image centre."""
    h, w = shape[:2]
    return cv2.getRotationMatrix2D((w / 2, h / 2), degrees, scale)


def equivariance(path: Path, cands: list, every: int, warps) -> dict:
    """Detect on every ``every``-th frame and on warped copies; map back; compare."""
    out = {c.name: {"pts": [], "lip": [], "lip_w": []} for c in cands}
    for i, rgb in enumerate(iter_frames(path)):
        if i % every:
            continue
        for c in cands:
            p0 = c.detect(rgb)
            if p0 is None:
                continue
            d = iod(p0)
            for scale, deg in warps:
                m = similarity(rgb.shape, scale, deg)
                warped = cv2.warpAffine(
                    rgb,
                    m,
                    rgb.shape[1::-1],
                    flags=cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE,
                )
                p1 = c.detect(warped)
                if p1 is None:
                    out[c.name]["pts"].append(np.nan)
                    continue
                back = cv2.invertAffineTransform(m)
                q = p1 @ back[:, :2].T + back[:, 2]
                out[c.name]["pts"].append(float(np.sqrt(np.mean(np.sum((q - p0) ** 2, 1)))) / d)
                out[c.name]["lip"].append(inner_open(p0) / d)
                out[c.name]["lip_w"].append(inner_open(q) / d)
    return out


def run_video(path: Path, cands: list, keep: bool = False) -> dict:
    res = {c.name: {"detect": Series(), "track": Series()} for c in cands}
    for c in cands:
        c.reset()
    n = 0
    for rgb in iter_frames(path):
        n += 1
        for c in cands:
            for mode in ("detect", "track"):
                p, w, cpu = timed(getattr(c, mode), rgb)
                res[c.name][mode].add(p, w, cpu)
                if mode == "track" and not c.last_detected:
                    res[c.name][mode].wall_lm += w
                    res[c.name][mode].n_lm += 1
                if keep:
                    res[c.name].setdefault(mode + "_points", []).append(p)
    res["n"] = n
    return res


def size_mb(dists: tuple[str, ...]) -> float:
    total = 0
    for d in dists:
        for f in md.distribution(d).files or ():
            p = f.locate()
            if p.is_file():
                total += p.stat().st_size
    return total / 1e6


def import_seconds(stmt: str, repeats: int = 3) -> float:
    code = f"import time; t = time.perf_counter(); {stmt}; print(time.perf_counter() - t)"
    out = []
    for _ in range(repeats):
        r = subprocess.run(
            [sys.executable, "-W", "ignore", "-c", code], capture_output=True, text=True, check=True
        )
        out.append(float(r.stdout.strip().splitlines()[-1]))
    return min(out)


def bench_demo(cands: list, emit) -> None:
    """Ground truth: the demo clip's mesh motion, projected from frame 0."""
    with tempfile.TemporaryDirectory() as tmp:
        clip = demo.make_demo(Path(tmp) / "demo", seed=0, seconds=10.0)
        truth = demo.load_truth(clip.truth)
        r = run_video(clip.video, cands, keep=True)
    s = np.array([0.3, 0.5, 0.7])
    c = demo._lip_curves(s)
    up = np.column_stack([c["x"], c["upper_inner"]])
    lo = np.column_stack([c["x"], c["lower_inner"]])
    tr = demo.project_points(truth, np.vstack([up, lo]))
    true_open = np.linalg.norm(tr[:, 3:] - tr[:, :3], axis=2).mean(1)
    emit("## Demo clip (ground truth: facedyn.data.demo seed 0, 640x480, 600 frames)")
    emit()
    emit(
        "inner-lip opening against the true opening of the painted mouth (mean of 3 pairs "
        "across the mouth); lip and nose points against the true motion of the material "
        "point under the frame-0 landmark (RMS over time of the error minus its mean)."
    )
    emit()
    emit(
        "| candidate | mode | found | lip r vs truth | lip gain (px/px) | mouth points RMS px "
        "| nose tip RMS px |"
    )
    emit("|---|---|---|---|---|---|---|")
    mouth = list(fl.GROUPS["outer_lip"] + fl.GROUPS["inner_lip"])
    for c_ in cands:
        for mode in ("detect", "track"):
            pts = r[c_.name][mode + "_points"]
            ok = np.array([p is not None for p in pts])
            P = np.array([p for p in pts if p is not None])
            op = np.array([inner_open(p) for p in P])
            rr = np.corrcoef(op, true_open[ok])[0, 1]
            gain = np.polyfit(true_open[ok], op, 1)[0]
            errs = {}
            for key, idx in (("mouth", mouth), ("nose", [NOSE_TIP])):
                t0 = demo.project_points(truth, P[0, idx], outside="static")[ok]
                e = P[:, idx] - t0
                e -= e.mean(0)
                errs[key] = float(np.sqrt(np.mean(np.sum(e**2, -1))))
            emit(
                f"| {c_.name} | {mode} | {ok.mean():.3f} | {rr:.3f} | {gain:.2f} "
                f"| {errs['mouth']:.2f} | {errs['nose']:.2f} |"
            )
    emit()


def disagreements(series, cands, emit, figures: Path | None, n: int = 6) -> None:
    """Frames where dlib and mediapipe-refine differ most in inner-lip opening (detect mode)."""
    emit("## Where dlib and mediapipe-refine disagree most (inner-lip opening / IOD, detect)")
    emit()
    emit("| video | frame: dlib / mediapipe-refine |")
    emit("|---|---|")
    by = {c.name: c for c in cands}
    for path, lips in series:
        a, b = np.asarray(lips["dlib"]), np.asarray(lips["mediapipe-refine"])
        d = np.where(np.isfinite(a) & np.isfinite(b), np.abs(a - b), -1.0)
        idx = sorted(int(i) for i in np.argsort(-d)[:n])
        emit(f"| {path.name} | " + ", ".join(f"{i}: {a[i]:.3f} / {b[i]:.3f}" for i in idx) + " |")
        if figures is None:
            continue
        figures.mkdir(parents=True, exist_ok=True)
        tiles = []
        for i, rgb in enumerate(iter_frames(path, 0, idx[-1] + 1)):
            if i not in idx:
                continue
            pa, pb = by["dlib"].detect(rgb), by["mediapipe-refine"].detect(rgb)
            m = pa[48:68]
            c, side = m.mean(0), int(2.0 * np.ptp(m[:, 0]))
            x0, y0 = int(c[0] - side / 2), int(c[1] - side / 2)
            crop = cv2.resize(rgb[y0 : y0 + side, x0 : x0 + side], (300, 300))
            rows = [crop]
            for pts, col in ((pa, (0, 255, 0)), (pb, (255, 0, 255))):
                im = crop.copy()
                for x, y in (pts[60:68] - (x0, y0)) * 300 / side:
                    cv2.circle(im, (int(x), int(y)), 3, col, -1)
                rows.append(im)
            tile = np.vstack(rows)
            cv2.putText(tile, str(i), (8, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (255, 255, 255), 2)
            tiles.append(tile)
        out = figures / f"disagree_{path.stem}.png"
        cv2.imwrite(str(out), cv2.cvtColor(np.hstack(tiles), cv2.COLOR_RGB2BGR))
        print(f"  {out}: rows = frame, dlib inner lip (green), mediapipe-refine (magenta)")
    emit()


# ------------------------------------------------------------------------------ main
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--grid-clips", type=int, default=20)
    ap.add_argument("--talking", nargs="*", default=list(TALKING))
    ap.add_argument("--out", type=Path, default=None, help="also write the tables here")
    ap.add_argument(
        "--figures",
        type=Path,
        default=None,
        help="write crops of the frames where dlib and mediapipe-refine disagree most here "
        "(derived from the real videos: keep them out of the repository)",
    )
    args = ap.parse_args()
    cands = [Dlib(), Mediapipe(refine=False), Mediapipe(refine=True)]
    names = [c.name for c in cands]
    lines: list[str] = []

    def emit(s: str = "") -> None:
        print(s, flush=True)
        lines.append(s)

    bench_demo(cands, emit)
    videos = [(v, SHARED / "talking" / v) for v in args.talking]
    grid = sorted((SHARED / "grid" / "s1").glob("*.mpg"))[: args.grid_clips]
    results = {}
    for label, p in videos:
        info = probe_video(p)
        results[label] = (f"{info.width}x{info.height}", run_video(p, cands))
    if grid:
        info = probe_video(grid[0])
        merged = None
        for p in grid:
            r = run_video(p, cands)
            if merged is None:
                merged = r
                first_grid = {nm: list(r[nm]["detect"].lip) for nm in names}
                continue
            merged["n"] += r["n"]
            for nm in names:
                for mode in ("detect", "track"):
                    a, b = merged[nm][mode], r[nm][mode]
                    a.found += b.found
                    # a NaN between clips keeps jitter from differencing across clips
                    a.lip += [np.nan, *b.lip]
                    a.nose += [(np.nan, np.nan), *b.nose]
                    a.iod += [np.nan, *b.iod]
                    a.wall += b.wall
                    a.cpu += b.cpu
                    a.wall_lm += b.wall_lm
                    a.n_lm += b.n_lm
        results[f"GRID s1 ({len(grid)} clips)"] = (f"{info.width}x{info.height}", merged)
    series = [(p, {nm: results[v][1][nm]["detect"].lip for nm in names}) for v, p in videos]
    if grid:
        series.append((grid[0], first_grid))
    disagreements(series, cands, emit, args.figures)

    emit("## Per video (one run, both candidates on the same decoded frames)")
    emit()
    emit(
        "| video | size | frames | candidate | found detect | found track | fps detect "
        "| fps track | fps landmark-only (frames) | CPU ms/frame track | lip p5-p95 (/IOD) "
        "| nose step px | nose noise px | noise % IOD |"
    )
    emit("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for label, (size, r) in results.items():
        for nm in names:
            d, t = r[nm]["detect"], r[nm]["track"]
            lip = np.asarray(t.lip)
            lip = lip[np.isfinite(lip)]
            p5, p95 = np.percentile(lip, [5, 95]) if lip.size else (np.nan, np.nan)
            st, nz, nzp = jitter(t)
            emit(
                f"| {label} | {size} | {r['n']} | {nm} | {np.mean(d.found):.3f} "
                f"| {np.mean(t.found):.3f} | {len(d.found) / d.wall:.0f} "
                f"| {len(t.found) / t.wall:.0f} "
                f"| {t.n_lm / t.wall_lm if t.n_lm else float('nan'):.0f} ({t.n_lm}) "
                f"| {1e3 * t.cpu / len(t.found):.2f} "
                f"| {p5:.3f}-{p95:.3f} | {st:.2f} | {nz:.2f} | {nzp:.2f} |"
            )
    emit()
    emit("## Agreement of the inner-lip opening (/IOD) between the candidates")
    emit()
    emit("Pearson r over the frames where both found a face.")
    emit()
    emit("| video | pair | r, track mode | frames | r, detect mode |")
    emit("|---|---|---|---|---|")
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
    pairs += [(nm, nm) for nm in names]
    for label, (_, r) in results.items():
        for a, b in pairs:
            if a == b:
                rt, nt = corr(r[a]["track"].lip, r[a]["detect"].lip)
                emit(f"| {label} | {a} track vs detect | {rt:.3f} | {nt} | |")
                continue
            rt, nt = corr(r[a]["track"].lip, r[b]["track"].lip)
            rd, _ = corr(r[a]["detect"].lip, r[b]["detect"].lip)
            emit(f"| {label} | {a} vs {b} | {rt:.3f} | {nt} | {rd:.3f} |")
    emit()
    emit("## Equivariance: detect on a frame and on its warped copy, map back, compare")
    emit()
    warps = ((0.7, 0.0), (1.0, 10.0), (0.8, -8.0))
    emit(
        f"Every 10th frame of each talking video and of the first GRID clips; warps (scale, "
        f"degrees) {warps} about the image centre. RMS of all 68 points and mean |difference| "
        "of the inner-lip opening, both / IOD; r = correlation of the inner-lip opening of "
        "the frame and of its warped copy."
    )
    emit()
    emit("| video | candidate | points RMS / IOD | lip abs diff / IOD | lip r | missed |")
    emit("|---|---|---|---|---|---|")
    sets = [(v, [p]) for v, p in videos] + [(f"GRID s1 ({len(grid[:5])} clips)", grid[:5])]
    for label, paths in sets:
        eq = {c.name: {"pts": [], "lip": [], "lip_w": []} for c in cands}
        for p in paths:
            for nm, v in equivariance(p, cands, 10, warps).items():
                for k in v:
                    eq[nm][k] += v[k]
        for nm in names:
            pts = np.asarray(eq[nm]["pts"])
            a, b = np.asarray(eq[nm]["lip"]), np.asarray(eq[nm]["lip_w"])
            emit(
                f"| {label} | {nm} | {np.nanmean(pts):.4f} | {np.mean(np.abs(a - b)):.4f} "
                f"| {np.corrcoef(a, b)[0, 1]:.3f} | {int(np.isnan(pts).sum())}/{pts.size} |"
            )
    emit()
    emit("## Footprint")
    emit()
    emit("| candidate | installed MB (RECORD of the distributions) | import s | model load s |")
    emit("|---|---|---|---|")
    sp = f"import dlib; dlib.shape_predictor({str(_dlib_model())!r})"
    emit(
        f"| dlib | {size_mb(Dlib.dists):.1f} | {import_seconds('import dlib'):.3f} "
        f"| {import_seconds(sp):.3f} |"
    )
    mp_import = "from facedyn.tracking.landmarks import _solution; _solution()"
    for refine in (False, True):
        mp_load = (
            "import numpy as np; from facedyn.tracking import landmarks as fl; fl.detect_landmarks("
            f"np.zeros((64, 64, 3), np.uint8), fl.LandmarkParams(refine={refine}))"
        )
        emit(
            f"| mediapipe{'-refine' if refine else ''} | {size_mb(Mediapipe.dists):.1f} "
            f"| {import_seconds(mp_import):.3f} | {import_seconds(mp_load):.3f} |"
        )
    if args.out is not None:
        args.out.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
