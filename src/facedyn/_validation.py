"""One home for the checks every estimator and stage repeats.

- :func:`check_fitted`: scikit-learn's :func:`~sklearn.utils.validation.check_is_fitted` for a
  scikit-learn estimator, the same attribute test for facedyn's (:mod:`facedyn._estimator`,
  without importing scikit-learn), raising facedyn's :class:`~facedyn.errors.NotFittedError`
  with a message that says what to call;
- :func:`fix_signs`: the deterministic sign of PCA/ICA components (largest-magnitude entry of
  each one positive), so refits and reruns give identical models;
- :func:`as_array`: a float array of the expected shape, without NaN/Inf;
- :func:`check_finite`: no NaN/Inf in an array, or a message that says where the first one is;
- :func:`positive`: a positive (or non-negative) finite number;
- :func:`int_in_range`: an integer between bounds (``None`` too, where it means "choose").

Each check raises the error class its caller passes (a :class:`~facedyn.errors.FacedynError`,
:class:`~facedyn.errors.InvalidSignalError` by default), with a message that names the
argument, gives the value or shape it got, and says what to do (the caller's ``fix``/``hint``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from facedyn.errors import FacedynError, InvalidSignalError, NotFittedError

__all__ = [
    "as_array",
    "check_finite",
    "check_fitted",
    "fix_signs",
    "int_in_range",
    "positive",
]

ErrorClass = type[FacedynError]


def check_fitted(estimator: Any, attributes: str | list[str], call: str) -> None:
    """Raise :class:`NotFittedError` unless ``estimator`` has the fitted ``attributes``.

    Parameters
    ----------
    estimator : object with a ``fit`` method
    attributes : str or list of str
        Learned attributes (ending in ``_``) that ``fit`` sets.
    call : str
        What to call first, named in the message (``"fit(points)"``).
    """
    names = [attributes] if isinstance(attributes, str) else list(attributes)
    if hasattr(estimator, "__sklearn_tags__"):  # a scikit-learn BaseEstimator
        from sklearn.exceptions import NotFittedError as _SkNotFittedError
        from sklearn.utils.validation import check_is_fitted

        try:
            check_is_fitted(estimator, names)
            return
        except _SkNotFittedError:
            pass
    elif all(hasattr(estimator, a) for a in names):  # duck-typed: the same attribute test
        return
    raise NotFittedError(f"This {type(estimator).__name__} is not fitted yet; call {call} first.")


def fix_signs(V: NDArray[np.float64], axis: int = 1) -> NDArray[np.float64]:
    """The signs (+-1) that make the largest-magnitude entry of each component positive.

    Parameters
    ----------
    V : ndarray of shape (k, d) (components in rows, ``axis=1``) or (d, k) (``axis=0``)
    axis : int
        The axis along which each component runs.

    Returns
    -------
    ndarray of shape (k,)
        Multiply the components by it (a zero component keeps its sign).
    """
    W = V if axis == 1 else V.T
    idx = np.argmax(np.abs(W), axis=1)
    signs = np.sign(W[np.arange(W.shape[0]), idx])
    signs[signs == 0] = 1.0
    return signs


def _then(text: str) -> str:
    """``"; text"``, or nothing for no text."""
    return f"; {text}" if text else ""


def check_finite(
    a: NDArray[Any],
    what: str,
    *,
    error: ErrorClass = InvalidSignalError,
    at: Sequence[str] | None = None,
    fix: str = "",
) -> None:
    """Raise ``error`` if ``a`` holds NaN or Inf, naming where the first one is.

    Parameters
    ----------
    a : ndarray
    what : str
        The argument, named in the message (``"points"``).
    error : type of FacedynError, default InvalidSignalError
    at : sequence of str, optional
        Names of the leading axes for the place of the first bad value (``("frame",
        "point")`` gives "first at frame 3, point 2"); default its index, "first at index
        (3, 2, 0)".
    fix : str
        What to do, after the message (``"interpolate lost points first"``).

    Raises
    ------
    error
        ``"{what} of shape {shape} contains NaN/Inf (first at ...); {fix}."``
    """
    bad = ~np.isfinite(a)
    if not bad.any():
        return
    first = tuple(int(i) for i in np.argwhere(bad)[0])
    if at:
        where = ", ".join(f"{name} {i}" for name, i in zip(at, first, strict=False))
    else:
        where = f"index {first}"
    raise error(f"{what} of shape {a.shape} contains NaN/Inf (first at {where}){_then(fix)}.")


def _shape_text(shape: Sequence[int | str]) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def as_array(
    x: ArrayLike,
    what: str,
    shape: Sequence[int | str] | None,
    *,
    error: ErrorClass = InvalidSignalError,
    finite: bool = True,
    column: bool = False,
    empty: bool = False,
    layout: str = "",
    fix: str = "",
    at: Sequence[str] | None = None,
    nan_fix: str | None = None,
) -> NDArray[np.float64]:
    """``x`` as a float64 array of the given shape (no axis empty), without NaN/Inf.

    Parameters
    ----------
    x : array_like
    what : str
        The argument, named in every message (``"points"``, ``"u sequence 0"``).
    shape : sequence of int or str, or None
        One entry per axis: an int is the size that axis must have, a str names an axis of
        any size >= 1 (``("n_frames", "n_points", 2)``); the message spells the shape so.
        ``None``: any shape.
    error : type of FacedynError, default InvalidSignalError
        The class raised.
    finite : bool, default True
        Check for NaN/Inf too (:func:`check_finite`).
    column : bool, default False
        A 1-D ``x`` is taken as one column, ``(T,) -> (T, 1)`` (for ``shape`` of 2 axes).
    empty : bool, default False
        Axes named by a str may have size 0 too.
    layout : str
        Said after the shape (``"with time on axis 0"``).
    fix : str
        What to do about a wrong shape, after the message.
    at : sequence of str, optional
        Names of the leading axes for the place of the first NaN/Inf (see
        :func:`check_finite`).
    nan_fix : str, optional
        What to do about NaN/Inf (default ``fix``).

    Returns
    -------
    ndarray of float64
        ``np.asarray(x, dtype=np.float64)`` (no copy when ``x`` is one already).

    Raises
    ------
    error
        ``x`` is not numeric, has another shape, or holds NaN/Inf.
    """
    text = "" if shape is None else _shape_text(shape) + (f" {layout}" if layout else "")
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise error(
            f"{what} must be a real numeric array{f' of shape {text}' if text else ''}; it "
            f"could not be converted to float ({exc})."
        ) from exc
    got = a.shape
    if column and a.ndim == 1:
        a = a[:, None]
    if shape is not None and (
        a.ndim != len(shape)
        or any(
            n != s if isinstance(s, int) else (n < 1 and not empty)
            for n, s in zip(a.shape, shape, strict=True)
        )
    ):
        raise error(f"{what} must have shape {text}, got shape {got}{_then(fix)}.")
    if finite:
        check_finite(a, what, error=error, at=at, fix=fix if nan_fix is None else nan_fix)
    return a


def _is_int(v: Any) -> bool:
    return isinstance(v, numbers.Integral) and not isinstance(v, bool | np.bool_)


def positive(
    value: Any,
    what: str,
    *,
    error: ErrorClass = InvalidSignalError,
    zero: bool = False,
    hint: str = "",
) -> float:
    """``value`` as a float, if it is a finite number > 0 (>= 0 with ``zero``).

    Parameters
    ----------
    value : real number (a Python or numpy scalar, or a 0-d array; not a bool, not a str)
    what : str
        The argument, named in the message (``"fps"``).
    error : type of FacedynError, default InvalidSignalError
    zero : bool, default False
        Accept 0.
    hint : str
        Said after the requirement (``"pixels"``, ``"the frame rate of the video"``).

    Raises
    ------
    error
        ``"{what}={value!r} must be a positive finite number; {hint}."``
    """
    ok = isinstance(value, numbers.Real) or (
        isinstance(value, np.ndarray) and value.ndim == 0 and value.dtype.kind in "iuf"
    )
    v = float(value) if ok and not isinstance(value, bool | np.bool_) else math.nan
    if not (math.isfinite(v) and (v >= 0.0 if zero else v > 0.0)):
        kind = "a finite number >= 0" if zero else "a positive finite number"
        raise error(f"{what}={value!r} must be {kind}{_then(hint)}.")
    return v


def int_in_range(
    value: Any,
    what: str,
    low: int | None = None,
    high: int | None = None,
    *,
    error: ErrorClass = InvalidSignalError,
    none: bool = False,
    hint: str = "",
) -> int | None:
    """``value`` as an int, if it is an integer in ``[low, high]`` (``None`` too with ``none``).

    Parameters
    ----------
    value : int (a Python or numpy integer; not a bool, not a float)
    what : str
        The argument, named in the message (``"n_frames"``).
    low, high : int, optional
        Inclusive bounds; ``None`` leaves that side open.
    error : type of FacedynError, default InvalidSignalError
    none : bool, default False
        Accept ``None`` (returned as it is).
    hint : str
        Said after the requirement (what the number counts, what to do).

    Raises
    ------
    error
        ``"{what}={value!r} must be {kind}; {hint}."``, where ``kind`` is "an integer >= low",
        "an integer in [low, high]", "an integer <= high" or "an integer", after "None or "
        with ``none``.
    """
    if value is None and none:
        return None
    if _is_int(value) and (low is None or value >= low) and (high is None or value <= high):
        return int(value)
    if high is not None:
        kind = f"an integer <= {high}" if low is None else f"an integer in [{low}, {high}]"
    else:
        kind = "an integer" if low is None else f"an integer >= {low}"
    raise error(f"{what}={value!r} must be {'None or ' if none else ''}{kind}{_then(hint)}.")
