"""Baselines the decoupled model is compared with, fitted on exactly its training sequences.

Every baseline maps the speech input ``u(t)`` of a sequence to outputs ``y(t)`` (in the
evaluation: the shape coordinates of eq. 2, the signal the model is identified on), is fitted
on a list of training sequences (one per stretch of training frames without a break, so no lag
crosses a clip boundary or a cut), and predicts a whole test sequence from its ``u`` alone:

- :class:`MeanShapeBaseline`: no motion, the mean training output.
- :class:`NearestNeighbourBaseline`: the training output whose ``u`` is nearest.
- :class:`LaggedRidgeBaseline`: FIR regression on ``u(t - w) ... u(t + w)`` (past and future
  context), window and penalty chosen by cross-validation over training clips (or over time
  blocks when the training frames come from fewer clips than folds: a half split).
- :class:`ARXBaseline`: ``y(t) = c + sum_i A_i y(t - i) + sum_j B_j u(t - j)``, orders and
  penalty chosen by the same cross-validation of its free-run simulation, simulated from the
  test ``u`` alone.
- :class:`N4SIDBaseline`: a joint state-space model from SIPPY's N4SID (bench extra), of a given
  order with a future horizon above it; SIPPY takes one record, so the training sequences are
  glued (said in its ``info_``).

:func:`sample_gaussian` draws a sampled version of any of them: the prediction plus IID Gaussian
noise with the covariance of the baseline's out-of-fold training residuals (``residual_cov_``),
so that a sampled baseline is scored against sampled motion like with like.

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, section 6. L. Ljung, System Identification: Theory for the User, 2nd ed.,
1999 (ARX, chapter 4). C. Bregler, M. Covell, M. Slaney, "Video Rewrite", SIGGRAPH 1997 (lookup).
"""

from __future__ import annotations

import contextlib
import io
import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from facedyn._validation import as_array
from facedyn.errors import InvalidSignalError
from facedyn.identify._subspace import simulate
from facedyn.io.modelfile import register_component

__all__ = [
    "ARXBaseline",
    "LaggedRidgeBaseline",
    "MeanShapeBaseline",
    "N4SIDBaseline",
    "NearestNeighbourBaseline",
    "Piece",
    "baseline_info",
    "cv_pieces",
    "sample_gaussian",
]

Array = NDArray[np.float64]


def _u(u: ArrayLike, what: str = "u") -> Array:
    return as_array(u, what, ("T", "k"), fix="give the speech input with time on axis 0")


def _sequences(
    us: ArrayLike | Sequence[ArrayLike], ys: ArrayLike | Sequence[ArrayLike]
) -> tuple[list[Array], list[Array]]:
    """Lists of training inputs (T_k, m) and outputs (T_k, p), checked."""
    if isinstance(us, np.ndarray) or not isinstance(us, Sequence):
        us, ys = [us], [ys]
    if len(us) != len(ys) or not us:
        raise InvalidSignalError(
            f"give one output sequence per input sequence (got {len(us)} and {len(ys)})."
        )
    uu = [_u(u, f"u[{k}]") for k, u in enumerate(us)]
    yy = [as_array(y, f"y[{k}]", ("T", "p")) for k, y in enumerate(ys)]
    for k, (u, y) in enumerate(zip(uu, yy, strict=True)):
        if u.shape[0] != y.shape[0]:
            raise InvalidSignalError(
                f"sequence {k}: u has {u.shape[0]} frames but y has {y.shape[0]}; give the "
                "training frames of both."
            )
    if len({u.shape[1] for u in uu}) != 1 or len({y.shape[1] for y in yy}) != 1:
        raise InvalidSignalError("every sequence must have the same input and output widths.")
    return uu, yy


# ------------------------------------------------------------------------ cross-validation
@dataclass(frozen=True)
class Piece:
    """A stretch of training frames in one cross-validation fold.

    Attributes
    ----------
    sequence : int
        Index of the training sequence it comes from.
    start, stop : int
        Frames ``[start, stop)`` of that sequence.
    fold : int
    """

    sequence: int
    start: int
    stop: int
    fold: int


