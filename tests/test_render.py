"""Tests of facedyn.render.texture: warp a known mesh, compare with OpenCV and scikit-image."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from scipy.spatial import Delaunay
from skimage.transform import PiecewiseAffineTransform, warp

from facedyn.errors import NotFittedError, RenderError
from facedyn.render.texture import (
    TextureRenderer,
    rasterize_mesh,
    triangulate,
    warp_piecewise_affine,
)

H, W = 160, 200


def smooth_image(rng: np.random.Generator, sigma: float = 1.5) -> np.ndarray:
    noise = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    return cv2.GaussianBlur(noise, (0, 0), sigma)


def grid_mesh(rng: np.random.Generator, jitter: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """7 x 6 grid: border points on a straight rectangle, interior ones jittered."""
    gx, gy = np.meshgrid(np.linspace(20, 180, 7), np.linspace(15, 145, 6))
    pts = np.c_[gx.ravel(), gy.ravel()]
    border = (
        np.isclose(pts[:, 0], 20)
        | np.isclose(pts[:, 0], 180)
        | np.isclose(pts[:, 1], 15)
        | np.isclose(pts[:, 1], 145)
    )
    pts = pts + np.where(border[:, None], 0.0, rng.uniform(-jitter, jitter, pts.shape))
    return pts, border


def in_mesh(points: np.ndarray, triangles: np.ndarray, margin: float) -> np.ndarray:
    """Pixels whose centre is inside the triangles, more than ``margin`` px from the border."""
    yy, xx = np.mgrid[0:H, 0:W]
    P = np.c_[xx.ravel(), yy.ravel()].astype(float)
    inside = np.zeros(len(P), dtype=bool)
    for t in triangles:
        a, b, c = points[t]
        lam = np.linalg.solve(np.array([b - a, c - a]).T, (P - a).T)
        inside |= (lam[0] >= 0) & (lam[1] >= 0) & (lam.sum(axis=0) <= 1)
    mask = inside.reshape(H, W).astype(np.uint8)
    return cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) > margin


# ---------------------------------------------------------------------------------------
# warp_piecewise_affine
# ---------------------------------------------------------------------------------------
def test_identity_is_exact_inside_and_outside(rng):
    img = smooth_image(rng)
    pts, _ = grid_mesh(rng)
    tri = triangulate(pts)
    out = warp_piecewise_affine(img, pts, pts, tri)
    assert out.dtype == np.uint8 and out.shape == img.shape
    np.testing.assert_array_equal(out, img)
    gray = img[:, :, 0].copy()
    np.testing.assert_array_equal(warp_piecewise_affine(gray, pts, pts, tri), gray)
    zero = warp_piecewise_affine(img, pts, pts, tri, outside="zero")
    inside = in_mesh(pts, tri, margin=1.0)
    np.testing.assert_array_equal(zero[inside], img[inside])


def test_integer_translation_moves_pixels_exactly(rng):
    img = smooth_image(rng)
    pts, _ = grid_mesh(rng)
    tri = triangulate(pts)
    dst = pts + np.array([3.0, -2.0])
    out = warp_piecewise_affine(img, pts, dst, tri)
    inside = in_mesh(dst, tri, margin=1.0)
    ys, xs = np.nonzero(inside)
    np.testing.assert_array_equal(out[ys, xs], img[ys + 2, xs - 3])
    far = in_mesh(dst, tri, margin=-3.0) == 0  # more than 3 px outside: untouched
    np.testing.assert_array_equal(out[far], img[far])


def test_global_affine_matches_cv2_warpaffine(rng):
    img = smooth_image(rng)
    pts, _ = grid_mesh(rng)
    tri = triangulate(pts)
    ang = np.deg2rad(7.0)
    A = 1.05 * np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    A = A @ np.array([[1.0, 0.08], [0.0, 0.95]])
    center = np.array([100.0, 80.0])
    t = center - A @ center + (2.3, -1.7)
    dst = pts @ A.T + t
    out = warp_piecewise_affine(img, pts, dst, tri)
    M = np.hstack([A, t[:, None]])
    ref = cv2.warpAffine(img, M, (W, H), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    inside = in_mesh(dst, tri, margin=2.0) & in_mesh(pts, tri, margin=-1e9)  # dst interior
    diff = np.abs(out.astype(float) - ref.astype(float))[inside]
    assert inside.sum() > 15000
    assert diff.mean() < 1.0
    assert diff.max() <= 3.0


def test_nonaffine_deformation_matches_scikit_image(rng):
    img = smooth_image(rng)
    src, border = grid_mesh(rng)
    dst = src + np.where(border[:, None], 0.0, rng.normal(0.0, 2.0, src.shape))
    tri = Delaunay(dst).simplices  # the triangulation scikit-image builds on dst
    out = warp_piecewise_affine(img, src, dst, tri)
    tform = PiecewiseAffineTransform.from_estimate(dst, src)  # output (x, y) -> input (x, y)
    assert tform
    ref = warp(img, tform, order=1, preserve_range=True)  # float in [0, 255]
    inside = in_mesh(dst, tri, margin=1.0)
    diff = np.abs(out.astype(float) - ref)[inside]
    # stated tolerance (25 seeds give mean <= 0.27, p99.9 <= 1.8, max <= 8): fixed-point
    # (1/32 px) bilinear sampling and uint8 rounding everywhere, plus isolated pixels on
    # interior triangle edges, which the raster may give to the neighbouring triangle (its
    # affine map extrapolated by < 0.7 px)
    assert diff.mean() < 0.5
    assert np.percentile(diff, 99.9) < 3.0
    assert diff.max() < 12.0
    # and the deformation is not trivial: the input differs from the output by much more
    assert np.abs(img.astype(float) - ref)[inside].mean() > 5 * diff.mean()


def test_outside_zero_and_feather(rng):
    img = smooth_image(rng)
    pts, _ = grid_mesh(rng)
    tri = triangulate(pts)
    dst = pts + rng.normal(0, 1.0, pts.shape)
    plain = warp_piecewise_affine(img, pts, dst, tri)
    zero = warp_piecewise_affine(img, pts, dst, tri, outside="zero")
    inside = in_mesh(dst, tri, margin=1.0)
    outside = in_mesh(dst, tri, margin=-2.0) == 0
    np.testing.assert_array_equal(zero[inside], plain[inside])
    assert not zero[outside].any()
    feathered = warp_piecewise_affine(img, pts, dst, tri, feather_px=5.0)
    deep = in_mesh(dst, tri, margin=7.0)
    np.testing.assert_array_equal(feathered[deep], plain[deep])
    np.testing.assert_array_equal(feathered[outside], img[outside])
    band = inside & ~deep
    lo = np.minimum(plain[band], img[band]).astype(int)
    hi = np.maximum(plain[band], img[band]).astype(int)
    assert np.all((feathered[band] >= lo - 1) & (feathered[band] <= hi + 1))
    fz = warp_piecewise_affine(img, pts, dst, tri, outside="zero", feather_px=5.0)
    assert not fz[outside].any()
    np.testing.assert_array_equal(fz[deep], plain[deep])


def test_precomputed_raster_and_degenerate_triangle(rng):
    img = smooth_image(rng)
    pts, _ = grid_mesh(rng)
    tri = triangulate(pts)
    dst = pts + rng.normal(0, 1.5, pts.shape)
    raster = rasterize_mesh(dst, tri, img.shape)
    np.testing.assert_array_equal(
        warp_piecewise_affine(img, pts, dst, tri, raster=raster),
        warp_piecewise_affine(img, pts, dst, tri),
    )
    with pytest.raises(RenderError, match="raster was made for other destination points"):
        warp_piecewise_affine(img, pts, pts, tri, raster=raster)
    collapsed = dst.copy()
    a, b, _ = tri[0]
    collapsed[b] = collapsed[a]  # triangle 0 (and its neighbours through b) degenerate
    out = warp_piecewise_affine(img, pts, collapsed, tri)
    assert out.dtype == np.uint8 and out.shape == img.shape


def test_warp_rejects_bad_input(rng):
    img = smooth_image(rng)
    pts, _ = grid_mesh(rng)
    tri = triangulate(pts)
    with pytest.raises(RenderError, match="must correspond one to one"):
        warp_piecewise_affine(img, pts, pts[:-1], tri)
    with pytest.raises(RenderError, match='outside must be "source" or "zero"'):
        warp_piecewise_affine(img, pts, pts, tri, outside="mirror")
    with pytest.raises(RenderError, match="triangles index vertices"):
        warp_piecewise_affine(img, pts, pts, tri + 100)
    bad = pts.copy()
    bad[3, 0] = np.nan
    with pytest.raises(RenderError, match=r"dst_points of shape \(\d+, 2\) contains NaN/Inf"):
        warp_piecewise_affine(img, pts, bad, tri)
    with pytest.raises(RenderError, match="image must have shape"):
        warp_piecewise_affine(img[None], pts, pts, tri)
    with pytest.raises(RenderError, match="feather_px"):
        warp_piecewise_affine(img, pts, pts, tri, feather_px=-1)


# ---------------------------------------------------------------------------------------
# triangulate
# ---------------------------------------------------------------------------------------
def test_triangulate_drops_border_sliver():
    # a shallow dent in the bottom border: Delaunay spans it with a 3.4 degree sliver (0, 1, 4)
    pts = np.array([[0, 0], [100, 0], [100, 100], [0, 100], [50, 3], [50, 60]], dtype=float)
    full = Delaunay(pts).simplices
    sliver = {0, 1, 4}
    assert any(set(t) == sliver for t in full.tolist())
    tri = triangulate(pts, min_angle_deg=10.0)
    sets = [set(t) for t in tri.tolist()]
    assert sliver not in sets
    assert len(tri) == len(full) - 1
    # the rest covers the square minus the dent (area 100 * 3 / 2), without holes
    v = pts[tri]
    e1, e2 = v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum()
    assert area == pytest.approx(100.0 * 100.0 - 150.0)
    assert len(triangulate(pts, min_angle_deg=0.0)) == len(full)


def test_triangulate_keeps_interior_and_rejects_degenerate(rng):
    pts, _ = grid_mesh(rng, jitter=2.0)
    tri = triangulate(pts)
    assert set(np.unique(tri)) == set(range(len(pts)))  # every vertex used
    with pytest.raises(RenderError, match="collinear"):
        triangulate(np.c_[np.arange(5.0), 2 * np.arange(5.0)])
    with pytest.raises(RenderError, match="at least 3 points"):
        triangulate(np.zeros((2, 2)))


# ---------------------------------------------------------------------------------------
# TextureRenderer
# ---------------------------------------------------------------------------------------
def training_set(rng, n=6):
    base = smooth_image(rng)
    pts, border = grid_mesh(rng)
    tri = triangulate(pts)
    moves = np.where(border[None, :, None], 0.0, rng.normal(0, 2.0, (n, *pts.shape)))
    shapes = pts[None] + moves
    frames = np.stack([warp_piecewise_affine(base, pts, s, tri) for s in shapes])
    return base, pts, tri, shapes, frames


def test_render_training_shape_returns_training_frame(rng):
    _, _, _, shapes, frames = training_set(rng)
    lossless = TextureRenderer(jpeg_quality=None).fit(shapes, frames)
    for k in range(len(shapes)):
        assert lossless.nearest(shapes[k]) == k
        np.testing.assert_array_equal(lossless.render(shapes[k]), frames[k])
    # JPEG: the identity warp returns the decoded texture exactly, which for a smooth
    # (face-like) frame is within JPEG error of the training frame
    smooth = np.stack([cv2.GaussianBlur(f, (0, 0), 3.0) for f in frames])
    jpeg = TextureRenderer(jpeg_quality=90).fit(shapes, smooth)
    out = jpeg.render(shapes[2])
    assert out.shape == frames[2].shape and out.dtype == np.uint8
    np.testing.assert_array_equal(out, jpeg.texture(2))
    assert np.abs(out.astype(float) - smooth[2]).mean() < 1.5
    assert all(t.ndim == 1 and t.dtype == np.uint8 for t in jpeg.textures_)
    assert sum(t.nbytes for t in jpeg.textures_) < frames.nbytes / 3


def test_render_new_shape_approximates_direct_warp(rng):
    base, pts, tri, shapes, frames = training_set(rng)
    r = TextureRenderer(triangles=tri, feather_px=3.0, jpeg_quality=None).fit(shapes, frames)
    target = shapes[4] + rng.normal(0, 0.7, shapes[4].shape)
    out = r.render(target)
    direct = warp_piecewise_affine(base, pts, target, tri)
    inside = in_mesh(target, tri, margin=5.0)
    assert np.abs(out.astype(float) - direct)[inside].mean() < 2.0
    many = list(r.render_many(np.stack([shapes[1], target])))
    assert len(many) == 2
    np.testing.assert_array_equal(many[0], frames[1])
    np.testing.assert_array_equal(many[1], out)


def test_nearest_small_case():
    shapes = np.array(
        [
            [[0, 0], [10, 0], [0, 10]],
            [[1, 1], [11, 1], [1, 11]],
            [[5, 5], [15, 5], [5, 15]],
        ],
        dtype=float,
    )
    frames = np.zeros((3, 20, 20, 3), dtype=np.uint8)
    r = TextureRenderer(jpeg_quality=None).fit(shapes, frames)
    assert r.nearest(shapes[0] + 0.4) == 0  # distance 0.98 vs 1.47 to shape 1
    assert r.nearest(shapes[0] + 0.6) == 1
    assert r.nearest(shapes[0] + 3.5) == 2  # 3.5 from shape 1 (2.5) vs shape 2 (1.5)
    assert r.nearest(shapes[0] + 2.9) == 1


def test_fit_from_encoded_textures_round_trips(rng):
    _, _, _, shapes, frames = training_set(rng, n=3)
    r = TextureRenderer(jpeg_quality=None).fit(shapes, frames)
    again = TextureRenderer(jpeg_quality=None).fit(shapes, r.textures_)
    np.testing.assert_array_equal(again.render(shapes[1]), frames[1])
    assert again.frame_shape_ == frames.shape[1:]
    gray = TextureRenderer(jpeg_quality=None).fit(shapes, frames[..., 0])
    np.testing.assert_array_equal(gray.render(shapes[0]), frames[0, :, :, 0])


def test_renderer_errors(rng):
    _, _, _, shapes, frames = training_set(rng, n=3)
    with pytest.raises(NotFittedError, match="not fitted yet"):
        TextureRenderer().render(shapes[0])
    with pytest.raises(RenderError, match="got 3 shapes but 2 frames"):
        TextureRenderer().fit(shapes, frames[:2])
    with pytest.raises(RenderError, match="jpeg_quality"):
        TextureRenderer(jpeg_quality=0).fit(shapes, frames)
    with pytest.raises(RenderError, match="not JPEG/PNG bytes"):
        TextureRenderer().fit(shapes, [np.zeros(10, np.uint8)] * 3)
    r = TextureRenderer().fit(shapes, frames)
    with pytest.raises(RenderError, match="has 5 points but the mesh has"):
        r.render(shapes[0][:5])


def test_renderer_survives_a_model_file(rng, tmp_path):
    from facedyn.io.modelfile import FacedynModel, load_model, save_model

    _, _, _, shapes, frames = training_set(rng, n=3)
    r = TextureRenderer(feather_px=2.0, jpeg_quality=85).fit(shapes, frames)
    path = tmp_path / "model.npz"
    save_model(path, FacedynModel(components={"renderer": r}))
    back = load_model(path).components["renderer"]
    assert isinstance(back, TextureRenderer)
    assert back.get_params() == r.get_params()
    query = shapes[1] + 0.3
    assert back.nearest(query) == r.nearest(query) == 1
    np.testing.assert_array_equal(back.render(query), r.render(query))


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32])
@pytest.mark.parametrize("gray", [False, True])
def test_feathered_identity_is_exact_for_every_dtype(rng, dtype, gray):
    img = smooth_image(rng).astype(dtype) * (dtype(200) if dtype == np.uint16 else dtype(1))
    if gray:
        img = np.ascontiguousarray(img[:, :, 1])
    pts, _ = grid_mesh(rng)
    tri = triangulate(pts)
    out = warp_piecewise_affine(img, pts, pts, tri, feather_px=3.0)
    assert out.dtype == img.dtype and out.shape == img.shape
    if dtype == np.float32:  # a * v + (1 - a) * v is v up to float rounding
        np.testing.assert_allclose(out, img, rtol=1e-6, atol=0)
    else:
        np.testing.assert_array_equal(out, img)
    shifted = warp_piecewise_affine(img, pts, pts + np.array([2.0, 1.0]), tri, feather_px=3.0)
    inside = in_mesh(pts + np.array([2.0, 1.0]), tri, margin=5.0)
    ys, xs = np.nonzero(inside)
    np.testing.assert_array_equal(shifted[ys, xs], img[ys - 1, xs - 2])


def test_render_many_reports_progress(rng):
    import io

    from facedyn._progress import configure_logging

    _, _, _, shapes, frames = training_set(rng, n=3)
    r = TextureRenderer(jpeg_quality=None).fit(shapes, frames)
    log = io.StringIO()
    configure_logging(0, stream=log)  # not a terminal: no bar, one line when done
    try:
        out = list(r.render_many(shapes, progress=True))
    finally:
        configure_logging(0)
    assert len(out) == 3
    for k in range(3):
        np.testing.assert_array_equal(out[k], frames[k])
    assert "render: 3/3 frame(s)" in log.getvalue()
    with pytest.raises(RenderError, match="shapes must have shape"):
        list(r.render_many(shapes[:, :5]))
