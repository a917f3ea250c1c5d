"""The one piecewise-affine map (facedyn.render.warp): per-triangle affine maps, barycentric
coordinates and the map of points, on meshes with a known answer. The image warp is tested in
test_render.py, the landmarks' use of the map in test_landmarks.py."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import Delaunay

from facedyn.errors import LandmarkInputError, RenderError
from facedyn.render.warp import barycentric, piecewise_affine_map, triangle_affines


@pytest.fixture
def mesh():
    rng = np.random.default_rng(7)
    pts = rng.uniform(0, 200, (40, 2))
    return pts, Delaunay(pts).simplices.astype(np.intp), rng


@pytest.mark.parametrize("method", ["inverse", "solve"])
def test_triangle_affines_send_corners_onto_corners(mesh, method):
    pts, tri, rng = mesh
    dst = pts + rng.normal(0, 3, pts.shape)
    aff = triangle_affines(pts, dst, tri, method=method)
    assert aff.shape == (len(tri), 2, 3)
    corners = np.einsum("mij,mkj->mki", aff[:, :, :2], pts[tri]) + aff[:, None, :, 2]
    np.testing.assert_allclose(corners, dst[tri], atol=1e-9)


def test_triangle_affines_methods_agree_to_rounding_and_recover_a_global_affine(mesh):
    pts, tri, _ = mesh
    A = np.array([[1.1, -0.2, 5.0], [0.3, 0.9, -7.0]])
    dst = pts @ A[:, :2].T + A[:, 2]
    inv = triangle_affines(pts, dst, tri, method="inverse")
    sol = triangle_affines(pts, dst, tri, method="solve")
    np.testing.assert_allclose(inv, np.broadcast_to(A, inv.shape), atol=1e-9)
    np.testing.assert_allclose(inv, sol, atol=1e-9)


def test_triangle_affines_inverse_maps_a_degenerate_triangle_to_the_centroid():
    frm = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 2.0]])  # 0-1-2 on a line
    to = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0], [1.0, 1.0]])
    aff = triangle_affines(frm, to, np.array([[0, 1, 2], [0, 2, 3]]))
    np.testing.assert_array_equal(aff[0, :, :2], 0.0)
    np.testing.assert_allclose(aff[0, :, 2], to[:3].mean(axis=0))
    with pytest.raises(RenderError, match='method must be "inverse" or "solve"'):
        triangle_affines(frm, to, np.array([[0, 2, 3]]), method="lstsq")


def test_barycentric_weights_rebuild_the_points(mesh):
    pts, tri, rng = mesh
    x = rng.uniform(20, 180, (25, 2))
    w = barycentric(x, pts[tri])
    assert w.shape == (25, len(tri), 3)
    np.testing.assert_allclose(w.sum(axis=2), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        np.einsum("lmk,mkd->lmd", w, pts[tri]), x[:, None].repeat(len(tri), 1), atol=1e-9
    )
    inside = (w >= -1e-12).all(axis=2)
    np.testing.assert_array_equal(inside.argmax(axis=1), Delaunay(pts).find_simplex(x))


def test_piecewise_affine_map_names_its_arguments_and_error_class(mesh):
    pts, _, _ = mesh
    m = piecewise_affine_map(pts, pts + 1.0)
    np.testing.assert_allclose(m(pts[:5]), pts[:5] + 1.0, atol=1e-9)
    assert m(np.zeros((0, 2))).shape == (0, 2)
    with pytest.raises(RenderError, match=r"src_points and dst_points must correspond"):
        piecewise_affine_map(pts, pts[:-1])
    bad = pts.copy()
    bad[4] = np.nan
    with pytest.raises(
        LandmarkInputError,
        match=r"b of shape \(40, 2\) contains NaN/Inf "
        r"\(first at point 4\)",
    ):
        piecewise_affine_map(pts, bad, error=LandmarkInputError, names=("a", "b"))
    with pytest.raises(LandmarkInputError, match=r"points must have shape \(m, 2\)"):
        piecewise_affine_map(pts, pts, error=LandmarkInputError)(np.zeros(3))