def cv_pieces(
    lengths: Sequence[int], groups: Sequence[int] | None = None, n_folds: int = 5
) -> list[Piece]:
    """Cross-validation folds over training clips, or over time blocks when there are too few.

    Parameters
    ----------
    lengths : sequence of int
        Frames of each training sequence.
    groups : sequence of int, optional
        The clip of each sequence (default: every sequence its own clip).
    n_folds : int, default 5

    Returns
    -------
    list of Piece
        With at least ``n_folds`` clips, every sequence of the ``j``-th clip (in order of first
        appearance) goes to fold ``j mod n_folds`` (whole clips are held out). Otherwise (a
        half split: one clip) every sequence is cut into ``n_folds`` contiguous time blocks
        and block ``j`` goes to fold ``j`` (so a held-out block is a stretch of time, the
        closest a single recording offers to a new clip).
    """
    groups = list(range(len(lengths))) if groups is None else list(groups)
    order = {g: i for i, g in enumerate(dict.fromkeys(groups))}
    if len(order) >= n_folds:
        return [
            Piece(k, 0, int(n), order[g] % n_folds)
            for k, (n, g) in enumerate(zip(lengths, groups, strict=True))
        ]
    out = []
    for k, n in enumerate(lengths):
        edges = np.linspace(0, int(n), n_folds + 1).round().astype(int)
        out += [
            Piece(k, int(a), int(b), j)
            for j, (a, b) in enumerate(itertools.pairwise(edges))
            if b > a
        ]
    return out


def _cut(xs: list[Array], pieces: list[Piece]) -> list[Array]:
    return [xs[p.sequence][p.start : p.stop] for p in pieces]


def _folds(pieces: list[Piece]) -> list[int]:
    return sorted({p.fold for p in pieces})


def _cov(residuals: list[Array]) -> Array:
    r = np.concatenate(residuals)
    r = r - r.mean(axis=0)
    return (r.T @ r) / max(r.shape[0] - 1, 1)


# ------------------------------------------------------------------------------ baselines
class MeanShapeBaseline:
    """No motion: every frame is the mean training output.

    Attributes
    ----------
    mean_ : ndarray of shape (p,)
    residual_cov_ : ndarray of shape (p, p)
        Covariance of the out-of-fold residuals (the held-out outputs about the other folds'
        mean); ``n_folds`` as in :func:`cv_pieces`.
    """

    def __init__(self, n_folds: int = 5) -> None:
        self.n_folds = n_folds

    def fit(self, us, ys, groups: Sequence[int] | None = None) -> MeanShapeBaseline:
        """Fit on training sequences ``us`` (T_k, m) and ``ys`` (T_k, p)."""
        _, yy = _sequences(us, ys)
        pieces = cv_pieces([y.shape[0] for y in yy], groups, self.n_folds)
        cut = _cut(yy, pieces)
        res = []
        for f in _folds(pieces):
            train = [c for c, p in zip(cut, pieces, strict=True) if p.fold != f]
            if train:
                m = np.concatenate(train).mean(axis=0)
                res += [c - m for c, p in zip(cut, pieces, strict=True) if p.fold == f]
        self.mean_ = np.concatenate(yy).mean(axis=0)
        self.residual_cov_ = _cov(res) if res else np.zeros((yy[0].shape[1],) * 2)
        self.n_outputs_ = yy[0].shape[1]
        return self

    def predict(self, u: ArrayLike) -> Array:
        """``mean_`` repeated for each of the ``T`` rows of ``u``: shape (T, p)."""
        a = _u(u)
        return np.broadcast_to(self.mean_, (a.shape[0], self.mean_.size)).copy()


def _nearest(train_u: Array, train_y: Array, u: Array) -> Array:
    d2 = np.sum(u**2, axis=1)[:, None] - 2.0 * u @ train_u.T + np.sum(train_u**2, axis=1)[None]
    return train_y[np.argmin(d2, axis=1)]


