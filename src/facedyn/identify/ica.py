"""Dynamic ICA of the innovations (paper section 4.2, eq. 9-10).

The stochastic part of the identified model is driven by the innovation ``e(t)`` of the
Kalman predictor. The paper does not model ``e(t)`` as Gaussian: it writes it as an
instantaneous mixture of independent, non-Gaussian sources::

    x(t + 1) = A x(t) + K e(t),   y(t) = C x(t) + e(t)                       (eq. 9)
    e(t) = D v(t),   v(t) = (v_1(t), ..., v_p(t)),   v_i IID with density q_i   (eq. 10)

:class:`DynamicICA` estimates the mixing matrix ``D`` with FastICA, the densities ``q_i`` as
histograms of the recovered sources, and draws new innovations from them for synthesis.
It also reports how non-Gaussian each source is (excess kurtosis, a normality test) and
whether the innovations are white (Ljung-Box), which is what justifies drawing ``v(t)`` IID.

:func:`amari_index` measures how well a mixing matrix was recovered, invariant to the
permutation and scaling that ICA cannot resolve; :func:`ljung_box` is the portmanteau
whiteness test; :func:`robust_outliers` flags the gross outliers (tracking glitches) that
:meth:`DynamicICA.fit` should leave out through its ``sample_mask``.
"""

from __future__ import annotations

import itertools
import math
import numbers
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from facedyn._estimator import Estimator
from facedyn._validation import as_array, check_fitted, fix_signs, int_in_range, positive
from facedyn.errors import (
    FacedynConvergenceWarning,
    IdentificationError,
    InsufficientDataError,
    InvalidSignalError,
)

__all__ = ["DynamicICA", "LjungBoxResult", "amari_index", "ljung_box", "robust_outliers"]


# --------------------------------------------------------------------------------------
# validation helpers
# --------------------------------------------------------------------------------------
def _as_signal(x: ArrayLike, what: str) -> NDArray[np.float64]:
    """Validate a finite real signal of shape (T, p) (or (T,) -> (T, 1)) and return float64."""
    return as_array(
        x,
        what,
        ("T", "p"),
        column=True,
        layout="with time on axis 0",
        fix="reshape it to (n_samples, n_channels)",
        at=("sample", "channel"),
        nan_fix="remove or interpolate the bad samples before calling facedyn.identify.ica",
    )


def _check_n(n: Any) -> int:
    return int_in_range(n, "n", 0, hint="the number of samples")


def _check_rng(rng: Any) -> np.random.Generator:
    if not isinstance(rng, np.random.Generator):
        raise InvalidSignalError(
            f"rng must be a numpy.random.Generator (np.random.default_rng(seed)), got "
            f"{type(rng).__name__}; facedyn never uses the global random state."
        )
    return rng


# --------------------------------------------------------------------------------------
# whiteness test
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class LjungBoxResult:
    """Result of :func:`ljung_box`; unpacks as ``statistic, pvalue = ljung_box(x)``.

    Attributes
    ----------
    statistic : float or ndarray of shape (p,)
        Ljung-Box ``Q`` per column.
    pvalue : float or ndarray of shape (p,)
        Upper tail probability of ``Q`` under chi-squared with ``lags`` degrees of freedom.
    lags : int
        Number of autocorrelation lags summed.
    """

    statistic: float | NDArray[np.float64]
    pvalue: float | NDArray[np.float64]
    lags: int

    def __iter__(self) -> Iterator[Any]:
        """Yield ``statistic`` then ``pvalue`` (tuple-like unpacking)."""
        yield self.statistic
        yield self.pvalue


