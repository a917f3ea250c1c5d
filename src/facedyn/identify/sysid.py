"""Decoupled deterministic + stochastic subspace identification (paper eq. 3, section 4.1).

The facial-motion model of Saisan et al. (2004) splits the output ``y`` (shape coefficients)
into a part driven by the speech features ``u`` and a part driven by independent sources::

    xi_d(t+1) = A_d xi_d(t) + B_d u(t)                       (deterministic subsystem)
    xi_s(t+1) = A_s xi_s(t) + K_s e(t)                       (stochastic subsystem)
    y(t)      = C_d xi_d(t) + D_d u(t) + C_s xi_s(t) + e(t)   e(t) = D v(t)          (eq. 3)

:class:`DecoupledSubspaceID` identifies both subsystems with the orthogonal-decomposition
(ORT) method of Chiuso and Picci, the paper's steps (``method="paper"``), followed by default
by a prediction-error refinement of the whole model (``method="refined"``); every sequence
has its own output offset and initial states. The independent components ``v`` of the
innovations ``e`` are the business of :mod:`facedyn.identify.ica`.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from facedyn._estimator import Estimator
from facedyn._validation import as_array, check_fitted, int_in_range
from facedyn.errors import (
    FacedynWarning,
    InsufficientDataError,
    InvalidSignalError,
)
from facedyn.identify import _oe
from facedyn.identify import _subspace as _ss

__all__ = [
    "METHODS",
    "DecoupledSubspaceID",
    "OrderCapWarning",
    "StabilizationWarning",
    "order_candidates",
    "rest_state",
]

Array = NDArray[np.float64]
#: the identification methods: the paper's steps, those steps + PEM refinement, and those
#: steps with the deterministic subsystem refined by output error (simulation error)
METHODS = ("paper", "refined", "oe")
_CRITERIA = ("auto", "cv", "aic", "bic", "svc")
_RADIUS = 0.999
#: the refinement runs when the Jacobian of the longest sequence (samples x outputs x
#: parameters; one sequence at a time is held) has at most this many entries (160 MB):
#: T <= ~6000 for p = 10, n_det = n_stoch = 6 ...
_PEM_MAX_ENTRIES = 20_000_000
#: ... and one Gauss-Newton step costs at most this many multiply-adds (sum over sequences
#: of T p n_theta^2; ~1 min on one core)
_PEM_MAX_FLOPS = 2e11
#: automatic horizon: windows per dimension s (m + p) of the past/future regressions
_HORIZON_RATIO = 4.0


class StabilizationWarning(FacedynWarning):
    """An identified matrix was unstable (or non-minimum-phase) and was corrected."""


class OrderCapWarning(FacedynWarning):
    """An automatic order is the largest one allowed: a bound, not a count."""


def _as_list(x: Any, what: str) -> tuple[list[Array], bool]:
    """Return a list of 2-D float arrays and whether the caller passed a list."""
    if isinstance(x, (list, tuple)) and len(x) > 0 and np.ndim(x[0]) >= 1:
        seqs, was_list = list(x), True
    else:
        seqs, was_list = [x], False
    out = [
        as_array(
            s,
            f"{what} sequence {k}",
            ("T", "channels"),
            column=True,
            layout="(time on axis 0)",
            fix="give a non-empty array of that shape, or a list of such arrays",
            at=("sample", "channel"),
            nan_fix="interpolate or drop those samples before identification",
        )
        for k, s in enumerate(seqs)
    ]
    widths = {a.shape[1] for a in out}
    if len(widths) != 1:
        raise InvalidSignalError(
            f"{what} sequences have different numbers of channels {sorted(widths)}; every "
            f"sequence must have the same channels"
        )
    return out, was_list


def _check_pairs(us: list[Array], ys: list[Array]) -> None:
    if len(us) != len(ys):
        raise InvalidSignalError(
            f"got {len(us)} input sequences but {len(ys)} output sequences; pass one u per y"
        )
    for k, (u, y) in enumerate(zip(us, ys, strict=True)):
        if u.shape[0] != y.shape[0]:
            raise InvalidSignalError(
                f"sequence {k}: u has {u.shape[0]} samples but y has {y.shape[0]}; inputs and "
                f"outputs must be sampled at the same instants (trim or resample one of them)"
            )


class DecoupledSubspaceID(Estimator):
    """Identify the decoupled deterministic + stochastic state-space model of eq. (3).

    Parameters
    ----------
    n_det, n_stoch : int or None, default None
        Orders of the deterministic and stochastic subsystems; ``None`` chooses them by
        ``order_criterion``. ``n_stoch=0`` gives a purely deterministic model with white
        innovations.
    horizon : int or None, default None
        Number ``s`` of block rows of the future (and of the stochastic past); ``None``
        chooses it from the data length (see Notes), at most ``max_horizon``.
    method : {"paper", "refined", "oe"}, default "refined"
        ``"paper"``: steps 1-5 of the Notes (the paper's section 4.1). ``"refined"``: the
        same, then the prediction-error refinement (step 6). The default is the method that
        predicted fresh data better on records no reported figure uses
        (``bench/sysid_select.py``: smaller median one-step excess in 7 of 7 cells, e.g.
        3.7 % against 9.1 % for one record of T = 300 of a 4 + 4 system). ``"oe"``: steps
        1-2, then an output-error refinement of ``(A_d, B_d, C_d, D_d)`` and each
        sequence's deterministic nuisance that minimises the deterministic SIMULATION error
        over all training sequences (what synthesis from novel speech is; Ljung 1999,
        sections 4.2 and 10.2), by variable projection (Golub and Pereyra 2003) with exact
        adjoint gradients; steps 3 and 5 then run on its residuals as for ``"paper"`` (no
        joint refinement afterwards). The criterion is the unweighted sum of squares (as the
        least squares of ``B_d, D_d`` in step 2); ``A_d`` is kept inside radius 0.999 where
        ``stabilize`` asks for a stable model, else its growth within the 1e12 over the
        longest sequence that ``stabilize="auto"`` accepts.
    input_window : int or None, default None
        Number ``P`` of past input lags spanning, with the ``s`` future lags, the input space
        of step 1 (``None`` = the horizon).
    max_order : int or None, default None
        Largest order the criterion may choose (``None``: all the horizon allows, <= 20).
        An automatic order equal to it is a bound, not a count: it warns
        (:class:`OrderCapWarning`) and is flagged in ``order_selection_``.
    max_horizon : int, default 10
        Largest automatic horizon (a time span: :func:`facedyn.synthesis.synthesizer.fit_face_model`
        sets it from the frame rate).
    order_criterion : {"auto", "cv", "bic", "aic", "svc"}, default "auto"
        ``"cv"``: cross-validation over whole sequences (``cv_folds`` folds; with fewer
        sequences than folds, over contiguous blocks of them) of the held-out error, first of
        the deterministic simulation (for ``n_det``), then of the one-step prediction (for
        ``n_stoch``), keeping the smallest order within one standard error of the best (see
        Notes). ``"bic"`` / ``"aic"``: Schwarz's / Akaike's criterion
        ``N log det R(n) + c d(n)`` (``c = log N`` / 2) on the training residuals, first of
        the deterministic simulation, then of the one-step prediction; ``N`` is the number of
        samples, each residual counted once (not the overlapping windows), ``d(n)`` the free
        parameters, nuisance included. ``"svc"``: Bauer's singular value criterion on the
        canonical correlations. ``"auto"``: ``"cv"`` when there are at least ``cv_folds``
        sequences, else ``"bic"``. With ``stabilize=True`` an order whose estimate is
        unstable is not a candidate (recorded as ``"inadmissible"``).
    order_penalty : float, default 1.0
        Multiplier of the penalty of ``"bic"``, ``"aic"`` and ``"svc"``.
    instruments : {"auto", "inputs", "inputs_outputs"}, default "auto"
        Instruments of the deterministic subspace step: past inputs (weighted PI-MOESP, the
        ORT choice of Chiuso and Picci) or past inputs and outputs (PO-MOESP). ``"auto"``:
        past inputs, unless ``n_stoch=0`` is given. With a stochastic subsystem the past
        outputs carry its states, so only the inputs separate the deterministic states (the
        decoupling of eq. 3); with ``n_stoch=0`` (white output noise) the past outputs are
        valid instruments and carry the state beyond the ``P``-lag input window (slow, lightly
        damped or integrating plants).
    offsets : bool, default True
        Estimate one output offset per sequence as part of the model (see Notes), so that
        constant differences between sequences (e.g. registration residuals between clips)
        are not modelled as dynamics.
    stabilize : bool or "auto", default "auto"
        True: move unstable poles of ``A_d`` and ``A_s`` onto radius 0.999 (see Notes) and
        keep the refinement inside that radius. False: poles as estimated. ``"auto"``:
        ``A_s`` is stabilised (the noise is stationary); an unstable ``A_d`` is kept only
        where the training data demonstrate the instability: its growth over the longest
        sequence is at most 1e12 and it simulates the training outputs better than the
        stabilised model (some plants are unstable: DaISy's ball and beam). Every unstable
        estimate warns and is recorded in ``corrections_``.
        :func:`facedyn.synthesis.synthesizer.fit_face_model` sets True (synthesis needs a stable
        model).
        The predictor is always made minimum phase.
    center : bool, default True
        Subtract the sample means of ``u`` and ``y`` (over all sequences) before fitting;
        they are stored in ``u_mean_`` / ``y_mean_`` and every method adds them back.
    refine_steps : int, default 5
        Largest number of Gauss-Newton steps of the refinement (``method="refined"``).
    cv_folds : int, default 5
        Folds of ``order_criterion="cv"``.
    output_weights : {"standardized", "equal"}, default "standardized"
        How ``"cv"`` adds up the held-out errors of the outputs: each divided by its
        variance (outputs in different units), or as they are (outputs in one unit:
        :func:`facedyn.synthesis.synthesizer.fit_face_model` passes ``"equal"``, its shape
        coordinates
        are pixels in an orthonormal basis, so their squared error is the squared point
        error in pixels that the model is judged by).

    det_initial : {"fitted", "rest"}, default "fitted"
        How a sequence's deterministic state starts and where its level comes from when the
        model is used on a new sequence, and so how ``"cv"`` scores a held-out unit:
        ``"fitted"`` fits the unit's offset on the unit itself (and, for a block inside a
        sequence, its state on the samples before it); ``"rest"`` scores it exactly as
        synthesis of a new clip runs, the state at rest for the unit's first input,
        ``x0 = (I - A_d)^{-1} B_d u(0)``, and the level of a typical training sequence (the
        length-weighted mean of the fold's fitted offsets), nothing fitted on the held-out
        samples. The output-error refinement (``method="oe"``) starts each training sequence
        the same way: fitted by least squares (as steps 1-2 do), or at rest for its first
        input. :func:`facedyn.synthesis.synthesizer.fit_face_model` passes ``"rest"``.
    order_rule : {"one_se", "min"}, default "one_se"
        How ``"cv"`` turns held-out errors into an order: the smallest order within one
        standard error of the best (Breiman et al.), or the best itself. The face model uses
        ``"min"``: it is judged by its prediction error on new clips, and on GRID s1 the
        one-standard-error rule kept ``n_det = 1`` where the folds' own minima were 1-8.

    Attributes
    ----------
    A_d_, B_d_, C_d_, D_d_ : ndarray of shapes (n_det, n_det), (n_det, m), (p, n_det), (p, m)
    A_s_, K_s_, C_s_ : ndarray of shapes (n_stoch, n_stoch), (n_stoch, p), (p, n_stoch)
    innovation_cov_ : ndarray of shape (p, p)
        Covariance of the innovations of the final predictor (the gain ``K_s_`` in use) on
        the training sequences, each started from its fitted nuisance: the covariance of
        exactly the signal :meth:`innovations` returns with ``initial="training"``.
    singular_values_det_, singular_values_stoch_ : ndarray
        Canonical correlations of steps 2 and 5 (descending, in [0, 1]).
    stochastic_variance_ratio_ : float
        How wide the stochastic subsystem's samples are against the data: the total variance
        of its stationary output, ``tr(C_s P C_s^T + innovation_cov_)`` with ``P`` from
        ``P = A_s P A_s^T + K_s innovation_cov_ K_s^T``, over the mean square of the training
        sequences' stochastic component (``y`` less the fitted deterministic response and
        offset; :func:`stationary_variance_ratio`). About 1 for a model that describes its
        data; much more than 1 means samples wider than anything seen in training, as on
        short records whose ``A_s`` has a root near 1. Infinite when ``A_s`` is not stable.
        Not added by the paper: a check on it.
    n_det_, n_stoch_ : int
    horizon_, input_window_ : int
        The horizon and input window used.
    order_selection_ : dict
        How the orders were chosen: ``"criterion"`` (``"fixed"`` when both were given) and,
        per automatic order, ``{"chosen", "max", "at_cap", "scores", "best", "fold_best"}``
        (``fold_best``: the order each cross-validation fold alone prefers).
    initial_states_ : list of ndarray of shape (n_det,)
        Initial deterministic state of each training sequence.
    initial_stoch_states_ : list of ndarray of shape (n_stoch,)
        Initial state of the predictor of each training sequence.
    offsets_ : list of ndarray of shape (p,)
        Output offset of each training sequence relative to ``y_mean_`` (zeros when
        ``offsets=False``); their sample-weighted mean is zero, so ``y_mean_`` is the offset of
        a typical sequence, the one synthesis of novel speech uses.
    u_mean_, y_mean_ : ndarray of shapes (m,), (p,)
    corrections_ : list of str
        Every stabilisation applied (what, which eigenvalues, how).
    n_samples_ : int
        Total number of training samples.
    sequence_lengths_ : list of int
        Length of each training sequence.
    refine_steps_ : int
        Accepted Gauss-Newton steps of the refinement (0 for ``method="paper"``).
    refinement_ : dict
        ``{"ran": bool, "reason": str, "steps": int}``; the refinement is skipped (and says
        so) when the Jacobian of the longest sequence would exceed 2e7 entries (T <~ 6000
        for p = 10 and 6 + 6 states), when one Gauss-Newton step would exceed 2e11
        multiply-adds, or when both orders are 0.
        With ``method="oe"``: the output-error refinement's ``{"ran", "reason" (the
        optimiser's message), "steps" (iterations), "cost_start", "cost_end" (weighted
        training simulation error before and after, ``cost_end <= cost_start``),
        "converged", "initial"}``.

    Notes
    -----
    The steps of the paper's section 4.1, in their finite-data form:

    1. **Deterministic component.** ``y_d = E[y | U]``, the orthogonal projection of the
       output onto the input space (Picci and Katayama 1996; Chiuso and Picci 2004). With
       finite data the input space is spanned, for the future block ``y(t), ..., y(t+s-1)``,
       by the window ``u(t-P), ..., u(t+s-1)`` (``P = input_window`` past lags and the ``s``
       future lags). The projection is computed in the LQ factor of the block-Hankel
       covariance of ``[U_f; U_p; Y_f]`` (Cholesky of the Gram matrix accumulated per
       sequence, no ``T x T`` projector): ``Y_f^d = L31 Q1 + L32 Q2``.
    2. **Deterministic subsystem** (Katayama 2005, ch. 9, ORT; Chiuso and Picci 2004). The
       part of ``Y_f^d`` not explained by ``U_f`` is ``L32 Q2 = Gamma_s X_d``; weighted
       PI-MOESP takes the SVD of ``cov(Y_f | U_f)^{-1/2} L32`` (its singular values are the
       canonical correlations between the future outputs and the past inputs given the future
       inputs), ``Gamma_s = cov(Y_f | U_f)^{1/2} U_n S_n^{1/2}``, ``C_d`` = its first block
       row and ``A_d`` by least squares on its shift invariance. ``B_d``, ``D_d`` and the
       nuisance of each sequence (initial state, offset) are then the linear least-squares
       fit of the simulated output to ``y``.
    3. **Stochastic component** ``y_s = y - c_k - y_hat_d`` with ``y_hat_d`` the
       deterministic SIMULATION of the fitted model from each sequence's fitted initial state
       (not the projection): the simulation is exactly what synthesis adds back, so ``y_s``
       is what the stochastic model must explain.
    4. **Finite-data re-orthogonalisation: removed.** An earlier version regressed ``y_s``
       on the input window to remove the deterministic estimation error, but then ran the
       predictor on the un-regressed ``y_s``; used consistently it would add a FIR term of
       ``(P + 1) m p`` coefficients to the deterministic model. Measured with that version
       (commit bb04358, ``prefilter`` False / True, steps 1-5, horizon 10) on five systems of
       each ``bench/sysid.py`` class at T = 3000 (seeds 1000 k + 8 and + 9, not the
       bench's), it changed the median one-step excess by less than 0.02 percentage points
       (class a: 0.45 % without, 0.44 % with; class b: 1.24 % and 1.23 %), so it is gone:
       one ``y_s`` throughout.
    5. **Stochastic subsystem** by canonical correlation analysis of the past
       ``[y_s(t-1); ...; y_s(t-s)]`` and future ``[y_s(t); ...; y_s(t+s-1)]`` (Van Overschee
       and De Moor 1993; Katayama ch. 8): the CCA state ``x(t) = V_n^T L_p^{-1} y_p(t)``,
       ``A_s, C_s`` by least squares of ``x(t+1)`` and ``y_s(t)`` on ``x(t)`` and ``K_s`` by
       least squares of the state residual ``x(t+1) - A_s x(t)`` on ``e = y_s - C_s x``. All
       products come from one block-Hankel covariance of ``y_s``. Each sequence's initial
       predictor state is then fitted by (weighted) least squares of its innovations.
    6. **Prediction-error refinement** (``method="refined"``; Ljung 1999, ch. 7 and 10).
       Steps 1-5 estimate ``G`` (deterministic) and ``H`` (stochastic) in two stages, the
       first with output-error weighting that ignores the colour of ``H e``; for short
       records and for data from a joint model (shared states: the decoupled form then
       needs ``n_det + n_stoch`` states) that costs variance. Starting from the subspace
       estimate, damped Gauss-Newton steps minimise ``sum_t e(t)^T Re^{-1} e(t)`` over all
       of ``(A_d, B_d, C_d, D_d, A_s, K_s, C_s)`` and each sequence's nuisance (both
       initial states and the offset), where ``e = H^{-1} (y - c - G u)`` is the one-step
       prediction error of eq. (3) computed exactly as in :meth:`innovations`. The Jacobian
       is exact (checked against finite differences in the tests). A step is accepted only
       if the criterion falls and the model stays minimum phase and, where ``stabilize``
       asks for it, stable (spectral radius < 0.999). Measured cost and gain:
       ``bench/results/sysid.md``; it runs within the budget of ``refinement_``.

    **One signal.** The innovations of the final predictor (the gain in use), started from
    each training sequence's fitted nuisance, are what ``innovation_cov_`` describes, what
    :meth:`innovations` returns with ``initial="training"`` and what
    :func:`facedyn.synthesis.synthesizer.fit_face_model` gives the dynamic ICA.

    **Offsets.** With ``offsets`` the model of sequence ``k`` is ``y_k = c_k + (eq. 3)``:
    steps 1, 2 and 5 use the within-sequence Hankel covariances (each window minus its
    sequence's mean window), step 2 fits ``c_k`` with the initial state and the refinement
    refines it. Adding any constant to a whole sequence therefore leaves the identified
    model exactly unchanged.

    **Horizon.** ``horizon=None`` takes the largest ``s <= max_horizon`` for which the
    ``2 s``-sample windows (counted inside each sequence) number at least
    ``4 s (m + p)``: the finite-sample error of the past/future regressions grows with
    their dimension per window. The ratio 4 (of 2, 4 and 8) was chosen on records no
    reported figure uses (``bench/sysid_select.py``); it gives s = 5 for one record of
    T = 300 with m = 4, p = 10, and 10 from T = 1000 on.

    **Orders.** With several sequences the sequences, not the overlapping windows, are the
    independent units: ``"cv"`` holds out whole sequences (fold ``k mod cv_folds``), and
    scores each by the model's prediction for a new sequence: the simulation from rest (for
    ``n_det``) and the causal predictor from rest (for ``n_stoch``), with only its offset
    fitted on it (the same ``p`` parameters for every order). The one-standard-error rule
    keeps the smallest order whose held-out error is within one (paired, per-sequence)
    standard error of the best. With one record, ``"bic"`` counts each one-step residual
    once, which is what makes its ``log N`` penalty the right one; measured on 10 random
    4 + 4 systems at T = 3000 (``tests/test_sysid.py``), both orders were right in 9.

    Stabilisation: eigenvalues of ``A_d`` or ``A_s`` with modulus >= 0.999 are scaled onto
    the circle of radius 0.999 (same argument; eigen-decomposition, real result), after which
    ``B_d, D_d`` and the nuisance are re-fitted (resp. ``K_s`` re-estimated). If
    ``A_s - K_s C_s`` has such eigenvalues, ``K_s`` is replaced by the Kalman gain of the
    fitted model (DARE with the residual covariances) or, if that fails, shrunk by the
    largest factor that makes it minimum phase. Every correction warns
    (:class:`StabilizationWarning`) and is recorded in ``corrections_``.

    References
    ----------
    P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and synthesis of facial motion
    driven by speech", ECCV 2004, section 4.1 and eq. (3).
    A. Chiuso, G. Picci, "Subspace identification by data orthogonalization and model
    decoupling", Automatica 40 (2004) 1689-1703.
    G. Picci, T. Katayama, "Stochastic realization with exogenous inputs and subspace methods
    identification", Signal Processing 52 (1996) 145-160.
    T. Katayama, "Subspace Methods for System Identification", Springer 2005, ch. 8-9.
    P. Van Overschee, B. De Moor, "Subspace algorithms for the stochastic identification
    problem", Automatica 29 (1993) 649-660.
    M. Verhaegen, P. Dewilde, "Subspace model identification", Int. J. Control 56 (1992).
    D. Bauer, "Order estimation for subspace methods", Automatica 37 (2001) 1561-1573.
    H. Akaike, "A new look at the statistical model identification", IEEE TAC 19 (1974).
    L. Breiman, J. Friedman, R. Olshen, C. Stone, "Classification and Regression Trees",
    Wadsworth 1984 (the one-standard-error rule).
    L. Ljung, "System Identification: Theory for the User", 2nd ed., Prentice Hall 1999
    (ch. 4 and 10: output-error models).
    G. Golub, V. Pereyra, "Separable nonlinear least squares: the variable projection method
    and its applications", Inverse Problems 19 (2003) R1-R26.
    """

    def __init__(
        self,
        n_det: int | None = None,
        n_stoch: int | None = None,
        horizon: int | None = None,
        method: str = "refined",
        input_window: int | None = None,
        max_order: int | None = None,
        max_horizon: int = 10,
        order_criterion: str = "auto",
        order_penalty: float = 1.0,
        instruments: str = "auto",
        offsets: bool = True,
        stabilize: bool | str = "auto",
        center: bool = True,
        refine_steps: int = 5,
        cv_folds: int = 5,
        output_weights: str = "standardized",
        det_initial: str = "fitted",
        order_rule: str = "one_se",
    ) -> None:
        self.n_det = n_det
        self.n_stoch = n_stoch
        self.horizon = horizon
        self.method = method
        self.input_window = input_window
        self.max_order = max_order
        self.max_horizon = max_horizon
        self.order_criterion = order_criterion
        self.order_penalty = order_penalty
        self.instruments = instruments
        self.offsets = offsets
        self.stabilize = stabilize
        self.center = center
        self.refine_steps = refine_steps
        self.cv_folds = cv_folds
        self.output_weights = output_weights
        self.det_initial = det_initial
        self.order_rule = order_rule

    # ------------------------------------------------------------------ validation
    def _params(self, us: list[Array], ys: list[Array]) -> tuple[int, int]:
        m, p = us[0].shape[1], ys[0].shape[1]
        int_in_range(self.n_det, "n_det", 0, none=True)
        int_in_range(self.n_stoch, "n_stoch", 0, none=True)
        int_in_range(self.refine_steps, "refine_steps", 0)
        int_in_range(self.cv_folds, "cv_folds", 2)
        cap = int_in_range(self.max_horizon, "max_horizon", 2)
        if self.method not in METHODS:
            raise InvalidSignalError(
                f"method must be 'paper' or 'refined' or 'oe', got {self.method!r}"
            )
        if self.det_initial not in _oe.INITIAL:
            raise InvalidSignalError(
                f"det_initial must be 'fitted' or 'rest', got {self.det_initial!r}"
            )
        if self.order_criterion not in _CRITERIA:
            raise InvalidSignalError(
                f"order_criterion must be one of {', '.join(map(repr, _CRITERIA))}, got "
                f"{self.order_criterion!r}"
            )
        if self.output_weights not in ("standardized", "equal"):
            raise InvalidSignalError(
                f"output_weights must be 'standardized' or 'equal', got {self.output_weights!r}"
            )
        if self.order_rule not in ("one_se", "min"):
            raise InvalidSignalError(
                f"order_rule must be 'one_se' or 'min', got {self.order_rule!r}"
            )
        if self.stabilize not in (True, False, "auto"):
            raise InvalidSignalError(
                f"stabilize must be True, False or 'auto', got {self.stabilize!r}"
            )
        if self.instruments not in ("auto", "inputs", "inputs_outputs"):
            raise InvalidSignalError(
                f"instruments must be 'auto', 'inputs' or 'inputs_outputs', got "
                f"{self.instruments!r}"
            )
        if self.horizon is None:
            s = _ss.auto_horizon([u.shape[0] for u in us], m, p, cap, _HORIZON_RATIO)
            if self.input_window is None:  # the data must at least fit the rank checks
                while s > 2 and not self._enough(us, s, s, m, p):
                    s -= 1
        else:
            s = int_in_range(self.horizon, "horizon", 1)
        P = s if self.input_window is None else int_in_range(self.input_window, "input_window", 1)
        return s, P

    def _stable(self) -> tuple[bool, bool]:
        """Whether the refinement must keep ``A_d`` and ``A_s`` stable."""
        if self.stabilize == "auto":
            return _ss.spectral_radius(self.A_d_) < _RADIUS, True
        return bool(self.stabilize), bool(self.stabilize)

    def _instruments(self) -> str:
        if self.instruments != "auto":
            return self.instruments
        return "inputs_outputs" if self.n_stoch == 0 else "inputs"

    def _max_orders(self, s: int, P: int, m: int, p: int) -> tuple[int, int]:
        inst = P * m if self._instruments() == "inputs" else P * (m + p)
        if self.max_order is None:
            # no cap tied to the output dimension: 20, or three per output when there are
            # more outputs (a stochastic order equal to the number of shape coordinates was
            # a bound on GRID, not a count); the horizon's limits stay
            cap_d, cap_s = 20, max(20, 3 * p)
        else:
            cap_d = cap_s = int(self.max_order)
        return min((s - 1) * p, inst, cap_d), min((s - 1) * p, s * p, cap_s)

    def _need_windows(self, s: int, P: int, m: int, p: int) -> int:
        # the Gram matrices used must be nonsingular: rows U_f, U_p, (Y_p), Y_f (steps 1-2)
        # and the 2s output lags of step 5
        used = (P + s) * m + s * p + (P * p if self._instruments() == "inputs_outputs" else 0)
        return max(used, 2 * s * p) + 1

    @staticmethod
    def _windows(us: list[Array], L: int) -> int:
        return sum(max(u.shape[0] - L + 1, 0) for u in us)

    def _enough(self, us: list[Array], s: int, P: int, m: int, p: int) -> bool:
        return self._windows(us, max(P + s, 2 * s)) >= self._need_windows(s, P, m, p)

    def _smaller_horizon(self, us: list[Array], s: int, m: int, p: int) -> str:
        """Advice for too little data: the largest horizon (and its orders) that fits, if any."""
        for h in range(s - 1, 1, -1):
            if self._enough(us, h, h, m, p):
                md, ms = self._max_orders(h, h, m, p)
                return (
                    f"With horizon={h} (and input_window={h}) the data fit orders up to "
                    f"n_det <= {md}, n_stoch <= {ms}; or give more data."
                )
        return "No order can be identified from so few samples, at any horizon: give more data."

    def _check_data(self, us: list[Array], ys: list[Array], s: int, P: int) -> None:
        m, p = us[0].shape[1], ys[0].shape[1]
        for what, seqs in (("u", us), ("y", ys)):
            allx = np.concatenate(seqs, axis=0)
            const = np.flatnonzero(np.ptp(allx, axis=0) == 0)
            if const.size:
                raise InvalidSignalError(
                    f"{what} channel(s) {const.tolist()} are constant over all the data; a "
                    f"constant channel carries no dynamics: drop it before identification"
                )
        need = self._need_windows(s, P, m, p)
        Lw = max(P + s, 2 * s)
        n_win = self._windows(us, Lw)
        md, ms = self._max_orders(s, P, m, p)
        if n_win < need:
            raise InsufficientDataError(
                f"{sum(u.shape[0] for u in us)} samples in {len(us)} sequence(s) give "
                f"{n_win} windows of length {Lw} (input_window {P} + horizon {s}), but "
                f"{need} are needed for m={m}, p={p}: a single sequence needs at least "
                f"T = {need + Lw - 1} samples. {self._smaller_horizon(us, s, m, p)}"
            )
        for name, v, mx in (("n_det", self.n_det, md), ("n_stoch", self.n_stoch, ms)):
            if v is not None and v > mx:
                raise InsufficientDataError(
                    f"{name}={v} exceeds the largest order horizon {s} / input_window {P} "
                    f"support with p={p}, m={m} (n_det <= {md}, n_stoch <= {ms}); increase "
                    f"the horizon"
                )

    def _warn(self, msg: str, category: type[Warning] = StabilizationWarning) -> None:
        if category is StabilizationWarning:
            self.corrections_.append(msg)
        warnings.warn(msg, category, stacklevel=3)

    # ------------------------------------------------------------------ fit
    def fit(self, u: ArrayLike | Sequence[ArrayLike], y: ArrayLike | Sequence[ArrayLike]):
        """Identify eq. (3) from inputs ``u`` and outputs ``y``.

        Parameters
        ----------
        u : ndarray of shape (T, m) or list of such arrays (one per sequence)
        y : ndarray of shape (T, p) or list of such arrays (same lengths as ``u``)

        Returns
        -------
        self

        Raises
        ------
        InvalidSignalError
            NaN/Inf, constant channels, mismatched lengths or shapes, bad parameters.
        InsufficientDataError
            Too few samples for the horizon and orders (the message gives the minimum
            ``T`` and the largest orders that fit).

        Warns
        -----
        StabilizationWarning
            A pole or the predictor was corrected (recorded in ``corrections_``).
        OrderCapWarning
            An automatic order reached ``max_order`` (flagged in ``order_selection_``).
        """
        us, _ = _as_list(u, "u")
        ys, _ = _as_list(y, "y")
        _check_pairs(us, ys)
        s, P = self._params(us, ys)
        self._check_data(us, ys, s, P)
        m, p = us[0].shape[1], ys[0].shape[1]
        self.corrections_ = []
        if self.center:
            self.u_mean_ = np.concatenate(us).mean(axis=0)
            self.y_mean_ = np.concatenate(ys).mean(axis=0)
        else:
            self.u_mean_ = np.zeros(m)
            self.y_mean_ = np.zeros(p)
        us = [a - self.u_mean_ for a in us]
        ys = [a - self.y_mean_ for a in ys]
        self.horizon_, self.input_window_ = s, P
        self.n_samples_ = int(sum(a.shape[0] for a in us))
        self.sequence_lengths_ = [int(a.shape[0]) for a in us]
        md, ms = self._max_orders(s, P, m, p)
        crit, units = self._criterion(us, ys, s, P, m, p)
        sel = _Selection(self, us, ys, s, P, crit, units)
        self.order_selection_ = {
            "criterion": crit if None in (self.n_det, self.n_stoch) else "fixed"
        }
        if units is not None:
            self.order_selection_["cv_units"] = units[3]

        # steps 1-2: deterministic subsystem (order by the criterion, model on all data)
        svd = sel.det_svd(sel.det_gram_all())
        self.singular_values_det_ = svd[2]
        n_det = self.n_det
        if n_det is None:
            n_det, info = sel.det_order(svd, md)
            self._record_order("n_det", n_det, md, info)
        self.n_det_ = int(n_det)
        A, B, C, D, x0s, cs = sel.det_model(svd, self.n_det_, us, ys, warn=True)
        oe = self._oe(A, B, C, D, us, ys) if self.method == "oe" else None
        if oe is not None:
            (A, B, C, D, x0s, cs), oe_info = oe
        self.A_d_, self.B_d_, self.C_d_, self.D_d_ = A, B, C, D
        # step 3: stochastic component from the deterministic simulation
        yss = sel.stochastic_component((A, B, C, D), us, ys, x0s, cs)
        # step 5: stochastic subsystem
        ssvd = sel.stoch_svd(yss)
        self.singular_values_stoch_ = ssvd[3]
        n_stoch = self.n_stoch
        if n_stoch is None:
            n_stoch, info = sel.stoch_order(ssvd, ms, self.n_det_, yss)
            self._record_order("n_stoch", n_stoch, ms, info)
        self.n_stoch_ = int(n_stoch)
        As, Cs, Ks, See = sel.stoch_model(ssvd, self.n_stoch_, warn=True)
        self.A_s_, self.C_s_, self.K_s_ = As, Cs, Ks
        # each sequence's initial predictor state, given its deterministic nuisance
        th = self._theta()
        q = p if self.offsets else 0
        zs = []
        Wl = _ss.chol_lower(See)
        for uk, yk, x0, c in zip(us, ys, x0s, cs, strict=True):
            z = np.concatenate([x0, c[:q], np.zeros(self.n_stoch_)])
            free = np.zeros(z.shape[0], bool)
            free[self.n_det_ + q :] = True
            zs.append(_ss.fit_nuisance(th, uk, yk, z, free, Wl))
        # step 6: prediction-error refinement of the whole predictor
        zs = self._refine(us, ys, zs)
        if oe is not None:
            self.refinement_ = oe_info
        th = self._theta()
        runs = [_ss.decoupled_innovations(th, a, b, z) for a, b, z in zip(us, ys, zs, strict=True)]
        E = np.concatenate([r[0] for r in runs])
        self.innovation_cov_ = 0.5 * (E.T @ E + (E.T @ E).T) / E.shape[0]
        V = np.concatenate([r[3] for r in runs])  # the stochastic component y_s, as fitted
        self.stochastic_variance_ratio_ = stationary_variance_ratio(
            self.A_s_, self.K_s_, self.C_s_, self.innovation_cov_, V
        )
        self._set_nuisance(zs)  # offsets relative to their mean; e unchanged
        return self

    def deterministic_cv(
        self,
        u: ArrayLike | Sequence[ArrayLike],
        y: ArrayLike | Sequence[ArrayLike],
        orders: Sequence[int] | None = None,
    ) -> dict[str, Any]:
        """Leave-units-out cross-validation of the deterministic simulation at this
        estimator's horizon, for every candidate ``n_det`` (steps 1-2 per fold).

        What ``order_criterion="cv"`` computes for ``n_det``, returned instead of acted on, so
        that a caller can choose settings outside the estimator (the speech look-ahead and
        the horizon: :func:`facedyn.identify.lookahead.choose_lookahead`) on the same held-out
        errors, unit by unit. ``orders`` restricts the candidates (default: every order the
        horizon allows, :func:`order_candidates`). With ``method="oe"`` each fold's model is
        refined by output error before it is scored (costly: give ``orders``).

        Returns
        -------
        dict
            ``orders`` (candidates), ``ss`` and ``dof`` (ndarray of shape (n_orders,
            n_units): held-out weighted squared error and its count), ``admissible``
            (bool per order), ``score`` (pooled ``ss / dof`` per order, NaN where not
            admissible), ``units`` (``"sequences"`` or ``"blocks"``), ``horizon``,
            ``max_order``.

        Raises
        ------
        InsufficientDataError
            Too few sequences or windows for a cross-validation at this horizon.
        """
        us, _ = _as_list(u, "u")
        ys, _ = _as_list(y, "y")
        _check_pairs(us, ys)
        s, P = self._params(us, ys)
        self._check_data(us, ys, s, P)
        m, p = us[0].shape[1], ys[0].shape[1]
        if self.center:
            um, ym = np.concatenate(us).mean(axis=0), np.concatenate(ys).mean(axis=0)
            us, ys = [a - um for a in us], [b - ym for b in ys]
        crit, units = self._criterion(us, ys, s, P, m, p)
        if crit != "cv":
            raise InsufficientDataError(
                f"deterministic_cv needs a cross-validation; the data give criterion {crit!r}"
                f" at horizon {s} (too few sequences or windows per fold)"
            )
        self.corrections_ = []
        sel = _Selection(self, us, ys, s, P, crit, units)
        svd = sel.det_svd(sel.det_gram_all())
        md, _ = self._max_orders(s, P, m, p)
        cands = order_candidates(md) if orders is None else [int(n) for n in orders if n <= md]
        ss, dof, ok = sel.det_cv(svd, cands, refine=self.method == "oe")
        score = ss.sum(axis=1) / dof.sum(axis=1)
        return {
            "orders": cands,
            "ss": ss,
            "dof": dof,
            "admissible": ok,
            "score": np.where(ok, score, np.nan),
            "units": units[3],
            "horizon": s,
            "max_order": md,
        }

    def _criterion(self, us, ys, s: int, P: int, m: int, p: int):
        """The criterion to use and, for ``"cv"``, its units (sequences, or contiguous blocks
        of them when there are fewer sequences than folds) and their folds."""
        folds = int(self.cv_folds)
        crit = self.order_criterion
        if crit == "auto":
            crit = "cv" if len(us) >= folds else "bic"
        if crit != "cv":
            return crit, None
        if len(us) >= folds:
            spans = [(k, 0, a.shape[0]) for k, a in enumerate(us)]
            units = (us, ys, np.arange(len(us)) % folds, "sequences", spans)
        else:
            cu, cy, fold, spans = [], [], [], []
            for k, (a, b) in enumerate(zip(us, ys, strict=True)):
                edges = np.linspace(0, a.shape[0], folds + 1).round().astype(int)
                for f in range(folds):
                    cu.append(a[edges[f] : edges[f + 1]])
                    cy.append(b[edges[f] : edges[f + 1]])
                    fold.append(f)
                    spans.append((k, int(edges[f]), int(edges[f + 1])))
            units = (cu, cy, np.asarray(fold), "blocks", spans)
        for f in range(folds):
            train = [a for a, g in zip(units[0], units[2], strict=True) if g != f]
            if not self._enough(train, s, P, m, p):
                if self.order_criterion == "cv":
                    raise InsufficientDataError(
                        f"order_criterion='cv': the training part of fold {f} ({len(train)} "
                        f"{units[3]}) has too few windows for horizon {s}; use fewer "
                        f"cv_folds, a smaller horizon or order_criterion='bic'"
                    )
                return "bic", None
        return crit, units

    def _record_order(self, name: str, n: int, mx: int, info: dict) -> None:
        at_cap = bool(n >= mx and info.get("best", n) >= mx)
        self.order_selection_[name] = {"chosen": int(n), "max": int(mx), "at_cap": at_cap, **info}
        if at_cap:
            self._warn(
                f"the automatic {name} = {n} is the largest order allowed (max_order / "
                f"horizon {mx}); the criterion still improved there, so {n} is a lower bound, "
                f"not a count. Give max_order (and a horizon) large enough, or fix {name}.",
                OrderCapWarning,
            )

    def _theta(self) -> dict[str, Array]:
        return {k: getattr(self, k + "_") for k in _ss._PEM_KEYS}

    def _set_nuisance(self, zs: list[Array]) -> None:
        n, ns, p = self.n_det_, self.n_stoch_, self.C_d_.shape[0]
        q = p if self.offsets else 0
        cs = [z[n : n + q] if q else np.zeros(p) for z in zs]
        w = np.asarray(self.sequence_lengths_, float)
        cbar = np.sum(w[:, None] * np.asarray(cs), axis=0) / w.sum()
        self.y_mean_ = self.y_mean_ + cbar
        self.offsets_ = [c - cbar for c in cs]
        self.initial_states_ = [z[:n].copy() for z in zs]
        self.initial_stoch_states_ = [z[n + q : n + q + ns].copy() for z in zs]

    def _nuisance(self, k: int) -> Array:
        q = self.C_d_.shape[0] if self.offsets else 0
        return np.concatenate(
            [self.initial_states_[k], self.offsets_[k][:q], self.initial_stoch_states_[k]]
        )

    def _refine(self, us: list[Array], ys: list[Array], zs: list[Array]) -> list[Array]:
        self.refine_steps_ = 0
        if self.method != "refined" or not int(self.refine_steps):
            self.refinement_ = {"ran": False, "reason": f"method={self.method!r}", "steps": 0}
            return zs
        if not (self.n_det_ or self.n_stoch_):
            self.refinement_ = {"ran": False, "reason": "both orders are 0", "steps": 0}
            return zs
        n_theta = sum(getattr(self, k + "_").size for k in _ss._PEM_KEYS) + zs[0].shape[0]
        p = ys[0].shape[1]
        entries = max(self.sequence_lengths_) * p * n_theta
        flops = self.n_samples_ * p * float(n_theta) ** 2
        reason = ""
        if entries > _PEM_MAX_ENTRIES:
            reason = f"Jacobian of {entries:.3g} entries exceeds {_PEM_MAX_ENTRIES:.3g}"
        elif flops > _PEM_MAX_FLOPS:
            reason = (
                f"a Gauss-Newton step of {flops:.3g} multiply-adds exceeds {_PEM_MAX_FLOPS:.3g}"
            )
        if reason:
            self.refinement_ = {"ran": False, "reason": reason, "steps": 0}
            return zs
        th, zs, _, self.refine_steps_ = _ss.pem_refine(
            self._theta(), us, ys, zs, int(self.refine_steps), _RADIUS, stable=self._stable()
        )
        for k, v in th.items():
            setattr(self, k + "_", v)
        self.refinement_ = {"ran": True, "reason": "", "steps": int(self.refine_steps_)}
        return zs

    def _oe(self, A, B, C, D, us, ys):
        """Output-error refinement of the deterministic subsystem (``method="oe"``): kept
        inside radius 0.999 where a stable model is required (a pole steps 1-2 put on that
        radius counts as stable), else within the growth ``"auto"`` accepts (1e12 over the
        longest sequence)."""
        stable = self.stabilize is True or (
            self.stabilize == "auto" and _ss.spectral_radius(A) <= _RADIUS + 1e-9
        )
        grow = 1e12 ** (1.0 / max(self.sequence_lengths_))
        r = _oe.oe_refine(
            A, B, C, D, us, ys,
            initial=self.det_initial, offsets=bool(self.offsets),
            radius=_RADIUS if stable else grow,
        )  # fmt: skip
        info = {
            "ran": True,
            "reason": r.message,
            "steps": int(r.iterations),
            "cost_start": float(r.cost_start),
            "cost_end": float(r.cost_end),
            "converged": bool(r.converged),
            "initial": str(self.det_initial),
        }
        return (r.A, r.B, r.C, r.D, r.initial_states, r.offsets), info

    @staticmethod
    def _min_phase_gain(A, C, Ks, Sww, Swe, See):
        try:
            P = sla.solve_discrete_are(A.T, C.T, 0.5 * (Sww + Sww.T), See, s=Swe)
            Kk = (A @ P @ C.T + Swe) @ np.linalg.inv(C @ P @ C.T + See)
            if _ss.spectral_radius(A - Kk @ C) < _RADIUS:
                return Kk, "K_s replaced by the Kalman gain of the fitted model (DARE)"
        except (np.linalg.LinAlgError, ValueError):
            pass
        lo, hi = 0.0, 1.0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            if _ss.spectral_radius(A - mid * Ks @ C) < _RADIUS:
                lo = mid
            else:
                hi = mid
        return lo * Ks, f"K_s shrunk by factor {lo:.4f} to make A_s - K_s C_s stable"

    # ------------------------------------------------------------------ use
    def _check_fitted(self) -> None:
        check_fitted(self, "A_s_", "fit(u, y)")

    def _prep_u(self, u):
        us, was_list = _as_list(u, "u")
        if us[0].shape[1] != self.B_d_.shape[1]:
            raise InvalidSignalError(
                f"u has {us[0].shape[1]} channels but the model was fitted with "
                f"{self.B_d_.shape[1]} inputs"
            )
        return us, was_list

    def simulate_deterministic(
        self, u: ArrayLike, x0: ArrayLike | None = None, offset: ArrayLike | None = None
    ):
        """Deterministic output ``C_d xi_d + D_d u + y_mean_ (+ offset)`` driven by ``u``.

        Parameters
        ----------
        u : ndarray of shape (T, m) (or a list; then ``x0`` and ``offset`` are lists or None)
        x0 : ndarray of shape (n_det,) or None
            Initial deterministic state, e.g. ``initial_states_[k]``; None: at rest for the
            first input with ``det_initial="rest"`` (what synthesis of a new clip does), else
            zeros.
        offset : ndarray of shape (p,) or None
            The sequence's offset relative to ``y_mean_`` (None: 0, a typical sequence), e.g.
            ``offsets_[k]``.

        Returns
        -------
        ndarray of shape (T, p) (list of them for a list input)
        """
        self._check_fitted()
        us, was_list = self._prep_u(u)
        x0s = x0 if (was_list and x0 is not None) else [x0] * len(us)
        offs = offset if (was_list and offset is not None) else [offset] * len(us)
        out = []
        rest = getattr(self, "det_initial", "fitted") == "rest"
        for a, x, c in zip(us, x0s, offs, strict=True):
            ua = a - self.u_mean_
            if x is None and rest:
                x = rest_state(self.A_d_, self.B_d_, ua[0])
            yd = _ss.simulate(
                self.A_d_,
                self.B_d_,
                self.C_d_,
                self.D_d_,
                ua,
                None if x is None else np.asarray(x, dtype=float),
            )
            out.append(yd + self.y_mean_ + (0.0 if c is None else np.asarray(c, dtype=float)))
        return out if was_list else out[0]

    def innovations(self, u: ArrayLike, y: ArrayLike, initial: str = "zero"):
        """One-step prediction errors ``e(t)`` of the innovation model (paper eq. 9).

        ``e = v - C_s x_f`` with ``v = y - y_mean_ - c - (C_d xi_d + D_d u)`` and the
        predictor ``x_f(t+1) = (A_s - K_s C_s) x_f(t) + K_s v(t)``.

        Parameters
        ----------
        u : ndarray of shape (T, m) or list of such arrays
        y : ndarray of shape (T, p) or list of such arrays
        initial : {"zero", "estimate", "training"}, default "zero"
            Each sequence's nuisance (initial states ``xi_d(0)``, ``x_f(0)`` and offset
            ``c``): ``"zero"`` starts both states at zero with the typical offset (the causal
            predictor of a new sequence); ``"estimate"`` fits all of them on the given
            sequence by least squares (weighted by ``innovation_cov_^{-1}``);
            ``"training"`` uses the fitted ones of the training sequences (``u`` and ``y``
            must be the training sequences, in order): the signal the model was fitted on.

        Returns
        -------
        ndarray of shape (T, p) (list of them for list inputs)
        """
        self._check_fitted()
        us, was_list = self._prep_u(u)
        ys, _ = _as_list(y, "y")
        _check_pairs(us, ys)
        if initial not in ("zero", "estimate", "training"):
            raise InvalidSignalError(
                f"initial must be 'zero', 'estimate' or 'training', got {initial!r}"
            )
        if initial == "training" and [a.shape[0] for a in us] != self.sequence_lengths_:
            raise InvalidSignalError(
                f"initial='training' needs the {len(self.sequence_lengths_)} training "
                f"sequence(s) in order (lengths {self.sequence_lengths_[:5]}...), got "
                f"{len(us)} of lengths {[a.shape[0] for a in us][:5]}...; use "
                f"initial='estimate' for other data"
            )
        th = self._theta()
        p = self.C_d_.shape[0]
        nz = self.n_det_ + self.n_stoch_ + (p if self.offsets else 0)
        Wl = _ss.chol_lower(self.innovation_cov_)
        out = []
        for k, (a, b) in enumerate(zip(us, ys, strict=True)):
            if b.shape[1] != p:
                raise InvalidSignalError(
                    f"y has {b.shape[1]} channels but the model has {p} outputs"
                )
            uc, yc = a - self.u_mean_, b - self.y_mean_
            if initial == "training":
                z = self._nuisance(k)
            elif initial == "estimate":
                z = _ss.fit_nuisance(th, uc, yc, np.zeros(nz), np.ones(nz, bool), Wl)
            else:
                z = np.zeros(nz)
            out.append(_ss.decoupled_innovations(th, uc, yc, z)[0])
        return out if was_list else out[0]

    def predict(self, u: ArrayLike, y: ArrayLike, initial: str = "zero"):
        """One-step predictions ``y(t) - e(t)`` (uses ``y`` up to ``t-1``), shape (T, p).

        ``initial`` as in :meth:`innovations`.
        """
        e = self.innovations(u, y, initial)
        if isinstance(e, list):
            ys, _ = _as_list(y, "y")
            return [b - ek for b, ek in zip(ys, e, strict=True)]
        return np.asarray(y, dtype=float).reshape(e.shape) - e

    def score(self, u: ArrayLike, y: ArrayLike, initial: str = "zero") -> float:
        """``1 - tr cov(e) / tr cov(y)``: share of output variance the one-step predictor
        explains (1 is perfect, 0 is no better than the mean); ``initial`` as in
        :meth:`innovations`."""
        e = self.innovations(u, y, initial)
        ys, _ = _as_list(y, "y")
        es = e if isinstance(e, list) else [e]
        E = np.concatenate(es)
        Y = np.concatenate(ys)
        return float(1.0 - E.var(axis=0).sum() / Y.var(axis=0).sum())


def stationary_variance_ratio(
    A_s: ArrayLike, K_s: ArrayLike, C_s: ArrayLike, innovation_cov: ArrayLike, v: ArrayLike
) -> float:
    """Total stationary variance of the stochastic subsystem over the data's.

    The subsystem ``x+ = A_s x + K_s e``, ``y_s = C_s x + e`` with ``Cov(e) = innovation_cov``
    has the stationary output covariance ``C_s P C_s^T + innovation_cov``, ``P`` solving
    ``P = A_s P A_s^T + K_s innovation_cov K_s^T``. Its trace is divided by the mean of
    ``|v(t)|^2`` over the rows of ``v`` (the stochastic component the subsystem was fitted
    to, zero-mean by construction). With no states the ratio is that of ``innovation_cov``
    alone. ``inf`` when ``A_s`` has an eigenvalue on or outside the unit circle (no
    stationary distribution); ``nan`` when ``v`` has no rows or no variance.
    """
    from scipy.linalg import solve_discrete_lyapunov

    A, K, C = (np.asarray(a, np.float64) for a in (A_s, K_s, C_s))
    S = np.asarray(innovation_cov, np.float64)
    V = np.asarray(v, np.float64)
    data = float(np.mean(np.sum(V**2, axis=1))) if V.shape[0] else float("nan")
    if not np.isfinite(data) or data <= 0:
        return float("nan")
    total = float(np.trace(S))
    if A.shape[0]:
        if _ss.spectral_radius(A) >= 1.0:
            return float("inf")
        P = solve_discrete_lyapunov(A, K @ S @ K.T)
        total += float(np.trace(C @ (0.5 * (P + P.T)) @ C.T))
    return total / data


class _Selection:
    """The numerics of one fit: steps 1-5 on any subset of the sequences, and the order
    criteria (which refit steps 1-5 per fold and per candidate order)."""

    def __init__(self, est: DecoupledSubspaceID, us, ys, s: int, P: int, criterion: str, units):
        self.est, self.us, self.ys, self.s, self.P = est, us, ys, s, P
        self.m, self.p = us[0].shape[1], ys[0].shape[1]
        self.offsets = bool(est.offsets)
        self.criterion = criterion
        self.K = len(us)
        if units is not None:  # cross-validation units (sequences or blocks) and folds
            self.cus, self.cys, self.fold_of, _, self.spans = units
            self.folds = int(self.fold_of.max()) + 1
            self.Kc = len(self.cus)
        Y = np.concatenate(ys)
        if est.output_weights == "equal":  # per-output weight of the held-out errors
            self.w = np.ones(Y.shape[1])
        else:
            self.w = 1.0 / np.maximum(Y.var(axis=0), np.finfo(float).tiny)
        m, p = self.m, self.p
        d = m + p
        L = P + s
        self.L = L

        def rows(kind: str, lags: range) -> list[int]:
            off, width = (0, m) if kind == "u" else (m, p)
            return [k * d + off + i for k in lags for i in range(width)]

        Uf, Up = rows("u", range(P, L)), rows("u", range(P))
        Yp, Yf = rows("y", range(P)), rows("y", range(P, L))
        inst = Up if est._instruments() == "inputs" else Up + Yp
        self.order = Uf + inst + Yf
        self.a, self.b = len(Uf), len(Uf) + len(inst)
        self._fold_grams: list[Array] | None = None

    # ------------------------------------------------------------ steps 1-2
    def _det_gram(self, us, ys) -> tuple[Array, int]:
        zs = [np.hstack([a, b]) for a, b in zip(us, ys, strict=True)]
        return _ss.hankel_gram(zs, self.L, demean=self.offsets)

    def det_gram_all(self) -> tuple[Array, int]:
        return self._det_gram(self.us, self.ys)

    def fold_grams(self) -> list[tuple[Array, int]]:
        if self._fold_grams is None:
            self._fold_grams = []
            for f in range(self.folds):
                idx = np.flatnonzero(self.fold_of == f)
                self._fold_grams.append(
                    self._det_gram([self.cus[k] for k in idx], [self.cys[k] for k in idx])
                )
        return self._fold_grams

    def fold_data(self, f: int):
        """Fold ``f``: the SVD of steps 1-2 on its training units, those units, the test ones."""
        tr = np.flatnonzero(self.fold_of != f)
        te = np.flatnonzero(self.fold_of == f)
        grams = self.fold_grams()
        G = sum(g for g, _ in grams) - grams[f][0]
        N = sum(n for _, n in grams) - grams[f][1]
        return self.det_svd((G, N)), [self.cus[k] for k in tr], [self.cys[k] for k in tr], te

    def det_svd(self, gram: tuple[Array, int]):
        G, N = gram
        G = G / max(N, 1)
        Lc = _ss.chol_lower(G[np.ix_(self.order, self.order)])
        a, b = self.a, self.b
        L32 = Lc[b:, a:b]
        Lw = _ss.chol_lower(Lc[b:, a:] @ Lc[b:, a:].T)  # cov(Y_f | U_f)^{1/2}
        Uu, S, _ = np.linalg.svd(_ss.inv_sqrt_solve(Lw, L32), full_matrices=False)
        return Lw, Uu, np.clip(S, 0.0, 1.0), N

    def _bd(self, A, C, us, ys):
        """``(B, D, x0s, cs)`` by least squares and the training simulation error's SS."""
        with np.errstate(all="ignore"):
            try:
                if self.est.det_initial == "rest" and _ss.spectral_radius(A) < 1.0:
                    # the model cross-validation and synthesis run: every sequence at rest
                    B, D, x0s, cs = fit_bd_rest(A, C, us, ys, offsets=self.offsets)
                else:
                    B, D, x0s, cs = _ss.fit_bd_x0(A, C, us, ys, with_d=True, offsets=self.offsets)
            except (np.linalg.LinAlgError, ValueError):  # an unstable A overflowed
                return None, np.inf
            res = self.stochastic_component((A, B, C, D), us, ys, x0s, cs)
            ss = float(sum(np.sum(r**2) for r in res))
        return (B, D, x0s, cs), ss if np.isfinite(ss) else np.inf

    def det_ac(self, svd, n: int) -> tuple[Array, Array]:
        """``A_d, C_d`` at order ``n`` from the SVD of step 2 (as estimated)."""
        Lw, Uu, S, _ = svd
        p = self.p
        Gam = Lw @ (Uu[:, :n] * np.sqrt(S[:n]))
        A = np.linalg.lstsq(Gam[:-p], Gam[p:], rcond=None)[0] if n else np.zeros((0, 0))
        return A, Gam[:p].copy()

    def admissible(self, radii: list[float]) -> np.ndarray:
        """With ``stabilize=True`` (a stable model is required) an order whose estimate is
        unstable is not a candidate: stabilising a pole the data put outside the circle
        distorts the model, and a smaller order that is stable by itself is preferred. If no
        order is, all are."""
        ok = np.asarray(radii) < _RADIUS
        return ok if (self.est.stabilize is True and ok.any()) else np.ones(ok.shape, bool)

    def det_model(self, svd, n: int, us, ys, warn: bool = False, candidate: bool = False):
        """Steps 2 (and the B, D, nuisance fit) at order ``n``. A ``candidate`` of the
        cross-validation is stabilised unless ``stabilize=False``: whether an instability is
        real is decided on the whole record, and a held-out simulation of a spurious one
        says nothing about the order."""
        A, C = self.det_ac(svd, n)
        A2, moved = _ss.stabilize_matrix(A, _RADIUS) if n else (A, [])
        fit, stab = None, self.est.stabilize
        if candidate and stab == "auto":
            stab = True
        if moved and stab == "auto":
            # keep the instability only where the training data demonstrate it: a growth the
            # record can show (radius^T <= 1e12) that simulates the training outputs better
            stab, T = True, max(u.shape[0] for u in us)
            if T * np.log(_ss.spectral_radius(A)) <= np.log(1e12):
                (f1, ss1), (f2, ss2) = self._bd(A, C, us, ys), self._bd(A2, C, us, ys)
                stab = bool(ss2 <= ss1 or f1 is None)
                fit = f2 if stab else f1
        if moved and warn:
            how = "scaled onto radius 0.999" if stab else "left as estimated"
            if self.est.stabilize == "auto" and not stab:
                how += " (it simulates the training outputs better than the stabilised model)"
            self.est._warn(
                f"A_d had eigenvalue(s) {np.round(moved, 4).tolist()} outside radius "
                f"{_RADIUS}: {how}; B_d, D_d and the initial states re-fitted"
            )
        if moved and stab:
            A = A2
        B, D, x0s, cs = fit if fit is not None else self._bd(A, C, us, ys)[0]
        return A, B, C, D, x0s, cs

    def det_residuals(self, mdl, idx, level=None) -> list[tuple[float, int, Array, int]]:
        """Held-out output errors of a deterministic model on the CV units ``idx``.

        With ``det_initial="fitted"``: a whole sequence is simulated from zero; a block
        ``[a, b)`` inside a sequence from the state at ``a - w`` fitted by least squares on the
        ``w = 2 s`` samples before it (past data, never the held-out samples); the unit's
        offset is fitted on it (the same ``p`` parameters for every order).

        With ``det_initial="rest"``: every unit is scored as synthesis of a new clip runs,
        from the state at rest for its first input and at ``level`` (the fold's typical
        offset, fitted on its training units): nothing is fitted on the held-out samples.

        Returns ``(weighted SS, dof, y_s, first)`` per unit: ``y_s`` the residual from the start
        of the simulation to the end of the unit, ``first`` the unit's first sample in it."""
        A, B, C, D = mdl
        if self.est.det_initial == "rest":
            out = []
            lev = np.zeros(self.p) if level is None else np.asarray(level, float)
            uu = [self.cus[k] for k in idx]
            with np.errstate(all="ignore"):
                sims = _ss.simulate_many(A, B, C, D, uu, _rest_states(A, B, uu))
                for k, u, yd in zip(idx, uu, sims, strict=True):
                    r = self.cys[k] - lev - yd
                    ss = float(np.sum(r**2 * self.w))
                    out.append((ss if np.isfinite(ss) else np.inf, u.shape[0] * self.p, r, 0))
            return out
        w = 2 * self.s
        out = []
        for k in idx:
            j, a, b = self.spans[k]
            t0 = a - w if a >= w else 0
            u, y = self.us[j][t0:b], self.ys[j][t0:b]
            with np.errstate(all="ignore"):
                r = y - _ss.simulate(A, B, C, D, u)
                if t0 < a and A.shape[0]:
                    O = _ss.free_response(A, C, a - t0).reshape(-1, A.shape[0])
                    x0 = np.linalg.lstsq(O, r[: a - t0].reshape(-1), rcond=None)[0]
                    r = r - _ss.free_response(A, C, b - t0) @ x0
            if self.offsets:
                r = r - r[a - t0 :].mean(axis=0)
            dof = (b - a) * self.p - (self.p if self.offsets else 0)
            ss = float(np.sum(r[a - t0 :] ** 2 * self.w))
            out.append((ss if np.isfinite(ss) else np.inf, dof, r, a - t0))
        return out

    @staticmethod
    def fold_level(us_tr, cs) -> Array:
        """The level of a typical training unit of a fold: its offsets' length-weighted mean
        (what synthesis of a new clip uses, ``y_mean_``)."""
        w = np.asarray([u.shape[0] for u in us_tr], float)
        return np.sum(w[:, None] * np.asarray(cs), axis=0) / w.sum()

    def det_cv(self, svd, cands, refine: bool = False) -> tuple[Array, Array, np.ndarray]:
        """Held-out SS and dof of every candidate order on every CV unit (and which
        candidates are admissible): the deterministic part of the ``"cv"`` criterion. With
        ``refine`` each fold's model is also refined by output error on its training units
        (``method="oe"``), so the held-out error is that of the method as fitted."""
        ok = self.admissible([_ss.spectral_radius(self.det_ac(svd, n)[0]) for n in cands])
        ss = np.zeros((len(cands), self.Kc))
        dof = np.ones((len(cands), self.Kc))
        for f in range(self.folds):
            fsvd, us_tr, ys_tr, te = self.fold_data(f)
            for i, n in enumerate(cands):
                if not ok[i]:
                    continue
                A, B, C, D, _x0s, cs = self.det_model(fsvd, n, us_tr, ys_tr, candidate=True)
                if refine and n:
                    r = _oe.oe_refine(
                        A, B, C, D, us_tr, ys_tr,
                        initial=self.est.det_initial, offsets=self.offsets, radius=_RADIUS,
                    )  # fmt: skip
                    A, B, C, D, cs = r.A, r.B, r.C, r.D, r.offsets
                lev = self.fold_level(us_tr, cs)
                res = self.det_residuals((A, B, C, D), te, lev)
                for k, (a, b, *_) in zip(te, res, strict=True):
                    ss[i, k], dof[i, k] = a, b
        return ss, dof, ok

    def det_order(self, svd, mx: int) -> tuple[int, dict]:
        cands = order_candidates(mx) if self.criterion == "cv" else list(range(mx + 1))
        if self.criterion == "svc":
            n = _ss.svc_order(svd[2], svd[3], self.est.order_penalty * (self.m + self.p), mx)
            return n, {"best": n}
        if self.criterion in ("aic", "bic"):
            ok = self.admissible([_ss.spectral_radius(self.det_ac(svd, n)[0]) for n in cands])
            scores = []
            N = sum(u.shape[0] for u in self.us)
            for n in cands:
                A, B, C, D, x0s, cs = self.det_model(svd, n, self.us, self.ys)
                R = self._residual_cov(
                    self.stochastic_component((A, B, C, D), self.us, self.ys, x0s, cs)
                )
                dof = n * (self.m + self.p) + n * self.K
                scores.append(N * _logdet(R) + self._ic_penalty(N) * dof)
            return self._ic(scores, ok)
        # cross-validation over units
        ss, dof, ok = self.det_cv(svd, cands)
        return self._one_se(ss, dof, ok, cands)

    @staticmethod
    def _ic(scores: list[float], ok: np.ndarray) -> tuple[int, dict]:
        sc = np.where(ok, scores, np.inf)
        n = int(np.argmin(sc))
        info = {"best": n, "scores": _finite(scores)}
        if not ok.all():
            info["inadmissible"] = [int(i) for i in np.flatnonzero(~ok)]
        return n, info

    def _one_se(self, ss, dof, ok, cands=None) -> tuple[int, dict]:
        cands = list(range(ss.shape[0])) if cands is None else list(cands)
        idx = np.flatnonzero(ok)
        j, jbest, sc = _ss.one_se_order(ss[idx], dof[idx])
        if self.est.order_rule == "min":
            j = jbest
        score = np.full(ss.shape[0], np.nan)
        score[idx] = sc
        fold_best = []
        for f in range(self.folds):
            te = self.fold_of == f
            fold_best.append(
                cands[int(idx[np.argmin(ss[idx][:, te].sum(axis=1) / dof[idx][:, te].sum(axis=1))])]
            )
        info = {
            "best": cands[int(idx[jbest])],
            "rule": self.est.order_rule,
            "scores": _finite(score),
            "fold_best": fold_best,
        }
        if cands != list(range(len(cands))):
            info["orders"] = [int(c) for c in cands]
        if not ok.all():
            info["inadmissible"] = [cands[int(i)] for i in np.flatnonzero(~ok)]
        return cands[int(idx[j])], info

    # ------------------------------------------------------------ step 3
    @staticmethod
    def stochastic_component(mdl, us, ys, x0s, cs) -> list[Array]:
        sims = _ss.simulate_many(*mdl, us, x0s)
        return [y - c - yd for y, c, yd in zip(ys, cs, sims, strict=True)]

    # ------------------------------------------------------------ step 5
    def stoch_svd(self, yss: list[Array]):
        s, p = self.s, self.p
        G, N = _ss.hankel_gram(yss, 2 * s, demean=self.offsets)
        G /= max(N, 1)

        def blk(ks):
            return [k * p + i for k in ks for i in range(p)]

        idx = {
            "past": blk(range(s - 1, -1, -1)),  # y(t-1) ... y(t-s)
            "past1": blk(range(s, 0, -1)),  # y(t) ... y(t-s+1)  (past at t+1)
            "fut": blk(range(s, 2 * s)),
            "now": blk([s]),
        }
        Lp = _ss.chol_lower(G[np.ix_(idx["past"], idx["past"])])
        Lf = _ss.chol_lower(G[np.ix_(idx["fut"], idx["fut"])])
        M = _ss.inv_sqrt_solve(Lf, _ss.inv_sqrt_solve(Lp, G[np.ix_(idx["past"], idx["fut"])]).T)
        _, S, Vt = np.linalg.svd(M, full_matrices=False)
        return G, idx, Lp, np.clip(S, 0.0, 1.0), Vt, N

    def stoch_radius(self, ssvd, n: int) -> float:
        """Spectral radius of ``A_s`` at order ``n`` as estimated (before stabilisation)."""
        G, idx, Lp, _, Vt, _ = ssvd
        if n == 0:
            return 0.0
        Kp = sla.solve_triangular(Lp, Vt[:n].T, lower=True, trans="T").T
        Sxx = Kp @ G[np.ix_(idx["past"], idx["past"])] @ Kp.T
        Sx1x = Kp @ G[np.ix_(idx["past1"], idx["past"])] @ Kp.T
        return _ss.spectral_radius(Sx1x @ np.linalg.inv(Sxx))

    def stoch_model(self, ssvd, n: int, warn: bool = False):
        G, idx, Lp, _, Vt, _ = ssvd
        p = self.p
        now, past, past1 = idx["now"], idx["past"], idx["past1"]
        Syy = G[np.ix_(now, now)]
        if n == 0:
            return np.zeros((0, 0)), np.zeros((p, 0)), np.zeros((0, p)), 0.5 * (Syy + Syy.T)
        Kp = sla.solve_triangular(Lp, Vt[:n].T, lower=True, trans="T").T  # V_n^T L_p^{-1}
        Sxx = Kp @ G[np.ix_(past, past)] @ Kp.T
        Sx1x = Kp @ G[np.ix_(past1, past)] @ Kp.T
        Syx = G[np.ix_(now, past)] @ Kp.T
        Sx1y = Kp @ G[np.ix_(past1, now)]
        Sxi = np.linalg.inv(Sxx)
        A = Sx1x @ Sxi
        C = Syx @ Sxi
        A2, moved = _ss.stabilize_matrix(A, _RADIUS)
        stab = bool(self.est.stabilize)  # "auto": the noise is stationary, A_s is stable
        if moved and warn:
            how = "scaled onto radius 0.999" if stab else "left as estimated"
            self.est._warn(
                f"A_s had eigenvalue(s) {np.round(moved, 4).tolist()} outside radius "
                f"{_RADIUS}: {how}; K_s re-estimated"
            )
        if moved and stab:
            A = A2
        # residual covariances of e = y - C x and w = x+ - A x
        See = Syy - C @ Syx.T - Syx @ C.T + C @ Sxx @ C.T
        See = 0.5 * (See + See.T)
        Swe = Sx1y - Sx1x @ C.T - A @ Syx.T + A @ Sxx @ C.T
        Sx1x1 = Kp @ G[np.ix_(past1, past1)] @ Kp.T
        Sww = Sx1x1 - A @ Sx1x.T - Sx1x @ A.T + A @ Sxx @ A.T
        Ks = Swe @ np.linalg.pinv(See)
        r = _ss.spectral_radius(A - Ks @ C)
        if r >= _RADIUS:
            msg = f"A_s - K_s C_s had spectral radius {r:.4f} >= {_RADIUS} (non-minimum phase)"
            Ks, how = self.est._min_phase_gain(A, C, Ks, Sww, Swe, See)
            msg += f": {how}"
            if warn:
                self.est._warn(msg)
        return A, C, Ks, See

    def _stoch_errors(self, st, yss, fit_x0: bool = True) -> list[Array]:
        """Innovations of the stochastic model alone on ``y_s`` sequences, each from its
        least-squares initial predictor state."""
        As, Cs, Ks, See = st
        if not fit_x0 or not As.shape[0]:  # from rest: one batched run of the predictor
            yh = _ss.simulate_many(As - Ks @ Cs, Ks, Cs, np.zeros((self.p, self.p)), yss)
            return [y - h for y, h in zip(yss, yh, strict=True)]
        m0 = np.zeros((0, 0))
        th = {"A_d": m0, "B_d": m0, "C_d": np.zeros((self.p, 0)), "D_d": np.zeros((self.p, 0))}
        th |= {"A_s": As, "K_s": Ks, "C_s": Cs}
        ns = As.shape[0]
        Wl = _ss.chol_lower(See)
        out = []
        for y in yss:
            u0 = np.zeros((y.shape[0], 0))
            z = np.zeros(ns)
            if fit_x0 and ns:
                z = _ss.fit_nuisance(th, u0, y, z, np.ones(ns, bool), Wl)
            out.append(_ss.decoupled_innovations(th, u0, y, z)[0])
        return out

    def stoch_order(self, ssvd, mx: int, n_det: int, yss: list[Array]) -> tuple[int, dict]:
        cands = order_candidates(mx) if self.criterion == "cv" else list(range(mx + 1))
        if self.criterion == "svc":
            n = _ss.svc_order(ssvd[3], ssvd[5], self.est.order_penalty * 2 * self.p, mx)
            return n, {"best": n}
        ok = self.admissible([self.stoch_radius(ssvd, n) for n in cands])
        if self.criterion in ("aic", "bic"):
            N = sum(y.shape[0] for y in yss)
            scores = []
            for n in cands:
                es = self._stoch_errors(self.stoch_model(ssvd, n), yss)
                dof = 2 * n * self.p + n * self.K
                scores.append(N * _logdet(self._residual_cov(es)) + self._ic_penalty(N) * dof)
            return self._ic(scores, ok)
        ss = np.zeros((len(cands), self.Kc))
        dof = np.ones((len(cands), self.Kc))
        for f in range(self.folds):
            fsvd, us_tr, ys_tr, te = self.fold_data(f)
            A, B, C, D, x0s, cs = self.det_model(fsvd, n_det, us_tr, ys_tr, candidate=True)
            yss_tr = self.stochastic_component((A, B, C, D), us_tr, ys_tr, x0s, cs)
            yss_te, starts = [], []
            lev = self.fold_level(us_tr, cs)
            res = self.det_residuals((A, B, C, D), te, lev)
            for k, (_, b, ysk, a) in zip(te, res, strict=True):
                dof[:, k] = b
                yss_te.append(ysk)
                starts.append(a)
            fss = self.stoch_svd(yss_tr)
            for i, n in enumerate(cands):
                if not ok[i]:
                    continue
                # the causal predictor of a new sequence: from rest, as for n_det
                es = self._stoch_errors(self.stoch_model(fss, n), yss_te, fit_x0=False)
                for k, e, a in zip(te, es, starts, strict=True):
                    v = float(np.sum(e[a:] ** 2 * self.w))
                    ss[i, k] = v if np.isfinite(v) else np.inf
        return self._one_se(ss, dof, ok, cands)

    def _ic_penalty(self, N: int) -> float:
        """Penalty per free parameter: 2 (Akaike) or log N (Schwarz), times order_penalty."""
        return self.est.order_penalty * (2.0 if self.criterion == "aic" else np.log(N))

    @staticmethod
    def _residual_cov(es: list[Array]) -> Array:
        E = np.concatenate(es)
        return E.T @ E / E.shape[0]


