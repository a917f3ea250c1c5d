"""The sweep's settings and its choice: which grid point the final model is fitted with.

Every point of the grid (speech ``features``, ``u_dim``, ``n_det``, ``n_stoch``) is fitted on
the training data less a validation part and scored there (``facedyn.pipeline.sweep.sweep_point``).
Two kinds of setting are chosen on two criteria, each on the validation part only:

1. the **deterministic** settings (``features``, ``u_dim``, ``n_det``, and ``lead_ms`` when a
   grid over it is given) on the ``deterministic`` mode's validation RMSE (``rmse_px``, the
   absolute point error: a setting that gets a clip's level wrong is worse; the offset-blind
   ``rmse_motion_px`` is not recorded by the sweep points). The energy score of the full model
   mixes the speech-driven part with the innovations and picked ``n_det = 0`` on GRID: a model
   that leaves everything to the noise is sharp in distribution and useless as a prediction.
   A deterministic setting is scored by the mean of its points over the stochastic orders
   tried (the refinement is joint, so they differ a little);
2. the **stochastic** setting (``n_stoch``) on the full model's validation energy score,
   among the points of the chosen deterministic settings.

:func:`choose` does both on the sweep's table and says why (``chosen.json``);
:func:`settings_from_choice` reads that document back for the final fit
(``model.from_sweep``), checking that it names only settings of the grid.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from facedyn._params import Bounds, check_params, from_mapping, param
from facedyn.errors import ConfigError
from facedyn.speech.features import FEATURES

__all__ = [
    "AUDIO_SETTINGS",
    "CRITERIA",
    "DETERMINISTIC_SETTINGS",
    "MODEL_SETTINGS",
    "STOCHASTIC_SETTINGS",
    "SweepParams",
    "apply_settings",
    "choose",
    "settings_from_choice",
]

#: criterion name -> (column of the sweep's table, "lower" or "higher" is better, kind)
CRITERIA: dict[str, tuple[str, str, str]] = {
    "deterministic_rmse_px": ("val_deterministic_rmse_px", "lower", "deterministic"),
    "deterministic_aperture_corr": ("val_deterministic_aperture_corr", "higher", "deterministic"),
    "full_energy_score": ("val_full_energy_score", "lower", "stochastic"),
}
#: Settings of the speech-driven part, chosen together on the deterministic criterion
#: (``lead_ms`` only when the table has it: a sweep over the look-ahead).
DETERMINISTIC_SETTINGS = ("features", "u_dim", "n_det", "lead_ms")
#: Settings of the innovations' part, chosen on the stochastic criterion.
STOCHASTIC_SETTINGS = ("n_stoch",)
#: Where a chosen setting goes in the config: the audio section, else the model section.
AUDIO_SETTINGS = ("features", "u_dim", "lead_ms")
MODEL_SETTINGS = ("n_det", "n_stoch")
#: Settings every chosen.json names (``lead_ms`` only with a grid over it).
REQUIRED_SETTINGS = ("features", "u_dim", "n_det", "n_stoch")


@dataclass(frozen=True)
class SweepParams:
    """The config's ``sweep:`` section.

    Parameters
    ----------
    n_det, n_stoch : tuple of (int or None), default ()
        Orders to try; None is the automatic (cross-validated) order.
    u_dim : tuple of int, default ()
        Speech input dimensions to try. An empty grid switches the sweep off.
    samples : int, default 3
        Samples of the sampled modes per point.
    features : tuple of str, default ()
        Speech features to try; empty: the audio section's ``features``.
    criterion_deterministic : str, default "deterministic_rmse_px"
        What ``features``, ``u_dim`` and ``n_det`` are chosen on (:data:`CRITERIA`).
    criterion_stochastic : str, default "full_energy_score"
        What ``n_stoch`` is chosen on, at the chosen deterministic settings.
    validation_fraction : float, default 0.2
        The validation part of the training data (see ``facedyn.pipeline.sweep._validation_split``).
    """

    n_det: tuple[int | None, ...] = param((), item=Bounds(ge=0, le=40))
    n_stoch: tuple[int | None, ...] = param((), item=Bounds(ge=0, le=40))
    u_dim: tuple[int, ...] = param((), item=Bounds(ge=1, le=64))
    samples: int = param(3, ge=1, le=50)
    features: tuple[str, ...] = param((), item=Bounds(choices=FEATURES))
    criterion_deterministic: str = "deterministic_rmse_px"
    criterion_stochastic: str = "full_energy_score"
    validation_fraction: float = param(0.2, gt=0, lt=1)

    def __post_init__(self) -> None:
        check_params(self, "sweep")
        for name, kind in (
            ("criterion_deterministic", "deterministic"),
            ("criterion_stochastic", "stochastic"),
        ):
            value = getattr(self, name)
            allowed = [k for k, v in CRITERIA.items() if v[2] == kind]
            if value not in allowed:
                raise ConfigError(
                    f"sweep.{name} = {value!r} is invalid: use one of {', '.join(allowed)}."
                )

    @classmethod
    def from_config(cls, sweep: SweepParams | Mapping[str, Any] | None) -> SweepParams:
        """A ``SweepParams`` from the config's section (lists become tuples; None: defaults)."""
        if isinstance(sweep, SweepParams):
            return sweep
        return from_mapping(cls, sweep, "sweep")


