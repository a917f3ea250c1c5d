"""Synthetic talking-face clip with ground truth (the default input of every stage).

:func:`make_demo` writes three files into a folder:

``demo.mp4``
    H.264 + AAC video, ``size`` pixels (default 640x480), ``fps`` (default 60) frames/s.
``demo.wav``
    The exact sound track, mono 16-bit PCM at 44.1 kHz.
``truth.npz``
    Everything that generated the motion. Keys (``T`` frames, ``K`` mesh vertices, ``M``
    triangles, ``p`` outputs, ``m`` inputs, ``n_d``/``n_s`` state orders):

    ``vertices`` (T, K, 2) float64
        Mesh vertex positions ``(x, y)`` px per frame; ``vertices[0] == rest``.
    ``rest`` (K, 2) float64
        Vertex positions in frame 0 (the undeformed photograph).
    ``triangles`` (M, 3) int64
        Delaunay triangles over ``rest``, counter-clockwise in image coordinates.
    ``border`` (K,) bool
        Vertices on the mesh boundary; they never move, so the warp is continuous with
        the static rest of the picture.
    ``basis`` (p, K, 2) float64
        Displacement basis: vertex displacement at frame t is ``sum_i s_i(t) basis[i]``.
    ``components`` (p,) str
        Name of each basis element (``mouth_open``, ``jaw_drop`` ...).
    ``A_d B_d C_d D_d`` (n_d, n_d), (n_d, m), (p, n_d), (p, m)
        Deterministic (speech-driven) subsystem of eq. (3).
    ``A_s K_s C_s`` (n_s, n_s), (n_s, p), (p, n_s)
        Stochastic subsystem of eq. (3) in innovation form.
    ``D`` (p, p)
        Mixing of the independent sources, ``e(t) = D v(t)``.
    ``u`` (T, m)
        Driving signal (frame loudness and two band energies of the audio, in [0, 1]).
    ``v`` (T, p)
        Independent unit-variance Laplace sources (``v[0] = 0``, see Notes of make_demo).
    ``e`` (T, p)
        Innovations ``D v``.
    ``y_d``, ``y_s``, ``y`` (T, p)
        Deterministic part, stochastic part and output ``y = y_d + y_s`` of eq. (3).
    ``shape_coef`` (T, p)
        Soft-limited outputs that actually move the mesh (equal to ``y`` up to a few %
        at the extremes; see ``limits``).
    ``guarded`` (T,) bool
        Frames whose coefficients were scaled back (towards 0) so that no triangle shrinks
        below 15 % of its rest area (rare; none for most seeds).
    ``limits`` (p, 2)
        ``(lower, upper)`` soft limits of each coefficient in px.
    ``face_box`` (4,) int
        Haar-cascade face box ``(x, y, w, h)`` on frame 0.
    ``fps``, ``seed``, ``audio_rate``, ``size`` (W, H), ``variance_ratio``, ``min_area_ratio``
        Scalars: frame rate, seed, sample rate of ``demo.wav``, frame size, the ratio
        ``sum var(y_s) / sum var(y_d)``, and the smallest triangle area over all frames
        divided by its rest area (> 0: no triangle flips).

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, eq. (3) and section 5.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from dataclasses import dataclass, fields
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import ndimage, signal
from scipy.spatial import Delaunay

from facedyn._atomic import atomic_path
from facedyn._params import check_params, param
from facedyn._progress import Progress
from facedyn._validation import as_array, positive
from facedyn.data._speech import synthesize_speech
from facedyn.errors import DemoError, PointOutsideMeshError
from facedyn.identify._subspace import simulate
from facedyn.render.warp import barycentric, warp_piecewise_affine

__all__ = ["DemoClip", "DemoParams", "DemoTruth", "load_truth", "make_demo", "project_points"]

CANON = (640, 480)  # (W, H) of the canonical frame the face is laid out in
AUDIO_RATE = 44100
COMPONENTS = (
    "mouth_open",
    "jaw_drop",
    "lip_stretch",
    "lip_round",
    "asym_open",
    "asym_stretch",
    "upper_lip_raise",
    "lip_press",
)
#: Soft limits (lower, upper) of each coefficient in px.
LIMITS = np.array(
    [[-5, 18], [-2, 8], [-5, 6], [-4, 5], [-3, 3], [-3, 3], [-3, 3], [-3, 3]], dtype=float
)
#: Peak (99.5th percentile of |y_d|) of each deterministic output in px.
PEAKS = np.array([14.0, 6.0, 4.0, 3.0, 1.5, 1.5, 2.0, 2.0])
MIN_AREA_RATIO = 0.15  # frames whose mesh would shrink a triangle further are scaled back
STOCHASTIC_RATIO = 0.12  # var(y_s) / var(y_d), per component
DYNAMIC_DB = 40.0  # loudness range (dB below the peak) the articulation features span
_CASCADE = "haarcascade_frontalface_default.xml"

# mouth geometry in the canonical frame: corners and lip curves as functions of s in [0, 1]
_XL, _YL, _XR, _YR = 275.0, 274.0, 361.0, 277.0


def _lip_curves(s: np.ndarray) -> dict[str, np.ndarray]:
    """Lip curves ``y(s)`` across the mouth (s = 0 left corner, 1 right corner)."""
    yc = _YL + (_YR - _YL) * s
    bump = np.sin(np.pi * np.clip(s, 0.0, 1.0))
    yu = yc + 3.0 * bump
    yl = yc + 19.0 * bump**0.8
    return {
        "x": _XL + (_XR - _XL) * s,
        "upper_outer": yc - 6.0 * bump**0.6,
        "upper_inner": yu,
        "teeth": yu + 0.4 * (yl - yu),
        "lower_inner": yl,
        "lower_outer": yl + 12.0 * bump**0.6,
        "bump": bump,
    }


@dataclass(frozen=True)
class DemoParams:
    """The config's ``demo:`` section: the clip that rule demo_clip writes to ``data/demo/``.

    The workflow makes it with ``facedyn demo-clip``, whose options are these fields;
    :func:`make_demo` takes the same two (any duration of one frame or more) and more.

    Parameters
    ----------
    seed : int, default 0
        Seed of the clip: picture texture, speech and motion.
    seconds : float, default 10.0
        Duration of the clip in seconds (at 60 fps).
    """

    seed: int = param(0, ge=0)
    seconds: float = param(10.0, ge=1, le=600)

    def __post_init__(self) -> None:
        check_params(self, "demo")


@dataclass(frozen=True)
class DemoClip:
    """Paths written by :func:`make_demo`.

    Attributes
    ----------
    video : Path
        ``demo.mp4`` (H.264 + AAC).
    wav : Path
        ``demo.wav`` (the exact audio).
    truth : Path
        ``truth.npz`` (see the module docstring for its keys).
    """

    video: Path
    wav: Path
    truth: Path


@dataclass(frozen=True)
class DemoTruth:
    """Ground truth of a demo clip (the arrays of ``truth.npz``; see the module docstring)."""

    vertices: NDArray[np.float64]
    rest: NDArray[np.float64]
    triangles: NDArray[np.int64]
    border: NDArray[np.bool_]
    basis: NDArray[np.float64]
    components: NDArray[np.str_]
    A_d: NDArray[np.float64]
    B_d: NDArray[np.float64]
    C_d: NDArray[np.float64]
    D_d: NDArray[np.float64]
    A_s: NDArray[np.float64]
    K_s: NDArray[np.float64]
    C_s: NDArray[np.float64]
    D: NDArray[np.float64]
    u: NDArray[np.float64]
    v: NDArray[np.float64]
    e: NDArray[np.float64]
    y_d: NDArray[np.float64]
    y_s: NDArray[np.float64]
    y: NDArray[np.float64]
    shape_coef: NDArray[np.float64]
    guarded: NDArray[np.bool_]
    limits: NDArray[np.float64]
    face_box: NDArray[np.int64]
    size: NDArray[np.int64]
    fps: float
    seed: int
    audio_rate: int
    variance_ratio: float
    min_area_ratio: float

    @property
    def n_frames(self) -> int:
        """Number of frames ``T``."""
        return int(self.vertices.shape[0])


_SCALARS = {
    "fps": float,
    "seed": int,
    "audio_rate": int,
    "variance_ratio": float,
    "min_area_ratio": float,
}


# --------------------------------------------------------------------------------------
# picture
# --------------------------------------------------------------------------------------
def _face_image(rng: np.random.Generator) -> np.ndarray:
    """The astronaut portrait, upscaled 2.1x and cropped to 640x480, with trackable texture.

    Adds skin micro-texture (band-pass noise and a jittered lattice of freckles), a dark mouth
    cavity under the upper teeth (it grows, hence darkens the mouth, as the lower lip drops),
    lip striations, darker nostrils and a mentolabial crease.
    """
    from skimage import data

    im = data.astronaut()
    big = cv2.resize(im, None, fx=2.1, fy=2.1, interpolation=cv2.INTER_CUBIC)
    img = big[18:498, 151:791].astype(np.float64)
    H, W = img.shape[:2]
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float64)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    skin = (r > 95) & (r > g + 10) & (g > b) & (r - b > 25)
    ell = ((xx - 318) / 118) ** 2 + ((yy - 292) / 92) ** 2 < 1
    skin_m = ndimage.gaussian_filter((skin & ell).astype(float), 2.0)
    n = rng.standard_normal((H, W))
    pores = ndimage.gaussian_filter(n, 0.8) - ndimage.gaussian_filter(n, 2.5)
    pores /= pores.std()
    lum = 1.0 + 0.04 * pores * skin_m
    # freckles on a jittered hexagonal lattice (8 px apart: one Shi-Tomasi corner each)
    gy, gx = np.mgrid[200:390:6.93, 198:440:8.0]
    gx = gx + 4.0 * (np.arange(gx.shape[0])[:, None] % 2)
    fx = (gx + rng.uniform(-1.0, 1.0, gx.shape)).ravel()
    fy = (gy + rng.uniform(-1.0, 1.0, gy.shape)).ravel()
    rad = rng.uniform(0.9, 1.8, fx.size)
    dep = rng.uniform(0.12, 0.26, fx.size)
    fr = np.zeros((H, W))
    for x0, y0, r0, d0 in zip(fx, fy, rad, dep, strict=True):
        sl = (slice(int(y0) - 4, int(y0) + 5), slice(int(x0) - 4, int(x0) + 5))
        blob = d0 * np.exp(-((xx[sl] - x0) ** 2 + (yy[sl] - y0) ** 2) / (2 * r0**2))
        fr[sl] = np.maximum(fr[sl], blob)
    lum *= 1.0 - fr * skin_m
    img *= lum[..., None]
    # mouth cavity below the upper teeth
    s = (xx - _XL) / (_XR - _XL)
    inside = (s >= 0) & (s <= 1)
    c = _lip_curves(s)
    cav = inside & (yy > c["teeth"]) & (yy < c["lower_inner"])
    depth = np.clip((yy - c["teeth"]) / np.maximum(c["lower_inner"] - c["teeth"], 1e-3), 0, 1)
    depth = np.sin(np.pi * depth) * c["bump"]
    dark = np.stack([90 - 65 * depth, 30 - 22 * depth, 35 - 25 * depth], -1)
    a = ndimage.gaussian_filter(cav.astype(float), 1.2)[..., None]
    img = img * (1 - a) + dark * a
    # lips
    up = (yy >= c["upper_outer"]) & (yy <= c["upper_inner"])
    lo = (yy >= c["lower_inner"]) & (yy <= c["lower_outer"])
    lm = ndimage.gaussian_filter((inside & (up | lo)).astype(float), 1.0)
    wobble = 6.0 * ndimage.gaussian_filter(rng.standard_normal((H, W)), 3.0)
    dashes = ndimage.gaussian_filter(rng.standard_normal((H, W)), 1.5) > 0
    stri = np.cos(2 * np.pi * xx / 4.1 + wobble) * (0.5 + dashes)
    img *= (1.0 - lm * (0.07 * stri + 0.06 * pores))[..., None]
    img[..., 1:] *= (1 - 0.15 * lm)[..., None]
    for x0, y0 in ((302.0, 256.0), (329.0, 256.0)):  # nostrils
        blob = np.exp(-(((xx - x0) / 4.5) ** 2 + ((yy - y0) / 2.6) ** 2))
        img *= (1 - 0.55 * blob)[..., None]
    crease = np.exp(-(((yy - 318) / 2.5) ** 2) - ((xx - 318) / 22) ** 2)
    img *= (1 - 0.18 * crease)[..., None]
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _detect_face(image: np.ndarray) -> NDArray[np.int64]:
    """Largest Haar-cascade frontal face ``(x, y, w, h)`` in ``image`` (RGB)."""
    cascade = cv2.CascadeClassifier(cv2.data.haarcascades + _CASCADE)
    boxes = cascade.detectMultiScale(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY))
    if len(boxes) == 0:
        raise DemoError(
            "The Haar cascade found no face on frame 0 of the demo clip; the requested size is "
            "probably too small. Use size >= (320, 240)."
        )
    return np.asarray(max(boxes, key=lambda bx: bx[2] * bx[3]), dtype=np.int64)


# --------------------------------------------------------------------------------------
# mesh and displacement basis
# --------------------------------------------------------------------------------------
def _mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Rest vertices (K, 2), triangles (M, 3), border mask (K,), and vertex groups."""
    groups: dict[str, list[int]] = {}
    pts: list[tuple[float, float]] = []

    def add(name: str, xy: list[tuple[float, float]]) -> None:
        groups[name] = list(range(len(pts), len(pts) + len(xy)))
        pts.extend(xy)

    ang = np.linspace(0, 2 * np.pi, 18, endpoint=False)
    add("border", [(318 + 118 * np.cos(a), 292 + 92 * np.sin(a)) for a in ang])
    add("corners", [(_XL, _YL), (_XR, _YR)])
    s = np.array([0.22, 0.5, 0.78])
    c = _lip_curves(s)
    for name in ("upper_outer", "upper_inner", "teeth", "lower_inner", "lower_outer"):
        add(name, list(zip(c["x"], c[name], strict=True)))
    add("chin", [(292.0, 327.0), (318.0, 331.0), (344.0, 329.0)])
    add("chin_low", [(288.0, 347.0), (318.0, 354.0), (348.0, 349.0)])
    add("cheek_up", [(252.0, 272.0), (384.0, 276.0)])
    add("cheek_low", [(260.0, 314.0), (376.0, 318.0)])
    add("nose", [(298.0, 257.0), (318.0, 255.0), (338.0, 258.0)])
    rest = np.asarray(pts, dtype=np.float64)
    tri = Delaunay(rest).simplices.astype(np.int64)
    tri = _ccw(rest, tri)
    border = np.zeros(len(rest), dtype=bool)
    border[groups["border"]] = True
    return rest, tri, border, {k: np.asarray(v) for k, v in groups.items()}