def fit_bd_rest(A: Array, C: Array, us, ys, offsets: bool = True):
    """``B``, ``D`` (and each sequence's offset) by linear least squares given ``A, C``, every
    sequence starting at rest for its first input.

    With ``x_k(0) = (I - A)^{-1} B u_k(0)`` the output ``c_k + C x_k(t) + D u_k(t)`` is still
    linear in ``(vec B, vec D)``: the regressor of ``B[l, j]`` is the input sensitivity plus
    ``C A^t (I - A)^{-1} e_l u_kj(0)``. The offsets are eliminated by demeaning each sequence
    (variable projection). All sequences are handled at once (padded to the longest, the
    padding masked), so the cost hardly grows with their number. This is step 2's least
    squares for ``det_initial="rest"``: it fits the model that cross-validation and synthesis
    run, with no free initial state per sequence to absorb what a new clip cannot have.
    Returns ``(B, D, x0s, cs)`` like :func:`facedyn.identify._subspace.fit_bd_x0`.
    """
    n, p, m = A.shape[0], C.shape[0], us[0].shape[1]
    modal = _ss._modal(A) if n else None
    if modal is not None and np.all(np.abs(1.0 - modal[0]) > 1e-9):
        return _fit_bd_rest_modal(A, C, us, ys, offsets, modal)
    K = len(us)
    lens = np.asarray([u.shape[0] for u in us])
    Tm = int(lens.max())
    mask = (np.arange(Tm)[None, :] < lens[:, None]).astype(float)  # (K, T)
    U = np.zeros((K, Tm, m))
    Y = np.zeros((K, Tm, p))
    for k, (u, y) in enumerate(zip(us, ys, strict=True)):
        U[k, : u.shape[0]], Y[k, : y.shape[0]] = u, y

    def demean(X: Array) -> Array:
        X = X * mask.reshape(mask.shape + (1,) * (X.ndim - 2))
        if not offsets:
            return X
        mu = X.sum(axis=1, keepdims=True) / lens.reshape((K,) + (1,) * (X.ndim - 1))
        return (X - mu) * mask.reshape(mask.shape + (1,) * (X.ndim - 2))

    Ut, Yt = demean(U), demean(Y)
    nB, nD = n * m, p * m
    XtX = np.zeros((nB + nD, nB + nD))
    Xty = np.zeros(nB + nD)
    UU = np.einsum("ktj,ktq->jq", Ut, Ut)
    XtX[nB:, nB:] = np.kron(np.eye(p), UU)
    Xty[nB:] = np.einsum("kti,ktj->ij", Yt, Ut).reshape(-1)
    if n:
        Z = np.zeros((K, Tm, p, n, m))
        for k, z in enumerate(_ss.input_sensitivity_many(A, C, [U[k] for k in range(K)])):
            Z[k] = z
        G = _ss.free_response(A, C, Tm) @ np.linalg.inv(np.eye(n) - A)  # (T, p, n)
        Z += G[None, :, :, :, None] * U[:, 0][:, None, None, None, :]
        Zt = demean(Z.reshape(K, Tm, p, nB))
        Zf = Zt.reshape(-1, nB)
        XtX[:nB, :nB] = Zf.T @ Zf
        cross = np.einsum("ktia,ktj->aij", Zt, Ut).reshape(nB, nD)
        XtX[:nB, nB:] = cross
        XtX[nB:, :nB] = cross.T
        Xty[:nB] = Zf.T @ Yt.reshape(-1)
    return _solve_rest(XtX, Xty, A, C, us, ys, offsets)


