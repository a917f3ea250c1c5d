"""Synthesis from an observed start: the first frames of a clip fix its state and offset.

Cold-start synthesis (:class:`facedyn.synthesis.synthesizer.Synthesizer`) begins every clip at zero
state
with the typical offset ``y_mean_``; a clip whose head sits elsewhere, or that starts
mid-motion, is then wrong by a constant that no speech can explain. Here the first ``n0``
frames are observed: the predictor form of eq. (3) is a steady-state Kalman filter (gain
``K_s``), whose innovations over the observed frames are affine in the unknown nuisance
``z = [x_d(0), c, x_s(0)]`` (deterministic state, offset relative to ``y_mean_``, predictor
state). ``z`` is their weighted least-squares estimate (weights ``innovation_cov_^-1``) with
Gaussian priors: on the offset, the covariance of the training sequences' offsets; on the
states, their stationary covariances. The filter then runs through the observed frames and
the remaining frames continue from speech alone (innovations 0, or drawn as the model does).

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, eq. (3). T. Katayama, Subspace Methods for System Identification,
Springer 2005, ch. 5 (innovation representation, steady-state Kalman filter).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import linalg

from facedyn.errors import InvalidSignalError

__all__ = ["ObservedStart", "estimate_start", "masked_shape_coordinates", "observed_start_y"]


@dataclass(frozen=True)
class ObservedStart:
    """The nuisance of a clip estimated from its observed frames (:func:`estimate_start`).

    Attributes
    ----------
    xd0 : ndarray of shape (n_det,)
        Deterministic state at frame 0.
    offset : ndarray of shape (p,)
        Output offset relative to ``y_mean_``.
    xs0 : ndarray of shape (n_stoch,)
        Predictor (stochastic) state at frame 0.
    xd, xs : ndarray
        States at frame ``n0`` after filtering the observed frames (where synthesis goes on).
    innovations : ndarray of shape (n0, p)
        The filter's innovations on the observed frames (NaN on unobserved frames).
    n_observed : int
    covariance : ndarray of shape (n_det + p + n_stoch,) * 2
        Posterior covariance of ``[xd0, offset, xs0]`` (Gaussian innovations and priors).
    """

    xd0: NDArray[np.float64]
    offset: NDArray[np.float64]
    xs0: NDArray[np.float64]
    xd: NDArray[np.float64]
    xs: NDArray[np.float64]
    innovations: NDArray[np.float64]
    n_observed: int
    covariance: NDArray[np.float64] | None = None


def _filter(sys: Any, uc: NDArray, yc: NDArray, ok: NDArray, z: NDArray):
    """Innovations (n0, p) and final states of the predictor from nuisance ``z``; frames
    without an observation (``ok`` False) are predicted (innovation 0, left out)."""
    n, p = sys.A_d_.shape[0], sys.C_d_.shape[0]
    xd, c, xs = z[:n], z[n : n + p], z[n + p :]
    E = np.zeros(yc.shape)
    for t in range(yc.shape[0]):
        pred = sys.C_d_ @ xd + sys.D_d_ @ uc[t] + sys.C_s_ @ xs + c
        e = yc[t] - pred if ok[t] else np.zeros(p)
        E[t] = e
        xd = sys.A_d_ @ xd + sys.B_d_ @ uc[t]
        xs = sys.A_s_ @ xs + sys.K_s_ @ e
    return E, xd, xs


def _prior_precision(sys: Any, u_cov: NDArray) -> NDArray:
    """Precision of the Gaussian prior of ``z = [x_d(0), c, x_s(0)]`` (block diagonal)."""
    n, p, ns = sys.A_d_.shape[0], sys.C_d_.shape[0], sys.A_s_.shape[0]
    R = 0.5 * (sys.innovation_cov_ + sys.innovation_cov_.T)

    def precision(P: NDArray) -> NDArray:
        P = 0.5 * (P + P.T)
        w, V = np.linalg.eigh(P)
        floor = 1e-9 * max(float(w.max(initial=0.0)), 1e-12)
        return (V / np.maximum(w, floor)) @ V.T

    blocks = []
    if n:
        rho = np.max(np.abs(np.linalg.eigvals(sys.A_d_)))
        Pd = (
            linalg.solve_discrete_lyapunov(sys.A_d_, sys.B_d_ @ u_cov @ sys.B_d_.T)
            if rho < 1
            else np.eye(n) * 1e6
        )
        blocks.append(precision(Pd))
    offs = [np.asarray(o, float) for o in (getattr(sys, "offsets_", None) or [])]
    if len(offs) >= 2:
        O = np.stack(offs)
        blocks.append(precision(O.T @ O / O.shape[0] + 1e-6 * np.trace(R) / p * np.eye(p)))
    else:  # one training sequence: no spread of offsets is known, the offset is free
        blocks.append(np.zeros((p, p)))
    if ns:
        rho = np.max(np.abs(np.linalg.eigvals(sys.A_s_)))
        Ps = (
            linalg.solve_discrete_lyapunov(sys.A_s_, sys.K_s_ @ R @ sys.K_s_.T)
            if rho < 1
            else np.eye(ns) * 1e6
        )
        blocks.append(precision(Ps))
    return linalg.block_diag(*blocks)


def estimate_start(
    system: Any, u: ArrayLike, y_observed: ArrayLike, observed: ArrayLike | None = None
) -> ObservedStart:
    """Estimate a clip's initial states and offset from its first frames (see module).

    Parameters
    ----------
    system : facedyn.identify.sysid.DecoupledSubspaceID
        Fitted (``A_d_, B_d_, C_d_, D_d_, A_s_, K_s_, C_s_, innovation_cov_, u_mean_,
        y_mean_``; ``offsets_`` of the training sequences give the offset's prior).
    u : array_like of shape (n0, m) or longer
        Speech input of the clip from frame 0 (only the first ``n0`` frames are used).
    y_observed : array_like of shape (n0, p)
        Shape coordinates (eq. 2) of the observed frames; rows may be NaN where ``observed``
        is False.
    observed : array_like of bool, shape (n0,), optional
        Frames with an observation (default: the finite rows).

    Returns
    -------
    ObservedStart

    Raises
    ------
    InvalidSignalError
        Shapes that do not match the model, or no observed frame.

    Notes
    -----
    The innovations ``e(t) = e_0(t) + J(t) z`` of the predictor of eq. (3),
    ``x_s(t+1) = A_s x_s(t) + K_s e(t)``, ``y = y_mean + c + C_d x_d + D_d u + C_s x_s + e``,
    are affine in ``z``; ``z`` minimises ``sum_t e(t)' R^-1 e(t) + z' Lambda z`` with ``R``
    the innovation covariance and ``Lambda`` the prior precision (stationary covariances of
    ``x_d`` under the clip's input covariance and of ``x_s``; the training offsets'
    covariance, no prior with one training sequence). Unobserved frames are predicted.
    """
    sys = system
    y = np.asarray(y_observed, dtype=np.float64)
    n0 = y.shape[0] if y.ndim == 2 else 0
    p = sys.C_d_.shape[0]
    if y.ndim != 2 or y.shape[1] != p or n0 < 1:
        raise InvalidSignalError(
            f"y_observed must have shape (n_observed >= 1, {p}), got {np.shape(y_observed)}."
        )
    ua = np.asarray(u, dtype=np.float64)
    if ua.ndim != 2 or ua.shape[0] < n0 or ua.shape[1] != sys.B_d_.shape[1]:
        raise InvalidSignalError(
            f"u must have shape (>= {n0}, {sys.B_d_.shape[1]}), got {ua.shape}."
        )
    ok = np.isfinite(y).all(axis=1) if observed is None else np.asarray(observed, bool)
    ok = ok & np.isfinite(y).all(axis=1)
    if not ok.any():
        raise InvalidSignalError("no observed frame: the start cannot be estimated.")
    uc = ua - sys.u_mean_
    yc = np.where(ok[:, None], y - sys.y_mean_, 0.0)
    n, ns = sys.A_d_.shape[0], sys.A_s_.shape[0]
    nz = n + p + ns
    E0, _, _ = _filter(sys, uc[:n0], yc, ok, np.zeros(nz))
    J = np.empty((n0, p, nz))
    zero_u, zero_y = np.zeros_like(uc[:n0]), np.zeros_like(yc)
    for k in range(nz):
        ek = np.zeros(nz)
        ek[k] = 1.0
        # linear part: the response to a unit nuisance with no input and no output
        Ek, _, _ = _filter(sys, zero_u, zero_y, ok, ek)
        J[:, :, k] = Ek
    R = 0.5 * (sys.innovation_cov_ + sys.innovation_cov_.T)
    Wi = np.linalg.inv(linalg.cholesky(R, lower=True))  # whitening: Wi e ~ N(0, I)
    A = np.einsum("ij,tjk->tik", Wi, J[ok]).reshape(-1, nz)
    b = (E0[ok] @ Wi.T).reshape(-1)
    u_cov = np.cov(uc.T).reshape(uc.shape[1], uc.shape[1]) if uc.shape[0] > 1 else np.eye(1)
    Lam = _prior_precision(sys, np.atleast_2d(u_cov))
    H = A.T @ A + Lam + 1e-12 * np.eye(nz)
    z = np.linalg.solve(H, -A.T @ b)
    E, xd, xs = _filter(sys, uc[:n0], yc, ok, z)
    E[~ok] = np.nan
    return ObservedStart(z[:n], z[n : n + p], z[n + p :], xd, xs, E, int(n0), np.linalg.inv(H))


def observed_start_y(
    system: Any,
    u: ArrayLike,
    start: ObservedStart,
    innovations: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Shape coordinates (T, p) of a clip: the filter's one-step predictions on the observed
    frames, then eq. (3) from the filtered state at ``n0`` driven by the speech alone.

    Parameters
    ----------
    system : facedyn.identify.sysid.DecoupledSubspaceID
    u : array_like of shape (T, m)
        Speech input of the whole clip (``Synthesizer(model).speech_input``).
    start : ObservedStart
        From :func:`estimate_start` on the first ``n0`` frames.
    innovations : array_like of shape (T - n0, p), optional
        Innovations of the frames after the observed window (default 0: the conditional
        mean; draw them as :class:`facedyn.synthesis.synthesizer.Synthesizer` does for sampled
        modes).

    Returns
    -------
    ndarray of shape (T, p)
    """
    sys = system
    uc = np.asarray(u, dtype=np.float64) - sys.u_mean_
    T, n0 = uc.shape[0], start.n_observed
    p = sys.C_d_.shape[0]
    e = np.zeros((T - n0, p)) if innovations is None else np.asarray(innovations, float)
    if e.shape != (T - n0, p):
        raise InvalidSignalError(f"innovations must have shape ({T - n0}, {p}), got {e.shape}.")
    out = np.empty((T, p))
    xd, xs = start.xd0.copy(), start.xs0.copy()
    E = np.nan_to_num(start.innovations)
    base = sys.y_mean_ + start.offset
    for t in range(T):
        et = E[t] if t < n0 else e[t - n0]
        pred = sys.C_d_ @ xd + sys.D_d_ @ uc[t] + sys.C_s_ @ xs + base
        out[t] = pred if t < n0 else pred + et
        xd = sys.A_d_ @ xd + sys.B_d_ @ uc[t]
        xs = sys.A_s_ @ xs + sys.K_s_ @ et
    return out


def masked_shape_coordinates(
    shape: Any, points: ArrayLike, mask: ArrayLike, min_fraction: float = 0.5
) -> NDArray[np.float64]:
    """Shape coordinates (T, kw) of frames with some points unmeasured: least squares of the
    measured coordinates on the basis (eq. 2); NaN rows where fewer than ``min_fraction`` of
    the points are measured.

    Parameters
    ----------
    shape : facedyn.identify.shape.ShapePCA
        ``mean_`` (l, 2) and ``components_`` (kw, 2 l).
    points : array_like of shape (T, l, 2)
    mask : array_like of bool, shape (T, l)
    """
    P = np.asarray(points, dtype=np.float64)
    m = np.asarray(mask, bool) & np.isfinite(P).all(axis=2)
    W = np.asarray(shape.components_, dtype=np.float64).T  # (2 l, kw)
    mu = np.asarray(shape.mean_, dtype=np.float64).reshape(-1)
    out = np.full((P.shape[0], W.shape[1]), np.nan)
    for t in range(P.shape[0]):
        if m[t].mean() < min_fraction:
            continue
        w = np.repeat(m[t], 2)
        out[t] = np.linalg.lstsq(W[w], P[t].reshape(-1)[w] - mu[w], rcond=None)[0]
    return out
