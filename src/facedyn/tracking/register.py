"""One point set per speaker: the reference points registered into another frame (a global
similarity, or the landmarks' piecewise-affine map), then refined by Lucas-Kanade.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from facedyn.errors import (
    TrackingError,
)
from facedyn.tracking import _lk, _mesh
from facedyn.tracking.face import _Face
from facedyn.tracking.params import TrackingParams


def _similarity_prior(
    src: NDArray[np.float64], dst: NDArray[np.float64], threshold: float
) -> NDArray[np.float64] | None:
    """Robust similarity src -> dst (RANSAC), None with fewer than 3 pairs."""
    return _lk.similarity(src, dst, threshold=threshold) if src.shape[0] >= 3 else None


def _align_faces(
    ref_gray: NDArray[np.uint8],
    ref_pts: NDArray[np.float32],
    gray: NDArray[np.uint8],
    size: float,
) -> tuple[NDArray[np.float64], float]:
    """Affine map (2, 3) from the reference face region to the same face in ``gray``.

    The region is the box of the reference points with a quarter face of margin. It is found
    in ``gray`` by normalised template matching within 0.4 face of where it was (the whole
    frame when the sizes differ), then refined by ECC (Evangelidis and Psarakis 2008:
    correlation, so robust to a change of light between recordings) with an affine motion,
    at a scale where the face is at most 160 px. Returns the map and the ECC correlation
    (the template score when ECC does not converge).
    """
    h, w = ref_gray.shape
    m = int(0.25 * size)
    x0, y0 = np.maximum(np.floor(ref_pts.min(axis=0)) - m, 0).astype(int)
    x1, y1 = (np.minimum(np.ceil(ref_pts.max(axis=0)) + m, [w - 1, h - 1]) + 1).astype(int)
    tmpl = ref_gray[y0:y1, x0:x1]
    if ref_gray.shape == gray.shape:
        r = int(0.4 * size)
        sx0, sy0 = max(0, x0 - r), max(0, y0 - r)
        sx1, sy1 = min(gray.shape[1], x1 + r), min(gray.shape[0], y1 + r)
    else:
        sx0, sy0, sx1, sy1 = 0, 0, gray.shape[1], gray.shape[0]
    area = gray[sy0:sy1, sx0:sx1]
    if area.shape[0] < tmpl.shape[0] or area.shape[1] < tmpl.shape[1]:
        return np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]), 0.0
    res = cv2.matchTemplate(area, tmpl, cv2.TM_CCOEFF_NORMED)
    _, best, _, loc = cv2.minMaxLoc(res)
    dx, dy = sx0 + loc[0] - x0, sy0 + loc[1] - y0
    f = min(1.0, 160.0 / max(size, 1.0))
    small_ref = cv2.resize(ref_gray, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    small = cv2.resize(gray, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
    mask = np.zeros(small_ref.shape, np.uint8)
    mask[int(y0 * f) : int(y1 * f), int(x0 * f) : int(x1 * f)] = 1
    warp = np.array([[1.0, 0.0, dx * f], [0.0, 1.0, dy * f]], np.float32)
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
    try:
        score, warp = cv2.findTransformECC(
            small_ref.astype(np.float32),
            small.astype(np.float32),
            warp,
            cv2.MOTION_AFFINE,
            criteria,
            mask,
            5,
        )
    except cv2.error:
        return np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]]), float(best)
    out = warp.astype(np.float64)
    out[:, 2] /= f
    return out, float(score)


def _register(
    ref_gray: NDArray[np.uint8],
    ref_pts: NDArray[np.float32],
    ref_lmk: NDArray[np.float64] | None,
    gray: NDArray[np.uint8],
    face: _Face | None,
    hoods: list[list[NDArray[np.intp]]],
    rp: dict[str, float],
    params: TrackingParams,
    backend,
) -> tuple[NDArray[np.float64], NDArray[np.bool_], NDArray[np.float32], dict]:
    """Register the reference points into ``gray``: positions, measured mask, FB errors, info.

    The initial map is the piecewise-affine map between the two frames' landmarks (when both
    have them) or a global similarity (phase correlation, then LK and RANSAC). The points are
    then matched by LK in ``gray`` warped back by the map's similarity (scale and rotation
    between the recordings removed, so the translational window fits), forward-backward and
    appearance checked. A second pass starts the points that failed from the position their
    matched mesh neighbours predict (the mouth may be open in one frame and closed in the
    other). Points that still fail are predicted from their neighbours, so every point has a
    position. ``info["similarity"]`` is the map's similarity (reference -> this frame).
    """
    win = int(rp["win_size"])
    h0, w0 = ref_gray.shape
    lmk = None if face is None else face.anchors
    info: dict[str, Any] = {"n_reference": int(ref_pts.shape[0])}
    if ref_lmk is not None and lmk is not None and backend is not None:
        if ref_lmk.shape != lmk.shape:  # a 68-point reference and a face mesh, or back
            ref_lmk, lmk = (
                a if a.shape[0] == 68 else a[backend.MESH_TO_68] for a in (ref_lmk, lmk)
            )
        init = backend.piecewise_affine_map(ref_lmk, lmk)(ref_pts.astype(np.float64))
        sim = _similarity_prior(ref_lmk, lmk, threshold=max(2.0, rp["face_size"] * 0.02))
        info["init"] = "landmarks"
    else:
        sim, score = _align_faces(ref_gray, ref_pts, gray, rp["face_size"])
        init = _lk.apply(sim, ref_pts)
        info["init"] = "ecc"
        info["alignment_score"] = score
    if sim is None:
        sim = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    info["similarity"] = sim.tolist()
    warped = cv2.warpAffine(
        gray,
        sim,
        (w0, h0),
        flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
        borderMode=cv2.BORDER_REPLICATE,
    )
    inv = _lk.invert(sim)
    half = win // 2
    lv = max(1, min(params.refine_levels + 1, params.max_level))
    ref_patches = _lk.patches(ref_gray, ref_pts, half)
    # between recordings the appearance differs more than between frames: twice the
    # forward-backward tolerance of the frame-to-frame step
    fb_thr = 2.0 * rp["fb_threshold"]

    def match(start: NDArray[np.float32], idx: NDArray[np.intp]):
        got, ok_f = _lk.lk(ref_gray, warped, ref_pts[idx], start[idx], win, lv)
        back, ok_b = _lk.lk(warped, ref_gray, got, ref_pts[idx], win, lv)
        fb = np.where(ok_f & ok_b, np.linalg.norm(back - ref_pts[idx], axis=1), np.inf)
        near = np.linalg.norm(got - start[idx], axis=1) <= half
        ncc = _lk.ncc(ref_patches[idx], _lk.patches(warped, got, half))
        good = (fb <= fb_thr) & near & (ncc >= params.ncc_threshold)
        return got, good, fb

    start = _lk.apply(inv, init).astype(np.float32)
    all_idx = np.arange(ref_pts.shape[0])
    pts_w, measured, fb = match(start, all_idx)
    info["first_pass"] = int(measured.sum())
    retry = np.flatnonzero(~measured)
    if retry.size and measured.sum() >= 3:
        # second pass from the neighbours' displacement (in the warped frame)
        pred = _mesh.predict_from_neighbours(
            retry, ref_pts, pts_w, measured, hoods, start[retry], np.eye(2)
        ).astype(np.float32)
        start2 = start.copy()
        start2[retry] = pred
        got, good, fb2 = match(start2, retry)
        pts_w[retry[good]] = got[good]
        fb[retry] = fb2
        measured[retry[good]] = True
    pts = _lk.apply(sim, pts_w)
    measured &= _lk.inside(pts, gray.shape)
    filled = np.flatnonzero(~measured)
    if filled.size:
        jac = np.asarray(sim, np.float64)[:, :2]
        pts[filled] = _mesh.predict_from_neighbours(
            filled, ref_pts, pts, measured, hoods, init[filled], jac
        )
    info["n_measured"] = int(measured.sum())
    return pts, measured, np.where(np.isfinite(fb), fb, 0).astype(np.float32), info


def _weighted_similarity(
    src: NDArray[np.float64], dst: NDArray[np.float64], w: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Least-squares similarity (2, 3) with ``dst ~ S(src)``, weights ``w`` (Umeyama 1991)."""
    w = w / w.sum()
    ms, md = w @ src, w @ dst
    a, b = src - ms, dst - md
    sxx = float(w @ np.sum(a * a, axis=1))
    c = float(w @ (a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1])) / sxx
    d = float(w @ (a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])) / sxx
    lin = np.array([[c, -d], [d, c]])
    return np.column_stack([lin, md - lin @ ms])