def _solve_rest(XtX, Xty, A, C, us, ys, offsets):
    """``(B, D, x0s, cs)`` from the normal equations of :func:`fit_bd_rest` (column-scaled):
    each sequence's state at rest for its first input, its offset the mean residual."""
    n, p, m = A.shape[0], C.shape[0], us[0].shape[1]
    nB = n * m
    sc = np.sqrt(np.clip(np.diag(XtX), np.finfo(float).tiny, None))
    theta = np.linalg.lstsq(XtX / np.outer(sc, sc), Xty / sc, rcond=None)[0] / sc
    B = theta[:nB].reshape(n, m)
    D = theta[nB:].reshape(p, m)
    x0s = _rest_states(A, B, us)
    if offsets:
        sims = _ss.simulate_many(A, B, C, D, us, x0s)
        cs = [(y - yd).mean(axis=0) for y, yd in zip(ys, sims, strict=True)]
    else:
        cs = [np.zeros(p) for _ in us]
    return B, D, x0s, cs


def _fit_bd_rest_modal(A, C, us, ys, offsets, modal):
    """:func:`fit_bd_rest` through the modes of a diagonalizable ``A = V L V^{-1}``: the
    regressor of ``B[l, j]`` at ``t`` is ``C V (F'[t, :, j] * V^{-1}[:, l])`` with
    ``F'[t, i, j] = sum_{k<t} lambda_i^(t-1-k) u_j(k) + lambda_i^t u_j(0) / (1 - lambda_i)``
    (the mode's filter started at rest), so every product is a sum over samples of
    ``F'`` (n m columns, not p n m) and all sequences stack into one GEMM."""
    lam, V, Vi = modal
    n, p, m = A.shape[0], C.shape[0], us[0].shape[1]
    nB, nD = n * m, p * m
    # every sequence at once, padded to the longest (the padding 0, so it adds nothing)
    K, lens = len(us), np.array([u.shape[0] for u in us])
    Tm = int(lens.max())
    inside = np.arange(Tm)[None, :] < lens[:, None]  # (K, Tm)
    U = np.zeros((K, Tm, m))
    Y = np.zeros((K, Tm, p))
    for k, (u, y) in enumerate(zip(us, ys, strict=True)):
        U[k, : u.shape[0]], Y[k, : y.shape[0]] = u, y
    F = _ss._modal_filters_padded(lam, U)  # (K, Tm, n, m) complex
    pw = lam[None, :] ** np.arange(Tm)[:, None]  # (Tm, n)
    F += (pw / (1.0 - lam))[None, :, :, None] * U[:, :1, None, :]
    F *= inside[:, :, None, None]
    if offsets:
        n_k = lens.astype(float)

        def demean(X):
            mu = X.sum(axis=1, keepdims=True) / n_k.reshape((K,) + (1,) * (X.ndim - 1))
            return (X - mu) * inside.reshape(inside.shape + (1,) * (X.ndim - 2))

        F, U, Y = demean(F), demean(U), demean(Y)
    F = F.reshape(K * Tm, n, m)
    U = U.reshape(K * Tm, m)
    Yc = Y.reshape(K * Tm, p)
    CV = C @ V
    Mh = CV.conj().T @ CV
    Ff = F.reshape(F.shape[0], nB)
    Fh = (Ff.conj().T @ Ff).reshape(n, m, n, m) * Mh[:, None, :, None]
    XtX = np.zeros((nB + nD, nB + nD))
    Xty = np.zeros(nB + nD)
    opt = {"optimize": True}
    XtX[:nB, :nB] = np.einsum("la,ljkq,kb->ajbq", Vi.conj(), Fh, Vi, **opt).real.reshape(nB, nB)
    FY = np.einsum("tlj,tl->lj", F, Yc @ CV, **opt)
    Xty[:nB] = np.einsum("la,lj->aj", Vi, FY).real.reshape(nB)
    FU = (Ff.T @ U).reshape(n, m, -1)  # sum_t F'[t, l, j] u_q(t)
    cross = np.einsum("il,la,ljq->ajiq", CV, Vi, FU, **opt).real.reshape(nB, nD)
    XtX[:nB, nB:] = cross
    XtX[nB:, :nB] = cross.T
    XtX[nB:, nB:] = np.kron(np.eye(p), U.T @ U)
    Xty[nB:] = (Yc.T @ U).reshape(-1)
    return _solve_rest(XtX, Xty, A, C, us, ys, offsets)


