"""The one piecewise-affine map of the paper (section 5): triangles, their affine maps, the map
of points and the backward warp of images.

A shape is covered by a triangle mesh on its points and each triangle is mapped affinely,
``x -> A(x) x + b(x)`` with ``A, b`` constant on every triangle:

- :func:`triangulate`: a Delaunay mesh of a (mean) shape with border slivers removed;
- :func:`triangle_affines`: the affine map ``[A | b]`` of every triangle between two point sets;
- :func:`barycentric`: the barycentric coordinates of points in triangles (the same map,
  written as weights on the corners);
- :func:`piecewise_affine_map` / :class:`PiecewiseAffineMap`: the map of points between two
  point sets (the landmarks' registration, :mod:`facedyn.tracking.landmarks`);
- :func:`rasterize_mesh` / :class:`MeshRaster`: the triangle-index image of a destination mesh;
- :func:`warp_piecewise_affine`: the vectorised backward warp of an image (one ``cv2.remap``
  per frame; the renderer, :mod:`facedyn.render.texture`, and the demo clip).

Points are ``(x, y)`` in pixels with the origin at the top-left corner; images are ``uint8``
``(H, W, 3)`` RGB (``(H, W)`` grey images are accepted too).

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, section 5 ("Synthesis").
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import Delaunay, QhullError

from facedyn._validation import as_array, check_finite, positive
from facedyn.errors import FacedynError, RenderError

__all__ = [
    "MeshRaster",
    "PiecewiseAffineMap",
    "barycentric",
    "piecewise_affine_map",
    "rasterize_mesh",
    "triangle_affines",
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
    p = as_array(
        points,
        name,
        ("n_points", 2),
        error=RenderError,
        finite=False,
        layout="of (x, y) pixels",
        fix="pass one frame's points, e.g. shapes[t]",
    )
    if n_points is not None and p.shape[0] != n_points:
        raise RenderError(
            f"{name} has {p.shape[0]} points but the mesh has {n_points}; "
            "source and destination points must correspond one to one"
        )
    check_finite(
        p, name, error=RenderError, at=("point",), fix="drop or interpolate lost points first"
    )
    return p


def _as_triangles(triangles: ArrayLike, n_points: int) -> NDArray[np.intp]:
    t = np.asarray(triangles)
    if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] == 0:
        raise RenderError(
            f"triangles must have shape (n_triangles, 3) with n_triangles >= 1, got {t.shape}; "
            "build them with facedyn.render.warp.triangulate(mean_shape)"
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
# the affine map of each triangle
# --------------------------------------------------------------------------------------
def triangle_affines(
    frm: NDArray[np.float64],
    to: NDArray[np.float64],
    triangles: NDArray[np.intp],
    method: str = "inverse",
) -> NDArray[np.float64]:
    """Per triangle, the affine map that sends its corners in ``frm`` onto its corners in ``to``.

    Parameters
    ----------
    frm, to : ndarray of shape (n_points, 2)
        Corresponding points, ``(x, y)`` pixels.
    triangles : ndarray of shape (n_triangles, 3), int
        Vertex indices.
    method : {"inverse", "solve"}, default "inverse"
        ``"inverse"``: ``A = [g1 g2] [e1 e2]^-1`` from the edge vectors ``e`` of the ``frm``
        triangle and ``g`` of the ``to`` triangle (2 x 2 inverse written out), ``b = to_0 -
        A frm_0``; a triangle degenerate in ``frm`` (``|det| <= 1e-9`` of its squared longest
        edge) maps everything to the centroid of its ``to`` corners. The renderer's map (its
        destination triangles may collapse). ``"solve"``: ``[x y 1] [A b]^T = to`` solved for
        each triangle (LU, :func:`numpy.linalg.solve`); every triangle must be
        non-degenerate. The landmark map's (it drops degenerate triangles first).

    Returns
    -------
    ndarray of shape (n_triangles, 2, 3), float64
        ``[A | b]``: ``to = A @ (x, y) + b`` for points ``(x, y)`` of the ``frm`` triangle.

    Notes
    -----
    The two methods agree to rounding (about 1e-10 px on a 300-px mesh), not to the last bit;
    each caller keeps the one it has always used, so renders and tracks stay bit-identical.
    """
    f = frm[triangles]
    t = to[triangles]
    if method == "solve":
        m = np.concatenate([f, np.ones((len(triangles), 3, 1))], axis=2)
        return np.linalg.solve(m, t).transpose(0, 2, 1)
    if method != "inverse":
        raise RenderError(f'method must be "inverse" or "solve", got {method!r}')
    e1, e2 = f[:, 1] - f[:, 0], f[:, 2] - f[:, 0]
    g1, g2 = t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    scale2 = np.maximum(np.einsum("mi,mi->m", e1, e1), np.einsum("mi,mi->m", e2, e2))
    degenerate = np.abs(det) <= 1e-9 * np.maximum(scale2, 1e-12)
    inv_det = np.where(degenerate, 0.0, 1.0 / np.where(degenerate, 1.0, det))
    # inverse of [e1 e2] (columns): 1/det [[e2y, -e2x], [-e1y, e1x]]
    inv = np.empty((len(triangles), 2, 2))
    inv[:, 0, 0] = e2[:, 1] * inv_det
    inv[:, 0, 1] = -e2[:, 0] * inv_det
    inv[:, 1, 0] = -e1[:, 1] * inv_det
    inv[:, 1, 1] = e1[:, 0] * inv_det
    G = np.stack([g1, g2], axis=2)  # (M, 2, 2): columns g1, g2
    A = G @ inv  # (M, 2, 2)
    b = t[:, 0] - np.einsum("mij,mj->mi", A, f[:, 0])
    # a degenerate triangle covers (at most) a line: map it to the centroid of its image
    # instead of dividing by zero
    b[degenerate] = t[degenerate].mean(axis=1)
    return np.concatenate([A, b[:, :, None]], axis=2)


def barycentric(points: NDArray[np.float64], corners: NDArray[np.float64]) -> NDArray[np.float64]:
    """Barycentric coordinates of every point in every triangle.

    Parameters
    ----------
    points : ndarray of shape (l, 2)
    corners : ndarray of shape (M, 3, 2)
        The corners of ``M`` non-degenerate triangles.

    Returns
    -------
    ndarray of shape (l, M, 3)
        ``w`` with ``points[i] = sum_k w[i, j, k] corners[j, k]`` and ``sum_k w[i, j, k] = 1``;
        the point lies inside triangle ``j`` where all three are >= 0. The same weights on the
        moved corners give the piecewise-affine image of the point.
    """
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]  # (M, 2)
    e1, e2 = b - a, c - a
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    d = points[:, None, :] - a[None]  # (l, M, 2)
    w1 = (d[..., 0] * e2[:, 1] - d[..., 1] * e2[:, 0]) / det
    w2 = (e1[:, 0] * d[..., 1] - e1[:, 1] * d[..., 0]) / det
    return np.stack([1 - w1 - w2, w1, w2], axis=-1)


# --------------------------------------------------------------------------------------
# the map of points
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PiecewiseAffineMap:
    """A piecewise-affine map between two point sets; call it on points.

    Attributes
    ----------
    src, dst : ndarray of shape (n, 2), float64
        Corresponding points in the source and destination images.
    triangles : ndarray of shape (k, 3), int
        Delaunay triangles of ``src`` (indices into ``src``), degenerate ones removed.
    affines : ndarray of shape (k, 2, 3), float64
        Per triangle, ``dst = A @ [x, y, 1]`` for source points of that triangle.
    """

    src: NDArray[np.float64]
    dst: NDArray[np.float64]
    triangles: NDArray[np.intp]
    affines: NDArray[np.float64]
    _delaunay: Delaunay = field(repr=False, compare=False)
    _keep: NDArray[np.intp] = field(repr=False, compare=False)
    _error: type[FacedynError] = field(default=RenderError, repr=False, compare=False)

    def triangle_of(self, points: ArrayLike) -> NDArray[np.intp]:
        """Index into ``triangles`` of the triangle whose affine map each point gets.

        A point inside a triangle gets that triangle; a point outside the hull (or inside a
        removed degenerate triangle) gets the triangle nearest to it (Euclidean distance).

        Parameters
        ----------
        points : ndarray of shape (m, 2)

        Returns
        -------
        ndarray of shape (m,), int
        """
        x = _as_xy(points, "points", self._error)
        simplex = self._delaunay.find_simplex(x)
        tri = np.where(simplex >= 0, self._keep[np.maximum(simplex, 0)], -1)
        miss = tri < 0
        if miss.any():
            tri[miss] = _nearest_triangle(x[miss], self.src[self.triangles])
        return tri

    def __call__(self, points: ArrayLike) -> NDArray[np.float64]:
        """Map points from the source image to the destination image.

        Parameters
        ----------
        points : ndarray of shape (m, 2)
            ``(x, y)`` in source pixels.

        Returns
        -------
        ndarray of shape (m, 2), float64
            ``(x, y)`` in destination pixels.
        """
        x = _as_xy(points, "points", self._error)
        a = self.affines[self.triangle_of(x)]
        return np.einsum("mij,mj->mi", a, np.column_stack([x, np.ones(len(x))]))


def _as_xy(points: ArrayLike, what: str, error: type[FacedynError]) -> NDArray[np.float64]:
    """Finite ``(m, 2)`` points (``m = 0`` too)."""
    if points is None:
        raise error(f"{what} is None; give an array of shape (m, 2) of (x, y) pixels.")
    return as_array(
        points,
        what,
        ("m", 2),
        error=error,
        empty=True,
        layout="of (x, y) pixels",
        at=("point",),
        nan_fix="give finite points (drop or interpolate lost ones)",
    )


def _seg_dist2(x: NDArray, a: NDArray, b: NDArray) -> NDArray:
    """Squared distance of points x (m, 1, 2) to segments a-b (1, k, 2): (m, k)."""
    ab = b - a
    t = np.clip(np.sum((x - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-300), 0, 1)
    return np.sum((x - a - t[..., None] * ab) ** 2, -1)


def _nearest_triangle(x: NDArray[np.float64], corners: NDArray[np.float64]) -> NDArray[np.intp]:
    """For points outside every triangle: the triangle with the nearest edge, (m,)."""
    xm = x[:, None, :]
    d = np.minimum.reduce(
        [_seg_dist2(xm, corners[None, :, i], corners[None, :, (i + 1) % 3]) for i in range(3)]
    )
    return np.argmin(d, axis=1)


def piecewise_affine_map(
    src_points: ArrayLike,
    dst_points: ArrayLike,
    indices: ArrayLike | None = None,
    *,
    error: type[FacedynError] = RenderError,
    names: tuple[str, str] = ("src_points", "dst_points"),
) -> PiecewiseAffineMap:
    """Piecewise-affine map from one image's points to another's.

    The source points are triangulated (Delaunay); each triangle carries the affine map that
    sends its three corners onto the corresponding destination points. A point is mapped
    with the affine map of the triangle that holds it; a point outside the hull with that of
    the nearest triangle.

    Parameters
    ----------
    src_points, dst_points : ndarray of shape (n, 2)
        Corresponding points (any n >= 3, not all on a line).
    indices : array-like of int, optional
        Use only these points.
    error : type of FacedynError, default RenderError
        The class raised for bad input (and by the map on bad points).
    names : (str, str)
        The names of the two point sets in messages.

    Returns
    -------
    PiecewiseAffineMap
        Callable: ``m(points)`` maps ``(m, 2)`` source points into the destination image.

    Raises
    ------
    error
        The sets differ in shape, hold NaN/Inf, have fewer than 3 points, or are collinear.

    Notes
    -----
    Triangles whose source area is below ``1e-6`` of the squared RMS spread of the points
    are removed (their affine map is ill-conditioned); points inside them get the nearest
    remaining triangle. Coincident source points are merged by the triangulation. The
    affine maps are :func:`triangle_affines` with ``method="solve"``.
    """
    s, d = _as_xy(src_points, names[0], error), _as_xy(dst_points, names[1], error)
    if s.shape != d.shape:
        raise error(
            f"{names[0]} and {names[1]} must correspond point for point, got shapes "
            f"{s.shape} and {d.shape}."
        )
    if indices is not None:
        idx = np.asarray(indices, dtype=np.intp).ravel()
        if idx.size and (idx.min() < -len(s) or idx.max() >= len(s)):
            raise error(f"indices must lie in [0, {len(s)}), got {idx}.")
        s, d = s[idx], d[idx]
    if len(s) < 3:
        raise error(f"a piecewise-affine map needs >= 3 points, got {len(s)}.")
    try:
        tri = Delaunay(s)
    except QhullError as e:
        raise error(
            f"the {len(s)} points of {names[0]} cannot be triangulated (all on a line?): {e}"
        ) from e
    simp = tri.simplices
    a, b, c = s[simp[:, 0]], s[simp[:, 1]], s[simp[:, 2]]
    u, v = b - a, c - a
    area = 0.5 * np.abs(u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0])
    spread2 = float(np.mean(np.sum((s - s.mean(0)) ** 2, axis=1)))
    ok = area > 1e-6 * spread2
    if not ok.any():
        raise error(f"every triangle of {names[0]} is degenerate.")
    keep = np.full(len(simp), -1, dtype=np.intp)
    keep[ok] = np.arange(int(ok.sum()))
    simp = simp[ok]
    affines = triangle_affines(s, d, simp, method="solve")
    return PiecewiseAffineMap(s, d, simp, affines, tri, keep, error)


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
    aff = triangle_affines(dst, src, tri)  # (M, 2, 3): rows [a_x b_x c_x], [a_y b_y c_y]
    table = np.empty((6, len(tri) + 1), dtype=np.float32)
    table[:, 0] = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    table[0:3, 1:] = aff[:, 0, :].T
    table[3:6, 1:] = aff[:, 1, :].T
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
    feather = positive(feather_px, "feather_px", error=RenderError, zero=True)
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