def _stabilize(
    ref: NDArray[np.float64],
    points: NDArray[np.float32],
    valid: NDArray[np.bool_],
    inside: NDArray[np.bool_],
) -> NDArray[np.float64]:
    """Per-frame head motion: the similarity from the reference points to each frame's points.

    The face is not rigid (the jaw and the lips move with speech), so the similarity is
    weighted towards the points that move least with respect to it: a least-squares fit on
    the measured points; then each point's non-rigid motion (its residual variance over the
    clip) gives it the weight ``1 / (var_i + 0.1 median var)``, and the fit is repeated, three
    times. Deterministic and smooth in time (a RANSAC consensus set changes from frame to
    frame, and its jitter would become shape variance).
    """
    frames = np.flatnonzero(inside)
    n_pts = ref.shape[0]
    w = np.ones(n_pts)
    out = np.full((points.shape[0], 2, 3), np.nan)
    for _ in range(4):
        res2 = np.zeros(n_pts)
        cnt = np.zeros(n_pts)
        for t in frames:
            ok = valid[t] if valid[t].sum() >= 3 else np.isfinite(points[t]).all(axis=1)
            if ok.sum() < 3:
                raise TrackingError(
                    f"no similarity fits the points of frame {t} to the reference points; "
                    f"use stabilize: none for this clip."
                )
            sim = _weighted_similarity(ref[ok], points[t][ok].astype(np.float64), w[ok])
            out[t] = sim
            r = points[t].astype(np.float64) - _lk.apply(sim, ref)
            res2[ok] += np.sum(r[ok] ** 2, axis=1)
            cnt[ok] += 1
        var = res2 / np.maximum(cnt, 1)
        var[cnt == 0] = np.inf
        w = 1.0 / (var + 0.1 * np.median(var[np.isfinite(var)]) + 1e-12)
    return out