def ljung_box(x: ArrayLike, lags: int = 20, lengths: ArrayLike | None = None) -> LjungBoxResult:
    """Ljung-Box portmanteau test of whiteness, column by column.

    Parameters
    ----------
    x : array_like of shape (T,) or (T, p)
        Signal(s), time on axis 0. Each column is tested separately.
    lags : int, default 20
        Number ``h`` of autocorrelation lags, ``1 <= h < T``.
    lengths : array_like of int or None, default None
        ``x`` is the concatenation of sequences of these lengths (summing to ``T``): the
        autocorrelations are then pooled over the sequences, with no lagged product across
        a boundary. None: one sequence.

    Returns
    -------
    LjungBoxResult
        ``statistic`` and ``pvalue`` are floats for 1-D input, arrays of shape ``(p,)``
        otherwise. Unpacks as ``(statistic, pvalue)``.

    Raises
    ------
    InvalidSignalError
        NaN/Inf, a wrong shape, a bad ``lags`` or ``lengths``, or a constant column.
    InsufficientDataError
        ``T <= lags``.

    Notes
    -----
    ``Q = sum_{k=1}^{h} r_k^2 T^2 (T + 2) / (T (T - k))`` with ``r_k`` the sample
    autocorrelation (mean removed, normalised by the lag-0 sum of squares); for one sequence
    this is ``T (T + 2) sum_k r_k^2 / (T - k)``, and for several, ``T - k`` becomes the number
    ``N_k`` of lag-``k`` products inside the sequences. Under the null hypothesis of an IID
    sequence ``Q`` is asymptotically chi-squared with ``h`` degrees of freedom.

    References
    ----------
    G. M. Ljung, G. E. P. Box, "On a measure of lack of fit in time series models",
    Biometrika 65(2), 1978, pp. 297-303.
    """
    arr0 = np.asarray(x)
    one_d = arr0.ndim == 1
    arr = _as_signal(x, "x")
    T = arr.shape[0]
    lags = int_in_range(lags, "lags", 1, hint="e.g. 20")
    if T <= lags:
        raise InsufficientDataError(
            f"ljung_box needs more than lags={lags} samples, got T={T}; pass a longer signal "
            "or fewer lags."
        )
    if lengths is None:
        bounds = np.array([0, T])
    else:
        ln = np.asarray(lengths)
        if ln.ndim != 1 or ln.size == 0 or np.any(ln < 1) or int(ln.sum()) != T:
            raise InvalidSignalError(
                f"lengths must be positive sequence lengths summing to the {T} samples of x, "
                f"got {np.asarray(lengths).tolist()[:10]}."
            )
        bounds = np.concatenate([[0], np.cumsum(ln.astype(int))])
    xc = arr - arr.mean(axis=0)
    denom = np.sum(xc**2, axis=0)
    if np.any(denom <= 0.0):
        col = int(np.argmax(denom <= 0.0))
        raise InvalidSignalError(
            f"column {col} of x is constant; its autocorrelation (and Ljung-Box) is undefined."
        )
    ks = np.arange(1, lags + 1)
    num = np.zeros((lags, arr.shape[1]))
    n_k = np.zeros(lags)
    for a, b in itertools.pairwise(bounds):
        seg = xc[a:b]
        for i, k in enumerate(ks):
            if b - a > k:
                num[i] += np.sum(seg[k:] * seg[:-k], axis=0)
                n_k[i] += b - a - k
    if np.any(n_k <= 0):
        raise InsufficientDataError(
            f"ljung_box: no sequence is longer than {lags} samples; pass fewer lags."
        )
    from scipy import stats

    r = num / denom  # (h, p)
    q = T * (T + 2.0) * np.sum(r**2 / n_k[:, None], axis=0)
    pval = stats.chi2.sf(q, df=lags)
    if one_d:
        return LjungBoxResult(float(q[0]), float(pval[0]), lags)
    return LjungBoxResult(q, pval, lags)