class NearestNeighbourBaseline:
    """Video-Rewrite-like lookup: the output of the training frame with the nearest ``u`` (L2).

    Attributes
    ----------
    u_, y_ : ndarray of shape (N, m), (N, p)
        Every training frame.
    residual_cov_ : ndarray of shape (p, p)
        Covariance of the out-of-fold residuals (each held-out frame looked up among the
        other folds' frames; in-sample the lookup would find the frame itself).

    References
    ----------
    C. Bregler, M. Covell, M. Slaney, "Video Rewrite: driving visual speech with audio",
    SIGGRAPH 1997 (here with single frames instead of triphones).
    """

    def __init__(self, n_folds: int = 5) -> None:
        self.n_folds = n_folds

    def fit(self, us, ys, groups: Sequence[int] | None = None) -> NearestNeighbourBaseline:
        """Store every training frame; estimate the residual covariance out of fold."""
        uu, yy = _sequences(us, ys)
        pieces = cv_pieces([y.shape[0] for y in yy], groups, self.n_folds)
        cu, cy = _cut(uu, pieces), _cut(yy, pieces)
        res = []
        for f in _folds(pieces):
            tr = [k for k, p in enumerate(pieces) if p.fold != f]
            if not tr:
                continue
            tu = np.concatenate([cu[k] for k in tr])
            ty = np.concatenate([cy[k] for k in tr])
            for k, p in enumerate(pieces):
                if p.fold == f:
                    res.append(cy[k] - _nearest(tu, ty, cu[k]))
        self.u_, self.y_ = np.concatenate(uu), np.concatenate(yy)
        self.residual_cov_ = _cov(res) if res else np.zeros((self.y_.shape[1],) * 2)
        self.n_outputs_ = self.y_.shape[1]
        return self

    def predict(self, u: ArrayLike) -> Array:
        """Per row of ``u`` (T, m): the training output with the closest ``u`` (lowest index on
        ties), shape (T, p)."""
        a = _u(u)
        if a.shape[1] != self.u_.shape[1]:
            raise InvalidSignalError(
                f"u has {a.shape[1]} features but the baseline was fitted on {self.u_.shape[1]}."
            )
        return _nearest(self.u_, self.y_, a).copy()


def _lagged(u: Array, w: int) -> Array:
    """``[u(t - w), ..., u(t + w)]`` per frame (edges repeated), shape (T, (2 w + 1) m)."""
    if w == 0:
        return u
    p = np.pad(u, ((w, w), (0, 0)), mode="edge")
    T = u.shape[0]
    return np.concatenate([p[k : k + T] for k in range(2 * w + 1)], axis=1)


def _ridge_path(X: Array, Y: Array) -> tuple[Array, Array, Array]:
    """SVD of centred ``X`` for a path of ridge penalties: ``(Vt, s, U^T Y)``."""
    U, s, Vt = np.linalg.svd(X, full_matrices=False)
    return Vt, s, U.T @ Y


def _ridge_coef(Vt: Array, s: Array, UtY: Array, alpha: float) -> Array:
    return Vt.T @ ((s / (s**2 + alpha))[:, None] * UtY)


