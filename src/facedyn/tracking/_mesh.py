"""Private helpers of :mod:`facedyn.tracking`: the point mesh and predictions from neighbours.

The reference points are the vertices of a Delaunay mesh. A vertex whose measurement fails in
a frame is not dropped: its position is predicted from the vertices around it that were
measured, by a local affine map of its neighbourhood from the template frame to the current
frame (:func:`predict_from_neighbours`). The map is regularised towards a prior motion (the
global similarity of the frame, or the piecewise-affine map of the facial landmarks), so a
vertex with only one or two measured neighbours, or collinear ones, still gets a sane position.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import Delaunay, QhullError


def neighbourhoods(points: NDArray[np.floating], rings: int = 2) -> list[list[NDArray[np.intp]]]:
    """For each vertex, its 1-ring, 2-ring, ... neighbours in the Delaunay mesh of ``points``.

    Returns ``hoods`` with ``hoods[i][k]`` the vertices at graph distance ``1..k+1`` from ``i``
    (cumulative, ``i`` itself excluded). With fewer than 3 points, or collinear ones, every
    vertex neighbours every other.
    """
    p = np.asarray(points, np.float64)
    n = p.shape[0]
    adj: list[set[int]] = [set() for _ in range(n)]
    try:
        tri = Delaunay(p).simplices if n >= 3 else np.zeros((0, 3), np.intp)
    except QhullError:
        tri = np.zeros((0, 3), np.intp)
    if tri.shape[0] == 0:
        for i in range(n):
            adj[i] = set(range(n)) - {i}
    for a, b, c in tri:
        adj[a] |= {b, c}
        adj[b] |= {a, c}
        adj[c] |= {a, b}
    hoods: list[list[NDArray[np.intp]]] = []
    for i in range(n):
        seen, frontier, levels = {i}, {i}, []
        for _ in range(rings):
            frontier = set().union(*(adj[j] for j in frontier)) - seen
            seen |= frontier
            levels.append(np.asarray(sorted(seen - {i}), np.intp))
        hoods.append(levels)
    return hoods


def _measured_ring(
    rings: list[NDArray[np.intp]], measured: NDArray[np.bool_], min_neighbours: int
) -> NDArray[np.intp]:
    """The measured vertices of the smallest ring holding ``min_neighbours`` of them (else of
    the largest ring; possibly none)."""
    for ring in rings:
        cand = ring[measured[ring]]
        if cand.size >= min_neighbours:
            return cand
    return rings[-1][measured[rings[-1]]]


def predict_from_neighbours(
    targets: NDArray[np.intp],
    template: NDArray[np.floating],
    current: NDArray[np.floating],
    measured: NDArray[np.bool_],
    hoods: list[list[NDArray[np.intp]]],
    prior: NDArray[np.floating],
    prior_jacobian: NDArray[np.floating],
    *,
    min_neighbours: int = 3,
    strength: float = 0.1,
) -> NDArray[np.float64]:
    """Positions of ``targets`` predicted from their measured mesh neighbours.

    Parameters
    ----------
    targets : ndarray of shape (k,), int
        Vertices to predict.
    template : ndarray of shape (n, 2)
        Every vertex on the template frame.
    current : ndarray of shape (n, 2)
        Current positions; only rows with ``measured`` are read.
    measured : ndarray of shape (n,), bool
    hoods : list
        :func:`neighbourhoods` of the template positions.
    prior : ndarray of shape (k, 2)
        The prior motion's position of each target (global similarity or landmark map).
    prior_jacobian : ndarray of shape (k, 2, 2) or (2, 2)
        The prior motion's linear part at each target.
    min_neighbours : int
        The smallest ring with at least this many measured vertices is used.
    strength : float
        Weight of the prior relative to the neighbours' scatter (ridge towards the prior).

    Returns
    -------
    ndarray of shape (k, 2)

    Notes
    -----
    For target ``i`` with template position ``c`` and measured neighbours ``j``, the affine
    map ``A`` (2 x 3) minimises ``sum_j w_j |A [p_j - c; 1] - q_j|^2 + lambda |A - A_0|^2`` with
    ``q_j`` their current positions, ``w_j = 1 / |p_j - c|`` and ``A_0`` the prior map at ``c``;
    the prediction is ``A [0; 1]``. With no measured neighbour it is the prior.
    """
    tmpl = np.asarray(template, np.float64)
    cur = np.asarray(current, np.float64)
    pr = np.asarray(prior, np.float64).reshape(-1, 2)
    jac = np.asarray(prior_jacobian, np.float64)
    if jac.ndim == 2:
        jac = np.broadcast_to(jac, (len(targets), 2, 2))
    out = pr.copy()
    for k, i in enumerate(np.asarray(targets, np.intp)):
        nb = _measured_ring(hoods[i], measured, min_neighbours)
        if nb.size == 0:
            continue
        d = tmpl[nb] - tmpl[i]
        w = 1.0 / np.maximum(np.hypot(d[:, 0], d[:, 1]), 1e-6)
        x = np.column_stack([d, np.ones(len(nb))])
        xw = x * w[:, None]
        a0 = np.column_stack([jac[k], pr[k]])  # (2, 3) prior map in coordinates centred on c
        g = x.T @ xw
        lam = strength * max(float(np.trace(g[:2, :2])), 1e-9) / 2.0
        reg = np.diag([lam, lam, strength * float(w.sum())])
        rhs = xw.T @ cur[nb] + reg @ a0.T
        try:
            a = np.linalg.solve(g + reg, rhs).T
        except np.linalg.LinAlgError:
            continue
        out[k] = a[:, 2]
    return out


def predict_by_residual(
    targets: NDArray[np.intp],
    template: NDArray[np.floating],
    current: NDArray[np.floating],
    measured: NDArray[np.bool_],
    hoods: list[list[NDArray[np.intp]]],
    prior: NDArray[np.floating],
    *,
    min_neighbours: int = 3,
) -> NDArray[np.float64]:
    """Positions of ``targets``: the prior map, corrected by the measured neighbours' residuals.

    Parameters
    ----------
    targets : ndarray of shape (k,), int
    template : ndarray of shape (n, 2)
        Every vertex on the template frame (for the neighbour weights).
    current : ndarray of shape (n, 2)
        Current positions; only rows with ``measured`` are read.
    measured : ndarray of shape (n,), bool
    hoods : list
        :func:`neighbourhoods` of the template positions.
    prior : ndarray of shape (n, 2)
        Every vertex's position under the prior map (the piecewise-affine map of the facial
        landmarks), which follows the lips where a local affine map of the neighbours cannot
        (the upper and lower lip part).

    Returns
    -------
    ndarray of shape (k, 2)

    Notes
    -----
    ``p_i = M(c_i) + sum_j w_j (q_j - M(c_j)) / sum_j w_j`` over the measured neighbours ``j``
    of the smallest ring with ``min_neighbours`` of them, ``w_j = 1 / |c_j - c_i|``: the
    landmark map's local bias is what the neighbours correct; with no measured neighbour the
    prediction is the map.
    """
    tmpl = np.asarray(template, np.float64)
    cur = np.asarray(current, np.float64)
    pr = np.asarray(prior, np.float64)
    out = pr[np.asarray(targets, np.intp)].copy()
    for k, i in enumerate(np.asarray(targets, np.intp)):
        nb = _measured_ring(hoods[i], measured, min_neighbours)
        if nb.size == 0:
            continue
        w = 1.0 / np.maximum(np.hypot(*(tmpl[nb] - tmpl[i]).T), 1e-6)
        out[k] += (w[:, None] * (cur[nb] - pr[nb])).sum(axis=0) / w.sum()
    return out