# --------------------------------------------------------------------------------------
# Amari index
# --------------------------------------------------------------------------------------
def amari_index(
    W_est_or_A_est: ArrayLike,
    A_true: ArrayLike,
    kind: Literal["mixing", "unmixing"] = "mixing",
) -> float:
    """Amari performance index of an estimated (un)mixing matrix, normalised to ``[0, 1]``.

    Parameters
    ----------
    W_est_or_A_est : array_like of shape (p, k) or (k, p)
        Estimated mixing matrix ``A_est`` (shape ``(p, k)``, ``kind="mixing"``) or unmixing
        matrix ``W_est`` (shape ``(k, p)``, ``kind="unmixing"``).
    A_true : array_like of shape (p, k)
        True mixing matrix.
    kind : {"mixing", "unmixing"}, default "mixing"
        Which matrix the first argument is.

    Returns
    -------
    float
        0 when the estimate equals ``A_true`` up to permutation and scaling of the sources,
        1 at worst (all entries of ``P`` of equal magnitude).

    Raises
    ------
    InvalidSignalError
        Incompatible shapes, NaN/Inf, an unknown ``kind``, or a singular product.

    Notes
    -----
    With ``P = pinv(A_est) A_true`` (or ``W_est A_true``) of shape ``(k, k)``::

        index = 1 / (2 k (k - 1)) * [ sum_i (sum_j |P_ij| / max_j |P_ij| - 1)
                                     + sum_j (sum_i |P_ij| / max_i |P_ij| - 1) ]

    which is invariant to ``A_est -> A_est Pi Lambda`` (permutation ``Pi``, non-singular
    diagonal ``Lambda``). ``k = 1`` gives 0.

    References
    ----------
    S. Amari, A. Cichocki, H. H. Yang, "A new learning algorithm for blind signal
    separation", NIPS 8, 1996.
    """
    if kind not in ("mixing", "unmixing"):
        raise InvalidSignalError(f"kind={kind!r} must be 'mixing' or 'unmixing'.")
    M = np.asarray(W_est_or_A_est, dtype=np.float64)
    A = np.asarray(A_true, dtype=np.float64)
    if M.ndim != 2 or A.ndim != 2 or not (np.all(np.isfinite(M)) and np.all(np.isfinite(A))):
        raise InvalidSignalError(
            f"amari_index needs finite 2-D matrices, got shapes {M.shape} and {A.shape}."
        )
    if (kind == "mixing" and M.shape[0] != A.shape[0]) or (
        kind == "unmixing" and M.shape[1] != A.shape[0]
    ):
        raise InvalidSignalError(
            f"{kind} estimate of shape {M.shape} is incompatible with A_true of shape "
            f"{A.shape}: both must act on the same p observed channels."
        )
    P = np.linalg.pinv(M) @ A if kind == "mixing" else M @ A
    if P.shape[0] != P.shape[1]:
        raise InvalidSignalError(
            f"estimate and A_true recover different numbers of sources (product shape "
            f"{P.shape}); the Amari index compares equal numbers of sources."
        )
    k = P.shape[0]
    if k == 1:
        return 0.0
    P = np.abs(P)
    row_max = P.max(axis=1)
    col_max = P.max(axis=0)
    if np.any(row_max <= 0.0) or np.any(col_max <= 0.0):
        raise InvalidSignalError(
            "the estimated and true mixing matrices give a singular product (a source is "
            "missed entirely); the Amari index is undefined. Check the estimate's rank."
        )
    rows = np.sum(P.sum(axis=1) / row_max - 1.0)
    cols = np.sum(P.sum(axis=0) / col_max - 1.0)
    return float((rows + cols) / (2.0 * k * (k - 1)))


# --------------------------------------------------------------------------------------
# robust outlier rule
# --------------------------------------------------------------------------------------
#: Default of :func:`robust_outliers`: robust standard deviations from the median.
OUTLIER_THRESHOLD = 7.0


def robust_outliers(
    e: ArrayLike, threshold: float = OUTLIER_THRESHOLD, mask: ArrayLike | None = None
) -> NDArray[np.bool_]:
    """Rows of ``e`` with a whitened channel further than ``threshold`` robust SDs from its median.

    Parameters
    ----------
    e : array_like of shape (T, p)
        Innovations, time on axis 0.
    threshold : float, default 7.0
        ``k`` in ``|z_i - median(z_i)| > k * 1.4826 * MAD(z_i)``.
    mask : array_like of bool of shape (T,) or None
        Rows that define the whitening, the medians and the MADs (e.g. the rows not already
        excluded for another reason); None: all rows. Every row is then tested.

    Returns
    -------
    ndarray of bool, shape (T,)
        True where a row is an outlier.

    Raises
    ------
    InvalidSignalError
        NaN/Inf, a wrong shape, a bad ``threshold`` or ``mask``, or fewer than 2 rows in
        ``mask``.

    Notes
    -----
    ``z = (e - mean) Sigma^{-1/2}`` with the symmetric root of the covariance of the ``mask``
    rows (channels decorrelated, so a glitch that moves several correlated coordinates
    together is seen in one channel); the median and ``1.4826 * MAD`` (the standard deviation
    for a Gaussian) of each channel are not moved by the outliers themselves, whatever the
    covariance did. The rule runs twice, the second time whitened with the covariance of the
    rows the first pass kept, so that a few huge glitches (which dominate the covariance and
    so choose the whitening's rotation) do not change which ordinary rows are flagged.
    Why ``k = 7``: a Gaussian channel exceeds it with probability 3e-12, and
    a Laplace channel (excess kurtosis 3, the kind of non-Gaussian innovation eq. (10) is
    there to model; ``1.4826 * MAD = 1.028 b`` for scale ``b``) with probability
    ``exp(-7.19) = 7.5e-4``, so genuine heavy tails lose less than 0.1 % per channel, while a
    tracking glitch (the GRID fit had a component of excess kurtosis 1320) sits tens of robust
    SDs out. A channel with MAD 0 (more than half its values equal) uses its standard
    deviation instead.
    """
    X = _as_signal(e, "e (innovations)")
    T = X.shape[0]
    k = positive(threshold, "threshold", hint="e.g. 7")
    if mask is None:
        m = np.ones(T, bool)
    else:
        m = np.asarray(mask)
        if m.shape != (T,) or m.dtype != bool:
            raise InvalidSignalError(
                f"mask must be a boolean array of shape ({T},), got {m.dtype} {m.shape}."
            )
    if int(m.sum()) < 2:
        raise InvalidSignalError(
            f"robust_outliers needs at least 2 rows in mask to estimate a scale, got "
            f"{int(m.sum())}."
        )
    flagged = _outlier_pass(X, k, m)
    ref = m & ~flagged
    if int(ref.sum()) >= 2:  # again, whitened without the outliers' share of the covariance
        flagged = _outlier_pass(X, k, ref)
    return flagged