class LaggedRidgeBaseline:
    """FIR ridge regression ``y(t) = c + sum_{k=-w}^{w} G_k u(t + k)``, window and penalty by CV.

    Parameters
    ----------
    windows : sequence of int, default (0, 1, 2, 4, 6, 9)
        Half-widths ``w`` tried (``w`` frames of past and of future context; 0 is the static
        regression).
    alphas : sequence of float, optional
        Ridge penalties tried, on inputs standardised with the training mean and standard
        deviation (default ``logspace(-2, 5, 15)``).
    n_folds : int, default 5
        Folds of :func:`cv_pieces` (over clips, or over time blocks for one clip).

    Attributes
    ----------
    window_, alpha_ : int, float
        The pair with the lowest cross-validated mean squared error.
    cv_mse_ : dict of (int, float) to float
        Cross-validated mean squared error of every pair.
    residual_cov_ : ndarray of shape (p, p)
        Covariance of the out-of-fold residuals at the chosen pair.

    Notes
    -----
    Lags never cross a sequence boundary: each sequence (and in the cross-validation each
    held-out piece) is padded with its own edge values.
    """

    def __init__(
        self,
        windows: Sequence[int] = (0, 1, 2, 4, 6, 9),
        alphas: ArrayLike | None = None,
        n_folds: int = 5,
    ) -> None:
        self.windows = windows
        self.alphas = alphas
        self.n_folds = n_folds

    def _features(self, u: Array, w: int) -> Array:
        return _lagged((u - self.u_mean_) / self.u_scale_, w)

    def fit(self, us, ys, groups: Sequence[int] | None = None) -> LaggedRidgeBaseline:
        """Choose window and penalty by cross-validation, then fit on every training frame."""
        uu, yy = _sequences(us, ys)
        alphas = np.logspace(-2, 5, 15) if self.alphas is None else np.asarray(self.alphas, float)
        allu = np.concatenate(uu)
        self.u_mean_ = allu.mean(axis=0)
        sd = allu.std(axis=0)
        self.u_scale_ = np.where(sd > 0, sd, 1.0)
        pieces = cv_pieces([y.shape[0] for y in yy], groups, self.n_folds)
        cu, cy = _cut(uu, pieces), _cut(yy, pieces)
        folds = _folds(pieces)
        sse: dict[tuple[int, float], float] = {}
        n_val = sum(c.shape[0] for c in cy) * yy[0].shape[1]
        for w in self.windows:
            feats = [self._features(c, int(w)) for c in cu]
            err = np.zeros(alphas.size)
            for f in folds:
                tr = [k for k, p in enumerate(pieces) if p.fold != f]
                va = [k for k, p in enumerate(pieces) if p.fold == f]
                if not tr or not va:
                    continue
                X, Y = np.concatenate([feats[k] for k in tr]), np.concatenate([cy[k] for k in tr])
                xm, ym = X.mean(axis=0), Y.mean(axis=0)
                Vt, s, UtY = _ridge_path(X - xm, Y - ym)
                Xv = np.concatenate([feats[k] for k in va]) - xm
                Yv = np.concatenate([cy[k] for k in va]) - ym
                for j, a in enumerate(alphas):
                    err[j] += float(np.sum((Yv - Xv @ _ridge_coef(Vt, s, UtY, a)) ** 2))
            for j, a in enumerate(alphas):
                sse[(int(w), float(a))] = err[j] / max(n_val, 1)
        (w_best, a_best) = min(sse, key=lambda k: (sse[k], k[0], -k[1]))
        self.window_, self.alpha_, self.cv_mse_ = w_best, a_best, sse
        # out-of-fold residuals at the chosen pair
        res = []
        feats = [self._features(c, w_best) for c in cu]
        for f in folds:
            tr = [k for k, p in enumerate(pieces) if p.fold != f]
            if not tr:
                continue
            X, Y = np.concatenate([feats[k] for k in tr]), np.concatenate([cy[k] for k in tr])
            xm, ym = X.mean(axis=0), Y.mean(axis=0)
            Vt, s, UtY = _ridge_path(X - xm, Y - ym)
            coef = _ridge_coef(Vt, s, UtY, a_best)
            res += [
                cy[k] - (ym + (feats[k] - xm) @ coef) for k, p in enumerate(pieces) if p.fold == f
            ]
        X = np.concatenate([self._features(u, w_best) for u in uu])
        Y = np.concatenate(yy)
        self.x_mean_, self.y_mean_ = X.mean(axis=0), Y.mean(axis=0)
        Vt, s, UtY = _ridge_path(X - self.x_mean_, Y - self.y_mean_)
        self.coef_ = _ridge_coef(Vt, s, UtY, a_best)
        self.residual_cov_ = _cov(res) if res else np.zeros((Y.shape[1],) * 2)
        self.n_outputs_ = Y.shape[1]
        return self

    def predict(self, u: ArrayLike) -> Array:
        """Outputs (T, p) of one test sequence from its inputs ``u`` (T, m)."""
        a = _u(u)
        return self.y_mean_ + (self._features(a, self.window_) - self.x_mean_) @ self.coef_


def _arx_rows(u: Array, y: Array, na: int, nb: int) -> tuple[Array, Array]:
    """Regressors ``[y(t-1) .. y(t-na), u(t) .. u(t-nb+1)]`` and targets ``y(t)`` of a piece."""
    t0 = max(na, nb - 1)
    T = y.shape[0]
    if T <= t0:
        return np.zeros((0, na * y.shape[1] + nb * u.shape[1])), np.zeros((0, y.shape[1]))
    cols = [y[t0 - i : T - i] for i in range(1, na + 1)]
    cols += [u[t0 - j : T - j] for j in range(nb)]
    return np.concatenate(cols, axis=1), y[t0:]


