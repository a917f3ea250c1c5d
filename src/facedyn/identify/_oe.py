"""Output-error refinement of the deterministic subsystem of eq. (3) (private helper of
:mod:`facedyn.identify.sysid`, ``method="oe"``).

:func:`oe_refine` minimises the deterministic SIMULATION error over all training sequences,

    sum_k sum_t || W^{1/2} (y_k(t) - c_k - C x_k(t) - D u_k(t)) ||^2,
    x_k(t+1) = A x_k(t) + B u_k(t),

the criterion of an output-error model (Ljung 1999, sections 4.2 and 10.2): synthesis from
novel speech is a pure simulation, so this is the error that synthesis makes on the training
data. The parameters that enter the output linearly are eliminated by variable projection
(Golub and Pereyra 1973, 2003): for each value of the nonlinear parameters they are the
linear least-squares solution, and only the nonlinear ones are searched (L-BFGS-B). By the
envelope property of the projected cost, its gradient is the partial gradient of the full
cost at the least-squares solution, computed exactly by the adjoint (backward) recursion
through the simulation. The two initial-state conventions use the two separable splits
under which the elimination is exact:

* ``initial="rest"``: ``x_k(0) = (I - A)^{-1} B u_k(0)``, the state at rest for the first
  input (what synthesis of a new clip does). Nonlinear ``(A, B)``; linear ``(C, D, c_k)``,
  one regression of the outputs on the simulated states, the inputs and (with ``offsets``)
  a constant per sequence (per-sequence demeaning). The adjoint includes the gradient of
  the rest state, ``dx0 = (I - A)^{-1} (dA x0 + dB u0)``.
* ``initial="fitted"``: a free initial state per sequence (the DaISy metric's convention).
  ``C A^t x0_k`` is bilinear in ``(C, x0_k)``, so the split is the other one: nonlinear
  ``(A, C)``; linear ``(B, D, x0_k, c_k)`` by :func:`facedyn.identify._subspace.fit_bd_x0` (the same
  least squares that steps 1-2 use, so the subspace estimate is a projected point).

All sequences are simulated in one blocked pass (:func:`facedyn.identify._subspace.simulate_many`),
forward for the states and backward (time reversed, ``A^T``) for the adjoint, so one cost
and gradient over 200 clips of 75 frames costs milliseconds. The search runs in a
normalised basis (unit-covariance states of the start, unit-variance inputs, outputs of
unit mean square) and the result is mapped back to the start's state basis.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from facedyn._validation import as_array, int_in_range
from facedyn.errors import FacedynConvergenceWarning, InvalidSignalError
from facedyn.identify import _subspace as _ss

Array = NDArray[np.float64]
INITIAL = ("rest", "fitted")


@dataclass(frozen=True)
class OEResult:
    """Result of :func:`oe_refine`.

    Attributes
    ----------
    A, B, C, D : ndarray of shapes (n, n), (n, m), (p, n), (p, m)
        The refined deterministic model (the start's, if nothing better was found).
    offsets : list of ndarray of shape (p,)
        Output offset ``c_k`` of each sequence (zeros with ``offsets=False``).
    initial_states : list of ndarray of shape (n,)
        Initial state of each sequence: the rest state ``(I - A)^{-1} B u_k(0)`` or the
        fitted one.
    cost_start, cost_end : float
        Weighted training simulation error (sum of squares over all samples and outputs) of
        the start (with its nuisance fitted) and of the result; ``cost_end <= cost_start``.
    iterations : int
        Iterations of the search (0 if it did not run).
    converged : bool
        Whether the search met its tolerance before ``max_iter``.
    message : str
        What happened (the optimiser's message, a stabilised start, a start returned).
    """

    A: Array
    B: Array
    C: Array
    D: Array
    offsets: list[Array]
    initial_states: list[Array]
    cost_start: float
    cost_end: float
    iterations: int
    converged: bool
    message: str


# --------------------------------------------------------------------------- validation
def _matrix(x: Any, name: str, shape: tuple[int | None, int | None]) -> Array:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidSignalError(f"{name} must be a real 2-D array ({exc})") from exc
    ok = a.ndim == 2 and all(s is None or s == d for s, d in zip(shape, a.shape, strict=True))
    if not ok:
        want = "(" + ", ".join("?" if s is None else str(s) for s in shape) + ")"
        raise InvalidSignalError(f"{name} has shape {a.shape}; expected {want}")
    if not np.all(np.isfinite(a)):
        raise InvalidSignalError(f"{name} contains NaN or Inf; pass a finite start model")
    return a


def _sequences(xs: Any, what: str, width: int) -> list[Array]:
    if not isinstance(xs, (list, tuple)) or not xs:
        raise InvalidSignalError(
            f"{what} must be a non-empty list of arrays of shape (T_k, {width}), one per "
            f"sequence (time on axis 0)"
        )
    return [
        as_array(
            s,
            f"{what} sequence {k}",
            ("T_k", width),
            layout="(time on axis 0, T_k >= 1, the model's channels)",
            at=("sample", "channel"),
            nan_fix="interpolate or drop those samples first",
        )
        for k, s in enumerate(xs)
    ]


# --------------------------------------------------------------------------- the problem
#: sequences at most this long are simulated sample by sample, all at once (padded to the
#: longest, masked); longer ones by the blocked Toeplitz scheme of _subspace.simulate_many
_LOOP_MAX_T = 400


class _Problem:
    """Data in the normalised basis, and the projected cost with its adjoint gradient.

    Sequences are held padded to the longest, ``(K, T_max, .)`` with a mask; padded samples
    have zero input and zero residual, so they add nothing to the cost or the adjoint."""

    def __init__(self, us, ys, initial, offsets, w, su, sy):
        self.initial, self.offsets = initial, offsets
        self.us = [u / su for u in us]
        self.ys = [y * (np.sqrt(w) / sy) for y in ys]
        self.lengths = np.array([u.shape[0] for u in us])
        K, Tm = len(us), int(self.lengths.max())
        self.mask = np.arange(Tm)[None, :] < self.lengths[:, None]  # (K, Tm)
        self.U = np.zeros((K, Tm, us[0].shape[1]))
        self.Y = np.zeros((K, Tm, ys[0].shape[1]))
        for k, (u, y) in enumerate(zip(self.us, self.ys, strict=True)):
            self.U[k, : u.shape[0]] = u
            self.Y[k, : y.shape[0]] = y
        self.loop = Tm <= _LOOP_MAX_T
        self.full = bool(self.mask.all())
        self.Ym = self._mean(self.Y)
        self.Yc = self._demean(self.Y) if offsets else self.Y

    def _mean(self, Z: Array) -> Array:
        return Z.sum(axis=1) / self.lengths[:, None]  # padded samples are zero

    def _masked(self, Z: Array) -> Array:
        return Z if self.full else Z * self.mask[:, :, None]

    def _demean(self, Z: Array) -> Array:
        return self._masked(Z - self._mean(Z)[:, None, :])

    def _pad(self, zs: list[Array]) -> Array:
        out = np.zeros((*self.mask.shape, zs[0].shape[1]))
        for k, z in enumerate(zs):
            out[k, : z.shape[0]] = z
        return out

    def rest_states(self, A: Array, B: Array) -> Array | None:
        """``(I - A)^{-1} B u_k(0)`` of every sequence, (K, n); None if ``I - A`` is singular."""
        n = A.shape[0]
        with np.errstate(all="ignore"):
            try:
                X0 = np.linalg.solve(np.eye(n) - A, B @ self.U[:, 0].T).T
            except np.linalg.LinAlgError:
                return None
        return X0 if np.all(np.isfinite(X0)) else None

    def states(self, A: Array, B: Array, X0: Array) -> Array:
        """State trajectories ``(K, T_max, n)`` (zero on padded samples)."""
        n = A.shape[0]
        with np.errstate(all="ignore"):
            if not self.loop:
                xs = _ss.simulate_many(
                    A, B, np.eye(n), np.zeros((n, B.shape[1])), self.us, list(X0)
                )
                return self._pad(xs)
            BU = self.U @ B.T
            X = np.empty((*self.mask.shape, n))
            x, At = X0, A.T
            for t in range(X.shape[1]):
                X[:, t] = x
                x = x @ At + BU[:, t]
        return self._masked(X)

    def adjoint(self, A: Array, G: Array) -> Array:
        """``lambda(t) = G(t) + A^T lambda(t+1)``, ``lambda(T_k) = 0``, per sequence (``G``
        = ``dJ/dx(t)`` direct, zero on padded samples): the time-reversed simulation of
        ``A^T``."""
        n = A.shape[0]
        with np.errstate(all="ignore"):
            if not self.loop:
                rev = [G[k, :T][::-1] for k, T in enumerate(self.lengths)]
                lam = _ss.simulate_many(A.T, np.eye(n), A.T, np.eye(n), rev)
                return self._pad([v[::-1] for v in lam])
            L = np.empty_like(G)
            lam = np.zeros((G.shape[0], n))
            for t in range(G.shape[1] - 1, -1, -1):
                lam = G[:, t] + lam @ A
                L[:, t] = lam
        return L

    def linear(self, X: Array) -> tuple[Array, Array, Array, Array]:
        """Least squares of the outputs on ``[x, u]`` (+ an offset per sequence): the
        ``(C, D, c_k)`` of the rest convention and the residual (K, T_max, p)."""
        Phi = np.concatenate([X, self.U], axis=2)
        K, Tm, q = Phi.shape
        p = self.Y.shape[2]
        if self.offsets:
            Pm = self._mean(Phi)
            F = self._masked(Phi - Pm[:, None, :]).reshape(-1, q)
        else:
            F = Phi.reshape(-1, q)
        Yc = self.Yc.reshape(-1, p)
        Gm = F.T @ F
        sc = np.sqrt(np.clip(np.diag(Gm), np.finfo(float).tiny, None))
        Gs = Gm / np.outer(sc, sc)
        try:  # normal equations, column-scaled; least squares if they are ill-conditioned
            if np.linalg.cond(Gs) > 1e8:
                raise np.linalg.LinAlgError
            Th = np.linalg.solve(Gs, (F.T @ Yc) / sc[:, None]) / sc[:, None]
        except np.linalg.LinAlgError:
            Th = np.linalg.lstsq(F, Yc, rcond=None)[0]
        R = (Yc - F @ Th).reshape(K, Tm, p)
        n = X.shape[2]
        C, D = Th[:n].T, Th[n:].T
        cs = self.Ym - Pm @ Th if self.offsets else np.zeros((K, p))
        return C, D, cs, R

    def fitted(self, A: Array, C: Array):
        """``(B, D, x0_k, c_k)`` by least squares given ``(A, C)``, the states and residual."""
        with np.errstate(all="ignore"):
            B, D, x0s, cs = _ss.fit_bd_x0(A, C, self.us, self.ys, True, self.offsets)
        X = self.states(A, B, np.asarray(x0s))
        cs = np.asarray(cs)
        R = self._masked(self.Y - X @ C.T - self.U @ D.T - cs[:, None, :])
        return B, D, np.asarray(x0s), cs, X, R

    def evaluate(self, A: Array, P: Array, grad: bool = True):
        """Projected cost (and gradient) at ``A`` and ``P`` (= ``B`` for "rest", ``C`` for
        "fitted"); also the full model ``(A, B, C, D, X0, cs)``. ``cost = inf`` where the
        simulation overflows or ``I - A`` is singular."""
        try:
            if self.initial == "rest":
                B = P
                X0 = self.rest_states(A, B)
                if X0 is None:
                    return np.inf, None, None
                X = self.states(A, B, X0)
                if not np.all(np.isfinite(X)):
                    return np.inf, None, None
                C, D, cs, R = self.linear(X)
            else:
                C = P
                B, D, X0, cs, X, R = self.fitted(A, C)
        except (np.linalg.LinAlgError, ValueError):
            return np.inf, None, None
        f = float(np.sum(R**2))
        if not np.isfinite(f):
            return np.inf, None, None
        mdl = (A, B, C, D, X0, cs)
        if not grad:
            return f, None, mdl
        n = A.shape[0]
        lam = self.adjoint(A, (-2.0 * R.reshape(-1, R.shape[2]) @ C).reshape(*R.shape[:2], n))
        L1 = lam[:, 1:].reshape(-1, n)  # lambda(t+1) with x(t), t < T_k - 1 (zero beyond)
        dA = L1.T @ X[:, :-1].reshape(-1, n)
        if self.initial == "rest":
            dB = L1.T @ self.U[:, :-1].reshape(-1, self.U.shape[2])
            # x0 = (I - A)^{-1} B u0: lambda(0)^T dx0 = mu^T (dA x0 + dB u0)
            Mu = np.linalg.solve((np.eye(n) - A).T, lam[:, 0].T)
            dA += Mu @ X0
            dB += Mu @ self.U[:, 0]
            dP = dB
        else:
            dP = -2.0 * R.reshape(-1, R.shape[2]).T @ X.reshape(-1, n)  # dJ/dC
        g = np.concatenate([dA.ravel(), dP.ravel()])
        if not np.all(np.isfinite(g)):
            return np.inf, None, None
        return f, g, mdl


# --------------------------------------------------------------------------- the search
def _start_cost(A, B, C, D, us, ys, initial, offsets, w) -> tuple[float, list, list]:
    """Weighted simulation error of the given model with only its nuisance fitted."""
    n, p = A.shape[0], C.shape[0]
    sw = np.sqrt(w)
    total, x0s, cs = 0.0, [], []
    with np.errstate(all="ignore"):
        if initial == "rest":
            X0 = _rest(A, B, [u[0] for u in us])
            for u, y, x0 in zip(us, ys, X0, strict=True):
                r = y - _ss.simulate(A, B, C, D, u, x0)
                c = r.mean(axis=0) if offsets else np.zeros(p)
                total += float(np.sum(((r - c) * sw) ** 2))
                x0s.append(x0)
                cs.append(c)
        else:
            T = max(u.shape[0] for u in us)
            O_all = _ss.nuisance_regressors(A, C, T, offsets)
            for u, y in zip(us, ys, strict=True):
                r = (y - _ss.simulate(A, B, C, D, u)) * sw
                Ok = O_all[: u.shape[0]] * sw[None, :, None]
                z = np.linalg.lstsq(Ok.reshape(-1, Ok.shape[2]), r.reshape(-1), rcond=None)[0]
                total += float(np.sum((r.reshape(-1) - Ok.reshape(-1, Ok.shape[2]) @ z) ** 2))
                x0s.append(z[:n])
                cs.append(z[n:] if offsets else np.zeros(p))
    return (total if np.isfinite(total) else np.inf), x0s, cs


def _rest(A: Array, B: Array, u0s: list[Array]) -> list[Array]:
    n = A.shape[0]
    if n == 0:
        return [np.zeros(0) for _ in u0s]
    X0 = np.linalg.solve(np.eye(n) - A, B @ np.asarray(u0s).T).T
    return list(X0)


def _lbfgs(fun, x, max_iter: int, tol: float, memory: int = 20) -> tuple[int, bool, str]:
    """Limited-memory BFGS (Nocedal and Wright 2006, alg. 7.5) with a backtracking Armijo
    line search that treats an infeasible point (``fun`` returns ``inf``: an unstable ``A``,
    an overflow) as a rejected trial step, which scipy's line searches do not. ``fun``
    records the best point itself; returns ``(iterations, converged, message)``."""
    f, g = fun(x)
    S: list[Array] = []
    Yv: list[Array] = []
    for it in range(1, max_iter + 1):
        gn = float(np.linalg.norm(g))
        if gn == 0.0:
            return it - 1, True, "zero gradient"
        q = -g.copy()
        al = []
        for s, y in zip(reversed(S), reversed(Yv), strict=True):
            a = (s @ q) / (y @ s)
            al.append(a)
            q -= a * y
        q *= (S[-1] @ Yv[-1]) / (Yv[-1] @ Yv[-1]) if S else 0.1 / gn
        for (s, y), a in zip(zip(S, Yv, strict=True), reversed(al), strict=True):
            q += s * (a - (y @ q) / (y @ s))
        d, gd = q, float(g @ q)
        if not gd < 0:  # not a descent direction: restart from steepest descent
            S.clear()
            Yv.clear()
            d = -g * (0.1 / gn)
            gd = float(g @ d)
        t = 1.0
        for _ in range(40):
            f1, g1 = fun(x + t * d)
            if np.isfinite(f1) and f1 <= f + 1e-4 * t * gd:
                break
            if np.isfinite(f1):  # minimiser of the quadratic through f, gd and f1, safeguarded
                t = float(np.clip(-gd * t * t / (2.0 * (f1 - f - gd * t)), 0.1 * t, 0.5 * t))
            else:
                t *= 0.25
        else:
            return it - 1, False, "line search found no decrease (a local minimum within rounding)"
        s, y = t * d, g1 - g
        if s @ y > 1e-12 * np.linalg.norm(s) * np.linalg.norm(y):
            S.append(s)
            Yv.append(y)
            if len(S) > memory:
                S.pop(0)
                Yv.pop(0)
        rel = (f - f1) / max(abs(f), np.finfo(float).tiny)
        x, f, g = x + s, f1, g1
        if rel <= tol:
            return it, True, f"relative decrease {rel:.2g} <= tol"
    return max_iter, False, f"max_iter = {max_iter} reached"


def oe_refine(
    A: Array,
    B: Array,
    C: Array,
    D: Array,
    us: list[Array],
    ys: list[Array],
    *,
    initial: str = "rest",
    offsets: bool = True,
    max_iter: int = 200,
    radius: float = 0.999,
    weights: Array | None = None,
    tol: float = 1e-10,
) -> OEResult:
    """Refine ``(A, B, C, D)`` by minimising the deterministic simulation error.

    Parameters
    ----------
    A, B, C, D : ndarray of shapes (n, n), (n, m), (p, n), (p, m)
        The start (e.g. steps 1-2 of :class:`facedyn.identify.sysid.DecoupledSubspaceID`).
    us, ys : list of ndarray of shapes (T_k, m), (T_k, p)
        The training sequences, already centred by the caller.
    initial : {"rest", "fitted"}, default "rest"
        Each sequence's initial state: at rest for its first input,
        ``(I - A)^{-1} B u_k(0)``, or free (fitted by least squares inside the cost).
    offsets : bool, default True
        One free output offset ``c_k`` per sequence (eliminated inside the cost).
    max_iter : int, default 200
        Largest number of L-BFGS-B iterations.
    radius : float, default 0.999
        Steps to ``A`` with spectral radius ``>= radius`` are rejected (``np.inf``: no
        constraint). An unstable start is first stabilised (eigenvalues scaled inside the
        radius).
    weights : ndarray of shape (p,) or None
        Positive weight of each output's squared error (None: all 1).
    tol : float, default 1e-10
        Relative decrease of the cost below which the search stops.

    Returns
    -------
    OEResult
        With ``cost_end <= cost_start``: if the search finds nothing better than the start
        (with its nuisance fitted), the start is returned and ``message`` says so.

    Raises
    ------
    InvalidSignalError
        NaN/Inf, mismatched shapes or lengths, bad ``initial``, ``weights`` or ``radius``.

    Warns
    -----
    FacedynConvergenceWarning
        The search stopped at ``max_iter`` (recorded as ``converged=False``).

    Notes
    -----
    Variable projection (Golub and Pereyra 2003) over the nonlinear parameters (``(A, B)``
    for ``"rest"``, ``(A, C)`` for ``"fitted"``) with the linear ones solved by least squares
    at every evaluation, exact adjoint gradients, L-BFGS-B (see the module docstring).

    References
    ----------
    L. Ljung, "System Identification: Theory for the User", 2nd ed., Prentice Hall 1999,
    sections 4.2 (output-error model structure) and 10.2.
    G. Golub, V. Pereyra, "Separable nonlinear least squares: the variable projection method
    and its applications", Inverse Problems 19 (2003) R1-R26.
    """
    A = _matrix(A, "A", (None, None))
    n = A.shape[0]
    if A.shape[1] != n:
        raise InvalidSignalError(f"A has shape {A.shape}; it must be square (n, n)")
    B = _matrix(B, "B", (n, None))
    m = B.shape[1]
    C = _matrix(C, "C", (None, n))
    p = C.shape[0]
    D = _matrix(D, "D", (p, m))
    us = _sequences(us, "us", m)
    ys = _sequences(ys, "ys", p)
    if len(us) != len(ys):
        raise InvalidSignalError(f"got {len(us)} input sequences but {len(ys)} output sequences")
    for k, (u, y) in enumerate(zip(us, ys, strict=True)):
        if u.shape[0] != y.shape[0]:
            raise InvalidSignalError(
                f"sequence {k}: u has {u.shape[0]} samples but y has {y.shape[0]}; inputs and "
                f"outputs must be sampled at the same instants"
            )
    if initial not in INITIAL:
        raise InvalidSignalError(f"initial must be 'rest' or 'fitted', got {initial!r}")
    w = np.ones(p) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (p,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
        raise InvalidSignalError(
            f"weights must be None or {p} positive finite numbers (one per output), got {weights!r}"
        )
    radius = float(radius)
    if not radius > 0:
        raise InvalidSignalError(f"radius must be > 0 (np.inf: unconstrained), got {radius!r}")
    int_in_range(max_iter, "max_iter", 0)
    offsets = bool(offsets)

    def result(Am, Bm, Cm, Dm, x0s, cs, c_end, it, conv, msg):
        return OEResult(
            Am.copy(), Bm.copy(), Cm.copy(), Dm.copy(),
            [np.asarray(c, float).copy() for c in cs],
            [np.asarray(x, float).copy() for x in x0s],
            float(cost_start), float(c_end), int(it), bool(conv), msg,
        )  # fmt: skip

    if initial == "rest" and n and abs(np.linalg.det(np.eye(n) - A)) < 1e-300:
        raise InvalidSignalError("I - A is singular: A has an eigenvalue 1, no rest state exists")
    cost_start, x0s0, cs0 = _start_cost(A, B, C, D, us, ys, initial, offsets, w)
    start = (A, B, C, D, x0s0, cs0)
    if n == 0 or max_iter == 0:
        why = "n = 0: no dynamics to refine" if n == 0 else "max_iter = 0"
        return result(*start, cost_start, 0, True, f"{why}; the start is returned")

    notes = []
    A1 = A
    rho = _ss.spectral_radius(A)
    if rho >= radius * (1 - 1e-5):
        # unstable, or poles on the radius (where steps 1-2 put the ones they stabilised):
        # pulled just inside, so that the search has room to move them
        A1, moved = _ss.stabilize_matrix(A, radius * (1 - 1e-4))
        what = "outside" if rho >= radius * (1 + 1e-9) else "on"
        notes.append(
            f"the start had eigenvalue(s) {np.round(moved, 4).tolist()} {what} radius "
            f"{radius}: moved onto radius {radius * (1 - 1e-4):.6g} before the search"
        )
    # normalised basis: unit-variance inputs, unit mean-square weighted outputs, states of
    # unit covariance along the start's simulation
    su = np.concatenate(us).std(axis=0)
    su = np.where(su > 0, su, 1.0)
    Yw = np.concatenate(ys) * np.sqrt(w)
    sy = float(np.sqrt(np.mean(Yw**2))) or 1.0
    prob = _Problem(us, ys, initial, offsets, w, su, sy)
    sc_out = np.sqrt(w) / sy
    if initial == "rest":
        x0 = prob.rest_states(A1, B / su)
        X = prob.states(A1, B / su, x0) if x0 is not None else None
    else:
        X = prob.fitted(A1, C * sc_out[:, None])[4]
    if X is None or not np.all(np.isfinite(X)):
        return result(*start, cost_start, 0, False, "the start's simulation overflowed")
    Xf = X[prob.mask]
    S = Xf.T @ Xf / Xf.shape[0]
    try:
        L = _ss.chol_lower(S)
    except np.linalg.LinAlgError:
        L = np.eye(n)
    # x = L x': A' = L^{-1} A L, B' = L^{-1} B, C' = C L
    An = np.linalg.solve(L, A1 @ L)
    if initial == "rest":
        Pn = np.linalg.solve(L, B / su)
    else:
        Pn = (C * sc_out[:, None]) @ L
    nA = n * n
    shapeP = Pn.shape

    # feasible up to rounding (a pole the caller put on the radius stays allowed there)
    bound = max(radius, _ss.spectral_radius(An) + 1e-12)
    f0 = prob.evaluate(An, Pn, grad=False)[0]
    if not np.isfinite(f0) or f0 <= 0:
        return result(*start, cost_start, 0, False, "the start's projected cost is not finite")
    scale = 1.0 / f0
    best = {"f": f0, "th": np.concatenate([An.ravel(), Pn.ravel()])}

    def fun(th):
        Ak = th[:nA].reshape(n, n)
        if bound < np.inf and _ss.spectral_radius(Ak) >= bound:
            return np.inf, np.zeros_like(th)
        f, g, _ = prob.evaluate(Ak, th[nA:].reshape(shapeP))
        if not np.isfinite(f):
            return np.inf, np.zeros_like(th)
        if f < best["f"]:
            best["f"], best["th"] = f, th.copy()
        return f * scale, g * scale

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        it, conv, msg = _lbfgs(fun, best["th"].copy(), int(max_iter), tol)
    th = best["th"]
    Ab, Pb = th[:nA].reshape(n, n), th[nA:].reshape(shapeP)
    mdl = prob.evaluate(Ab, Pb, grad=False)[2]
    An_, Bn_, Cn_, Dn_ = mdl[:4]
    # back to the caller's units and the start's state basis
    Ao = L @ An_ @ np.linalg.inv(L)
    Bo = (L @ Bn_) / su
    Co = (Cn_ @ np.linalg.inv(L)) / sc_out[:, None]
    Do = Dn_ / su / sc_out[:, None]
    # the nuisance (and the cost) of the result in the caller's coordinates, by the same
    # least squares as the start's: exact there even where an unstable model amplifies the
    # rounding of a change of basis
    cost_end, x0o, cso = _start_cost(Ao, Bo, Co, Do, us, ys, initial, offsets, w)
    if not cost_end < cost_start:
        notes.append(
            f"the search found no cost below the start's {cost_start:.6g} (it ended at "
            f"{cost_end:.6g}): the start is returned"
        )
        return result(*start, cost_start, it, conv, "; ".join([msg, *notes]))
    if not conv and it >= max_iter:
        warnings.warn(
            f"oe_refine stopped at max_iter={max_iter} (cost {cost_start:.6g} -> "
            f"{cost_end:.6g}); raise max_iter for a tighter optimum",
            FacedynConvergenceWarning,
            stacklevel=2,
        )
    return result(Ao, Bo, Co, Do, x0o, cso, cost_end, it, conv, "; ".join([msg, *notes]))