def _outlier_pass(X: NDArray[np.float64], k: float, m: NDArray[np.bool_]) -> NDArray[np.bool_]:
    ref = X[m]
    mu = ref.mean(axis=0)
    evals, evecs = np.linalg.eigh(np.cov(ref.T, bias=True).reshape(X.shape[1], X.shape[1]))
    tiny = max(float(evals.max()), 1e-300) * 1e-12
    inv_root = (evecs / np.sqrt(np.maximum(evals, tiny))) @ evecs.T
    Z = (X - mu) @ inv_root
    med = np.median(Z[m], axis=0)
    scale = 1.4826 * np.median(np.abs(Z[m] - med), axis=0)
    scale = np.where(scale > 0.0, scale, Z[m].std(axis=0))
    scale = np.where(scale > 0.0, scale, np.inf)
    return np.any(np.abs(Z - med) > k * scale, axis=1)


def _runs(keep: NDArray[np.bool_], bounds: NDArray[np.int64]) -> list[int]:
    """Lengths of the contiguous runs of kept rows inside each sequence, in order."""
    out = []
    for a, b in itertools.pairwise(bounds):
        seg = np.concatenate([[False], keep[a:b], [False]])
        d = np.flatnonzero(np.diff(seg.astype(np.int8)))
        out.extend((d[1::2] - d[0::2]).tolist())
    return out


# --------------------------------------------------------------------------------------
# dynamic ICA
# --------------------------------------------------------------------------------------
def _n_bins(s: NDArray[np.float64], bins: Any, min_bins: int, max_bins: int) -> int:
    """Number of histogram bins for one source (Freedman-Diaconis, clipped)."""
    if isinstance(bins, numbers.Integral) and not isinstance(bins, bool):
        return int(bins)
    T = s.shape[0]
    q75, q25 = np.percentile(s, [75.0, 25.0])
    width = 2.0 * (q75 - q25) / T ** (1.0 / 3.0)
    span = float(s.max() - s.min())
    n = max_bins if width <= 0.0 else math.ceil(span / width)
    return int(min(max(n, min_bins), max_bins))