def _arx_simulate(A: Array, B: Array, c: Array, u: Array, y0: Array, na: int, nb: int) -> Array:
    """Free run of the ARX model from ``u`` alone, the past outputs starting at ``y0``."""
    T, p = u.shape[0], y0.size
    upad = np.concatenate([np.repeat(u[:1], max(nb - 1, 0), axis=0), u])
    # u(t), u(t-1), ... u(t-nb+1) of every frame at once: the input part is known in advance
    ulag = np.concatenate([upad[nb - 1 - j : nb - 1 - j + T] for j in range(nb)], axis=1)
    drive = ulag @ B.T + c
    hist = np.tile(y0, na)  # y(t-1), ..., y(t-na)
    out = np.empty((T, p))
    for t in range(T):
        yt = drive[t] + A @ hist if na else drive[t]
        out[t] = yt
        if na:
            hist = np.concatenate([yt, hist[:-p]])
        if not np.all(np.abs(yt) < 1e12):
            out[t:] = np.nan
            break
    return out


class ARXBaseline:
    """ARX model ``y(t) = c + sum_{i=1}^{na} A_i y(t-i) + sum_{j=0}^{nb-1} B_j u(t-j) + e(t)``.

    Parameters
    ----------
    na : sequence of int, default (1, 2, 3)
        Output orders tried.
    nb : sequence of int, default (1, 3, 6)
        Input orders tried (``u(t) ... u(t - nb + 1)``).
    alphas : sequence of float, default (1e-2, 1.0, 100.0)
        Ridge penalties of the least-squares fit, on inputs standardised as in
        :class:`LaggedRidgeBaseline`.
    n_folds : int, default 5

    Attributes
    ----------
    na_, nb_, alpha_
        The orders and penalty whose free-run simulation of the held-out pieces (from their
        ``u`` alone, started at the training mean) has the lowest cross-validated mean
        squared error; an unstable fit diverges there and is never chosen.
    cv_mse_ : dict
    spectral_radius_ : float
        Of the AR part's companion matrix.
    residual_cov_ : ndarray of shape (p, p)
        Covariance of the out-of-fold simulation residuals at the chosen orders.

    Notes
    -----
    Fitted by regularised least squares of the one-step equation over every training sequence
    (rows never cross a sequence boundary), used in simulation: a new speech signal has no
    measured past motion, so the model runs on its own past outputs.
    """

    def __init__(
        self,
        na: Sequence[int] = (1, 2, 3),
        nb: Sequence[int] = (1, 3, 6),
        alphas: Sequence[float] = (1e-2, 1.0, 100.0),
        n_folds: int = 5,
    ) -> None:
        self.na = na
        self.nb = nb
        self.alphas = alphas
        self.n_folds = n_folds

    def _fit_ls(self, us, ys, na, nb, alpha):
        rows = [_arx_rows(u, y, na, nb) for u, y in zip(us, ys, strict=True)]
        X = np.concatenate([r[0] for r in rows])
        Y = np.concatenate([r[1] for r in rows])
        if X.shape[0] <= X.shape[1]:
            return None
        xm, ym = X.mean(axis=0), Y.mean(axis=0)
        Xc = X - xm
        coef = np.linalg.solve(Xc.T @ Xc + alpha * np.eye(X.shape[1]), Xc.T @ (Y - ym)).T
        p = Y.shape[1]
        A, B = coef[:, : na * p], coef[:, na * p :]
        c = ym - coef @ xm
        return A, B, c

    def fit(self, us, ys, groups: Sequence[int] | None = None) -> ARXBaseline:
        """Choose orders and penalty by cross-validated simulation, then fit on every frame."""
        uu, yy = _sequences(us, ys)
        allu = np.concatenate(uu)
        self.u_mean_ = allu.mean(axis=0)
        sd = allu.std(axis=0)
        self.u_scale_ = np.where(sd > 0, sd, 1.0)
        uu = [(u - self.u_mean_) / self.u_scale_ for u in uu]
        pieces = cv_pieces([y.shape[0] for y in yy], groups, self.n_folds)
        cu, cy = _cut(uu, pieces), _cut(yy, pieces)
        folds = _folds(pieces)
        n_val = sum(c.size for c in cy)
        mse: dict[tuple[int, int, float], float] = {}
        resid: dict[tuple[int, int, float], list[Array]] = {}
        for na in self.na:
            for nb in self.nb:
                for alpha in self.alphas:
                    key = (int(na), int(nb), float(alpha))
                    err, res = 0.0, []
                    for f in folds:
                        tr = [k for k, p in enumerate(pieces) if p.fold != f]
                        va = [k for k, p in enumerate(pieces) if p.fold == f]
                        fit = self._fit_ls([cu[k] for k in tr], [cy[k] for k in tr], *key)
                        if fit is None or not va:
                            err = math.inf
                            break
                        y0 = np.concatenate([cy[k] for k in tr]).mean(axis=0)
                        for k in va:
                            sim = _arx_simulate(*fit, cu[k], y0, key[0], key[1])
                            r = cy[k] - sim
                            err += float(np.sum(r**2)) if np.all(np.isfinite(r)) else math.inf
                            res.append(r)
                    mse[key] = err / max(n_val, 1)
                    resid[key] = res
        best = min(mse, key=lambda k: (mse[k], k[0], k[1], -k[2]))
        if not math.isfinite(mse[best]):
            raise InvalidSignalError(
                "every ARX order diverges or has too few training rows; give more training frames."
            )
        self.na_, self.nb_, self.alpha_ = best
        self.cv_mse_ = mse
        self.A_, self.B_, self.c_ = self._fit_ls(uu, yy, *best)
        self.y0_ = np.concatenate(yy).mean(axis=0)
        p = self.y0_.size
        comp = np.zeros((self.na_ * p, self.na_ * p))
        comp[:p] = self.A_
        comp[p:, :-p] = np.eye((self.na_ - 1) * p)
        self.spectral_radius_ = float(np.max(np.abs(np.linalg.eigvals(comp))))
        self.residual_cov_ = _cov(resid[best])
        self.n_outputs_ = p
        return self

    def predict(self, u: ArrayLike) -> Array:
        """Free-run simulation (T, p) from the test inputs ``u`` (T, m), started at the mean."""
        a = (_u(u) - self.u_mean_) / self.u_scale_
        return _arx_simulate(self.A_, self.B_, self.c_, a, self.y0_, self.na_, self.nb_)


