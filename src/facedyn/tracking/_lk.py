"""Private helpers of :mod:`facedyn.tracking`: cropped pyramidal Lucas-Kanade and similarities.

OpenCV's Python binding cannot pass prebuilt pyramids to ``calcOpticalFlowPyrLK``, so every
call rebuilds the pyramid and the image derivatives of both images. The points of a lower face
cover a small part of the frame, so :func:`lk` runs on crops around the points (with a margin
that covers the pyramid's reach), which gives the same result at a fraction of the cost.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)


def _crop_rect(
    pts: NDArray[np.float32], margin: int, shape: tuple[int, ...]
) -> tuple[int, int, int, int]:
    """Rectangle (x0, y0, x1, y1) holding ``pts`` with ``margin`` px, clipped to ``shape``."""
    h, w = shape[:2]
    x0 = max(int(np.floor(pts[:, 0].min())) - margin, 0)
    y0 = max(int(np.floor(pts[:, 1].min())) - margin, 0)
    x1 = min(int(np.ceil(pts[:, 0].max())) + margin + 1, w)
    y1 = min(int(np.ceil(pts[:, 1].max())) + margin + 1, h)
    return x0, y0, x1, y1


def lk(
    img0: NDArray[np.uint8],
    img1: NDArray[np.uint8],
    p0: NDArray[np.float32],
    p1_init: NDArray[np.float32] | None,
    win_size: int,
    max_level: int,
    motion: float = 16.0,
) -> tuple[NDArray[np.float32], NDArray[np.bool_]]:
    """Pyramidal LK of points ``p0`` (l, 2) of gray ``img0`` into gray ``img1``.

    ``p1_init`` (l, 2), when given, is the initial estimate (``OPTFLOW_USE_INITIAL_FLOW``).
    Both images are cropped around their points; the margin covers the window at the coarsest
    level plus ``motion`` px of displacement left to find. Returns positions (l, 2) float32 in
    ``img1`` pixels and a boolean status (l,).
    """
    l = p0.shape[0]
    if l == 0:
        return np.zeros((0, 2), np.float32), np.zeros(0, bool)
    half = win_size // 2 + 2
    margin = int(np.ceil(half * 2**max_level + motion * (2 if p1_init is None else 1)))
    init = p0 if p1_init is None else p1_init
    # calcOpticalFlowPyrLK needs equal sizes: one rectangle for both images
    shape = (min(img0.shape[0], img1.shape[0]), min(img0.shape[1], img1.shape[1]))
    x0, y0, x1, y1 = _crop_rect(np.concatenate([p0, init]), margin, shape)
    c0 = img0[y0:y1, x0:x1]
    c1 = img1[y0:y1, x0:x1]
    o0 = o1 = np.array([x0, y0], np.float32)
    q0 = np.ascontiguousarray((p0 - o0).reshape(-1, 1, 2), dtype=np.float32)
    q1 = np.ascontiguousarray((init - o1).reshape(-1, 1, 2), dtype=np.float32)
    q1, status, _err = cv2.calcOpticalFlowPyrLK(
        c0,
        c1,
        q0,
        q1,
        winSize=(win_size, win_size),
        maxLevel=max_level,
        criteria=_CRITERIA,
        flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )
    out = q1.reshape(-1, 2) + o1
    ok = status.reshape(-1).astype(bool) & np.all(np.isfinite(out), axis=1)
    return out.astype(np.float32), ok


def inside(pts: NDArray[np.float32], shape: tuple[int, ...]) -> NDArray[np.bool_]:
    """True for points (l, 2) inside an image of ``shape`` (H, W, ...)."""
    h, w = shape[:2]
    x, y = pts[:, 0], pts[:, 1]
    return (x >= 0) & (y >= 0) & (x <= w - 1) & (y <= h - 1)


def similarity(
    src: NDArray[np.floating], dst: NDArray[np.floating], threshold: float = 2.0
) -> NDArray[np.float64] | None:
    """Robust similarity (2, 3) with ``dst ~ S(src)`` by RANSAC, or None when it cannot be fit."""
    if src.shape[0] < 3:
        return None
    m, _inl = cv2.estimateAffinePartial2D(
        np.ascontiguousarray(src, np.float32),
        np.ascontiguousarray(dst, np.float32),
        method=cv2.RANSAC,
        ransacReprojThreshold=threshold,
        maxIters=2000,
        confidence=0.995,
        refineIters=10,
    )
    return None if m is None else m.astype(np.float64)


def apply(m: NDArray[np.floating], pts: NDArray[np.floating]) -> NDArray[np.float64]:
    """Apply a (2, 3) affine map to points (l, 2)."""
    return pts @ m[:, :2].T + m[:, 2]


def invert(m: NDArray[np.floating]) -> NDArray[np.float64]:
    """Inverse of a (2, 3) affine map."""
    return cv2.invertAffineTransform(np.asarray(m, np.float64))


def patches(img: NDArray[np.uint8], pts: NDArray[np.floating], half: int) -> NDArray[np.float32]:
    """Bilinear patches (l, 2 half + 1, 2 half + 1) of gray ``img`` centred on points (l, 2).

    One ``cv2.remap`` call, each patch one row of its maps: remap computes every pixel from
    its own map entry, so the layout changes no value, but rows of k * k pixels keep remap on
    its vector path (rows of k = 2 half + 1 pixels spent most of it on the scalar tail of each
    row, at 2.5 times the cost).
    """
    k = 2 * half + 1
    return patch_rows(img, pts, half).reshape(-1, k, k).astype(np.float32)


def patch_rows(img: NDArray[np.uint8], pts: NDArray[np.floating], half: int) -> NDArray[np.uint8]:
    """The patches of :func:`patches` as they come from ``cv2.remap``: rows (l, k * k) of
    uint8 (what :func:`moments` takes)."""
    k = 2 * half + 1
    l = pts.shape[0]
    if l == 0:
        return np.zeros((0, k * k), np.uint8)
    off = np.arange(-half, half + 1, dtype=np.float32)
    # row i of the maps: x = pts[i, 0] + off repeated k times, y = pts[i, 1] + each off k times
    mx = np.tile(np.asarray(pts[:, 0], np.float32)[:, None] + off, (1, k))
    my = np.repeat(np.asarray(pts[:, 1], np.float32)[:, None] + off, k, axis=1)
    return cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def moments(p: NDArray) -> tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.int64]]:
    """Patches (l, k, k) or rows (l, k * k) of integer grey levels (as :func:`patches` and
    :func:`patch_rows` give) as int32 rows, their sums and their sums of squares: the half of
    :func:`ncc_moments` that depends on one side only. Integer arithmetic, so exact (a row of
    up to 33 000 pixels stays within int32)."""
    p = np.asarray(p)
    rows = p.reshape(p.shape[0], int(np.prod(p.shape[1:])))
    x = rows.astype(np.int32)
    if rows.dtype == np.uint8 and rows.shape[0]:
        s = cv2.reduce(rows, 1, cv2.REDUCE_SUM, dtype=cv2.CV_32S).reshape(-1).astype(np.int64)
    else:
        s = x.sum(axis=1, dtype=np.int64)
    return x, s, np.einsum("ij,ij->i", x, x).astype(np.int64)


def ncc_moments(
    a: tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.int64]],
    b: tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.int64]],
) -> NDArray[np.float64]:
    """:func:`ncc` of paired patches given as :func:`moments` of each side: the same
    correlation, from exact integer sums (n sum ab - sum a sum b over the root of the product
    of n sum a^2 - (sum a)^2 and the same of b), rounded once instead of per pixel."""
    (xa, sa, qa), (xb, sb, qb) = a, b
    n = xa.shape[1]
    num = n * np.einsum("ij,ij->i", xa, xb).astype(np.int64) - sa * sb
    den = np.sqrt((n * qa - sa * sa).astype(np.float64) * (n * qb - sb * sb).astype(np.float64))
    return np.divide(num.astype(np.float64), den, out=np.zeros(num.shape), where=den > 0)


def centred(p: NDArray[np.floating]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Patches (l, k, k) as rows (l, k * k) minus their means, and the rows' sums of squares:
    the half of :func:`ncc` that depends on one side only (kept for patches used again)."""
    c = p.reshape(p.shape[0], -1).astype(np.float64)
    c = c - c.mean(axis=1, keepdims=True)
    return c, (c * c).sum(axis=1)


def ncc_centred(
    a: tuple[NDArray[np.float64], NDArray[np.float64]],
    b: tuple[NDArray[np.float64], NDArray[np.float64]],
) -> NDArray[np.float64]:
    """:func:`ncc` of paired patches given as :func:`centred` of each side."""
    (ca, sa), (cb, sb) = a, b
    den = np.sqrt(sa * sb)
    num = (ca * cb).sum(axis=1)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def ncc(a: NDArray[np.float32], b: NDArray[np.float32]) -> NDArray[np.float64]:
    """Normalised cross-correlation of paired patches (l, k, k), in [-1, 1] (0 if flat)."""
    return ncc_centred(centred(a), centred(b))
