"""Benchmark of facedyn.render.texture: piecewise-affine warp vs scikit-image, and TextureRenderer.

Run: ``.venv/bin/python bench/render.py [--frames 300] [--skimage-frames 3]``

Prints, on one core (``cv2.setNumThreads(1)``), at 640x480 with a 200-point mesh:
- frames/s of :func:`facedyn.render.texture.warp_piecewise_affine` on a moving mesh,
- frames/s of ``skimage.transform.PiecewiseAffineTransform`` + ``skimage.transform.warp``,
- their ratio and the mean absolute difference of the two images inside the mesh,
- ms per frame of :meth:`TextureRenderer.render` including the JPEG decode of the texture,
- ms per frame and file size of the H.264 encoding of a 1280x480 side-by-side video (as
  :func:`facedyn.render.texture.render_video` writes it) with its preset ``veryfast`` against
  ``medium`` (the preset of :func:`facedyn.io.media.write_video`), both at crf 18.

Wall-clock figures are best of 3 passes; on a shared machine the process-CPU-time figures
(also printed) are the better measure of the code itself.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial import Delaunay
from skimage.transform import PiecewiseAffineTransform, warp

from facedyn.io.media import write_video
from facedyn.render.texture import (
    TextureRenderer,
    rasterize_mesh,
    triangulate,
    warp_piecewise_affine,
)

H, W = 480, 640


def texture(rng: np.random.Generator) -> np.ndarray:
    """Smooth colour noise with sharp checker edges: exercises bilinear sampling."""
    noise = cv2.GaussianBlur(rng.integers(0, 256, (H, W, 3), dtype=np.uint8), (0, 0), 3)
    yy, xx = np.mgrid[0:H, 0:W]
    checker = (((xx // 24) + (yy // 24)) % 2 * 60).astype(np.int16)[:, :, None]
    return np.clip(noise.astype(np.int16) + checker - 30, 0, 255).astype(np.uint8)


def mesh(rng: np.random.Generator) -> np.ndarray:
    """200 points: a jittered 20 x 10 grid over the central face-sized region."""
    gx, gy = np.meshgrid(np.linspace(100, 540, 20), np.linspace(60, 420, 10))
    return np.c_[gx.ravel(), gy.ravel()] + rng.uniform(-6, 6, (200, 2))


def motion(src: np.ndarray, n_frames: int, amplitude: float = 6.0) -> np.ndarray:
    """Smooth non-rigid motion of the mesh: low-frequency travelling waves, (T, 200, 2)."""
    t = np.arange(n_frames)[:, None]
    x, y = src[:, 0][None], src[:, 1][None]
    dx = amplitude * np.sin(2 * np.pi * (x / 300 + t / 40)) * np.cos(2 * np.pi * y / 350)
    dy = amplitude * np.cos(2 * np.pi * (y / 250 - t / 55)) * np.sin(2 * np.pi * x / 400)
    return src[None] + np.stack([dx, dy], axis=2)


def interior(points: np.ndarray, simplices: np.ndarray, margin: float = 1.5) -> np.ndarray:
    """Pixels whose centre lies in the mesh, farther than ``margin`` px from its border."""
    yy, xx = np.mgrid[0:H, 0:W]
    tess = Delaunay(points)
    inside = tess.find_simplex(np.c_[xx.ravel(), yy.ravel()]) >= 0
    mask = inside.reshape(H, W).astype(np.uint8)
    return cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) > margin


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--skimage-frames", type=int, default=3)
    args = ap.parse_args()
    cv2.setNumThreads(1)
    rng = np.random.default_rng(20040511)
    img = texture(rng)
    src = mesh(rng)
    tri = triangulate(src)
    dsts = motion(src, args.frames)
    print(f"image {W}x{H}, {len(src)} points, {len(tri)} triangles, cv2 threads 1")

    for d in dsts[:5]:  # warm-up
        warp_piecewise_affine(img, src, d, tri)
    passes, cpu = [], []
    for _ in range(3):  # best of 3 passes: the machine may be shared
        t0, c0 = time.perf_counter(), time.process_time()
        for d in dsts:
            warp_piecewise_affine(img, src, d, tri)
        passes.append(len(dsts) / (time.perf_counter() - t0))
        cpu.append(len(dsts) / (time.process_time() - c0))
    ours = max(passes)
    print(
        f"facedyn warp_piecewise_affine: {ours:8.1f} frames/s ({1e3 / ours:.2f} ms/frame; "
        f"best of 3 passes of {len(dsts)} frames, worst {min(passes):.1f} frames/s; "
        f"by process CPU time {max(cpu):.1f} frames/s)"
    )

    t0 = time.perf_counter()
    for d in dsts:
        rasterize_mesh(d, tri, img.shape)
    per = (time.perf_counter() - t0) / len(dsts) * 1e3
    print(f"  of which rasterize_mesh (loop of {len(tri)} cv2.fillConvexPoly): {per:.2f} ms/frame")
    raster = rasterize_mesh(dsts[0], tri, img.shape)
    t0 = time.perf_counter()
    for _ in range(len(dsts)):
        warp_piecewise_affine(img, src, dsts[0], tri, raster=raster)
    fixed = len(dsts) / (time.perf_counter() - t0)
    print(f"  with a precomputed raster (fixed destination mesh): {fixed:.1f} frames/s")

    k = args.skimage_frames
    sk_frames = []
    t0, c0 = time.perf_counter(), time.process_time()
    for d in dsts[:k]:
        tf = PiecewiseAffineTransform.from_estimate(d, src)
        sk_frames.append(warp(img, tf, order=1, preserve_range=True))
    sk = k / (time.perf_counter() - t0)
    sk_cpu = k / (time.process_time() - c0)
    print(
        f"scikit-image PiecewiseAffine+warp: {sk:8.2f} frames/s ({1e3 / sk:.0f} ms/frame; "
        f"{k} frames; by process CPU time {sk_cpu:.2f} frames/s)"
    )
    print(
        f"speed ratio (facedyn / scikit-image): {ours / sk:.0f}x wall clock, "
        f"{max(cpu) / sk_cpu:.0f}x process CPU time"
    )

    diffs = []
    for d, ref in zip(dsts[:k], sk_frames, strict=True):
        simplices = Delaunay(d).simplices  # the triangulation scikit-image uses
        out = warp_piecewise_affine(img, src, d, simplices)
        mask = interior(d, simplices)
        diffs.append(np.abs(out.astype(np.float64) - ref)[mask].mean())
    print(f"mean abs difference inside the mesh (grey levels): {np.mean(diffs):.3f}")

    n_train = 40
    train_shapes = motion(src, n_train, amplitude=5.0)
    train_frames = np.stack([warp_piecewise_affine(img, src, s, tri) for s in train_shapes])
    renderer = TextureRenderer(feather_px=4.0, jpeg_quality=90).fit(train_shapes, train_frames)
    # shapes near successive training shapes, cycling through more of them than the cache
    queries = train_shapes + rng.normal(0, 0.5, train_shapes.shape)
    queries = np.concatenate([queries, queries])
    t0 = time.perf_counter()
    for q in queries:
        renderer.render(q)
    per = (time.perf_counter() - t0) / len(queries) * 1e3
    print(f"TextureRenderer.render (nearest + JPEG decode + feathered warp): {per:.2f} ms/frame")
    q = queries[0]
    t0 = time.perf_counter()
    for _ in range(50):
        renderer.render(q)
    per = (time.perf_counter() - t0) / 50 * 1e3
    print(f"TextureRenderer.render, texture already decoded (cached): {per:.2f} ms/frame")

    # the side-by-side video of the render rule: the actual frame | the synthesized one
    side = [
        np.hstack([train_frames[i % n_train], renderer.render(q)]) for i, q in enumerate(queries)
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for preset in ("veryfast", "medium"):
            out = Path(tmp) / f"{preset}.mp4"
            best = np.inf
            for _ in range(3):
                t0 = time.perf_counter()
                write_video(out, side, 60.0, preset=preset)
                best = min(best, time.perf_counter() - t0)
            print(
                f"H.264 1280x480, crf 18, preset {preset:8s}: "
                f"{best / len(side) * 1e3:5.2f} ms/frame, "
                f"{out.stat().st_size / 1024:.0f} KiB for {len(side)} frames"
            )


if __name__ == "__main__":
    main()