class DynamicICA(Estimator):
    """Independent components of the innovations, ``e(t) = D v(t)`` (paper eq. 10).

    Parameters
    ----------
    n_components : int or None, default None
        Number ``k`` of independent sources; ``None`` uses ``p`` (the number of innovation
        channels), which is what eq. (10) assumes.
    random_state : int, numpy.random.Generator or None, default None
        Seed of FastICA's initial rotation. ``None`` draws a fresh seed from OS entropy (not
        reproducible); the global numpy random state is never used.
    max_iter : int, default 1000
        FastICA iteration limit.
    tol : float, default 1e-5
        FastICA convergence tolerance.
    bins : "fd" or int, default "fd"
        Histogram bin rule for the densities ``q_i``: ``"fd"`` is Freedman-Diaconis
        (width ``2 IQR / T^(1/3)``) with the count clipped to ``[min_bins, max_bins]``; an
        integer fixes the count.
    min_bins, max_bins : int, default 20, 200
        Bounds on the Freedman-Diaconis bin count.
    fun : {"logcosh", "exp", "cube"}, default "logcosh"
        FastICA contrast function.
    ljung_box_lags : int, default 20
        Lags of the whiteness test of the innovations (reduced to ``T // 4`` and to the
        shortest sequence less one if larger).

    Attributes
    ----------
    mixing_ : ndarray of shape (p, k)
        ``D`` in ``e = D v + mean_``.
    unmixing_ : ndarray of shape (k, p)
        ``v = unmixing_ (e - mean_)``; equals ``inv(D)`` when ``k = p``.
    mean_ : ndarray of shape (p,)
        Mean of the training innovations (about zero for true innovations).
    covariance_ : ndarray of shape (p, p)
        Covariance of the training innovations (ddof=0); equals ``D D^T`` when ``k = p``.
    sources_ : ndarray of shape (n_samples_, k)
        Recovered sources ``v(t)`` of the kept training rows (all rows without a
        ``sample_mask``): the data of the densities.
    densities_ : list of dict
        One histogram per source: ``{"bin_edges": (n_bins + 1,), "probabilities": (n_bins,)}``
        with probabilities summing to 1.
    kurtosis_ : ndarray of shape (k,)
        Excess kurtosis of each source (0 for a Gaussian).
    skewness_ : ndarray of shape (k,)
        Skewness of each source.
    normality_pvalue_ : ndarray of shape (k,)
        D'Agostino-Pearson ``K^2`` normality test p-value of each source
        (``scipy.stats.normaltest``); small means clearly non-Gaussian.
    ljung_box_ : dict
        Whiteness of the innovations: ``"statistic"`` and ``"pvalue"`` (arrays of shape
        ``(p,)``, one per output component), ``"lags"``, and ``"summary"`` with
        ``"min_pvalue"``, ``"bonferroni_pvalue"`` (``min(1, p * min_pvalue)``) and
        ``"n_rejected_0.05"``.
    converged_ : bool
        Whether FastICA converged within ``max_iter``.
    n_iter_ : int
        FastICA iterations run.
    n_components_ : int
        ``k``.
    n_features_in_ : int
        ``p``.
    n_samples_ : int
        Number of training innovations fitted on (the kept rows).
    sample_mask_ : ndarray of bool of shape (T,)
        Which of the rows given to :meth:`fit` were kept.

    Notes
    -----
    Scale, sign and order, which ICA cannot identify, are fixed by convention:

    - scale: every source has unit variance over the (kept) training data (ddof=0);
    - sign: the largest-magnitude entry of each column of ``mixing_`` is positive (this is
      well defined also for symmetric sources such as Laplace, where a skewness rule is not);
    - order: sources sorted by decreasing ``|kurtosis_|`` (most non-Gaussian first).

    The densities ``q_i`` are histograms; :meth:`sample` inverts their piecewise-linear CDF
    (uniform within each bin), so draws are continuous, have no atoms at bin centres, and
    stay inside the observed range of each source. Within-bin uniform draws add about
    ``h^2 / 12`` to each variance (Sheppard), a fraction of a percent at the default bins.

    References
    ----------
    P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion
    Driven by Speech", ECCV 2004, section 4.2, eq. (9)-(10).

    A. Hyvarinen, E. Oja, "Independent component analysis: algorithms and applications",
    Neural Networks 13(4-5), 2000, pp. 411-430.

    D. Freedman, P. Diaconis, "On the histogram as a density estimator: L2 theory",
    Z. Wahrscheinlichkeitstheorie verw. Gebiete 57, 1981, pp. 453-476.
    """

    def __init__(
        self,
        n_components: int | None = None,
        random_state: int | np.random.Generator | None = None,
        max_iter: int = 1000,
        tol: float = 1e-5,
        bins: str | int = "fd",
        min_bins: int = 20,
        max_bins: int = 200,
        fun: str = "logcosh",
        ljung_box_lags: int = 20,
    ) -> None:
        self.n_components = n_components
        self.random_state = random_state
        self.max_iter = max_iter
        self.tol = tol
        self.bins = bins
        self.min_bins = min_bins
        self.max_bins = max_bins
        self.fun = fun
        self.ljung_box_lags = ljung_box_lags

    # ---------------------------------------------------------------- fit
    def _validate_params(self, p: int) -> int:
        hint = f"the number of innovation channels, or None for all {p}"
        k = int_in_range(
            self.n_components, "n_components", 1, p, error=IdentificationError, none=True, hint=hint
        )
        k = p if k is None else k
        if not (
            self.bins == "fd"
            or (isinstance(self.bins, numbers.Integral) and not isinstance(self.bins, bool))
        ) or (self.bins != "fd" and int(self.bins) < 2):
            raise IdentificationError(
                f"bins={self.bins!r} must be 'fd' (Freedman-Diaconis) or an integer >= 2."
            )
        if not (2 <= int(self.min_bins) <= int(self.max_bins)):
            raise IdentificationError(
                f"min_bins={self.min_bins!r} and max_bins={self.max_bins!r} must satisfy "
                "2 <= min_bins <= max_bins."
            )
        int_in_range(self.max_iter, "max_iter", 1, error=IdentificationError)
        positive(self.tol, "tol", error=IdentificationError)
        int_in_range(self.ljung_box_lags, "ljung_box_lags", 1, error=IdentificationError)
        return k

    def _seed(self) -> int:
        rs = self.random_state
        if rs is None:
            return int(np.random.default_rng().integers(2**31 - 1))
        if isinstance(rs, np.random.Generator):
            return int(rs.integers(2**31 - 1))
        if isinstance(rs, numbers.Integral) and not isinstance(rs, bool):
            return int(rs)
        raise IdentificationError(
            f"random_state={rs!r} must be an int, a numpy.random.Generator or None."
        )

    @staticmethod
    def min_samples(n_channels: int) -> int:
        """Fewest innovation samples :meth:`fit` accepts for ``n_channels`` channels.

        ``max(50, 10 * n_channels)``: enough for the normality test, a histogram with at
        least ``min_bins`` bins of a few counts each, and a meaningful un-mixing.
        """
        return max(50, 10 * int(n_channels))

    def fit(
        self,
        e: ArrayLike,
        y: object = None,
        lengths: ArrayLike | None = None,
        sample_mask: ArrayLike | None = None,
    ) -> DynamicICA:
        """Estimate ``D``, the sources ``v(t)`` and their densities from innovations ``e``.

        Parameters
        ----------
        e : array_like of shape (T, p)
            Innovations (one-step prediction errors of the identified model), time on axis 0.
        y : ignored
        lengths : array_like of int or None, default None
            ``e`` is the concatenation of the innovations of sequences of these lengths (e.g.
            one per training clip): the whiteness test pools autocorrelations within them.
        sample_mask : array_like of bool of shape (T,) or None, default None
            Rows to fit on (True: keep). The rows left out (filled tracking samples, the
            predictor's first frames, gross outliers: see :func:`robust_outliers`) take no
            part in the mean, the covariance, the un-mixing, the densities, the moments or
            the whiteness test. None keeps every row.

        Returns
        -------
        self : DynamicICA

        Raises
        ------
        InvalidSignalError
            NaN/Inf, a wrong shape, a constant channel, linearly dependent channels, or a
            ``sample_mask`` that is not boolean of shape (T,).
        InsufficientDataError
            Fewer than :meth:`min_samples` (kept) samples.
        IdentificationError
            Bad parameters (``n_components``, ``bins`` ...).

        Warns
        -----
        FacedynConvergenceWarning
            FastICA did not converge within ``max_iter``; ``converged_`` is False.

        Notes
        -----
        With a mask, the Ljung-Box test runs on the kept rows cut into their contiguous runs
        (inside each sequence of ``lengths``): no lagged product spans a removed row, and
        ``N_k`` counts only the products inside the runs. The number of lags is chosen from
        ``lengths`` as without a mask (and reduced to the longest run less one if that is
        shorter).
        """
        X_all = _as_signal(e, "e (innovations)")
        T_all, p = X_all.shape
        k = self._validate_params(p)
        if sample_mask is None:
            keep = np.ones(T_all, bool)
        else:
            keep = np.asarray(sample_mask)
            if keep.shape != (T_all,) or keep.dtype != bool:
                raise InvalidSignalError(
                    f"sample_mask must be a boolean array of shape ({T_all},) (True: fit on the "
                    f"row), got {keep.dtype} of shape {keep.shape}."
                )
        if lengths is None:
            bounds = np.array([0, T_all])
        else:
            ln = np.asarray(lengths)
            if ln.ndim != 1 or ln.size == 0 or np.any(ln < 1) or int(ln.sum()) != T_all:
                raise InvalidSignalError(
                    f"lengths must be positive sequence lengths summing to the {T_all} rows of "
                    f"e, got {np.asarray(lengths).tolist()[:10]}."
                )
            bounds = np.concatenate([[0], np.cumsum(ln.astype(int))])
        X = X_all[keep]
        T = X.shape[0]
        need = self.min_samples(p)
        if T < need:
            raise InsufficientDataError(
                f"DynamicICA needs at least {need} innovation samples for {p} channels "
                f"(max(50, 10 * p)), got T={T}"
                + (f" kept of {T_all}" if T < T_all else "")
                + "; use a longer training sequence."
            )
        mean = X.mean(axis=0)
        Xc = X - mean
        std = Xc.std(axis=0)
        scale = np.maximum(np.abs(X).max(axis=0), 1.0)
        if np.any(std <= 1e-12 * scale):
            col = int(np.argmax(std <= 1e-12 * scale))
            raise InvalidSignalError(
                f"channel {col} of the innovations is constant; drop it before DynamicICA."
            )
        sv = np.linalg.svd(Xc / std, compute_uv=False)
        if sv[k - 1] <= 1e-10 * sv[0]:
            raise InvalidSignalError(
                f"the innovations have rank < {k} (singular values {sv.tolist()}): channels "
                f"are linearly dependent; pass n_components <= the rank."
            )

        # imported where they run: loading a model needs neither (facedyn._estimator)
        from scipy import stats
        from sklearn.decomposition import FastICA
        from sklearn.exceptions import ConvergenceWarning

        ica = FastICA(
            n_components=k,
            whiten="unit-variance",
            random_state=self._seed(),
            max_iter=int(self.max_iter),
            tol=float(self.tol),
            fun=self.fun,
        )
        converged = True
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            ica.fit(X)
        for w in caught:
            if issubclass(w.category, ConvergenceWarning):
                converged = False
            else:
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        if not converged:
            warnings.warn(
                f"FastICA did not converge in max_iter={self.max_iter} iterations (tol="
                f"{self.tol}); the sources may be poorly separated. Raise max_iter or tol; "
                "converged_ is recorded as False.",
                FacedynConvergenceWarning,
                stacklevel=2,
            )

        W = np.asarray(ica.components_, dtype=np.float64)  # (k, p), acts on centred data
        S = Xc @ W.T
        s_std = S.std(axis=0)
        W = W / s_std[:, None]
        D = np.linalg.pinv(W) if k < p else np.linalg.inv(W)
        # sign: largest-magnitude entry of each mixing column positive
        signs = fix_signs(D, axis=0)
        W = W * signs[:, None]
        D = D * signs[None, :]
        S = Xc @ W.T
        kurt = stats.kurtosis(S, axis=0, fisher=True, bias=True)
        order = np.argsort(-np.abs(kurt), kind="stable")
        W, D, S, kurt = W[order], D[:, order], S[:, order], kurt[order]

        densities = []
        for i in range(k):
            nb = _n_bins(S[:, i], self.bins, int(self.min_bins), int(self.max_bins))
            counts, edges = np.histogram(S[:, i], bins=nb)
            densities.append(
                {"bin_edges": edges.astype(np.float64), "probabilities": counts / float(T)}
            )

        shortest = T_all if lengths is None else int(np.min(lengths))
        lags = int(min(self.ljung_box_lags, max(1, T // 4), max(1, shortest - 1)))
        if keep.all():
            q, pv = ljung_box(X, lags=lags, lengths=lengths)
        else:
            runs = _runs(keep, bounds)
            lags = int(min(lags, max(1, max(runs) - 1)))
            q, pv = ljung_box(X, lags=lags, lengths=runs)
        pv = np.asarray(pv, dtype=np.float64)
        min_p = float(pv.min())

        self.mean_ = mean
        self.covariance_ = (Xc.T @ Xc) / T
        self.unmixing_ = W
        self.mixing_ = D
        self.sources_ = S
        self.densities_ = densities
        self.kurtosis_ = np.asarray(kurt, dtype=np.float64)
        self.skewness_ = np.asarray(stats.skew(S, axis=0, bias=True), dtype=np.float64)
        self.normality_pvalue_ = np.asarray(stats.normaltest(S, axis=0).pvalue, np.float64)
        self.ljung_box_ = {
            "statistic": np.asarray(q, dtype=np.float64),
            "pvalue": pv,
            "lags": lags,
            "summary": {
                "min_pvalue": min_p,
                "bonferroni_pvalue": float(min(1.0, p * min_p)),
                "n_rejected_0.05": int(np.sum(pv < 0.05)),
            },
        }
        self.converged_ = bool(converged)
        self.n_iter_ = int(ica.n_iter_)
        self.n_components_ = k
        self.n_features_in_ = p
        self.n_samples_ = T
        self.sample_mask_ = keep.copy()
        return self

    # ---------------------------------------------------------------- use
    def _check_fitted(self) -> None:
        check_fitted(self, "mixing_", "fit(e)")

    def transform(self, e: ArrayLike) -> NDArray[np.float64]:
        """Sources ``v = unmixing_ (e - mean_)``.

        Parameters
        ----------
        e : array_like of shape (T, p)

        Returns
        -------
        v : ndarray of shape (T, k)

        Raises
        ------
        NotFittedError, InvalidSignalError
        """
        self._check_fitted()
        X = _as_signal(e, "e (innovations)")
        if X.shape[1] != self.n_features_in_:
            raise InvalidSignalError(
                f"e has {X.shape[1]} channels but this DynamicICA was fitted on "
                f"{self.n_features_in_}; pass innovations of the same model."
            )
        return (X - self.mean_) @ self.unmixing_.T

    def inverse_transform(self, v: ArrayLike) -> NDArray[np.float64]:
        """Innovations ``e = D v + mean_`` (eq. 10).

        Parameters
        ----------
        v : array_like of shape (T, k)

        Returns
        -------
        e : ndarray of shape (T, p)

        Raises
        ------
        NotFittedError, InvalidSignalError
        """
        self._check_fitted()
        V = _as_signal(v, "v (sources)")
        if V.shape[1] != self.n_components_:
            raise InvalidSignalError(
                f"v has {V.shape[1]} columns but this DynamicICA has {self.n_components_} sources."
            )
        return V @ self.mixing_.T + self.mean_

    def quantile(self, uniforms: ArrayLike) -> NDArray[np.float64]:
        """Map uniforms to sources through the inverse CDFs of the fitted densities ``q_i``.

        Parameters
        ----------
        uniforms : array_like of shape (n, k)
            Values in ``[0, 1)``; column ``i`` is mapped through the inverse CDF of ``q_i``.

        Returns
        -------
        v : ndarray of shape (n, k)

        Notes
        -----
        Inverse-CDF of the piecewise-linear CDF through the bin edges: with ``u`` in bin ``j``
        (``F_j <= u < F_{j+1}``) the value is ``edge_j + (u - F_j) / p_j (edge_{j+1} - edge_j)``;
        empty bins are never hit, so there are no atoms and the range is that of the data.
        """
        self._check_fitted()
        U = np.asarray(uniforms, dtype=np.float64)
        if U.ndim != 2 or U.shape[1] != self.n_components_:
            raise InvalidSignalError(
                f"uniforms must have shape (n, {self.n_components_}), got {U.shape}."
            )
        out = np.empty_like(U)
        for i, dens in enumerate(self.densities_):
            edges = np.asarray(dens["bin_edges"], dtype=np.float64)
            prob = np.asarray(dens["probabilities"], dtype=np.float64)
            cdf = np.concatenate([[0.0], np.cumsum(prob)])
            cdf /= cdf[-1]
            u = U[:, i]
            j = np.searchsorted(cdf, u, side="right") - 1
            j = np.clip(j, 0, prob.size - 1)
            width_p = cdf[j + 1] - cdf[j]
            frac = np.where(width_p > 0, (u - cdf[j]) / np.where(width_p > 0, width_p, 1), 0.5)
            out[:, i] = edges[j] + frac * (edges[j + 1] - edges[j])
        return out

    def sample(self, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """Draw ``n`` IID source vectors ``v(t)`` from the fitted densities ``q_i``.

        Parameters
        ----------
        n : int
            Number of samples.
        rng : numpy.random.Generator
            Random generator (``np.random.default_rng(seed)``).

        Returns
        -------
        v : ndarray of shape (n, k)
            Independent columns, column ``i`` distributed as the histogram ``q_i``.

        Raises
        ------
        NotFittedError, InvalidSignalError

        Notes
        -----
        :meth:`quantile` of ``rng.random((n, k))``. The uniforms are drawn row by row, so
        ``n`` calls with ``n = 1`` give the same draws as one call with ``n`` (what the
        streaming synthesizer relies on).
        """
        self._check_fitted()
        n = _check_n(n)
        rng = _check_rng(rng)
        return self.quantile(rng.random((n, self.n_components_)))

    def sample_innovations(self, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """Draw ``n`` innovations ``e = D v + mean_`` with ``v`` from :meth:`sample` (eq. 10).

        Parameters
        ----------
        n : int
        rng : numpy.random.Generator

        Returns
        -------
        e : ndarray of shape (n, p)
        """
        self._check_fitted()
        n = _check_n(n)
        _check_rng(rng)
        if n == 0:
            return self._empty()
        return self.inverse_transform(self.sample(n, rng))

    def gaussian_sample_innovations(self, n: int, rng: np.random.Generator) -> NDArray[np.float64]:
        """Gaussian innovations with the training mean and covariance (a baseline).

        Parameters
        ----------
        n : int
        rng : numpy.random.Generator

        Returns
        -------
        e : ndarray of shape (n, p)
            ``N(mean_, covariance_)`` draws, the innovation model of a purely Gaussian
            stochastic realisation (what eq. 10 replaces).
        """
        self._check_fitted()
        n = _check_n(n)
        rng = _check_rng(rng)
        if n == 0:
            return self._empty()
        # Symmetric square root via eigh: robust for PSD covariance.
        evals, evecs = np.linalg.eigh(self.covariance_)
        root = evecs * np.sqrt(np.clip(evals, 0.0, None))
        z = rng.standard_normal((n, self.n_features_in_))
        return z @ root.T + self.mean_

    def _empty(self) -> NDArray[np.float64]:
        self._check_fitted()
        return np.empty((0, self.n_features_in_), dtype=np.float64)
