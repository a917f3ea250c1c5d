"""Private numerics of :mod:`facedyn.identify.sysid`: block-Hankel Gram matrices (plain and within
sequence), batched simulation, least-squares input matrices and per-sequence nuisance (initial
states, offsets), CCA stochastic realization, order criteria, the prediction-error
refinement, stabilisation and random test systems.

Everything works on lists of sequences: a block-Hankel window never crosses the boundary
between two sequences, and many short sequences are simulated in one pass. Memory is
``O(block^2)`` for the Gram matrices (from lagged products, exact), ``O(T n m)`` for the
least-squares products of ``B`` and ``D`` when ``A`` is diagonalizable (``O(T p n m)``
otherwise) and ``O(T_k p n_theta)`` for the refinement's Jacobian of one sequence.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

Array = NDArray[np.float64]

_SIM_BLOCK = 64


# --------------------------------------------------------------------------- Hankel Gram
def hankel_gram(seqs: Sequence[Array], window: int, demean: bool = False) -> tuple[Array, int]:
    """Sum over all windows of ``w(t) = [z(t); z(t+1); ...; z(t+window-1)]`` of ``w w^T``.

    ``seqs`` are arrays of shape ``(T_k, d)``; windows are taken inside each sequence only.
    Returns the Gram matrix of shape ``(window*d, window*d)`` (block ``k`` = lag ``k``) and the
    number of windows ``N``. With ``demean`` every window has the mean window of its own
    sequence subtracted (``sum_t (w(t) - wbar_k)(w(t) - wbar_k)^T``, the "within" Gram of a
    model with one unknown constant per sequence): a constant added to a whole sequence then
    leaves the result exactly unchanged.

    The block ``(i, j)``, ``i >= j``, equals ``sum_{tau=j}^{j+N-1} z(tau+i-j) z(tau)^T``: the
    full lagged product sum ``R_{i-j}`` minus the head and tail terms outside the range, which
    involve only the first and last ``window`` samples. The cost is therefore
    ``O(T window d^2)`` (not ``O(T (window d)^2)`` as for the explicit Hankel product) and
    the memory ``O((window d)^2 + T d)``; the result is exact, not a Toeplitz approximation.
    Sequences shorter than ``window`` hold no window and add nothing.
    """
    d = seqs[0].shape[1]
    L = window
    G = np.zeros((L, L, d, d))
    zs = [z for z in (np.asarray(s, dtype=np.float64) for s in seqs) if z.shape[0] >= L]
    if not zs:
        return G.transpose(0, 2, 1, 3).reshape(L * d, L * d), 0
    ns = np.array([z.shape[0] - L + 1 for z in zs])  # windows per sequence
    # All sequences at once, lag by lag (a loop over lags, not over sequences and lags):
    # - the full lagged sums from one product over the sequences laid end to end with L
    #   zero rows after each, so that no product of lag < L pairs two sequences;
    # - the head and tail terms from the first and the last L samples of every sequence.
    Z = np.concatenate([np.vstack([z, np.zeros((L, d))]) for z in zs])
    first = np.stack([z[:L] for z in zs])  # (n, L, d)
    last = np.stack([z[-L:] for z in zs])  # (n, L, d): sample T - L + i at i
    rows = Z.shape[0]
    for k in range(L):
        full = Z[k:].T @ Z[: rows - k]  # sum over sequences of sum_tau z(tau+k) z(tau)^T
        nj = L - k  # j = 0..L-1-k
        head = np.zeros((nj, d, d))
        tail = np.zeros((nj, d, d))
        if nj > 1:
            # head(j) = sum_{tau<j}: cumulative over tau = 0..nj-2
            hz = np.einsum("nta,ntb->tab", first[:, k : k + nj - 1], first[:, : nj - 1])
            head[1:] = np.cumsum(hz, axis=0)
            # tail(j) = sum_{tau=j+T-L+1}^{T-1-k}: tau = T-L+1 .. T-1-k (nj-1 terms)
            tz = np.einsum("nta,ntb->tab", last[:, 1 + k :], last[:, 1 : L - k])
            tail[: nj - 1] = np.cumsum(tz[::-1], axis=0)[::-1]
        blocks = full[None] - head - tail  # (nj, d, d), block (j+k, j)
        jj = np.arange(nj)
        G[jj + k, jj] += blocks
        if k:
            G[jj, jj + k] += blocks.transpose(0, 2, 1)
    if demean:
        # the mean window of each sequence: wbar[i] = mean of z(t + i) over its windows
        cs = [np.concatenate([np.zeros((1, d)), np.cumsum(z, axis=0)]) for z in zs]
        wbar = np.stack([(c[n : n + L] - c[:L]) / n for c, n in zip(cs, ns, strict=True)])
        W = wbar.reshape(len(zs), L * d)  # sum_k N_k wbar_k wbar_k^T, as one product
        G -= ((W * ns[:, None]).T @ W).reshape(L, d, L, d).transpose(0, 2, 1, 3)
    return G.transpose(0, 2, 1, 3).reshape(L * d, L * d), int(ns.sum())


def chol_lower(S: Array, rel_jitter: float = 1e-12) -> Array:
    """Lower Cholesky factor of a symmetric positive semidefinite matrix (jittered if needed)."""
    S = 0.5 * (S + S.T)
    scale = max(float(np.trace(S)) / max(S.shape[0], 1), np.finfo(float).tiny)
    jitter = rel_jitter * scale
    for _ in range(12):
        try:
            return np.linalg.cholesky(S + jitter * np.eye(S.shape[0]))
        except np.linalg.LinAlgError:
            jitter *= 100.0
    raise np.linalg.LinAlgError("covariance is not positive semidefinite")


def inv_sqrt_solve(L: Array, X: Array) -> Array:
    """``L^{-1} X`` for lower-triangular ``L``."""
    return sla.solve_triangular(L, X, lower=True)


# --------------------------------------------------------------------------- simulation
def _powers(A: Array, k: int) -> Array:
    n = A.shape[0]
    P = np.empty((k + 1, n, n))
    P[0] = np.eye(n)
    for i in range(1, k + 1):
        P[i] = A @ P[i - 1]
    return P


def _block(T: int) -> int:
    """Block length for ``T`` samples: at most ``_SIM_BLOCK``, with little padding."""
    T = max(int(T), 1)
    return -(-T // -(-T // _SIM_BLOCK))


def _blocks(ws: Sequence[Array], Lb: int) -> tuple[Array, Array, list[int]]:
    """Stack sequences into zero-padded blocks ``(n_blocks, Lb, q)``; flag each sequence's
    first block (where the carried state is reset) and return the blocks per sequence."""
    q = ws[0].shape[1]
    nbs = [-(-w.shape[0] // Lb) for w in ws]
    W = np.zeros((sum(nbs), Lb, q))
    first = np.zeros(sum(nbs), bool)
    c0 = 0
    for w, k in zip(ws, nbs, strict=True):
        if not k:  # an empty sequence has no block (and flags none)
            continue
        flat = W[c0 : c0 + k].reshape(k * Lb, q)
        flat[: w.shape[0]] = w
        first[c0] = True
        c0 += k
    return W, first, nbs


def _unblock(Y: Array, ws: Sequence[Array], nbs: list[int], Lb: int) -> list[Array]:
    flat = Y.reshape(Y.shape[0] * Lb, *Y.shape[2:])
    out, r = [], 0
    for w, k in zip(ws, nbs, strict=True):
        out.append(flat[r : r + w.shape[0]])
        r += k * Lb
    return out


def forced_responses(A: Array, B: Array, C: Array, ws: Sequence[Array]) -> list[Array]:
    """Zero-state outputs ``y = C x`` of ``x+ = A x + B w`` for each sequence ``w`` (T_k, q).

    Computed in blocks: the forced response inside a block is one Toeplitz product with the
    Markov parameters ``C A^k B``, and the block-initial states are carried by a short loop
    over blocks (reset at each sequence's first block), so the cost is
    ``O(T * block * p * q)`` without a Python loop over samples, for any number of
    sequences at once.
    """
    n, p, q = A.shape[0], C.shape[0], B.shape[1]
    if n == 0:
        return [np.zeros((w.shape[0], p)) for w in ws]
    Lb = _block(max(w.shape[0] for w in ws))
    W, _, nbs = _blocks(ws, Lb)
    nb = W.shape[0]
    P = _powers(A, Lb)  # A^0..A^Lb
    CP = C @ P[:Lb]  # C A^k, k = 0..Lb-1
    M = np.zeros((Lb, p, q))  # Markov parameters M[k] = C A^(k-1) B, k >= 1
    M[1:] = CP[: Lb - 1] @ B
    idx = np.arange(Lb)
    lag = idx[:, None] - idx[None, :]
    Tz = np.where((lag > 0)[:, :, None, None], M[np.clip(lag, 0, Lb - 1)], 0.0)  # (k,i,p,q)
    Tm = Tz.transpose(0, 2, 1, 3).reshape(Lb * p, Lb * q)
    Wf = W.reshape(nb, Lb * q)
    Y = (Wf @ Tm.T).reshape(nb, Lb, p)
    # state at the end of each block from its own inputs: sum_i A^(Lb-1-i) B w_i
    PB = (P[Lb - 1 :: -1] @ B).transpose(1, 0, 2).reshape(n, Lb * q)
    Xend = Wf @ PB.T  # (nb, n)
    # the state at the start of each block: 0 at a sequence's first block, else carried from
    # the block before; one step for every sequence's j-th block at once
    ALb = P[Lb]
    Xstart = np.zeros((nb, n))
    starts = np.cumsum([0, *nbs[:-1]])
    pos = np.arange(nb) - np.repeat(starts, nbs)  # each block's index in its sequence
    for j in range(1, max(nbs, default=0)):
        c = np.flatnonzero(pos == j)
        Xstart[c] = Xstart[c - 1] @ ALb.T + Xend[c - 1]
    Y += (Xstart @ CP.reshape(Lb * p, n).T).reshape(nb, Lb, p)
    return _unblock(Y, ws, nbs, Lb)


def simulate_many(
    A: Array, B: Array, C: Array, D: Array, us: Sequence[Array], x0s=None
) -> list[Array]:
    """:func:`simulate` of several sequences (``x0s``: list of initial states or None)."""
    ys = forced_responses(A, B, C, us)
    if x0s is not None and A.shape[0]:
        O = free_response(A, C, max(u.shape[0] for u in us))
        ys = [y if x0 is None else y + O[: y.shape[0]] @ x0 for y, x0 in zip(ys, x0s, strict=True)]
    return [y + u @ D.T for y, u in zip(ys, us, strict=True)]


def simulate(A: Array, B: Array, C: Array, D: Array, u: Array, x0: Array | None = None) -> Array:
    """Output of ``x+ = A x + B u``, ``y = C x + D u`` from ``x0`` (zeros if None); (T, p)."""
    return simulate_many(A, B, C, D, [u], None if x0 is None else [x0])[0]


def free_response(A: Array, C: Array, T: int) -> Array:
    """Stacked ``C A^t`` for t = 0..T-1, shape (T, p, n)."""
    n = A.shape[0]
    p = C.shape[0]
    out = np.empty((T, p, n))
    if T == 0:
        return out
    Lb = min(_SIM_BLOCK, T)
    P = _powers(A, Lb)
    CP = C @ P[:Lb]  # (Lb, p, n): C A^k
    Ak = np.eye(n)
    for a in range(0, T, Lb):
        b = min(T, a + Lb)
        out[a:b] = CP[: b - a] @ Ak
        Ak = P[Lb] @ Ak
    return out


# --------------------------------------------------------------------------- least squares
def input_sensitivity(A: Array, C: Array, u: Array) -> Array:
    """``Z[t, :, l, j] = sum_{k<t} C A^(t-1-k) e_l u_j(k)``: d y(t) / d B[l, j], (T, p, n, m).

    Same blocked scheme as :func:`channel_responses`, with one GEMM for all ``(l, j)``.
    """
    return input_sensitivity_many(A, C, [u])[0]


def input_sensitivity_many(A: Array, C: Array, us: Sequence[Array]) -> list[Array]:
    """:func:`input_sensitivity` of several sequences (each from a zero state) in one pass.

    Each sequence is padded to whole blocks and the block-initial state is reset at the
    first block of every sequence, so many short sequences cost one set of GEMMs.
    """
    m = us[0].shape[1]
    n = A.shape[0]
    p = C.shape[0]
    Lb = _block(max(u.shape[0] for u in us))
    W, first, nbs = _blocks(us, Lb)
    nb = W.shape[0]
    P = _powers(A, Lb)
    CP = np.einsum("pn,knm->kpm", C, P[:Lb])  # (Lb, p, n): C A^k
    M = np.zeros((Lb, p, n))
    M[1:] = CP[: Lb - 1]  # M[k] = C A^(k-1)
    idx = np.arange(Lb)
    lag = idx[:, None] - idx[None, :]
    Tz = np.where((lag > 0)[:, :, None, None], M[np.clip(lag, 0, Lb - 1)], 0.0)  # (k,i,p,n)
    Tm = np.ascontiguousarray(Tz.transpose(0, 2, 3, 1)).reshape(Lb * p * n, Lb)
    Wm = np.ascontiguousarray(W.transpose(1, 0, 2)).reshape(Lb, nb * m)
    Y = (Tm @ Wm).reshape(Lb, p, n, nb, m).transpose(3, 0, 1, 2, 4)  # (c, k, p, n, m)
    PB = P[Lb - 1 :: -1]  # (i, n, n): A^(Lb-1-i)
    Xend = (
        (np.ascontiguousarray(PB.transpose(1, 2, 0)).reshape(n * n, Lb) @ Wm)
        .reshape(n, n, nb, m)
        .transpose(2, 0, 1, 3)
    )  # (c, n, l, j): sum_i A^(Lb-1-i)[:, l] u_j(i)
    xs = np.zeros((n, n, m))
    Xstart = np.empty((nb, n, n, m))
    ALb = P[Lb]
    for c in range(nb):
        if first[c]:
            xs = np.zeros((n, n, m))
        Xstart[c] = xs
        xs = np.einsum("ab,blj->alj", ALb, xs) + Xend[c]
    free = (CP.reshape(Lb * p, n) @ Xstart.transpose(1, 0, 2, 3).reshape(n, nb * n * m)).reshape(
        Lb, p, nb, n, m
    )
    return _unblock(Y + free.transpose(2, 0, 1, 3, 4), us, nbs, Lb)


def nuisance_regressors(A: Array, C: Array, T: int, offsets: bool) -> Array:
    """Regressors of the per-sequence nuisance ``[x0; c]`` in ``y(t) = C A^t x0 + c + ...``.

    Returns (T, p, n + q) with ``q = p`` if ``offsets`` else 0: the free response ``C A^t``
    and, for the offset ``c``, the identity at every sample.
    """
    p = C.shape[0]
    O = free_response(A, C, T) if A.shape[0] else np.zeros((T, p, 0))
    if not offsets:
        return O
    return np.concatenate([O, np.broadcast_to(np.eye(p), (T, p, p))], axis=2)


def _modal(A: Array, max_cond: float = 1e6) -> tuple[Array, Array, Array] | None:
    """``(lambda, V, V^{-1})`` of a diagonalizable ``A`` with well-conditioned eigenvectors
    (``cond(V) <= max_cond``), else None."""
    lam, V = np.linalg.eig(A)
    with np.errstate(all="ignore"):
        cond = np.linalg.cond(V)
    if not (np.all(np.isfinite(lam)) and np.isfinite(cond) and cond <= max_cond):
        return None
    return lam, V, np.linalg.inv(V)


def _modal_filters_padded(lam: Array, U: Array) -> Array:
    """``F[k, t, l, j] = sum_{s<t} lambda_l^(t-1-s) U[k, s, j]`` for sequences padded to one
    length, ``U`` (K, T, m): (K, T, n, m) complex, the input responses of the modes of ``A``,
    one first-order filter each (a sequence's padding after its end leaves its own samples
    as they are)."""
    from scipy.signal import lfilter  # here: loading a model needs no scipy.signal

    K, T, m = U.shape
    F = np.empty((T, lam.shape[0], K * m), complex)
    Ut = U.transpose(1, 0, 2).reshape(T, K * m)
    for i, lm in enumerate(lam):
        F[:, i] = lfilter([0.0, 1.0], [1.0, -lm], Ut, axis=0)
    return F.reshape(T, lam.shape[0], K, m).transpose(2, 0, 1, 3)


def _modal_filters(lam: Array, us: Sequence[Array]) -> list[Array]:
    """:func:`_modal_filters_padded` of each sequence, (T_k, n, m) complex."""
    U = np.zeros((len(us), max(u.shape[0] for u in us), us[0].shape[1]))
    for k, u in enumerate(us):
        U[k, : u.shape[0]] = u
    F = _modal_filters_padded(lam, U)
    return [F[k, : u.shape[0]] for k, u in enumerate(us)]


def fit_bd_x0(
    A: Array,
    C: Array,
    us: Sequence[Array],
    ys: Sequence[Array],
    with_d: bool = True,
    offsets: bool = False,
) -> tuple[Array, Array, list[Array], list[Array]]:
    """``B``, ``D`` and, per sequence, an initial state (and an offset) by linear least squares
    given ``A, C``.

    ``y_k(t) = c_k + C A^t x0_k + sum_j C A^(t-1-j) B u_k(j) + D u_k(t)`` is linear in
    ``(vec B, vec D)`` and the nuisance ``(x0_k, c_k)`` of each sequence ``k`` (``c_k = 0``
    unless ``offsets``). Small problems are solved densely by ``lstsq`` (one block of nuisance
    columns per sequence). Large ones use structured normal equations (the ``D`` regressors
    are ``e_i u_j(t)``, never formed), column-scaled, with each sequence's nuisance eliminated
    by a Schur complement and recovered afterwards. For those, when ``A`` is diagonalizable
    with well-conditioned eigenvectors ``V``, the ``B`` regressors ``Z = C V F V^{-1}`` are
    never formed either: their products come from the ``n m`` first-order mode filters ``F``
    of the input (``O(T n m)`` instead of ``O(T p n m)`` memory and a block factor less time);
    otherwise from :func:`input_sensitivity_many`. Returns ``(B, D, x0s, cs)``.
    """
    n = A.shape[0]
    p = C.shape[0]
    m = us[0].shape[1]
    nB, nD = n * m, (p * m if with_d else 0)
    nt = nB + nD
    nz = n + (p if offsets else 0)
    K = len(us)
    n_rows = sum(u.shape[0] for u in us) * p
    dense = n_rows * (nt + nz * K) <= 400_000
    modal = None if (dense or not n) else _modal(A)
    if modal is not None:
        lam, V, Vi = modal
        CV = C @ V
        Mh = CV.conj().T @ CV
        Fs = _modal_filters(lam, us)
    elif n:
        Zs = input_sensitivity_many(A, C, us)
    if dense:
        Mx = np.zeros((n_rows, nt + nz * K))
        rhs = np.zeros(n_rows)
    NtN = np.zeros((nt, nt))
    Nty = np.zeros(nt)
    keep = []
    Oinv: dict[int, Array] = {}
    paths: dict[tuple, list] = {}

    def es(expr: str, *ops: Array) -> Array:
        """``np.einsum`` with its contraction path computed once per expression and shapes
        (the same for every sequence of one length)."""
        key = (expr, *(o.shape for o in ops))
        if key not in paths:
            paths[key] = np.einsum_path(expr, *ops, optimize="greedy")[0]
        return np.einsum(expr, *ops, optimize=paths[key])

    r = 0
    O_all = nuisance_regressors(A, C, max(u.shape[0] for u in us), offsets)
    for k, (u, y) in enumerate(zip(us, ys, strict=True)):
        T = u.shape[0]
        O = O_all[:T]
        Of = O.reshape(T * p, nz)
        if dense:
            Z = Zs[k].reshape(T, p, nB) if n else np.zeros((T, p, 0))
            blk = Mx[r : r + T * p]
            blk[:, :nB] = Z.reshape(T * p, nB)
            if with_d:
                ZD = np.zeros((T, p, p, m))
                for i in range(p):
                    ZD[:, i, i, :] = u
                blk[:, nB:nt] = ZD.reshape(T * p, nD)
            blk[:, nt + nz * k : nt + nz * (k + 1)] = Of
            rhs[r : r + T * p] = y.reshape(-1)
            r += T * p
            continue
        N = np.zeros((nt, nt))
        Ny = np.zeros(nt)
        OtP = np.zeros((nz, nt))
        if modal is not None:
            F = Fs[k]
            Ff = F.reshape(T, nB)
            Fh = (Ff.conj().T @ Ff).reshape(n, m, n, m) * Mh[:, None, :, None]
            N[:nB, :nB] = es("la,ljkq,kb->ajbq", Vi.conj(), Fh, Vi).real.reshape(nB, nB)
            Ny[:nB] = es("la,tlj,tl->aj", Vi, F, y @ CV).real.reshape(nB)
            # nuisance x B: sum_t O(t)^T C V F(t) V^{-1}, with C A^t = C V L^t V^{-1} for x0
            # and the identity for the offset, so O is never multiplied through
            X = np.zeros((nz, n, m), complex)
            pw = np.ones((n, T), complex)  # lambda^t
            if T > 1:
                pw[:, 1:] = np.cumprod(np.broadcast_to(lam[:, None], (n, T - 1)), axis=1)
            G = pw @ Ff  # (n, n m): sum_t lambda^t F(t)
            McV = (CV.T @ CV)[:, :, None] * Vi[:, None, :]  # (l', l, b)
            X[:n] = np.einsum("klb,klj->blj", McV, G.reshape(n, n, m)[:, :, :])
            if nz > n:
                X[n:] = np.einsum("il,lj->ilj", CV, F.sum(axis=0))
            OtP[:, :nB] = np.einsum("la,blj->baj", Vi, X).real.reshape(nz, nB)
            if with_d:
                FU = np.einsum("tlj,tq->ljq", F, u)
                ZtD = es("il,la,ljq->ajiq", CV, Vi, FU).real.reshape(nB, nD)
        elif n:
            Z = Zs[k].reshape(T, p, nB)
            Zf = Z.reshape(T * p, nB)
            N[:nB, :nB] = Zf.T @ Zf
            Ny[:nB] = Zf.T @ y.reshape(-1)
            OtP[:, :nB] = Of.T @ Zf
            if with_d:
                ZtD = np.einsum("tiq,tj->qij", Z, u).reshape(nB, nD)
        if with_d:
            if n:
                N[:nB, nB:] = ZtD
                N[nB:, :nB] = ZtD.T
            N[nB:, nB:] = np.kron(np.eye(p), u.T @ u)
            Ny[nB:] = (y.T @ u).reshape(-1)
            OtP[:, nB:] = (
                (Of.reshape(T, p * nz).T @ u).reshape(p, nz, m).transpose(1, 0, 2).reshape(nz, nD)
            )
        Oty = Of.T @ y.reshape(-1)
        if T not in Oinv:  # the same for every sequence of this length
            Oinv[T] = np.linalg.pinv(Of.T @ Of)
        Oi = Oinv[T]
        NtN += N - OtP.T @ Oi @ OtP
        Nty += Ny - OtP.T @ Oi @ Oty
        keep.append((Oi, OtP, Oty))
    if not (
        np.all(np.isfinite(Mx if dense else NtN)) and np.all(np.isfinite(rhs if dense else Nty))
    ):
        raise np.linalg.LinAlgError("non-finite regressors: the free response of A overflowed")
    if dense:
        sol = sla.lstsq(Mx, rhs, lapack_driver="gelsy")[0]
        theta = sol[:nt]
        zs = [sol[nt + nz * k : nt + nz * (k + 1)] for k in range(K)]
    else:
        sc = np.sqrt(np.clip(np.diag(NtN), np.finfo(float).tiny, None))
        theta = np.linalg.lstsq(NtN / np.outer(sc, sc), Nty / sc, rcond=None)[0] / sc
        zs = [Oi @ (Oty - OtP @ theta) for Oi, OtP, Oty in keep]
    B = theta[:nB].reshape(n, m)
    D = theta[nB:].reshape(p, m) if with_d else np.zeros((p, m))
    cs = [z[n:] if offsets else np.zeros(p) for z in zs]
    return B, D, [z[:n] for z in zs], cs


# --------------------------------------------------------------------------- orders
def svc_order(sv: Array, n_samples: int, dof_per_state: float, max_order: int) -> int:
    """Bauer's singular value criterion on canonical correlations ``sv`` (descending).

    ``SVC(n) = sv[n]^2 + log(N) * n * dof_per_state / N``; the minimiser over
    ``0..max_order`` is returned.
    """
    N = max(n_samples, 2)
    k = min(max_order, len(sv))
    s2 = np.concatenate([np.asarray(sv[: k + 1], dtype=float) ** 2, [0.0]])
    crit = [s2[n] + np.log(N) * n * dof_per_state / N for n in range(k + 1)]
    return int(np.argmin(crit))


def one_se_order(ss: Array, dof: Array) -> tuple[int, int, Array]:
    """Order from held-out errors by the one-standard-error rule (Breiman et al. 1984).

    ``ss[n, k]`` is the weighted sum of squared held-out errors of candidate order ``n`` on
    sequence ``k`` and ``dof[n, k]`` its degrees of freedom (samples times outputs less the
    nuisance fitted on that sequence). The score of ``n`` is the pooled
    ``sum_k ss / sum_k dof``; ``best`` minimises it, and the order returned is the smallest
    ``n`` whose score exceeds the best by at most one standard error of the paired,
    per-sequence difference (sequences are the independent units; their windows are not).
    Returns ``(order, best, scores)``.
    """
    score = ss.sum(axis=1) / dof.sum(axis=1)
    best = int(np.argmin(score))
    K = ss.shape[1]
    w = dof[best] / dof[best].sum()
    per = ss / dof
    for n in range(best):
        d = per[n] - per[best]
        mean = float(np.sum(w * d))
        se = float(np.sqrt(np.sum(w**2 * (d - mean) ** 2) * K / max(K - 1, 1)))
        if score[n] - score[best] <= se:
            return n, best, score
    return best, best, score


def auto_horizon(lengths: Sequence[int], m: int, p: int, cap: int, ratio: float) -> int:
    """Horizon ``s`` from the data length: the largest ``s <= cap`` (at least 2) whose
    ``2 s``-sample windows number at least ``ratio * s * (m + p)`` (the windows per
    dimension of the past-future regressions), counted inside each sequence."""
    for s in range(max(int(cap), 2), 1, -1):
        n_win = sum(max(int(t) - 2 * s + 1, 0) for t in lengths)
        if n_win >= ratio * s * (m + p):
            return s
    return 2


# --------------------------------------------------------------------------- stabilisation
def stabilize_matrix(A: Array, radius: float = 0.999) -> tuple[Array, list[complex]]:
    """Scale eigenvalues with ``|lambda| >= radius`` onto the circle of that radius.

    ``A = V diag(lambda) V^{-1}``; unstable ``lambda`` become ``radius * lambda / |lambda|``
    (conjugate pairs stay pairs, so the result is real). Returns the new matrix and the list
    of eigenvalues that were moved.
    """
    if A.shape[0] == 0:
        return A, []
    lam, V = np.linalg.eig(A)
    bad = np.abs(lam) >= radius
    if not bad.any():
        return A, []
    lam2 = np.where(bad, radius * lam / np.abs(lam), lam)
    A2 = (V * lam2) @ np.linalg.inv(V)
    return np.real(A2), [complex(x) for x in lam[bad]]


def spectral_radius(A: Array) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(A)))) if A.shape[0] else 0.0


# --------------------------------------------------------------------------- test systems
def random_stable_matrix(n: int, rng: np.random.Generator, rmin=0.3, rmax=0.9) -> Array:
    """Real ``n x n`` matrix with eigenvalues of modulus in ``[rmin, rmax]`` (complex pairs)."""
    blocks = []
    k = n
    while k > 0:
        r = rng.uniform(rmin, rmax)
        if k >= 2 and rng.random() < 0.7:
            th = rng.uniform(0.2, 2.8)
            blocks.append(r * np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]))
            k -= 2
        else:
            blocks.append(np.array([[r * rng.choice([-1.0, 1.0])]]))
            k -= 1
    Ab = sla.block_diag(*blocks) if blocks else np.zeros((0, 0))
    Q = np.linalg.qr(rng.standard_normal((n, n)))[0] if n else np.zeros((0, 0))
    S = np.diag(rng.uniform(0.5, 2.0, n))
    Tm = Q @ S
    return Tm @ Ab @ np.linalg.inv(Tm)


def random_decoupled_system(
    rng: np.random.Generator,
    n_det: int = 4,
    n_stoch: int = 4,
    m: int = 4,
    p: int = 10,
    rmin: float = 0.3,
    rmax: float = 0.9,
    noise_ratio: float = 0.5,
) -> dict[str, Array]:
    """Random system of eq. (3): stable ``A_d``, ``A_s``, minimum-phase ``A_s - K_s C_s`` and a
    random mixing ``D`` (``e = D v``), scaled so that for white unit-variance inputs and
    sources the stationary stochastic output variance is ``noise_ratio`` times the
    deterministic one (summed over outputs; discrete Lyapunov equations)."""
    while True:
        A_s = random_stable_matrix(n_stoch, rng, rmin, rmax)
        C_s = rng.standard_normal((p, n_stoch))
        K_s = 0.3 * rng.standard_normal((n_stoch, p)) / np.sqrt(p)
        if spectral_radius(A_s - K_s @ C_s) < 0.9:
            break
    sys = {
        "A_d": random_stable_matrix(n_det, rng, rmin, rmax),
        "B_d": rng.standard_normal((n_det, m)),
        "C_d": rng.standard_normal((p, n_det)),
        "D_d": 0.5 * rng.standard_normal((p, m)),
        "A_s": A_s,
        "C_s": C_s,
        "K_s": K_s,
        "D": rng.standard_normal((p, p)),
    }
    Pd = sla.solve_discrete_lyapunov(sys["A_d"], sys["B_d"] @ sys["B_d"].T)
    var_d = np.trace(sys["C_d"] @ Pd @ sys["C_d"].T + sys["D_d"] @ sys["D_d"].T)
    Re = sys["D"] @ sys["D"].T
    Ps = sla.solve_discrete_lyapunov(A_s, K_s @ Re @ K_s.T)
    var_s = np.trace(C_s @ Ps @ C_s.T + Re)
    sys["D"] = sys["D"] * np.sqrt(noise_ratio * var_d / var_s)
    return sys


def simulate_decoupled(
    sys: dict[str, Array],
    T: int,
    rng: np.random.Generator,
    colored: bool = False,
    burn: int = 200,
) -> tuple[Array, Array, Array, Array]:
    """Simulate eq. (3) with unit-variance Laplace sources ``v`` (``e = D v``) and white or
    AR(1)-coloured (pole 0.8, unit variance) Gaussian inputs, after ``burn`` samples.

    Returns ``(u, y, e, v)`` of shapes (T, m), (T, p), (T, p), (T, p).
    """
    m = sys["B_d"].shape[1]
    p = sys["C_d"].shape[0]
    Tt = T + burn
    u = rng.standard_normal((Tt, m))
    if colored:
        b = np.sqrt(1 - 0.8**2)
        u = simulate(np.eye(m) * 0.8, np.eye(m) * b, np.eye(m), np.zeros((m, m)), u)
    v = rng.laplace(scale=1 / np.sqrt(2), size=(Tt, p))
    e = v @ sys["D"].T
    y = simulate(sys["A_d"], sys["B_d"], sys["C_d"], sys["D_d"], u)
    y += simulate(sys["A_s"], sys["K_s"], sys["C_s"], np.eye(p), e)
    return u[burn:], y[burn:], e[burn:], v[burn:]


def random_joint_system(
    rng: np.random.Generator, n: int = 6, m: int = 4, p: int = 10
) -> dict[str, Array]:
    """Random joint innovation model ``x+ = A x + B u + K e``, ``y = C x + D u + e`` (shared
    states, minimum phase), ``e = M v``, scaled so that for white unit-variance inputs and
    sources the stochastic output variance is half the deterministic one."""
    while True:
        A = random_stable_matrix(n, rng, 0.3, 0.9)
        C = rng.standard_normal((p, n))
        K = 0.3 * rng.standard_normal((n, p)) / np.sqrt(p)
        if spectral_radius(A - K @ C) < 0.9:
            break
    B, D = rng.standard_normal((n, m)), 0.5 * rng.standard_normal((p, m))
    Mx = rng.standard_normal((p, p))
    var_d = np.trace(C @ sla.solve_discrete_lyapunov(A, B @ B.T) @ C.T + D @ D.T)
    var_s = np.trace(C @ sla.solve_discrete_lyapunov(A, K @ Mx @ Mx.T @ K.T) @ C.T + Mx @ Mx.T)
    return dict(A=A, B=B, C=C, D=D, K=K, M=Mx * np.sqrt(0.5 * var_d / var_s))


def simulate_joint(
    sys: dict[str, Array], T: int, rng: np.random.Generator, burn: int = 200
) -> tuple[Array, Array, Array, Array]:
    """Simulate :func:`random_joint_system` with white Gaussian input and unit-variance
    Laplace sources after ``burn`` samples. Returns ``(u, y, e, y_d)``, ``y_d`` the
    deterministic part of ``y``."""
    u = rng.standard_normal((T + burn, sys["B"].shape[1]))
    e = rng.laplace(scale=1 / np.sqrt(2), size=(T + burn, sys["C"].shape[0])) @ sys["M"].T
    p = sys["C"].shape[0]
    yd = simulate(sys["A"], sys["B"], sys["C"], sys["D"], u)
    y = yd + simulate(sys["A"], sys["K"], sys["C"], np.eye(p), e)
    return u[burn:], y[burn:], e[burn:], yd[burn:]


# --------------------------------------------------------------------------- innovations
def decoupled_innovations(
    th: dict[str, Array], u: Array, y: Array, z: Array
) -> tuple[Array, Array, Array, Array]:
    """Innovations ``e`` of eq. (3) for one sequence, from its nuisance ``z``.

    ``z = [xi(0); c; x_f(0)]``: the initial deterministic state (``n_det``), the sequence's
    output offset (``p`` entries, or none: ``len(z) = n_det + n_stoch`` means no offset) and
    the initial state of the predictor ``x_f+ = (A_s - K_s C_s) x_f + K_s v`` (``n_stoch``).
    Returns ``(e, xi, xf, v)``: the deterministic and predictor state trajectories and the
    stochastic component ``v = y - c - C_d xi - D_d u``, each with time on axis 0.
    """
    n, ns = th["A_d"].shape[0], th["A_s"].shape[0]
    q = z.shape[0] - n - ns
    xi = simulate(th["A_d"], th["B_d"], np.eye(n), np.zeros((n, u.shape[1])), u, z[:n])
    v = y - xi @ th["C_d"].T - u @ th["D_d"].T
    if q:
        v = v - z[n : n + q]
    Af = th["A_s"] - th["K_s"] @ th["C_s"]
    xf = simulate(Af, th["K_s"], np.eye(ns), np.zeros((ns, y.shape[1])), v, z[n + q :])
    return v - xf @ th["C_s"].T, xi, xf, v


def nuisance_response(th: dict[str, Array], T: int, offsets: bool) -> Array:
    """``d e / d z`` of :func:`decoupled_innovations` (``e`` is affine in ``z``), (T, p, nz).

    The free response of the cascade with state ``[xi; c; x_f]``: ``xi+ = A_d xi``,
    ``c+ = c``, ``x_f+ = (A_s - K_s C_s) x_f - K_s (C_d xi + c)`` and
    ``e = -(C_d xi + c + C_s x_f)``.
    """
    A, C, As, K, Cs = th["A_d"], th["C_d"], th["A_s"], th["K_s"], th["C_s"]
    n, ns, p = A.shape[0], As.shape[0], C.shape[0]
    q = p if offsets else 0
    Ac = np.zeros((n + q + ns, n + q + ns))
    Ac[:n, :n] = A
    Ac[n : n + q, n : n + q] = np.eye(q)
    Ac[n + q :, :n] = -K @ C
    Ac[n + q :, n : n + q] = -K[:, :q]
    Ac[n + q :, n + q :] = As - K @ Cs
    Cc = -np.hstack([C, np.eye(p)[:, :q], Cs])
    return free_response(Ac, Cc, T)


def fit_nuisance(
    th: dict[str, Array],
    u: Array,
    y: Array,
    z: Array,
    free: Array,
    weight: Array | None = None,
) -> Array:
    """Least-squares update of the entries ``free`` (boolean mask) of one sequence's nuisance.

    Minimises ``sum_t e(t)^T Re^{-1} e(t)`` (``weight`` = the lower Cholesky factor of
    ``Re``; identity if None) over ``z[free]`` with the other entries held; ``e`` is affine in
    ``z``, so one linear least-squares solve is exact. Returns the new ``z``.
    """
    z = np.asarray(z, dtype=float).copy()
    if not np.any(free):
        return z
    n, ns, p = th["A_d"].shape[0], th["A_s"].shape[0], y.shape[1]
    q = z.shape[0] - n - ns
    T = y.shape[0]
    if not np.any(free[n : n + q]):
        # the free columns are free responses of stable filters: beyond the sample where they
        # have decayed to 1e-13 they add nothing to the least-squares problem
        r = max(spectral_radius(th["A_d"]), spectral_radius(th["A_s"] - th["K_s"] @ th["C_s"]))
        if 0.0 < r < 1.0:
            T = min(T, int(np.ceil(np.log(1e-13) / np.log(r))) + 1)
    e0 = decoupled_innovations(th, u[:T], y[:T], z)[0]
    O = nuisance_response(th, T, q > 0)[:, :, free]
    if weight is not None:
        Li = sla.solve_triangular(weight, np.eye(p), lower=True)
        e0 = e0 @ Li.T
        O = np.einsum("ij,tjk->tik", Li, O)
    dz = np.linalg.lstsq(O.reshape(-1, O.shape[2]), -e0.reshape(-1), rcond=None)[0]
    z[free] += dz
    return z


# --------------------------------------------------------------------------- refinement
_PEM_KEYS = ("A_d", "B_d", "C_d", "D_d", "A_s", "K_s", "C_s")


def pem_jacobian(th: dict[str, Array], u: Array, y: Array, z: Array) -> tuple[Array, Array]:
    """``(e, J)`` with ``J = -d e / d theta`` of shape (T, p, n_theta) (``theta`` = the
    entries of ``_PEM_KEYS`` in order, row-major, then the nuisance ``z`` of
    :func:`decoupled_innovations`).

    Deterministic parameters act through the cascade ``F G`` of the predictor filter
    ``F = H^{-1}`` after the deterministic subsystem (state ``[xi; x_f]``); the stochastic
    ones through the predictor ``x_f+ = (A_s - K_s C_s) x_f + K_s v`` alone. Every column is
    one output of :func:`input_sensitivity` (or a direct-feedthrough term); the nuisance
    columns are :func:`nuisance_response`.
    """
    A, C, As, K, Cs = th["A_d"], th["C_d"], th["A_s"], th["K_s"], th["C_s"]
    n, ns, p = A.shape[0], As.shape[0], C.shape[0]
    T = u.shape[0]
    e, xi, xf, _ = decoupled_innovations(th, u, y, z)
    Af = As - K @ Cs
    Ac = np.block([[A, np.zeros((n, ns))], [K @ C, Af]])
    Cc = np.hstack([C, -Cs])
    ip = np.arange(p)
    cols = []
    Zx = input_sensitivity(Ac, Cc, xi)  # (T, p, n+ns, n)
    cols.append(Zx[:, :, :n, :].reshape(T, p, n * n))  # A_d[l, k]
    Zu = input_sensitivity(Ac, Cc, u)  # (T, p, n+ns, m)
    cols.append(Zu[:, :, :n, :].reshape(T, p, n * u.shape[1]))  # B_d[l, j]
    JC = np.einsum("tqlk,li->tqik", Zx[:, :, n:, :], K)
    JC[:, ip, ip, :] += xi[:, None, :]
    cols.append(JC.reshape(T, p, p * n))  # C_d[i, k]
    JD = np.einsum("tqlj,li->tqij", Zu[:, :, n:, :], K)
    JD[:, ip, ip, :] += u[:, None, :]
    cols.append(JD.reshape(T, p, p * u.shape[1]))  # D_d[i, j]
    Sx = input_sensitivity(Af, Cs, xf)  # (T, p, ns, ns)
    cols.append(Sx.reshape(T, p, ns * ns))  # A_s[l, k]
    cols.append(input_sensitivity(Af, Cs, e).reshape(T, p, ns * p))  # K_s[l, i]
    JCs = -np.einsum("tqlk,li->tqik", Sx, K)
    JCs[:, ip, ip, :] += xf[:, None, :]
    cols.append(JCs.reshape(T, p, p * ns))  # C_s[i, k]
    cols.append(-nuisance_response(th, T, z.shape[0] > n + ns))
    return e, np.concatenate(cols, axis=2)


def pem_refine(
    th: dict[str, Array],
    us: Sequence[Array],
    ys: Sequence[Array],
    zs: Sequence[Array],
    n_iter: int = 5,
    radius: float = 0.999,
    rtol: float = 1e-5,
    stable: tuple[bool, bool] = (True, True),
) -> tuple[dict[str, Array], list[Array], Array, int]:
    """Damped Gauss-Newton (Levenberg-Marquardt) steps on the prediction-error criterion
    ``sum_t e(t)^T Re^{-1} e(t)`` of eq. (3) over all of ``(A_d, B_d, C_d, D_d, A_s, K_s,
    C_s)`` and every sequence's nuisance ``z = [xi(0); c; x_f(0)]`` (initial deterministic
    state, offset, initial predictor state), started from the subspace estimate.

    The weight ``Re`` is the residual covariance at the start of each step. A step is kept
    only if it lowers the criterion and keeps ``A_s - K_s C_s`` (minimum phase) and, as
    ``stable = (for A_d, for A_s)`` asks, ``A_d`` and ``A_s`` with spectral radius below
    ``radius``; otherwise the
    damping grows tenfold (at most 6 times per iteration). The similarity-transform
    directions of the (non-canonical) parametrisation make the Gauss-Newton matrix singular;
    the damping regularises them. Each sequence's nuisance is eliminated by a Schur complement
    (cost linear in the number of sequences). Iterations stop early when a step lowers the
    criterion by less than ``rtol`` (relative). Returns the parameters, the nuisances, the
    final residual covariance and the number of accepted steps.
    """
    sizes = [th[k].size for k in _PEM_KEYS]
    nt = int(sum(sizes))

    def unpack(theta):
        out, a = {}, 0
        for k, sz in zip(_PEM_KEYS, sizes, strict=True):
            out[k] = theta[a : a + sz].reshape(th[k].shape)
            a += sz
        return out

    def residuals(t, xs):
        with np.errstate(all="ignore"):  # a trial step may diverge: rejected by cost()
            return [
                decoupled_innovations(t, u, y, z)[0] for u, y, z in zip(us, ys, xs, strict=True)
            ]

    def cost(es, Wl):
        if not all(np.all(np.isfinite(e)) for e in es):
            return np.inf
        with np.errstate(all="ignore"):
            c = sum(np.sum(sla.solve_triangular(Wl, e.T, lower=True) ** 2) for e in es)
        return float(c) if np.isfinite(c) else np.inf

    def ok(t):
        if spectral_radius(t["A_s"] - t["K_s"] @ t["C_s"]) >= radius:
            return False
        return (not stable[0] or spectral_radius(t["A_d"]) < radius) and (
            not stable[1] or spectral_radius(t["A_s"]) < radius
        )

    theta = np.concatenate([th[k].ravel() for k in _PEM_KEYS])
    xs = [np.asarray(z, dtype=float).copy() for z in zs]
    es = residuals(th, xs)
    E = np.concatenate(es)
    Re = E.T @ E / E.shape[0]
    accepted = 0
    lam = 1e-4
    for _ in range(n_iter):
        Wl = chol_lower(Re)
        c0 = cost(es, Wl)
        N = np.zeros((nt, nt))
        g = np.zeros(nt)
        keep = []
        t_cur = unpack(theta)
        finite = True
        for u, y, z in zip(us, ys, xs, strict=True):
            with np.errstate(all="ignore"):
                e, J = pem_jacobian(t_cur, u, y, z)
                JxJ = J[:, :, nt:].reshape(-1, J.shape[2] - nt)
                JxJ = JxJ.T @ JxJ
            if not (np.all(np.isfinite(J)) and np.all(np.isfinite(JxJ))):
                finite = False  # an unstable model's sensitivities overflowed: stop here
                break
            T, p, nc = J.shape
            Jw = sla.solve_triangular(Wl, J.transpose(1, 0, 2).reshape(p, -1), lower=True)
            Jw = Jw.reshape(p, T, nc).transpose(1, 0, 2).reshape(T * p, nc)
            ew = sla.solve_triangular(Wl, e.T, lower=True).T.reshape(-1)
            Jt, Jx = Jw[:, :nt], Jw[:, nt:]
            Oi = np.linalg.pinv(Jx.T @ Jx)
            OtJ = Jx.T @ Jt
            Ote = Jx.T @ ew
            N += Jt.T @ Jt - OtJ.T @ Oi @ OtJ
            g += Jt.T @ ew - OtJ.T @ Oi @ Ote
            keep.append((Oi, OtJ, Ote))
        if not finite:
            break
        sc = np.sqrt(np.clip(np.diag(N), np.finfo(float).tiny, None))
        Ns = N / np.outer(sc, sc)
        gs = g / sc
        step_ok = False
        for _ in range(6):
            d = np.linalg.solve(Ns + lam * np.eye(nt), gs) / sc
            t_new = unpack(theta + d)
            if ok(t_new):
                xs_new = [
                    x + Oi @ (Ote - OtJ @ d) for x, (Oi, OtJ, Ote) in zip(xs, keep, strict=True)
                ]
                es_new = residuals(t_new, xs_new)
                if cost(es_new, Wl) < c0:
                    step_ok = True
                    break
            lam *= 10.0
        if not step_ok:
            break
        c1 = cost(es_new, Wl)
        theta, xs, es = theta + d, xs_new, es_new
        E = np.concatenate(es)
        Re = E.T @ E / E.shape[0]
        accepted += 1
        lam = max(lam / 10.0, 1e-8)
        if c0 - c1 <= rtol * c0:
            break
    out = unpack(theta)
    return {k: v.copy() for k, v in out.items()}, xs, 0.5 * (Re + Re.T), accepted
