"""Shape model: principal components of tracked point sets (paper section 3.2, eq. 2).

The shape at frame ``t`` is the vector ``s(t) in R^{2l}`` of the ``l`` tracked points
``(x_1, y_1, ..., x_l, y_l)``; it is represented by its coordinates ``y(t) in R^{kw}`` in the
principal subspace of the training frames::

    s(t) = s_mean + W y(t)                                                   (eq. 2)

:class:`ShapePCA` learns ``s_mean`` (``mean_``) and ``W`` (``components_.T``) from training
frames only; the caller slices the frames (fitting on test frames would leak them into the model).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from facedyn._validation import as_array, check_fitted, fix_signs, int_in_range
from facedyn.errors import InvalidSignalError

__all__ = ["ShapePCA", "motion_energy"]


def _as_points(points: ArrayLike, what: str = "points") -> NDArray[np.float64]:
    """Validate a point array of shape (T, l, 2) and return it as float64."""
    return as_array(
        points,
        what,
        ("n_frames", "n_points", 2),
        layout="with (x, y) in the last axis",
        fix="reshape tracks to (T, l, 2) before calling ShapePCA",
        at=("frame", "point"),
        nan_fix="interpolate or drop lost points before fitting the shape model",
    )


class ShapePCA:
    """Principal component model of point-set shapes, ``s(t) = s_mean + W y(t)`` (eq. 2).

    Parameters
    ----------
    n_components : int or None, default None
        Number ``kw`` of shape coordinates. ``None`` chooses the smallest ``kw`` whose
        components retain at least ``variance`` of the training variance.
    variance : float, default 0.95
        Fraction of variance to retain when ``n_components`` is None, in ``(0, 1]``.
    max_components : int or None, default None
        Most coordinates the variance rule may keep.

    Attributes
    ----------
    mean_ : ndarray of shape (n_points, 2)
        Mean shape ``s_mean`` (x, y pixels).
    components_ : ndarray of shape (kw, 2 * n_points)
        Orthonormal rows; ``W = components_.T``. Coordinates are ordered
        ``(x_1, y_1, x_2, y_2, ...)``. Sign fixed so the largest-magnitude loading is positive.
    explained_variance_ : ndarray of shape (kw,)
        Variance of each coordinate ``y_i(t)`` over the training frames (ddof=1).
    explained_variance_ratio_ : ndarray of shape (kw,)
        ``explained_variance_`` divided by the total training variance.
    singular_values_ : ndarray of shape (kw,)
        Singular values of the centred training matrix.
    n_components_ : int
        ``kw``.
    n_points_ : int
        ``l``, the number of points per frame.

    Notes
    -----
    Computed with a thin SVD of the centred ``(T, 2l)`` training matrix. At full rank
    (``kw = rank``) :meth:`inverse_transform` of :meth:`transform` reproduces the training
    frames to rounding error.

    References
    ----------
    P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion
    Driven by Speech", ECCV 2004, section 3.2, eq. (2).
    """

    def __init__(
        self,
        n_components: int | None = None,
        variance: float = 0.95,
        max_components: int | None = None,
    ) -> None:
        self.n_components = n_components
        self.variance = variance
        self.max_components = max_components

    def fit(
        self,
        points: ArrayLike,
        y: object = None,
        *,
        filled: ArrayLike | None = None,
        filled_weight: float = 1.0,
    ) -> ShapePCA:
        """Learn the mean shape and principal directions from training frames.

        Parameters
        ----------
        points : array_like of shape (n_frames, n_points, 2)
            Training point sets, (x, y) pixels. Must be finite.
        y : ignored
        filled : array_like of shape (n_frames, n_points), bool, optional
            True where a point was not measured but filled from its mesh neighbours
            (``~Tracks.valid``).
        filled_weight : float, default 1.0
            Weight in [0, 1] of the filled samples. Below 1, the subspace is fitted by EM:
            filled coordinates are replaced by ``w x + (1 - w) x_hat`` with ``x_hat`` the
            current rank-``kw`` reconstruction, 20 times (``w = 0``: they count as missing).

        Returns
        -------
        self : ShapePCA

        Raises
        ------
        InvalidSignalError
            Wrong shape, NaN/Inf, fewer than 2 frames, a constant shape, or a bad
            ``n_components`` / ``variance``.
        """
        arr = _as_points(points)
        n_frames, n_points, _ = arr.shape
        if n_frames < 2:
            raise InvalidSignalError(
                f"points has shape {arr.shape}: at least 2 training frames are needed to "
                "estimate shape variation; pass more frames."
            )
        if not (0.0 < float(self.variance) <= 1.0):
            raise InvalidSignalError(
                f"variance={self.variance!r} must be in (0, 1]; e.g. 0.95 keeps 95% of the "
                "variance."
            )
        X = arr.reshape(n_frames, 2 * n_points)
        if not 0.0 <= float(filled_weight) <= 1.0:
            raise InvalidSignalError(f"filled_weight={filled_weight!r} must be in [0, 1].")
        gaps = None
        if filled is not None and float(filled_weight) < 1.0:
            f = np.asarray(filled, bool)
            if f.shape != (n_frames, n_points):
                raise InvalidSignalError(
                    f"filled has shape {f.shape}, expected {(n_frames, n_points)} (one flag "
                    "per point and frame)."
                )
            gaps = np.repeat(f, 2, axis=1) if f.any() else None
        Z = X
        for _ in range(20 if gaps is not None else 1):
            mean = Z.mean(axis=0)
            Xc = Z - mean
            _, S, Vt = np.linalg.svd(Xc, full_matrices=False)
            if gaps is None:
                break
            k_em = self._rank(S, n_frames, n_points)
            R = mean + (Xc @ Vt[:k_em].T) @ Vt[:k_em]
            w = float(filled_weight)
            Z = np.where(gaps, w * X + (1.0 - w) * R, X)
        total = float(np.sum(S**2))
        if total <= 0.0 or S[0] <= 1e-12 * max(1.0, float(np.abs(X).max())):
            raise InvalidSignalError(
                f"points of shape {arr.shape} do not vary over the training frames (constant "
                "shape); a shape model needs motion: check the tracker output."
            )
        ratio_all = S**2 / total
        max_k = min(n_frames, 2 * n_points)
        if self.n_components is None:
            cum = np.cumsum(ratio_all)
            # Small tolerance so that a threshold hit exactly is not missed by rounding.
            k = int(np.searchsorted(cum, float(self.variance) - 1e-12) + 1)
            k = min(k, max_k)
            if self.max_components is not None:
                k = min(k, int(self.max_components))
        else:
            k = int_in_range(
                self.n_components,
                "n_components",
                1,
                max_k,
                hint=f"[1, min(n_frames, 2 * n_points)] for points of shape {arr.shape}",
            )
        Vt = Vt[:k]
        # Deterministic sign: largest-magnitude loading of each component positive.
        Vt = Vt * fix_signs(Vt)[:, None]

        self.mean_ = mean.reshape(n_points, 2)
        self.components_ = Vt
        self.singular_values_ = S[:k]
        self.explained_variance_ = S[:k] ** 2 / (n_frames - 1)
        self.explained_variance_ratio_ = ratio_all[:k]
        self.n_components_ = k
        self.n_points_ = n_points
        return self

    def _rank(self, S: NDArray[np.float64], n_frames: int, n_points: int) -> int:
        """The variance rule's ``kw`` for singular values ``S`` (or ``n_components``)."""
        if self.n_components is not None:
            return max(1, min(int(self.n_components), S.size))
        cum = np.cumsum(S**2) / max(float(np.sum(S**2)), 1e-300)
        k = int(np.searchsorted(cum, float(self.variance) - 1e-12) + 1)
        if self.max_components is not None:
            k = min(k, int(self.max_components))
        return max(1, min(k, S.size))

    def _check_fitted(self) -> None:
        check_fitted(self, "components_", "fit(points)")

    def transform(self, points: ArrayLike) -> NDArray[np.float64]:
        """Shape coordinates ``y(t) = W^T (s(t) - s_mean)``.

        Parameters
        ----------
        points : array_like of shape (n_frames, n_points, 2)

        Returns
        -------
        y : ndarray of shape (n_frames, kw)

        Raises
        ------
        InvalidSignalError
            Wrong shape (including a different ``n_points`` than at fit) or NaN/Inf.
        NotFittedError
            Called before :meth:`fit`.
        """
        self._check_fitted()
        arr = _as_points(points)
        if arr.shape[1] != self.n_points_:
            raise InvalidSignalError(
                f"points has shape {arr.shape} but the model was fitted on {self.n_points_} "
                "points per frame; use the same tracked points as at fit."
            )
        X = arr.reshape(arr.shape[0], -1) - self.mean_.reshape(-1)
        return X @ self.components_.T

    def inverse_transform(self, y: ArrayLike) -> NDArray[np.float64]:
        """Shapes from coordinates, ``s(t) = s_mean + W y(t)`` (eq. 2).

        Parameters
        ----------
        y : array_like of shape (n_frames, kw)

        Returns
        -------
        points : ndarray of shape (n_frames, n_points, 2)

        Raises
        ------
        InvalidSignalError
            ``y`` is not 2-D with ``kw`` columns, or contains NaN/Inf.
        NotFittedError
            Called before :meth:`fit`.
        """
        self._check_fitted()
        Y = np.asarray(y, dtype=np.float64)
        if Y.ndim != 2 or Y.shape[1] != self.n_components_:
            raise InvalidSignalError(
                f"y must have shape (n_frames, {self.n_components_}) for this model, got shape "
                f"{Y.shape}."
            )
        if not np.all(np.isfinite(Y)):
            raise InvalidSignalError(f"y of shape {Y.shape} contains NaN/Inf.")
        S = self.mean_.reshape(-1) + Y @ self.components_
        return S.reshape(Y.shape[0], self.n_points_, 2)

    def fit_transform(self, points: ArrayLike, y: object = None) -> NDArray[np.float64]:
        """Fit on ``points`` and return their coordinates, shape (n_frames, kw)."""
        return self.fit(points).transform(points)


def motion_energy(points: ArrayLike) -> NDArray[np.float64]:
    """Per-frame motion energy of a point set, shape (T,).

    Parameters
    ----------
    points : array_like of shape (T, l, 2)

    Returns
    -------
    ndarray of shape (T,)
        ``sum_i |p_i(t) - p_i(t-1)|^2`` (0 for frame 0): the visual series whose
        cross-correlation with the audio energy gives the audio-visual lead
        (:func:`facedyn.speech.features.estimate_lead`). Frames outside the tracked segments (NaN
        points) contribute 0.
    """
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 3 or pts.shape[2] != 2 or pts.shape[0] < 1:
        _as_points(pts)  # raises with the shape message
    d = np.nan_to_num(np.diff(pts, axis=0), nan=0.0, posinf=0.0, neginf=0.0)
    return np.concatenate([[0.0], np.einsum("tlk,tlk->t", d, d)])
