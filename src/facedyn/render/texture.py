"""Piecewise-affine mesh warp and textured rendering of synthesised shapes (paper, section 5).

The paper renders a synthesised shape by warping a texture taken from the training frame whose
shape is closest: the face is covered by a triangle mesh on the tracked points and each triangle
is mapped affinely, ``x -> A(x) x + b(x)`` with ``A, b`` constant on every triangle.

This module provides

- :func:`triangulate`: a Delaunay mesh of a (mean) shape with border slivers removed;
- :func:`rasterize_mesh` / :class:`MeshRaster`: the triangle-index image of a destination mesh;
- :func:`warp_piecewise_affine`: the vectorised backward warp (one ``cv2.remap`` per frame);
- :class:`TextureRenderer`: a scikit-learn style estimator that stores the training shapes and
  their (JPEG/PNG compressed) frames, and renders new shapes from the nearest training texture.

Points are ``(x, y)`` in pixels with the origin at the top-left corner; images are ``uint8``
``(H, W, 3)`` RGB (``(H, W)`` grey images are accepted too).

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, section 5 ("Synthesis").
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import Delaunay, QhullError, cKDTree
from sklearn.base import BaseEstimator

from facedyn._progress import Progress
from facedyn._validation import check_fitted
from facedyn.errors import RenderError
from facedyn.io.modelfile import register_component

__all__ = [
    "MeshRaster",
    "TextureRenderer",
    "draw_points",
    "label_frame",
    "rasterize_mesh",
    "render_video",
    "triangulate",
    "warp_piecewise_affine",
]

_SHIFT = 4  # sub-pixel bits used when rasterising triangles with cv2.fillConvexPoly
_PAD = 2  # background pixels kept around the mesh bounding box
_WORK = threading.local()  # per-thread scratch buffers, reused from frame to frame


def _scratch(name: str, shape: tuple[int, ...], dtype: type) -> np.ndarray:
    """A per-thread reusable buffer of ``shape``; its content is undefined.

    Reusing memory between frames avoids the page faults of freshly mapped multi-megabyte
    arrays, which otherwise cost as much as the warp itself.
    """
    n = int(np.prod(shape))
    buf = getattr(_WORK, name, None)
    if buf is None or buf.size < n or buf.dtype != dtype:
        buf = np.empty(max(n, 1), dtype=dtype)
        setattr(_WORK, name, buf)
    return buf[:n].reshape(shape)


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------
def _as_points(points: ArrayLike, name: str, n_points: int | None = None) -> NDArray[np.float64]:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise RenderError(
            f"{name} must have shape (n_points, 2) of (x, y) pixels, got shape {p.shape}; "
            "pass one frame's points, e.g. shapes[t]"
        )
    if n_points is not None and p.shape[0] != n_points:
        raise RenderError(
            f"{name} has {p.shape[0]} points but the mesh has {n_points}; "
            "source and destination points must correspond one to one"
        )
    if not np.all(np.isfinite(p)):
        raise RenderError(f"{name} contains NaN or Inf; drop or interpolate lost points first")
    return p


def _as_triangles(triangles: ArrayLike, n_points: int) -> NDArray[np.intp]:
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] == 0:
        raise RenderError(
            f"triangles must have shape (n_triangles, 3) with n_triangles >= 1, got {t.shape}; "
            "build them with facedyn.render.texture.triangulate(mean_shape)"
        )
    if not np.issubdtype(t.dtype, np.integer):
        raise RenderError(f"triangles must be integer vertex indices, got dtype {t.dtype}")
    if t.min() < 0 or t.max() >= n_points:
        raise RenderError(
            f"triangles index vertices {t.min()}..{t.max()} but there are only {n_points} "
            "points; the triangles were built for a different point set"
        )
    return t.astype(np.intp, copy=False)


def _check_image(image: ArrayLike) -> np.ndarray:
    img = np.asarray(image)
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (1, 3, 4)):
        raise RenderError(
            f"image must have shape (H, W, 3) RGB or (H, W) grey, got shape {img.shape}"
        )
    if img.dtype not in (np.uint8, np.uint16, np.float32):
        raise RenderError(
            f"image dtype {img.dtype} is not supported; use uint8 (or uint16/float32)"
        )
    if img.shape[0] < 2 or img.shape[1] < 2:
        raise RenderError(f"image of shape {img.shape} is too small to warp")
    return img


# --------------------------------------------------------------------------------------
# triangulation
# --------------------------------------------------------------------------------------
def _min_angles_and_areas(
    points: NDArray[np.float64], tri: NDArray[np.intp]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    v = points[tri]  # (M, 3, 2)
    e = np.roll(v, -1, axis=1) - v  # edge i: v[i] -> v[i+1]
    lengths = np.linalg.norm(e, axis=2)
    area = 0.5 * np.abs(e[:, 0, 0] * e[:, 2, 1] - e[:, 0, 1] * e[:, 2, 0])
    # angle at vertex i between edges (i -> i+1) and (i -> i-1)
    a = e
    b = -np.roll(e, 1, axis=1)
    cosang = np.einsum("mij,mij->mi", a, b) / np.maximum(
        lengths * np.roll(lengths, 1, axis=1), np.finfo(float).tiny
    )
    angles = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
    return angles.min(axis=1), area


def triangulate(points: ArrayLike, min_angle_deg: float = 10.0) -> NDArray[np.intp]:
    """Delaunay mesh of a shape with the slivers on its border removed.

    Parameters
    ----------
    points : array_like of shape (n_points, 2)
        The (mean) shape, ``(x, y)`` pixels. The same triangles are used for every frame.
    min_angle_deg : float, default 10.0
        A triangle on the border of the mesh whose smallest angle is below this (in degrees),
        or whose area is nearly zero, is dropped. Dropping is repeated, so slivers that become
        border triangles after a removal are peeled too.

    Returns
    -------
    triangles : ndarray of shape (n_triangles, 3), int
        Vertex indices into ``points``.

    Raises
    ------
    RenderError
        Fewer than 3 points, NaN/Inf, all points collinear, or every triangle is a sliver.

    Notes
    -----
    The Delaunay triangulation of a point set covers its convex hull, and the hull of tracked
    face points usually carries long thin triangles between nearly collinear border points.
    They carry no texture and their affine maps (section 5, ``x -> A x + b`` per triangle) are
    badly conditioned, so they are removed. Interior triangles are kept whatever their shape:
    removing one would punch a hole in the warp.
    """
    p = _as_points(points, "points")
    if p.shape[0] < 3:
        raise RenderError(f"triangulate needs at least 3 points, got {p.shape[0]}")
    if not 0.0 <= float(min_angle_deg) < 60.0:
        raise RenderError(f"min_angle_deg must be in [0, 60), got {min_angle_deg}")
    try:
        tri = Delaunay(p).simplices.astype(np.intp)
    except QhullError as exc:
        raise RenderError(
            f"cannot triangulate {p.shape[0]} points (are they all collinear or duplicated?): "
            f"{str(exc).splitlines()[0]}"
        ) from exc
    scale2 = float(np.ptp(p, axis=0).max()) ** 2
    min_ang, area = _min_angles_and_areas(p, tri)
    bad = (min_ang < min_angle_deg) | (area <= 1e-9 * scale2)
    keep = np.ones(len(tri), dtype=bool)
    while True:
        idx = np.flatnonzero(keep)
        edges = np.sort(tri[idx][:, [[0, 1], [1, 2], [2, 0]]], axis=2).reshape(-1, 2)
        _, inverse, counts = np.unique(edges, axis=0, return_inverse=True, return_counts=True)
        on_border = (counts[inverse.ravel()] == 1).reshape(-1, 3).any(axis=1)
        drop = idx[on_border & bad[idx]]
        if drop.size == 0:
            break
        keep[drop] = False
        if not keep.any():
            raise RenderError(
                f"every triangle of the {p.shape[0]}-point mesh is a sliver with an angle "
                f"below {min_angle_deg} degrees; lower min_angle_deg or check the points"
            )
    return tri[keep]


# --------------------------------------------------------------------------------------
# rasterisation and warp
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MeshRaster:
    """Triangle-index image of a destination mesh, reusable while the mesh does not move.

    Attributes
    ----------
    labels : ndarray of shape (h, w), int32
        ``labels[r, c] = j + 1`` if pixel ``(x0 + c, y0 + r)`` lies in triangle ``j``, else 0.
    x0, y0 : int
        Top-left corner of ``labels`` in the image.
    image_shape : tuple of int
        ``(H, W)`` of the images this raster is for.
    dst_points : ndarray of shape (n_points, 2)
        The destination points it was rasterised from (checked on use).
    n_triangles : int
        Number of triangles rasterised.
    """

    labels: NDArray[np.int32]
    x0: int
    y0: int
    image_shape: tuple[int, int]
    dst_points: NDArray[np.float64]
    n_triangles: int


def _raster_labels(
    p: NDArray[np.float64], tri: NDArray[np.intp], H: int, W: int, reuse: bool
) -> tuple[NDArray[np.int32], int, int]:
    """Label image over the clipped bounding box of the mesh (see :func:`rasterize_mesh`)."""
    lo = np.floor(p.min(axis=0)).astype(int) - _PAD
    hi = np.ceil(p.max(axis=0)).astype(int) + _PAD + 1
    x0, y0 = max(int(lo[0]), 0), max(int(lo[1]), 0)
    x1, y1 = min(int(hi[0]), W), min(int(hi[1]), H)
    if x1 <= x0 or y1 <= y0:  # the mesh lies entirely outside the image
        x0, y0, x1, y1 = 0, 0, 1, 1
    shape = (y1 - y0, x1 - x0)
    if reuse:
        labels = _scratch("labels", shape, np.int32)
        labels.fill(0)
    else:
        labels = np.zeros(shape, dtype=np.int32)
    # fillConvexPoly wants int32 coordinates; keep them in a safe range for far-off meshes
    q = np.clip(np.rint((p - (x0, y0)) * (1 << _SHIFT)), -(2**28), 2**28).astype(np.int32)
    polys = q[tri]
    fill = cv2.fillConvexPoly
    for j in range(polys.shape[0]):
        fill(labels, polys[j], j + 1, cv2.LINE_8, _SHIFT)
    return labels, x0, y0


def rasterize_mesh(
    dst_points: ArrayLike, triangles: ArrayLike, image_shape: Sequence[int]
) -> MeshRaster:
    """Rasterise the triangle index of every pixel covered by the destination mesh.

    Parameters
    ----------
    dst_points : array_like of shape (n_points, 2)
        Mesh vertices in the output image, ``(x, y)`` pixels.
    triangles : array_like of shape (n_triangles, 3), int
        Vertex indices (see :func:`triangulate`).
    image_shape : sequence of int
        Shape of the output image; only ``(H, W)`` is used.

    Returns
    -------
    MeshRaster
        Labels over the bounding box of the mesh (plus a small margin), clipped to the image.

    Notes
    -----
    Each triangle is filled with ``cv2.fillConvexPoly`` at 1/16 pixel vertex precision, in
    order, so a pixel on an edge shared by two triangles takes the later one (both affine maps
    agree on the shared edge, so the choice does not change the warp) and pixels within about
    half a pixel outside the mesh border are included (their map is extrapolated).
    """
    p = _as_points(dst_points, "dst_points")
    tri = _as_triangles(triangles, p.shape[0])
    H, W = int(image_shape[0]), int(image_shape[1])
    labels, x0, y0 = _raster_labels(p, tri, H, W, reuse=False)
    return MeshRaster(labels, x0, y0, (H, W), p.copy(), int(tri.shape[0]))


def _affine_coefficients(
    src: NDArray[np.float64], dst: NDArray[np.float64], tri: NDArray[np.intp]
) -> NDArray[np.float32]:
    """Per-triangle maps dst -> src as a (6, M + 1) table; column 0 is the identity.

    Rows are ``a_x, b_x, c_x, a_y, b_y, c_y`` with ``src_x = a_x x + b_x y + c_x`` (and y).
    """
    d = dst[tri]
    s = src[tri]
    e1, e2 = d[:, 1] - d[:, 0], d[:, 2] - d[:, 0]
    f1, f2 = s[:, 1] - s[:, 0], s[:, 2] - s[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    scale2 = np.maximum(np.einsum("mi,mi->m", e1, e1), np.einsum("mi,mi->m", e2, e2))
    degenerate = np.abs(det) <= 1e-9 * np.maximum(scale2, 1e-12)
    inv_det = np.where(degenerate, 0.0, 1.0 / np.where(degenerate, 1.0, det))
    # inverse of [e1 e2] (columns): 1/det [[e2y, -e2x], [-e1y, e1x]]
    inv = np.empty((len(tri), 2, 2))
    inv[:, 0, 0] = e2[:, 1] * inv_det
    inv[:, 0, 1] = -e2[:, 0] * inv_det
    inv[:, 1, 0] = -e1[:, 1] * inv_det
    inv[:, 1, 1] = e1[:, 0] * inv_det
    F = np.stack([f1, f2], axis=2)  # (M, 2, 2): columns f1, f2
    A = F @ inv  # (M, 2, 2)
    b = s[:, 0] - np.einsum("mij,mj->mi", A, d[:, 0])
    # a degenerate destination triangle covers (at most) a line of pixels: map it to the
    # centroid of its source triangle instead of dividing by zero
    b[degenerate] = s[degenerate].mean(axis=1)
    table = np.empty((6, len(tri) + 1), dtype=np.float32)
    table[:, 0] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    table[0, 1:], table[1, 1:], table[2, 1:] = A[:, 0, 0], A[:, 0, 1], b[:, 0]
    table[3, 1:], table[4, 1:], table[5, 1:] = A[:, 1, 0], A[:, 1, 1], b[:, 1]
    return table


def warp_piecewise_affine(
    image: ArrayLike,
    src_points: ArrayLike,
    dst_points: ArrayLike,
    triangles: ArrayLike,
    outside: str = "source",
    feather_px: float = 0.0,
    *,
    raster: MeshRaster | None = None,
) -> np.ndarray:
    """Deform ``image`` so that mesh vertex ``i`` moves from ``src_points[i]`` to ``dst_points[i]``.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3) or (H, W), uint8
        Texture to deform (RGB or grey; uint16 and float32 work too).
    src_points : array_like of shape (n_points, 2)
        Mesh vertices in ``image``, ``(x, y)`` pixels.
    dst_points : array_like of shape (n_points, 2)
        Where the vertices go in the output, ``(x, y)`` pixels.
    triangles : array_like of shape (n_triangles, 3), int
        Mesh triangles (see :func:`triangulate`), shared by source and destination.
    outside : {"source", "zero"}, default "source"
        Pixels outside the destination mesh are copied from ``image`` unchanged, or set to 0.
    feather_px : float, default 0.0
        If positive, the warped face is blended into the outside over a band of about this
        width (rounded to whole pixels) inside the mesh border, which hides the seam: the
        weight of the warped texture is ``clip(2 * box_mean(mask) - 1, 0, 1)`` over a
        ``(2r + 1)``-pixel box, rising linearly from 0 at a straight border to 1 at ``r`` px
        inside. Where the mesh reaches the image edge there is no seam and no blending.
    raster : MeshRaster, optional
        Precomputed :func:`rasterize_mesh` of ``dst_points`` (saves the rasterisation when the
        destination mesh is fixed and only the source moves).

    Returns
    -------
    ndarray, same shape and dtype as ``image``

    Raises
    ------
    RenderError
        Bad shapes, NaN points, triangles out of range, unknown ``outside``, or a ``raster``
        made for other points or another image size.

    Notes
    -----
    Section 5 of the paper: the warp is ``x -> A(x) x + b(x)`` with ``(A, b)`` constant on each
    triangle. It is applied backwards: every output pixel ``x`` inside destination triangle
    ``j`` samples ``image`` at ``A_j x + b_j`` (the affine map of triangle ``j`` from its
    destination to its source vertices), bilinearly. The triangle index of every pixel comes
    from a raster (:func:`rasterize_mesh`), the per-pixel maps from a gather into the table of
    per-triangle coefficients, and the sampling from a single ``cv2.remap`` (fixed-point
    bilinear, 1/32 pixel) over the bounding box of the mesh. Pixels outside the mesh get the
    identity map, so ``outside="source"`` costs nothing extra. Source positions beyond the
    image border replicate the edge pixels.
    """
    img = _check_image(image)
    src = _as_points(src_points, "src_points")
    dst = _as_points(dst_points, "dst_points", n_points=src.shape[0])
    tri = _as_triangles(triangles, src.shape[0])
    if outside not in ("source", "zero"):
        raise RenderError(f'outside must be "source" or "zero", got {outside!r}')
    feather = float(feather_px)
    if not np.isfinite(feather) or feather < 0:
        raise RenderError(f"feather_px must be a finite number >= 0, got {feather_px}")
    H, W = img.shape[:2]
    if raster is None:
        labels, x0, y0 = _raster_labels(dst, tri, H, W, reuse=True)
    else:
        if raster.image_shape != (H, W):
            raise RenderError(
                f"raster was made for images of shape {raster.image_shape}, got {(H, W)}"
            )
        if raster.n_triangles != tri.shape[0] or not np.array_equal(raster.dst_points, dst):
            raise RenderError(
                "raster was made for other destination points or triangles; "
                "rebuild it with rasterize_mesh(dst_points, triangles, image.shape)"
            )
        labels, x0, y0 = raster.labels, raster.x0, raster.y0

    table = _affine_coefficients(src, dst, tri)
    h, w = labels.shape
    c = _scratch("coef", (6, h, w), np.float32)
    np.take(table, labels, axis=1, out=c, mode="clip")  # (6, h, w): per-pixel coefficients
    xs = np.arange(x0, x0 + w, dtype=np.float32)[None, :]
    ys = np.arange(y0, y0 + h, dtype=np.float32)[:, None]
    c[0] *= xs
    c[1] *= ys
    c[0] += c[1]
    c[0] += c[2]  # source x of every output pixel
    c[3] *= xs
    c[4] *= ys
    c[3] += c[4]
    c[3] += c[5]  # source y
    map1 = _scratch("map1", (h, w, 2), np.int16)
    map2 = _scratch("map2", (h, w), np.uint16)
    cv2.convertMaps(c[0], c[3], cv2.CV_16SC2, dstmap1=map1, dstmap2=map2)
    squeeze = img.ndim == 3 and img.shape[2] == 1
    src_img = np.ascontiguousarray(img[:, :, 0] if squeeze else img)
    region = (slice(y0, y0 + h), slice(x0, x0 + w))
    inside = labels > 0
    if outside == "source":
        out = src_img.copy()
    else:
        out = np.zeros_like(src_img)
    roi = out[region]
    cv2.remap(src_img, map1, map2, cv2.INTER_LINEAR, dst=roi, borderMode=cv2.BORDER_REPLICATE)
    if outside == "zero":
        roi[~inside] = 0
    if feather > 0:
        # weight of the warped texture: 2 * (box mean of the mesh mask) - 1, clipped to
        # [0, 1]; across a straight border it rises linearly from 0 to 1 over r pixels inside
        r = max(1, round(feather))
        alpha = cv2.boxFilter(
            inside.astype(np.float32), -1, (2 * r + 1, 2 * r + 1), borderType=cv2.BORDER_REPLICATE
        )
        alpha *= np.float32(2.0)
        alpha -= np.float32(1.0)
        np.clip(alpha, 0.0, 1.0, out=alpha)
        base = src_img[region] if outside == "source" else np.zeros_like(roi)
        if img.dtype == np.uint8:  # fast path (OpenCV, rounds to nearest)
            roi[...] = cv2.blendLinear(roi, base, alpha, np.float32(1.0) - alpha)
        else:
            a3 = alpha[:, :, None] if roi.ndim == 3 else alpha
            blended = roi * a3 + base * (np.float32(1.0) - a3)
            if np.issubdtype(img.dtype, np.integer):
                info = np.iinfo(img.dtype)
                blended = np.clip(np.rint(blended), info.min, info.max)
            roi[...] = blended
    return out[:, :, None] if squeeze else out


# --------------------------------------------------------------------------------------
# textured rendering
# --------------------------------------------------------------------------------------
_MAGIC = (b"\xff\xd8\xff", b"\x89PNG\r\n\x1a\n")


def _encode(frame: np.ndarray, jpeg_quality: int | None) -> NDArray[np.uint8]:
    bgr = cv2.cvtColor(frame, cv2.COLOR_RGB2BGR) if frame.ndim == 3 else frame
    if jpeg_quality is None:
        ok, buf = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 3])
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(jpeg_quality)])
    if not ok:  # pragma: no cover - OpenCV reports failure only on unsupported input
        raise RenderError(f"cv2.imencode failed on a frame of shape {frame.shape}")
    return buf.reshape(-1)


def _decode(buf: np.ndarray, index: int) -> np.ndarray:
    img = cv2.imdecode(np.asarray(buf, dtype=np.uint8).reshape(-1), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise RenderError(
            f"texture {index} is not a decodable JPEG/PNG image; refit the renderer or "
            "check the model file it came from"
        )
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    return img


@register_component
class TextureRenderer(BaseEstimator):
    """Render shapes by warping the texture of the nearest training frame (paper, section 5).

    Parameters
    ----------
    triangles : array_like of shape (n_triangles, 3), int, optional
        Mesh triangles; by default :func:`triangulate` of the mean training shape.
    feather_px : float, default 4.0
        Width of the blended seam at the mesh border (see :func:`warp_piecewise_affine`).
    jpeg_quality : int or None, default 90
        Quality (1-100) of the JPEG-compressed textures; ``None`` stores lossless PNG.

    Attributes
    ----------
    triangles_ : ndarray of shape (n_triangles, 3)
        Mesh used for every frame.
    shapes_ : ndarray of shape (n_frames, n_points, 2)
        Training shapes, ``(x, y)`` pixels.
    kdtree_ : scipy.spatial.cKDTree
        Tree over the flattened training shapes, ``(n_frames, 2 n_points)`` (a property
        rebuilt from ``shapes_`` on first use, so a model file need not store it).
    textures_ : list of ndarray of shape (n_bytes,), uint8
        Encoded training frames (``cv2.imencode``; RGB frames are stored as BGR JPEG/PNG).
    frame_shape_ : tuple of int
        Shape of a decoded frame, ``(H, W, 3)`` or ``(H, W)``.

    Notes
    -----
    Section 5: the synthesised shape ``y(t)`` is rendered by choosing the training frame whose
    shape is nearest (L2 over all point coordinates) and warping its texture with the
    piecewise-affine map that takes its shape onto ``y(t)``.

    References
    ----------
    P. Saisan et al., "Modeling and Synthesis of Facial Motion Driven by Speech", ECCV 2004.
    """

    def __init__(
        self,
        triangles: ArrayLike | None = None,
        feather_px: float = 4.0,
        jpeg_quality: int | None = 90,
    ) -> None:
        self.triangles = triangles
        self.feather_px = feather_px
        self.jpeg_quality = jpeg_quality

    # -- fitting -------------------------------------------------------------------------
    def fit(self, shapes: ArrayLike, frames: ArrayLike | Sequence[ArrayLike]) -> TextureRenderer:
        """Store the training shapes and their compressed frames.

        Parameters
        ----------
        shapes : array_like of shape (n_frames, n_points, 2)
            Tracked points of every training frame.
        frames : ndarray of shape (n_frames, H, W, 3) or (n_frames, H, W), uint8, or sequence
            The frames themselves, or a sequence of already encoded JPEG/PNG byte arrays (as in
            ``textures_``, e.g. from a model file).

        Returns
        -------
        self

        Raises
        ------
        RenderError
            Mismatched counts, bad shapes or dtypes, undecodable textures, bad parameters.
        """
        S = np.asarray(shapes, dtype=np.float64)
        if S.ndim != 3 or S.shape[2] != 2 or S.shape[0] == 0:
            raise RenderError(f"shapes must have shape (n_frames, n_points, 2), got {S.shape}")
        if not np.all(np.isfinite(S)):
            raise RenderError("shapes contain NaN or Inf; fit only on fully tracked frames")
        q = self.jpeg_quality
        if q is not None and not (isinstance(q, int | np.integer) and 1 <= int(q) <= 100):
            raise RenderError(f"jpeg_quality must be an int in [1, 100] or None, got {q!r}")
        feather = float(self.feather_px)
        if not np.isfinite(feather) or feather < 0:
            raise RenderError(f"feather_px must be a finite number >= 0, got {self.feather_px}")

        n = S.shape[0]
        if isinstance(frames, np.ndarray) and frames.ndim >= 3 and frames.dtype != object:
            items: Sequence = list(frames)
        else:
            items = list(frames)
        if len(items) != n:
            raise RenderError(f"got {n} shapes but {len(items)} frames; give one frame per shape")
        textures: list[NDArray[np.uint8]] = []
        frame_shape: tuple[int, ...] | None = None
        for i, item in enumerate(items):
            if isinstance(item, bytes | bytearray):
                item = np.frombuffer(item, dtype=np.uint8)
            arr = np.asarray(item)
            if arr.ndim == 1:
                if arr.dtype != np.uint8 or not bytes(arr[:8]).startswith(_MAGIC):
                    raise RenderError(
                        f"frame {i} is a 1-D array but not JPEG/PNG bytes; give decoded "
                        "(H, W, 3) uint8 frames or cv2.imencode output"
                    )
                buf = np.ascontiguousarray(arr)
                shape_i = _decode(buf, i).shape if frame_shape is None else frame_shape
            else:
                if arr.dtype != np.uint8 or arr.ndim not in (2, 3):
                    raise RenderError(
                        f"frame {i} must be a uint8 (H, W, 3) RGB or (H, W) grey image, got "
                        f"shape {arr.shape} dtype {arr.dtype}"
                    )
                if arr.ndim == 3 and arr.shape[2] == 1:
                    arr = arr[:, :, 0]
                if arr.ndim == 3 and arr.shape[2] != 3:
                    raise RenderError(f"frame {i} has {arr.shape[2]} channels; expected 3")
                buf = _encode(arr, None if q is None else int(q))
                shape_i = arr.shape
            if frame_shape is None:
                frame_shape = tuple(shape_i)
            elif tuple(shape_i) != frame_shape:
                raise RenderError(
                    f"frame {i} has shape {shape_i} but frame 0 has {frame_shape}; "
                    "all frames must have the same size"
                )
            textures.append(buf)

        if self.triangles is None:
            tri = triangulate(S.mean(axis=0))
        else:
            tri = _as_triangles(self.triangles, S.shape[1])

        self.shapes_ = S
        self.triangles_ = tri
        self.textures_ = textures
        self.frame_shape_ = frame_shape
        self._tree = None
        self._cache = OrderedDict()
        return self

    @property
    def kdtree_(self) -> cKDTree:
        """Tree over the flattened training shapes (built lazily from ``shapes_``)."""
        self._check_fitted()
        tree = getattr(self, "_tree", None)
        if tree is None or tree.n != self.shapes_.shape[0]:
            tree = cKDTree(self.shapes_.reshape(self.shapes_.shape[0], -1))
            self._tree = tree
        return tree

    # -- use -----------------------------------------------------------------------------
    def _check_fitted(self) -> None:
        check_fitted(self, ["shapes_", "textures_", "triangles_"], "fit(shapes, frames)")

    def _shape(self, shape: ArrayLike) -> NDArray[np.float64]:
        return _as_points(shape, "shape", n_points=self.shapes_.shape[1])

    def nearest(self, shape: ArrayLike) -> int:
        """Index of the training shape nearest to ``shape`` (L2 over all coordinates).

        Parameters
        ----------
        shape : array_like of shape (n_points, 2)

        Returns
        -------
        int
        """
        self._check_fitted()
        p = self._shape(shape)
        _, idx = self.kdtree_.query(p.reshape(-1), k=1)
        return int(idx)

    def texture(self, index: int) -> np.ndarray:
        """Decoded training frame ``index`` (``uint8`` RGB, shape ``frame_shape_``)."""
        self._check_fitted()
        index = int(index)
        if not 0 <= index < len(self.textures_):
            raise RenderError(
                f"texture index {index} out of range for {len(self.textures_)} frames"
            )
        cache = getattr(self, "_cache", None)
        if cache is None:  # e.g. a renderer rebuilt from a model file
            cache = self._cache = OrderedDict()
        if index in cache:
            cache.move_to_end(index)
            return cache[index]
        img = _decode(self.textures_[index], index)
        cache[index] = img
        while len(cache) > 8:
            cache.popitem(last=False)
        return img

    def render(self, shape: ArrayLike) -> np.ndarray:
        """Render ``shape`` from the nearest training frame's texture.

        Parameters
        ----------
        shape : array_like of shape (n_points, 2)
            Synthesised points, ``(x, y)`` pixels.

        Returns
        -------
        ndarray of shape ``frame_shape_``, uint8
        """
        self._check_fitted()
        p = self._shape(shape)
        k = self.nearest(p)
        return warp_piecewise_affine(
            self.texture(k),
            self.shapes_[k],
            p,
            self.triangles_,
            outside="source",
            feather_px=float(self.feather_px),
        )

    def render_many(self, shapes: ArrayLike, progress: bool = False) -> Iterator[np.ndarray]:
        """Render a sequence of shapes lazily, one frame at a time.

        Parameters
        ----------
        shapes : array_like of shape (n_frames, n_points, 2)
        progress : bool, default False
            A progress bar over the frames (see :mod:`facedyn._progress`).

        Yields
        ------
        ndarray of shape ``frame_shape_``, uint8
        """
        self._check_fitted()
        S = np.asarray(shapes, dtype=np.float64)
        if S.ndim != 3 or S.shape[1:] != self.shapes_.shape[1:]:
            raise RenderError(
                f"shapes must have shape (n_frames, {self.shapes_.shape[1]}, 2), got {S.shape}"
            )
        with Progress(S.shape[0], "render", unit="frame", enabled=progress) as bar:
            for t in range(S.shape[0]):
                yield self.render(S[t])
                bar.update()


# --------------------------------------------------------------------------------------
# video of a synthesized motion
# --------------------------------------------------------------------------------------
def label_frame(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with ``text`` written in its top-left corner (white on a black outline)."""
    out = np.ascontiguousarray(frame)
    scale = max(0.4, out.shape[0] / 600)
    org = (8, int(22 * scale / 0.7))
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(out, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return out


def draw_points(frame: np.ndarray, points: ArrayLike, colour: tuple[int, int, int]) -> np.ndarray:
    """``frame`` with a dot of ``colour`` (RGB) at every ``(x, y)`` of ``points`` (l, 2)."""
    out = np.ascontiguousarray(frame)
    for x, y in np.asarray(points, dtype=np.float64):
        cv2.circle(out, (round(float(x)), round(float(y))), 1, colour, -1, cv2.LINE_AA)
    return out


def render_video(
    model,
    points: ArrayLike,
    audio,
    out,
    *,
    actual_video=None,
    actual_frames: tuple[int, int] | None = None,
    actual_points: ArrayLike | None = None,
    draw: bool = False,
    progress: bool = False,
) -> None:
    """Write the textured face for ``points`` as H.264 with ``audio`` as its AAC sound track.

    Parameters
    ----------
    model : facedyn.synthesis.synthesizer.FaceModel
        A model fitted with textures (its ``renderer``).
    points : array_like of shape (T, l, 2)
        Synthesized points, one frame per model frame period.
    audio : facedyn.io.media.Audio
        The speech, muxed as the sound track.
    out : path
        Output video (.mp4).
    actual_video, actual_frames : path, (start, stop), optional
        With them the video is side by side: the actual frames | the synthesized ones.
    actual_points : array_like of shape (T, l', 2), optional
        Tracked points drawn (green) on the actual frames when ``draw``.
    draw : bool, default False
        Draw the synthesized (red) and tracked (green) points.
    progress : bool, default False
        A progress bar over the rendered frames.

    Raises
    ------
    RenderError
        The model was fitted without textures.

    Notes
    -----
    Each frame warps the nearest training frame onto the synthesized shape (section 5).
    """
    from facedyn.io.media import iter_frames, write_video

    if model.renderer is None:
        raise RenderError(
            "this model was fitted without textures (FitParams(textures=False)); refit it with "
            "textures to render video."
        )
    pts = np.asarray(points, dtype=np.float64)
    synth = model.renderer.render_many(pts, progress=progress)

    def frames() -> Iterator[np.ndarray]:
        if actual_video is None:
            for t, img in enumerate(synth):
                yield draw_points(img, pts[t], (255, 40, 40)) if draw else img
            return
        a, b = actual_frames or (0, pts.shape[0])
        real = iter_frames(actual_video, start=a, stop=b)
        for t, (img, act) in enumerate(zip(synth, real, strict=False)):
            if draw:
                img = draw_points(img, pts[t], (255, 40, 40))
                if actual_points is not None:
                    act = draw_points(act, np.asarray(actual_points)[t], (40, 220, 40))
            yield np.hstack([label_frame(act, "actual"), label_frame(img, "synthesized")])

    write_video(out, frames(), model.fps, audio=audio)