def _ccw(points: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Reorder triangles so that their signed area (x right, y down) is positive."""
    a = _signed_areas(points[None], tri)[0]
    tri = tri.copy()
    tri[a < 0] = tri[a < 0][:, [0, 2, 1]]
    return tri


def _signed_areas(vertices: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Signed triangle areas, shape (T, M), for vertices of shape (T, K, 2)."""
    p0, p1, p2 = (vertices[:, tri[:, k]] for k in range(3))
    d1, d2 = p1 - p0, p2 - p0
    return 0.5 * (d1[..., 0] * d2[..., 1] - d1[..., 1] * d2[..., 0])


def _basis(rest: np.ndarray, groups: dict[str, np.ndarray]) -> np.ndarray:
    """Displacement basis (p, K, 2) in px per unit coefficient; zero on the border."""
    K = len(rest)
    B = np.zeros((len(COMPONENTS), K, 2))
    xc, hw = 0.5 * (_XL + _XR), 0.5 * (_XR - _XL)
    side = np.clip((rest[:, 0] - xc) / hw, -1.5, 1.5)  # -1 left corner, +1 right corner
    g = groups
    w_mid = np.sin(np.pi * np.array([0.22, 0.5, 0.78])) ** 0.5

    def put(i: int, name: str, dx: ArrayLike = 0.0, dy: ArrayLike = 0.0) -> None:
        B[i, g[name], 0] += dx
        B[i, g[name], 1] += dy

    # 0 mouth open: the lower lip drops, the cavity opens, the upper lip lifts slightly
    put(0, "lower_inner", dy=1.0 * w_mid)
    put(0, "lower_outer", dy=0.92 * w_mid)
    put(0, "teeth", dy=0.12 * w_mid)
    put(0, "upper_inner", dy=-0.10 * w_mid)
    put(0, "upper_outer", dy=-0.06 * w_mid)
    put(0, "corners", dx=-0.08 * side[g["corners"]], dy=0.25)
    put(0, "chin", dy=0.55)
    put(0, "chin_low", dy=0.4)
    put(0, "cheek_low", dy=0.12)
    # 1 jaw drop
    put(1, "chin", dy=1.0)
    put(1, "chin_low", dy=0.85)
    put(1, "lower_outer", dy=0.7)
    put(1, "lower_inner", dy=0.6)
    put(1, "corners", dy=0.25)
    put(1, "cheek_low", dx=-0.15 * side[g["cheek_low"]], dy=0.4)
    # 2 lip stretch (smile): corners out and up, lips thinner
    for name in ("upper_outer", "upper_inner", "teeth", "lower_inner", "lower_outer"):
        put(2, name, dx=0.55 * side[g[name]])
    put(2, "corners", dx=1.0 * side[g["corners"]], dy=-0.3)
    put(2, "upper_outer", dy=0.15)
    put(2, "lower_outer", dy=-0.15)
    put(2, "cheek_up", dx=0.3 * side[g["cheek_up"]] / 1.5, dy=-0.2)
    # 3 lip round: corners in, lips thicker
    for name in ("upper_outer", "upper_inner", "teeth", "lower_inner", "lower_outer"):
        put(3, name, dx=-0.45 * side[g[name]])
    put(3, "corners", dx=-1.0 * side[g["corners"]])
    put(3, "upper_outer", dy=-0.35)
    put(3, "lower_outer", dy=0.35)
    # 4 asymmetric opening (one side opens more), 5 one-sided stretch (smirk)
    B[4] = B[0] * side[:, None] * (~np.isin(np.arange(K), g["border"]))[:, None]
    put(5, "corners", dx=np.array([0.0, 1.0]), dy=np.array([0.0, -0.6]))
    for name in ("upper_inner", "teeth", "lower_inner"):
        put(5, name, dx=0.35 * np.clip(side[g[name]], 0, None))
    # 6 upper lip raise
    put(6, "upper_outer", dy=-1.0)
    put(6, "upper_inner", dy=-0.9)
    put(6, "teeth", dy=-0.6)
    put(6, "corners", dy=-0.3)
    put(6, "nose", dy=-0.4)
    # 7 lip press: lower lip tucks up
    put(7, "lower_inner", dy=-0.7 * w_mid)
    put(7, "lower_outer", dy=-0.4)
    put(7, "chin", dy=-0.2)
    B[:, g["border"]] = 0.0
    return B


def _soft_limit(y: np.ndarray, limits: np.ndarray, knee: float = 0.7) -> np.ndarray:
    """Identity for ``|y| <= knee L``, then a tanh roll-off to the limit ``L`` (C^1).

    ``L`` is the upper limit for ``y > 0`` and minus the lower limit for ``y < 0``.
    """
    L = np.where(y >= 0, limits[:, 1], -limits[:, 0])
    a, r = np.abs(y), (1.0 - knee) * L
    rolled = knee * L + r * np.tanh((a - knee * L) / r)
    return np.sign(y) * np.where(a <= knee * L, a, rolled)


def _guard_flips(
    coef: np.ndarray, rest: np.ndarray, basis: np.ndarray, tri: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Scale back the coefficients of frames where a triangle would shrink below MIN_AREA_RATIO.

    Returns the coefficients and a (T,) mask of the frames that were scaled (bisection on
    the scale factor; area ratios are continuous in it and equal 1 at scale 0).
    """
    area0 = _signed_areas(rest[None], tri)[0]

    def worst(c: np.ndarray) -> np.ndarray:
        v = rest[None] + np.einsum("tp,pkd->tkd", c, basis)
        return (_signed_areas(v, tri) / area0).min(axis=1)

    coef = coef.copy()
    guarded = worst(coef) < MIN_AREA_RATIO
    for t in np.flatnonzero(guarded):
        lo, hi = 0.0, 1.0
        for _ in range(30):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if worst(mid * coef[t : t + 1])[0] >= MIN_AREA_RATIO else (lo, mid)
        coef[t] *= lo
    return coef, guarded


# --------------------------------------------------------------------------------------
# the system of eq. (3)
# --------------------------------------------------------------------------------------
def _articulation(samples: np.ndarray, rate: int, fps: float, n_frames: int) -> np.ndarray:
    """Per-frame loudness and band energies (T, 3): decibels below the peak, mapped to [0, 1]."""
    x = samples.astype(np.float64)
    bands = [
        x,
        signal.sosfiltfilt(signal.butter(4, [200, 1000], "bandpass", fs=rate, output="sos"), x),
        signal.sosfiltfilt(signal.butter(4, [2000, 6000], "bandpass", fs=rate, output="sos"), x),
    ]
    hop = rate / fps
    win = np.hanning(2 * round(hop) + 1)
    win /= win.sum()
    centers = np.round((np.arange(n_frames) + 0.5) * hop).astype(int)
    u = np.empty((n_frames, len(bands)))
    for k, band in enumerate(bands):
        power = np.convolve(band**2, win, mode="same")
        u[:, k] = power[np.clip(centers, 0, len(x) - 1)]
    # Loudness in decibels over a DYNAMIC_DB range below each band's peak, in [0, 1]: the
    # mouth follows perceived (logarithmic) loudness, and silence (below the range) is 0.
    db = 10.0 * np.log10(np.maximum(u, 1e-20) / np.maximum(u.max(axis=0), 1e-20))
    return np.clip(1.0 + db / DYNAMIC_DB, 0.0, 1.0)


def _rotate(rng: np.random.Generator, A: np.ndarray) -> np.ndarray:
    """Random well-conditioned similarity transform of ``A`` (eigenvalues unchanged)."""
    n = A.shape[0]
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    T = Q * rng.uniform(0.7, 1.4, n)
    return T @ A @ np.linalg.inv(T)


def _rot2(r: float, theta: float) -> np.ndarray:
    return r * np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])


def _system(rng: np.random.Generator, u: np.ndarray, fps: float) -> dict[str, np.ndarray]:
    """Draw the matrices of eq. (3), scale them to the target amplitudes and simulate."""
    p, m = len(COMPONENTS), u.shape[1]
    syll = 2 * np.pi * 4.5 / fps  # resonance at the syllable rate
    A_d = np.zeros((4, 4))
    A_d[:2, :2] = _rot2(float(rng.uniform(0.86, 0.9)), syll)
    A_d[2, 2], A_d[3, 3] = rng.uniform(0.75, 0.85), rng.uniform(0.5, 0.65)
    A_d = _rotate(rng, A_d)
    A_s = np.zeros((3, 3))
    A_s[0, 0] = rng.uniform(0.88, 0.93)
    A_s[1:, 1:] = _rot2(float(rng.uniform(0.8, 0.87)), float(rng.uniform(0.2, 0.4)))
    A_s = _rotate(rng, A_s)
    B_d = rng.standard_normal((4, m))
    C_d = rng.standard_normal((p, 4))
    D_d = 0.3 * rng.standard_normal((p, m))
    # mouth opening and jaw follow loudness and F1-band energy with positive DC gain
    # (direct term dominant; the state term adds lag and the syllable-rate resonance)
    X = simulate(A_d, B_d, np.eye(4), np.zeros((4, m)), u, np.zeros(4))  # states (T, n_d)
    for i, g in ((0, [1.0, 0.6, -0.1]), (1, [0.6, 0.5, -0.1])):
        D_d[i] = np.array(g)
        direct = u @ D_d[i]
        c = X.T @ (direct - direct.mean())  # state direction best aligned with the direct term
        lag = X @ c
        if np.std(lag) > 0 and np.std(direct) > 0:
            C_d[i] = 0.35 * np.std(direct) / np.std(lag) * c
        else:
            C_d[i] = 0.1 * c / max(np.linalg.norm(c), 1e-12)
    y_d = simulate(A_d, B_d, C_d, D_d, u, np.zeros(4))
    scale = PEAKS / np.maximum(np.percentile(np.abs(y_d), 99.5, axis=0), 1e-9)
    C_d *= scale[:, None]
    D_d *= scale[:, None]
    y_d = simulate(A_d, B_d, C_d, D_d, u, np.zeros(4))

    T = u.shape[0]
    v = rng.laplace(0.0, 1.0 / np.sqrt(2.0), (T, p))  # unit variance, independent
    v[0] = 0.0
    Dmix = np.eye(p) + 0.5 * rng.standard_normal((p, p)) / np.sqrt(p)
    K_s = 0.4 * rng.standard_normal((3, p)) / np.sqrt(p)
    C_s = rng.standard_normal((p, 3))
    e = v @ Dmix.T
    y_s = simulate(A_s, K_s, C_s, np.eye(p), e, np.zeros(3))
    var_d = y_d.var(axis=0) if T > 1 else PEAKS**2
    var_s = y_s.var(axis=0) if T > 1 else np.ones(p)
    # reference variances from the targets keep the scaling defined for silent clips
    ref = np.maximum(var_d, (0.25 * PEAKS) ** 2)
    S = np.sqrt(STOCHASTIC_RATIO * ref / np.maximum(var_s, 1e-12))
    C_s, Dmix, K_s = S[:, None] * C_s, S[:, None] * Dmix, K_s / S[None, :]
    e = v @ Dmix.T
    y_s = simulate(A_s, K_s, C_s, np.eye(p), e, np.zeros(3))
    return dict(
        A_d=A_d,
        B_d=B_d,
        C_d=C_d,
        D_d=D_d,
        A_s=A_s,
        K_s=K_s,
        C_s=C_s,
        D=Dmix,
        v=v,
        e=e,
        y_d=y_d,
        y_s=y_s,
        y=y_d + y_s,
    )


# --------------------------------------------------------------------------------------
# public API
# --------------------------------------------------------------------------------------
def _progress_fn(progress: bool | Callable[[int, int], None], n_frames: int):
    """A callable ``f(i, n)`` and the bar it drives (None for a caller's own callable)."""
    if callable(progress):
        return progress, None
    bar = Progress(n_frames, "demo-clip", unit="frame", enabled=bool(progress))
    return (lambda i, n: bar.update()), bar


def make_demo(
    out_dir: str | os.PathLike[str],
    seed: int = DemoParams.seed,
    seconds: float = DemoParams.seconds,
    fps: float = 60.0,
    size: tuple[int, int] = (640, 480),
    progress: bool | Callable[[int, int], None] = False,
) -> DemoClip:
    """Write a synthetic talking-face clip with its ground truth.

    Parameters
    ----------
    out_dir : str or path-like
        Folder for ``demo.mp4``, ``demo.wav`` and ``truth.npz`` (created if missing).
    seed : int, default ``DemoParams.seed``
        Seed of every random choice; the same seed gives identical arrays and wav bytes.
    seconds : float, default ``DemoParams.seconds``
        Duration; ``T = round(seconds * fps)`` frames.
    fps : float, default 60.0
        Frame rate.
    size : (int, int), default (640, 480)
        Frame ``(width, height)``, both even. The face is laid out in a 640x480 frame and
        resized (other aspect ratios stretch it).
    progress : bool or callable, default False
        ``True`` shows a progress bar (:mod:`facedyn._progress`); a callable is called as
        ``f(i, n_frames)`` after each frame.

    Returns
    -------
    DemoClip
        The three paths.

    Raises
    ------
    DemoError
        Bad ``seconds``/``fps``/``size``, or no face detectable at the requested size.

    Notes
    -----
    The face motion is eq. (3) of the paper,

    ``xi_d(t+1) = A_d xi_d(t) + B_d u(t)``, ``xi_s(t+1) = A_s xi_s(t) + K_s e(t)``,
    ``y(t) = C_d xi_d(t) + C_s xi_s(t) + D_d u(t) + e(t)``, ``e(t) = D v(t)``,

    with ``u`` the loudness and F1-band / high-band energies of the audio at the frame rate,
    ``v`` independent Laplace sources, zero initial states and ``v(0) = 0`` so that frame 0
    is the undeformed photograph (the speech starts after a 0.25 s lead-in, so ``u(0) = 0``).
    The mesh moves by ``basis`` weighted with ``y`` passed through a smooth soft limit.
    Frame ``t`` is frame 0 warped piecewise-affinely (section 5) from ``rest`` to
    ``vertices[t]`` with :func:`facedyn.render.warp.warp_piecewise_affine`; so a frame-0 point
    inside the mesh keeps its barycentric coordinates in its triangle (:func:`project_points`).
    """
    import soundfile as sf

    from facedyn.io.media import Audio, write_video

    W, H = (int(size[0]), int(size[1]))
    if W % 2 or H % 2 or W < 64 or H < 48:
        raise DemoError(f"size must be (width, height), both even and >= (64, 48); got {size}.")
    positive(fps, "fps", error=DemoError)
    n_frames = round(seconds * fps)
    if not np.isfinite(seconds) or n_frames < 1:
        raise DemoError(f"seconds must give at least one frame at {fps} fps, got {seconds!r}.")
    out = Path(out_dir)
    rng = np.random.default_rng(seed)
    rng_img, rng_audio, rng_sys = rng.spawn(3)

    # picture and mesh, laid out at 640x480, then scaled to the requested size
    image = _face_image(rng_img)
    rest, tri, border, groups = _mesh()
    basis = _basis(rest, groups)
    sx, sy = W / CANON[0], H / CANON[1]
    if (W, H) != CANON:
        image = cv2.resize(image, (W, H), interpolation=cv2.INTER_AREA)
        rest = (rest + 0.5) * (sx, sy) - 0.5
        basis = basis * (sx, sy)
    face_box = _detect_face(image)

    # sound and the articulation signal
    speech = synthesize_speech(n_frames / fps, AUDIO_RATE, rng_audio, lead_in=0.25)
    u = _articulation(speech.samples, AUDIO_RATE, fps, n_frames)
    sysd = _system(rng_sys, u, fps)
    coef = _soft_limit(sysd["y"], LIMITS)
    coef, guarded = _guard_flips(coef, rest, basis, tri)
    vertices = rest[None] + np.einsum("tp,pkd->tkd", coef, basis)
    area0 = _signed_areas(rest[None], tri)
    min_ratio = float((_signed_areas(vertices, tri) / area0).min())
    if min_ratio <= 0:  # pragma: no cover - the limits are designed to prevent it
        raise DemoError(f"a mesh triangle flipped (area ratio {min_ratio:.3f}); report a bug.")
    var_d, var_s = sysd["y_d"].var(axis=0).sum(), sysd["y_s"].var(axis=0).sum()
    ratio = float(var_s / var_d) if var_d > 0 else float("inf")

    report, bar = _progress_fn(progress, n_frames)

    def frames() -> Iterator[np.ndarray]:
        yield image
        report(1, n_frames)
        for t in range(1, n_frames):
            yield warp_piecewise_affine(image, rest, vertices[t], tri)
            report(t + 1, n_frames)

    truth = dict(
        vertices=vertices,
        rest=rest,
        triangles=tri,
        border=border,
        basis=basis,
        components=np.array(COMPONENTS),
        u=u,
        shape_coef=coef,
        guarded=guarded,
        limits=LIMITS.copy(),
        face_box=face_box,
        size=np.array([W, H], dtype=np.int64),
        fps=float(fps),
        seed=int(seed),
        audio_rate=AUDIO_RATE,
        variance_ratio=ratio,
        min_area_ratio=min_ratio,
        **sysd,
    )
    clip = DemoClip(video=out / "demo.mp4", wav=out / "demo.wav", truth=out / "truth.npz")
    audio = Audio(speech.samples, AUDIO_RATE)
    # 16-bit PCM, sample k/32768 -> code k exactly (soundfile writes integer samples as given)
    pcm = np.clip(np.round(audio.samples.astype(np.float64) * 32768.0), -32768, 32767)
    with atomic_path(clip.wav) as tmp:
        sf.write(tmp, pcm.astype(np.int16), AUDIO_RATE, subtype="PCM_16", format="WAV")
    with atomic_path(clip.truth) as tmp:
        np.savez_compressed(tmp, **truth)
    try:
        write_video(clip.video, frames(), fps, audio=audio)
    finally:
        if bar is not None:
            bar.close()
    return clip


def load_truth(path: str | os.PathLike[str]) -> DemoTruth:
    """Read ``truth.npz`` written by :func:`make_demo`.

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    DemoTruth

    Raises
    ------
    DemoError
        The file is missing, not an npz, or lacks keys (the message names them).
    """
    p = Path(path)
    if not p.is_file():
        raise DemoError(f"Demo truth file {p} does not exist; run `facedyn demo-clip --out DIR`.")
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise DemoError(f"{p} is not a readable truth.npz ({exc}); regenerate the demo.") from exc
    names = [f.name for f in fields(DemoTruth)]
    missing = [k for k in names if k not in arrays]
    if missing:
        raise DemoError(f"{p} lacks keys {missing}; it was not written by make_demo. Regenerate.")
    kw = {k: (_SCALARS[k](arrays[k]) if k in _SCALARS else arrays[k]) for k in names}
    return DemoTruth(**kw)


def project_points(
    truth: DemoTruth, points0: ArrayLike, outside: str = "raise", tol: float = 1e-6
) -> NDArray[np.float64]:
    """True positions over time of points given in frame 0.

    Parameters
    ----------
    truth : DemoTruth
    points0 : array_like of shape (l, 2)
        Points ``(x, y)`` px in frame 0.
    outside : {"raise", "static", "nan"}, default "raise"
        What to do with points outside the mesh: raise, keep them fixed (which is what the
        rendered video does: pixels outside the mesh never move), or return NaN rows.
    tol : float
        Barycentric tolerance for points on the mesh boundary.

    Returns
    -------
    ndarray of shape (T, l, 2)
        ``out[t, i] = sum_k w_ik vertices[t, tri_i[k]]`` with ``w_i`` the barycentric
        coordinates of ``points0[i]`` in its triangle ``tri_i`` of ``vertices[0]``.

    Raises
    ------
    PointOutsideMeshError
        ``outside="raise"`` and some points lie outside the mesh (the message gives how many
        and the first indices).
    DemoError
        Bad ``points0`` shape or ``outside`` value.
    """
    pts = as_array(points0, "points0", ("l", 2), error=DemoError, empty=True, layout="of (x, y) px")
    if outside not in ("raise", "static", "nan"):
        raise DemoError(f"outside must be 'raise', 'static' or 'nan', got {outside!r}.")
    tri = truth.triangles
    w = barycentric(pts, truth.vertices[0][tri])  # (l, M, 3)
    score = w.min(axis=-1)
    j = np.argmax(score, axis=1)
    inside = score[np.arange(len(pts)), j] >= -tol
    if outside == "raise" and not inside.all():
        bad = np.flatnonzero(~inside)
        raise PointOutsideMeshError(
            f"{bad.size} of {len(pts)} points lie outside the demo mesh (first indices "
            f"{bad[:5].tolist()}); keep points inside the mesh, or pass outside='static' "
            "(they do not move in the video) or outside='nan'."
        )
    wj = w[np.arange(len(pts)), j]  # (l, 3)
    out = np.einsum("lk,tlkd->tld", wj, truth.vertices[:, tri[j]])
    if not inside.all():
        out[:, ~inside] = pts[~inside] if outside == "static" else np.nan
    return out
