"""The estimator base of facedyn's estimators: scikit-learn's parameter contract, without
importing scikit-learn.

:class:`~facedyn.identify.sysid.DecoupledSubspaceID`, :class:`~facedyn.identify.ica.DynamicICA`
and :class:`~facedyn.render.texture.TextureRenderer` follow scikit-learn's estimator contract:
``__init__`` stores its keyword parameters as they are, ``fit`` returns ``self`` and learned
attributes end in ``_``. This base gives them what :class:`sklearn.base.BaseEstimator` gives
such a class: ``get_params`` and ``set_params`` (the parameters are the keywords of
``__init__``), so that :func:`sklearn.base.clone`, grid searches and the model file work with
them, and a ``repr`` that names the parameters set to something other than their default.

It is not :class:`sklearn.base.BaseEstimator` itself because importing scikit-learn imports
scipy.stats and pandas (``sklearn.utils.fixes``): about 1.5 s of start-up in every process that
loads a model (a render, synthesis or figure job, ``facedyn synthesize``, ``facedyn live``),
where nothing of scikit-learn runs. Fitting imports scikit-learn where it uses it (FastICA).
tests/test_estimator.py holds the three methods to scikit-learn's on the same classes.
"""

from __future__ import annotations

import inspect
from typing import Any

__all__ = ["Estimator"]


class Estimator:
    """scikit-learn's ``get_params`` / ``set_params`` contract for a subclass whose
    ``__init__`` takes keyword parameters only and stores each as an attribute of its name."""

    @classmethod
    def _get_param_names(cls) -> list[str]:
        """The names of the keyword parameters of ``__init__``, sorted (as scikit-learn)."""
        init = cls.__init__
        if init is object.__init__:
            return []
        names = []
        for p in inspect.signature(init).parameters.values():
            if p.name == "self" or p.kind == p.VAR_KEYWORD:
                continue
            if p.kind == p.VAR_POSITIONAL:
                raise RuntimeError(
                    f"{cls.__name__}.__init__ takes *{p.name}: an estimator's parameters must "
                    "be explicit keywords (scikit-learn's convention)."
                )
            names.append(p.name)
        return sorted(names)

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """The estimator's parameters, ``{name: value}``; with ``deep``, also those of the
        parameters that are estimators themselves, as ``name__param``."""
        out: dict[str, Any] = {}
        for name in self._get_param_names():
            value = getattr(self, name)
            if deep and hasattr(value, "get_params") and not isinstance(value, type):
                out.update((f"{name}__{k}", v) for k, v in value.get_params().items())
            out[name] = value
        return out

    def set_params(self, **params: Any) -> Estimator:
        """Set parameters (``name=value``, or ``name__param=value`` for a nested estimator);
        returns ``self``. An unknown name raises ValueError, as in scikit-learn."""
        if not params:
            return self
        valid = self.get_params(deep=True)
        nested: dict[str, dict[str, Any]] = {}
        for key, value in params.items():
            name, sep, sub = key.partition("__")
            if name not in valid:
                raise ValueError(
                    f"Invalid parameter {name!r} for estimator {type(self).__name__}. Valid "
                    f"parameters are: {self._get_param_names()!r}."
                )
            if sep:
                nested.setdefault(name, {})[sub] = value
            else:
                setattr(self, name, value)
                valid[name] = value
        for name, sub_params in nested.items():
            valid[name].set_params(**sub_params)
        return self

    def __repr__(self) -> str:
        """``Name(param=value, ...)`` of the parameters that differ from their default."""
        defaults = {
            p.name: p.default for p in inspect.signature(type(self).__init__).parameters.values()
        }
        changed = []
        for name, value in self.get_params(deep=False).items():
            default = defaults.get(name, inspect.Parameter.empty)
            if not _same_value(value, default):
                changed.append(f"{name}={value!r}")
        return f"{type(self).__name__}({', '.join(changed)})"


def _same_value(value: Any, default: Any) -> bool:
    """Whether a parameter is at its default (arrays and NaN compare as values)."""
    if value is default:
        return True
    if type(value) is not type(default):
        return False
    try:
        same = value == default
        return bool(same) if not hasattr(same, "all") else bool(same.all())
    except (TypeError, ValueError):
        return False
