"""What every stage shares: a rule's log, the loop over a batch of clips, JSON writing and the
config sections as parameter dataclasses.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from facedyn._atomic import atomic_path

PathLike = str | os.PathLike[str]


log = logging.getLogger(__name__)


def run_logged(log: PathLike, fn, *args: Any, **kwargs: Any) -> Any:
    """Run ``fn(*args, **kwargs)`` with its log records and standard error going to ``log``.

    Used by the Snakemake scripts: a failure writes its message (a facedyn error) or its
    traceback (anything else) into the log before it propagates, so the rule's log says why.
    Progress bars stay silent there (not a terminal); each logs one summary line instead.
    """
    import contextlib
    import sys
    import traceback

    from facedyn._progress import configure_logging
    from facedyn.errors import FacedynError

    configure_logging(0)  # to sys.stderr, which is the log file in the block below
    with open(log, "w", encoding="utf-8") as fh, contextlib.redirect_stderr(fh):
        try:
            return fn(*args, **kwargs)
        except FacedynError as exc:
            print(f"error: {exc}", file=sys.stderr)
            raise
        except BaseException:
            traceback.print_exc(file=sys.stderr)
            raise


def for_each_clip(
    fn: Callable[[Any], Any], items: Sequence[Any], what: str, name: Callable[[Any], Any]
) -> None:
    """``fn(item)`` for each item of one batch job, one log line each (``what``, the
    position in the batch, ``name(item)``: the file the call writes): a job of the workflow
    does a batch of clips, as its start-up costs more than one short clip."""
    for i, item in enumerate(items, start=1):
        log.info("%s %d/%d: %s", what, i, len(items), name(item))
        fn(item)


def write_json(path: PathLike, data: Mapping[str, Any]) -> None:
    """Write ``data`` as indented, key-sorted JSON (reruns give identical bytes)."""
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=2, sort_keys=True, default=_jsonable) + "\n")


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


# ---------------------------------------------------------------------------- parameters
def as_tracking_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.tracking.params.TrackingParams` from the config's ``tracking:`` section.

    YAML lists become the tuples the dataclass holds (``face_fraction``, ``polygon``).
    """
    from facedyn.tracking.params import TrackingParams

    fields = dict(params or {})
    for key in ("face_fraction", "polygon"):
        if fields.get(key) is not None:
            fields[key] = tuple(tuple(v) if isinstance(v, list | tuple) else v for v in fields[key])
    return TrackingParams(**fields)


def as_audio_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.speech.features.AudioParams` from the config's ``audio:`` section."""
    from facedyn.speech.features import AudioParams

    return AudioParams(**dict(params or {}))


def as_fit_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.synthesis.synthesizer.FitParams` from the config's ``model:`` section."""
    from facedyn.synthesis.synthesizer import FitParams

    return FitParams(**dict(params or {}))
