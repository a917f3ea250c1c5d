"""The one validation layer (facedyn._validation): each error class passes through, and every
message names the argument and what it got."""

from __future__ import annotations

import numpy as np
import pytest

from facedyn._validation import as_array, check_finite, int_in_range, positive
from facedyn.errors import (
    AudioFeatureError,
    IdentificationError,
    InvalidSignalError,
    LandmarkInputError,
    MediaArgumentError,
    RenderError,
)

ERRORS = [
    InvalidSignalError,
    IdentificationError,
    AudioFeatureError,
    RenderError,
    LandmarkInputError,
    MediaArgumentError,
]


# ------------------------------------------------------------------------------ as_array
def test_as_array_returns_float64_without_copy():
    x = np.arange(6.0).reshape(3, 2)
    assert as_array(x, "points", ("n_points", 2)) is x
    a = as_array([[1, 2], [3, 4]], "points", ("n_points", 2))
    assert a.dtype == np.float64
    np.testing.assert_array_equal(a, [[1.0, 2.0], [3.0, 4.0]])


def test_as_array_column_turns_a_series_into_one_channel():
    a = as_array(np.arange(4.0), "u", ("T", "p"), column=True)
    assert a.shape == (4, 1)
    with pytest.raises(InvalidSignalError, match=r"u must have shape \(T, p\), got shape \(4,\)"):
        as_array(np.arange(4.0), "u", ("T", "p"))


@pytest.mark.parametrize("error", ERRORS)
@pytest.mark.parametrize(
    ("x", "match"),
    [
        (np.zeros((3, 3)), r"pts must have shape \(n_points, 2\) of pixels, got shape \(3, 3\); "),
        (np.zeros((0, 2)), r"pts must have shape \(n_points, 2\) of pixels, got shape \(0, 2\)"),
        (np.zeros(4), r"got shape \(4,\)"),
        ([["a", "b"]], r"pts must be a real numeric array of shape \(n_points, 2\) of pixels; "),
    ],
)
def test_as_array_bad_shape_names_argument_shape_and_fix(error, x, match):
    with pytest.raises(error, match=match) as exc:
        as_array(x, "pts", ("n_points", 2), error=error, layout="of pixels", fix="pass one frame")
    assert type(exc.value) is error
    if "converted" not in str(exc.value):
        assert str(exc.value).endswith("; pass one frame.")


@pytest.mark.parametrize("error", ERRORS)
def test_as_array_nan_names_the_first_bad_place(error):
    x = np.zeros((4, 5, 2))
    x[3, 2, 1] = np.nan
    x[3, 4, 0] = np.inf
    with pytest.raises(error) as exc:
        as_array(
            x,
            "tracks",
            ("n_frames", "n_points", 2),
            error=error,
            at=("frame", "point"),
            fix="fix the shape",
            nan_fix="interpolate lost points",
        )
    assert type(exc.value) is error
    assert str(exc.value) == (
        "tracks of shape (4, 5, 2) contains NaN/Inf (first at frame 3, point 2); "
        "interpolate lost points."
    )
    # finite=False lets NaN through
    assert as_array(x, "tracks", ("n_frames", "n_points", 2), finite=False) is x


def test_check_finite_default_place_is_the_index():
    x = np.ones(5)
    check_finite(x, "errors")
    x[3] = -np.inf
    with pytest.raises(
        InvalidSignalError,
        match=r"^errors of shape \(5,\) contains NaN/Inf "
        r"\(first at index \(3,\)\)\.$",
    ):
        check_finite(x, "errors")


# ------------------------------------------------------------------------------ positive
@pytest.mark.parametrize("error", ERRORS)
@pytest.mark.parametrize("value", [0, -1.5, np.nan, np.inf, "3", None, True, np.array([1.0])])
def test_positive_rejects_with_value_in_message(error, value):
    with pytest.raises(error) as exc:
        positive(value, "fps", error=error, hint="the frame rate of the video")
    assert type(exc.value) is error
    assert str(exc.value) == (
        f"fps={value!r} must be a positive finite number; the frame rate of the video."
    )


def test_positive_accepts_numbers_and_zero_when_asked():
    assert positive(25, "fps") == 25.0
    assert positive(np.float32(0.5), "fps") == 0.5
    assert positive(np.array(2.0), "fps") == 2.0
    assert positive(0.0, "feather_px", zero=True) == 0.0
    with pytest.raises(RenderError, match=r"^feather_px=-1 must be a finite number >= 0\.$"):
        positive(-1, "feather_px", error=RenderError, zero=True)


# ------------------------------------------------------------------------------ int_in_range
@pytest.mark.parametrize("error", ERRORS)
@pytest.mark.parametrize(
    ("value", "low", "high", "kind"),
    [
        (-1, 0, None, "an integer >= 0"),
        (0, 1, None, "an integer >= 1"),
        (1, 2, None, "an integer >= 2"),
        (9, 1, 8, r"an integer in \[1, 8\]"),
        (9, None, 8, "an integer <= 8"),
        (2.0, 1, None, "an integer >= 1"),
        (True, 0, None, "an integer >= 0"),
        ("3", None, None, "an integer"),
    ],
)
def test_int_in_range_rejects_with_value_and_range(error, value, low, high, kind):
    with pytest.raises(error, match=rf"^n={value!r} must be {kind}; the samples\.$") as exc:
        int_in_range(value, "n", low, high, error=error, hint="the samples")
    assert type(exc.value) is error


def test_int_in_range_accepts_integers_and_none_when_asked():
    assert int_in_range(np.int64(3), "n", 1, 3) == 3
    assert type(int_in_range(np.int64(3), "n", 1)) is int
    assert int_in_range(None, "n_det", 0, none=True) is None
    with pytest.raises(InvalidSignalError, match=r"^n_det=None must be an integer >= 2\.$"):
        int_in_range(None, "n_det", 2)
    with pytest.raises(InvalidSignalError, match=r"^n_det=-1 must be None or an integer >= 0\.$"):
        int_in_range(-1, "n_det", 0, none=True)