class N4SIDBaseline:
    """A joint state-space model ``(u, y)`` of a given order by SIPPY's N4SID.

    Parameters
    ----------
    order : int
        State dimension (the evaluation gives ``n_det + n_stoch`` of the decoupled model).
    horizon : int or None
        Future (= past) horizon ``f``; SIPPY caps the order at ``f - 1``, so it is raised to
        ``order + 1`` when smaller (None: ``order + 1``).

    Attributes
    ----------
    A_, B_, C_, D_ : ndarray
    info_ : dict
        Order, horizon, spectral radius, SIPPY's printed output, and how the sequences were
        given (glued: SIPPY's ``system_identification`` takes one record).
    residual_cov_ : ndarray of shape (p, p)
        Covariance of the in-sample simulation residuals (one fit per fold would multiply the
        cost of the slowest baseline by the number of folds).

    Raises
    ------
    ImportError
        ``sippy_unipi`` is not installed (``make bench-install``).
    InvalidSignalError
        SIPPY fails, returns a model of another order, or one whose simulation diverges.

    Notes
    -----
    Simulated deterministically from the test ``u`` with zero initial state; inputs and
    outputs are centred on their training means.
    """

    def __init__(self, order: int, horizon: int | None = None) -> None:
        self.order = order
        self.horizon = horizon

    def fit(self, us, ys, groups: Sequence[int] | None = None) -> N4SIDBaseline:
        """Glue the training sequences and identify with SIPPY's N4SID."""
        from sippy_unipi import system_identification

        uu, yy = _sequences(us, ys)
        n = max(1, int(self.order))
        f = max(int(self.horizon or 0), n + 1)
        u, y = np.concatenate(uu), np.concatenate(yy)
        self.u_mean_, self.y_mean_ = u.mean(axis=0), y.mean(axis=0)
        out = io.StringIO()
        try:
            with contextlib.redirect_stdout(out):
                m = system_identification(
                    (y - self.y_mean_).T,
                    (u - self.u_mean_).T,
                    "N4SID",
                    SS_fixed_order=n,
                    SS_f=f,
                    SS_D_required=True,
                    SS_A_stability=True,
                )
            A, B, C, D = (np.asarray(getattr(m, k), dtype=np.float64) for k in "ABCD")
        except Exception as exc:  # a third-party failure: the caller records why
            raise InvalidSignalError(f"SIPPY N4SID failed: {exc!r}") from exc
        if A.shape != (n, n) or not np.all(np.isfinite(A)):
            raise InvalidSignalError(
                f"SIPPY N4SID returned A of shape {A.shape} for order {n} (horizon {f})."
            )
        self.A_, self.B_, self.C_, self.D_ = A, B, C, D
        rho = float(np.max(np.abs(np.linalg.eigvals(A))))
        fitted = [self.predict(uk) for uk in uu]
        if not all(np.all(np.isfinite(v)) for v in fitted):
            raise InvalidSignalError(
                f"SIPPY N4SID simulation diverged (spectral radius {rho:.3f})."
            )
        self.residual_cov_ = _cov([yk - v for yk, v in zip(yy, fitted, strict=True)])
        self.n_outputs_ = y.shape[1]
        self.info_ = {
            "order": n,
            "horizon": f,
            "spectral_radius": rho,
            "sequences": len(uu),
            "glued": len(uu) > 1,
            "note": "SIPPY's system_identification takes one record: the training sequences "
            "are glued end to end (their joins enter a few block rows)",
            "stdout": out.getvalue().strip(),
        }
        return self

    def predict(self, u: ArrayLike) -> Array:
        """Deterministic simulation (T, p) from ``u`` (T, m) with zero initial state."""
        a = _u(u) - self.u_mean_
        return simulate(self.A_, self.B_, self.C_, self.D_, a) + self.y_mean_


