"""The fields of the parameter dataclasses: each config key's default and bounds, said once.

Each stage's frozen dataclass (``TrackingParams``, ``AudioParams``, ``SplitParams``,
``FitParams``, ``SynthesisParams``, ``EvaluateParams``, ``SweepParams``, ``DemoParams``) is the
home of its config section: a field's annotation is its type, :func:`param` gives its default
and its bounds, the class docstring describes it, and ``__post_init__`` calls
:func:`check_params` first (the rules that tie two fields together follow there).

The config schema (``facedyn/schemas/config.schema.yaml``), which the workflow validates a config
with before it imports facedyn, says the same once more for the workflow; ``tests/
test_params_schema.py`` checks every key of it against the dataclasses: the same default, the
same type, and bounds that agree on both sides of every limit.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from collections.abc import Mapping
from typing import Any

import numpy as np

from facedyn.errors import ConfigError, FacedynError

__all__ = ["Bounds", "bounds_of", "check_params", "from_mapping", "param", "violation"]


@dataclasses.dataclass(frozen=True)
class Bounds:
    """What a field's value must satisfy besides its type.

    ``ge``/``le`` are inclusive limits, ``gt``/``lt`` exclusive ones (JSON Schema's minimum,
    maximum, exclusiveMinimum, exclusiveMaximum); ``choices`` the allowed values (an enum);
    ``min_len`` the fewest elements of a tuple field and ``item`` the bounds of each element.
    """

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[Any, ...] | None = None
    min_len: int | None = None
    item: Bounds | None = None

    def violated_by(self, value: Any) -> str | None:
        """Why ``value`` (of the right type) is out of these bounds, or None."""
        if self.choices is not None:
            if value not in self.choices:
                return f"unknown value, use one of {', '.join(map(repr, self.choices))}"
            return None
        low = self.ge if self.ge is not None else self.gt
        high = self.le if self.le is not None else self.lt
        out = (
            (self.ge is not None and value < self.ge)
            or (self.gt is not None and value <= self.gt)
            or (self.le is not None and value > self.le)
            or (self.lt is not None and value >= self.lt)
        )
        if not out:
            return None
        if low is not None and high is not None:
            left, right = "[" if self.ge is not None else "(", "]" if self.le is not None else ")"
            return f"it must be in {left}{low}, {high}{right}"
        if low is not None:
            return f"it must be {'>=' if self.ge is not None else '>'} {low}"
        return f"it must be {'<=' if self.le is not None else '<'} {high}"


_NO_BOUNDS = Bounds()


def param(
    default: Any,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: tuple[Any, ...] | None = None,
    min_len: int | None = None,
    item: Bounds | None = None,
) -> Any:
    """A dataclass field with its default and its bounds (see :class:`Bounds`).

    The class attribute is the default, so ``TrackingParams.max_points`` can be a function's
    default argument.
    """
    bounds = Bounds(ge=ge, gt=gt, le=le, lt=lt, choices=choices, min_len=min_len, item=item)
    return dataclasses.field(default=default, metadata={"bounds": bounds})


def bounds_of(field: dataclasses.Field) -> Bounds:
    """The bounds :func:`param` gave a field (none for a plain field)."""
    return field.metadata.get("bounds", _NO_BOUNDS)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _alternatives(hint: Any) -> tuple[Any, ...]:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return typing.get_args(hint)
    return (hint,)


def _is_bool(v: Any) -> bool:
    return isinstance(v, bool | np.bool_)


def _wrong_type(value: Any, kind: Any) -> str | None:
    base = typing.get_origin(kind) or kind
    if base is bool:
        return None if _is_bool(value) else "it must be true or false"
    if base is int:
        ok = isinstance(value, int | np.integer) and not _is_bool(value)
        return None if ok else "it must be an integer"
    if base is float:
        ok = isinstance(value, int | float | np.integer | np.floating) and not _is_bool(value)
        return None if ok and math.isfinite(value) else "it must be a finite number"
    if base is str:
        return None if isinstance(value, str) else "it must be a string"
    if base is tuple:
        return None if isinstance(value, tuple | list | np.ndarray) else "it must be a list"
    return None


def violation(value: Any, hint: Any, bounds: Bounds = _NO_BOUNDS) -> str | None:
    """Why ``value`` is not a value of type ``hint`` within ``bounds``, or None."""
    kinds = _alternatives(hint)
    if value is None:
        return None if type(None) in kinds else "it must be given (null is not allowed here)"
    kind = next(k for k in kinds if k is not type(None))
    why = _wrong_type(value, kind)
    if why is not None:
        return why
    if (typing.get_origin(kind) or kind) is not tuple:
        return bounds.violated_by(value)
    args = typing.get_args(kind)
    if len(args) == 2 and args[1] is Ellipsis:
        elements = [(v, args[0]) for v in value]
    elif args:
        if len(value) != len(args):
            return f"it must have {len(args)} elements"
        elements = list(zip(value, args, strict=True))
    else:
        elements = [(v, Any) for v in value]
    if bounds.min_len is not None and len(value) < bounds.min_len:
        return f"it must have at least {bounds.min_len} elements"
    for v, h in elements:
        why = violation(v, h, bounds.item or _NO_BOUNDS) if h is not Any else None
        if why is not None:
            return f"its element {v!r} is invalid ({why})"
    return None


def check_params(obj: Any, section: str, error: type[FacedynError] = ConfigError) -> None:
    """Check every field of the dataclass ``obj`` against its type and :func:`param` bounds.

    Raises
    ------
    error
        Naming ``section.key``, the value and the rule it breaks.
    """
    hints = _hints(type(obj))
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        why = violation(value, hints[f.name], bounds_of(f))
        if why is not None:
            raise error(
                f"{section}.{f.name}={value!r} is invalid: {why}; fix it in the '{section}' "
                "section of the config (config/README.md lists every key)."
            )


def _tuples(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return tuple(_tuples(v) for v in value)
    return value


def from_mapping(cls: type, values: Mapping[str, Any] | None, section: str) -> Any:
    """``cls`` from the config's ``section:`` mapping (YAML lists become tuples).

    Raises
    ------
    ConfigError
        A key that is no field of ``cls`` (named, with the allowed keys), or a bad value.
    """
    values = dict(values or {})
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = [k for k in values if k not in names]
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(f'{section}.{k}' for k in unknown)}: the '{section}' "
            f"section has {', '.join(names)}; check the spelling (config/README.md lists "
            "every key)."
        )
    return cls(**{k: _tuples(v) for k, v in values.items()})