def _rest_states(A: Array, B: Array, us: Sequence[Array]) -> list[Array]:
    """:func:`rest_state` of each sequence's first input, in one solve."""
    n = A.shape[0]
    if not n:
        return [np.zeros(0) for _ in us]
    U0 = np.stack([np.asarray(u[0], float) for u in us], axis=1)  # (m, K)
    return list(np.linalg.solve(np.eye(n) - A, B @ U0).T)


def rest_state(A: Array, B: Array, u0: Array) -> Array:
    """The state at rest for a constant input ``u0``: ``x = (I - A)^{-1} B u0`` (A stable)."""
    n = A.shape[0]
    if not n:
        return np.zeros(0)
    return np.linalg.solve(np.eye(n) - A, B @ np.asarray(u0, float))


def order_candidates(mx: int) -> list[int]:
    """The orders a criterion scores: every order up to 20, then a sparser grid up to ``mx``
    (and ``mx`` itself), so that large caps stay affordable."""
    grid = list(range(min(mx, 20) + 1))
    grid += [k for k in (24, 28, 32, 40, 48, 56, 64, 80, 96, 128, 160, 192, 256) if 20 < k < mx]
    if mx > 20:
        grid.append(mx)
    return grid


def _logdet(R: Array) -> float:
    sign, val = np.linalg.slogdet(0.5 * (R + R.T))
    return float(val) if sign > 0 else float("inf")


def _finite(values) -> list[float | None]:
    """JSON-able scores: None where a candidate was not scored (or diverged)."""
    return [float(v) if np.isfinite(v) else None for v in values]