def sample_gaussian(
    prediction: ArrayLike, cov: ArrayLike, n_samples: int, rng: np.random.Generator
) -> Array:
    """Samples of a baseline: its prediction plus IID Gaussian noise of covariance ``cov``.

    Parameters
    ----------
    prediction : array_like of shape (T, p)
    cov : array_like of shape (p, p)
        The baseline's ``residual_cov_``.
    n_samples : int
    rng : numpy.random.Generator

    Returns
    -------
    ndarray of shape (n_samples, T, p)
    """
    y = np.asarray(prediction, dtype=np.float64)
    c = np.asarray(cov, dtype=np.float64)
    w, V = np.linalg.eigh((c + c.T) / 2.0)
    L = V * np.sqrt(np.clip(w, 0.0, None))
    z = rng.standard_normal((int(n_samples), y.shape[0], y.shape[1]))
    return y[None] + z @ L.T


def baseline_info(name: str, b: Any) -> dict[str, Any]:
    """What a fitted baseline chose (for the evaluation's metadata)."""
    info: dict[str, Any] = {}
    if isinstance(b, LaggedRidgeBaseline):
        info = {"window": b.window_, "alpha": b.alpha_, "cv_mse": min(b.cv_mse_.values())}
    elif isinstance(b, ARXBaseline):
        info = {
            "na": b.na_,
            "nb": b.nb_,
            "alpha": b.alpha_,
            "cv_mse": b.cv_mse_[(b.na_, b.nb_, b.alpha_)],
            "spectral_radius": b.spectral_radius_,
        }
    elif isinstance(b, N4SIDBaseline):
        info = dict(b.info_)
    info["residual_trace"] = float(np.trace(b.residual_cov_))
    return info


for _cls in (
    MeanShapeBaseline,
    NearestNeighbourBaseline,
    LaggedRidgeBaseline,
    ARXBaseline,
    N4SIDBaseline,
):
    register_component(_cls)  # fitted baselines are saved once per dataset (stages)