def _plain(v: Any) -> Any:
    """A table value as JSON: NaN -> None (an automatic order), whole floats -> int."""
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return None
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, float) and v.is_integer():
        return int(v)
    return v


def _row(r: Mapping[str, Any]) -> dict[str, Any]:
    return {k: _plain(v) for k, v in r.items()}


def _best(scores: list[tuple[dict, float]], sense: str):
    """The first (settings, score) with the best score (ties: the grid's order)."""
    if not scores:
        return None
    pick = min if sense == "lower" else max
    return pick(scores, key=lambda p: p[1])


def choose(table, params: SweepParams | Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The deterministic settings by their criterion, then ``n_stoch`` by the stochastic one.

    Parameters
    ----------
    table : pandas.DataFrame
        One row per grid point: the settings (``features``, ``u_dim``, ``n_det``,
        ``n_stoch``, optionally ``lead_ms``; NaN or None is the automatic order) and the
        validation scores (``val_<mode>_<metric>``); a point that could not be fitted has no
        finite score and is never chosen. Sorted in the grid's order (ties go to the first).
    params : SweepParams or mapping, optional
        The criteria (default: :class:`SweepParams`' defaults).

    Returns
    -------
    dict
        ``settings`` (what the final fit takes, None when nothing could be chosen),
        ``deterministic`` and ``stochastic`` (each its criterion, column, sense, the settings
        it chose, the score that decided and every candidate's score) and ``chosen`` (the
        chosen point's row, validation and test scores).
    """
    p = SweepParams.from_config(params)
    det_col, det_sense, _ = CRITERIA[p.criterion_deterministic]
    sto_col, sto_sense, _ = CRITERIA[p.criterion_stochastic]
    det_keys = [k for k in DETERMINISTIC_SETTINGS if k in table]
    sto_keys = [k for k in STOCHASTIC_SETTINGS if k in table]
    rows = [_row(r) for r in table.to_dict(orient="records")]

    def score(r, col):
        v = r.get(col)
        return v if isinstance(v, int | float) and np.isfinite(v) else None

    groups: dict[tuple, list[float]] = {}
    for r in rows:
        key = tuple(r[k] for k in det_keys)
        if score(r, det_col) is not None:
            groups.setdefault(key, []).append(score(r, det_col))
    det_scores = [
        (dict(zip(det_keys, k, strict=True)), float(np.mean(v))) for k, v in groups.items()
    ]
    det = {
        "criterion": p.criterion_deterministic,
        "column": det_col,
        "sense": det_sense,
        "settings": det_keys,
        "aggregate": "mean over the stochastic orders of the settings' fitted points",
        "candidates": [
            {**s, "score": v, "points": len(groups[tuple(s.values())])} for s, v in det_scores
        ],
        "chosen": None,
        "score": None,
    }
    sto = {
        "criterion": p.criterion_stochastic,
        "column": sto_col,
        "sense": sto_sense,
        "settings": sto_keys,
        "among": "the grid points of the chosen deterministic settings",
        "candidates": [],
        "chosen": None,
        "score": None,
    }
    doc = {"settings": None, "deterministic": det, "stochastic": sto, "chosen": None}
    best_det = _best(det_scores, det_sense)
    if best_det is None:
        return doc
    det["chosen"], det["score"] = best_det
    at = [r for r in rows if all(r[k] == v for k, v in best_det[0].items())]
    sto_scores = [
        ({k: r[k] for k in sto_keys}, score(r, sto_col), r)
        for r in at
        if score(r, sto_col) is not None
    ]
    sto["candidates"] = [{**s, "score": v} for s, v, _ in sto_scores]
    best_sto = _best([(s, v) for s, v, _ in sto_scores], sto_sense)
    if best_sto is None:
        return doc
    sto["chosen"], sto["score"] = best_sto
    doc["chosen"] = next(r for s, v, r in sto_scores if (s, v) == best_sto)
    doc["settings"] = {**best_det[0], **best_sto[0]}
    return doc


def _grid_values(sweep: SweepParams | Mapping[str, Any], audio_features: str | None) -> dict:
    p = SweepParams.from_config(sweep)
    features = list(p.features) or ([audio_features] if audio_features else [])
    grid = {"n_det": list(p.n_det), "n_stoch": list(p.n_stoch), "u_dim": list(p.u_dim)}
    if features:
        grid["features"] = features
    return grid


def settings_from_choice(
    doc: Any,
    where: str,
    *,
    sweep: SweepParams | Mapping[str, Any] | None = None,
    audio_features: str | None = None,
) -> dict[str, Any]:
    """The settings a ``chosen.json`` document names, checked against the sweep's grid.

    Parameters
    ----------
    doc : dict
        The parsed ``chosen.json`` (written by :func:`choose` via the ``sweep_summary`` rule).
    where : str
        The file, named in every message.
    sweep : SweepParams or mapping, optional
        The config's sweep grid: every chosen value must be one of its values (``features``
        empty: the audio section's ``audio_features``). The grid recorded in the document is
        checked too.

    Returns
    -------
    dict
        ``{"features", "u_dim", "n_det", "n_stoch"[, "lead_ms"]}``; None is an automatic order.

    Raises
    ------
    ConfigError
        The document chose nothing, misses a setting, or names one that is not in the grid.
    """
    redo = "run the sweep again (snakemake --forcerun sweep_summary) or set model.from_sweep: false"
    if not isinstance(doc, Mapping) or "settings" not in doc:
        raise ConfigError(f"{where}: no 'settings' key (not a sweep's chosen.json?); {redo}.")
    settings = doc["settings"]
    if settings is None:
        errors = "; ".join(f"{n}x {e}" for e, n in (doc.get("errors") or {}).items())
        raise ConfigError(
            f"{where}: the sweep chose no point (no grid point has finite validation scores"
            f"{': ' + errors if errors else ''}); change the grid so that its points can be "
            "fitted, or set model.from_sweep: false."
        )
    if not isinstance(settings, Mapping):
        raise ConfigError(f"{where}: 'settings' is not a mapping; {redo}.")
    missing = [k for k in REQUIRED_SETTINGS if k not in settings]
    if missing:
        raise ConfigError(f"{where}: 'settings' has no {', '.join(missing)}; {redo}.")
    unknown = [k for k in settings if k not in (*AUDIO_SETTINGS, *MODEL_SETTINGS)]
    if unknown:
        raise ConfigError(
            f"{where}: 'settings' names unknown setting(s) {', '.join(unknown)}; {redo}."
        )
    grids = []
    if isinstance(doc.get("grid"), Mapping):
        grids.append(("the grid it records", doc["grid"]))
    if sweep is not None:
        grids.append(("the config's sweep grid", _grid_values(sweep, audio_features)))
    for name, grid in grids:
        for key, value in settings.items():
            if key in grid and value not in list(grid[key]):
                shown = ", ".join("auto" if v is None else str(v) for v in grid[key])
                raise ConfigError(
                    f"{where}: the chosen {key} = {'auto' if value is None else value!r} is not "
                    f"in {name} ({key}: [{shown}]); {redo}."
                )
    return dict(settings)


def apply_settings(
    settings: Mapping[str, Any],
    audio: Mapping[str, Any] | None,
    model: Mapping[str, Any] | None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The config's audio and model sections with the chosen settings laid over them.

    ``features``, ``u_dim`` (and ``lead_ms``) go to the audio section, ``n_det`` and
    ``n_stoch`` to the model section; an automatic (None) choice stays None. The model
    section records ``from_sweep=True``.
    """
    a, m = dict(audio or {}), dict(model or {})
    for key, value in settings.items():
        (a if key in AUDIO_SETTINGS else m)[key] = value
    m["from_sweep"] = True
    return a, m
