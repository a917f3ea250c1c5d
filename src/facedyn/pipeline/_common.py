"""What every stage shares: a rule's log, the loop over a batch of clips, JSON writing and the
config sections as parameter dataclasses.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from facedyn._atomic import atomic_path
from facedyn._params import from_mapping

PathLike = str | os.PathLike[str]


log = logging.getLogger(__name__)


def run_logged(log: PathLike, fn, *args: Any, **kwargs: Any) -> Any:
    """Run ``fn(*args, **kwargs)`` with its log records and standard error going to ``log``.

    Used by the Snakemake scripts: a failure writes its message (a facedyn error) or its
    traceback (anything else) into the log before it propagates, so the rule's log says why.
    Progress bars stay silent there (not a terminal); each logs one summary line instead.
    """
    import contextlib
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
        finally:
            print(resources_line(), file=sys.stderr)


#: The last line of a rule's log (:func:`run_logged`): the job's CPU time and peak memory.
RESOURCES = (
    "job resources: cpu_s={:.2f} max_rss_mb={:.1f} "
    "(getrusage: this process from its start, and the children it waited for)"
)


def resources_line() -> str:
    """This process's CPU seconds (user and system, with the children it waited for) and its
    peak resident memory (or the largest child's, if larger), from ``getrusage``. Snakemake's
    ``benchmark:`` samples a job every 30 s after its first 15 s and keeps the last sample, so
    for a longer job its ``cpu_time`` and ``max_rss`` miss up to 30 s of the end;
    ``bench/workflow_time.py`` reads this line instead.

    The process's own peak is its memory map's high-water mark (``VmHWM``) where Linux gives
    it: ``getrusage``'s ``ru_maxrss`` of a process started by ``exec`` also holds the peak of
    the process that started it (Linux keeps the larger of the two across ``exec``), so a job
    started directly by a large process (a test runner, a cluster wrapper) would report that
    process's memory as its own."""
    import resource

    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime
    per_mb = 1024.0 * (1024.0 if sys.platform == "darwin" else 1.0)  # bytes on macOS, else KiB
    own = _peak_rss_kib()
    own_mb = own / 1024 if own is not None else me.ru_maxrss / per_mb
    return RESOURCES.format(cpu, max(own_mb, kids.ru_maxrss / per_mb))


def _peak_rss_kib() -> float | None:
    """``VmHWM`` of /proc/self/status in KiB (this process since its ``exec``), or None where
    there is none (not Linux)."""
    try:
        with open("/proc/self/status", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1])
    except OSError:
        return None
    return None


def job_resources(log: PathLike) -> tuple[float, float] | None:
    """(CPU s, peak RSS MB) from the last :data:`RESOURCES` line of a rule's log, or None for
    a log without one (missing, or written by an older facedyn)."""
    import re

    path = Path(log)
    if not path.is_file():
        return None
    pattern = r"^job resources: cpu_s=([\d.]+) max_rss_mb=([\d.]+) "
    found = re.findall(pattern, path.read_text(errors="replace"), re.M)
    return (float(found[-1][0]), float(found[-1][1])) if found else None


def for_each_clip(
    fn: Callable[[Any], Any], items: Sequence[Any], what: str, name: Callable[[Any], Any]
) -> None:
    """``fn(item)`` for each item of one batch job, one log line each (``what``, the
    position in the batch, ``name(item)``: the file the call writes): a job of the workflow
    does a batch of clips, as its start-up costs more than one short clip."""
    for i, item in enumerate(items, start=1):
        log.info("%s %d/%d: %s", what, i, len(items), name(item))
        fn(item)


#: Face models read by this process, by (real path, mtime, size): see :func:`face_model`.
_MODELS: dict[tuple[str, int, int], Any] = {}


def face_model(path: PathLike):
    """The face model at ``path``, read once per process (a batch job reads it for every clip:
    0.5 s each for a GRID speaker's 20 MB model). A file rewritten since (another mtime or
    size) is read again; only the last model read is kept."""
    from facedyn.synthesis.synthesizer import load_face_model

    try:
        st = os.stat(path)
    except OSError:
        return load_face_model(path)  # its own message (ModelNotFoundError)
    key = (os.path.realpath(path), st.st_mtime_ns, st.st_size)
    if key not in _MODELS:
        _MODELS.clear()
        _MODELS[key] = load_face_model(path)
    return _MODELS[key]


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
# Each config section as its stage's dataclass (facedyn._params.from_mapping: YAML lists become
# tuples; a key the dataclass does not have is a ConfigError naming it and the allowed keys).
def as_tracking_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.tracking.params.TrackingParams` from the config's ``tracking:`` section."""
    from facedyn.tracking.params import TrackingParams

    return from_mapping(TrackingParams, params, "tracking")


def as_audio_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.speech.features.AudioParams` from the config's ``audio:`` section."""
    from facedyn.speech.features import AudioParams

    return from_mapping(AudioParams, params, "audio")


def as_fit_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.synthesis.synthesizer.FitParams` from the config's ``model:`` section."""
    from facedyn.synthesis.synthesizer import FitParams

    return from_mapping(FitParams, params, "model")


def as_synthesis_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.synthesis.params.SynthesisParams` from the config's ``synthesis:``
    section."""
    from facedyn.synthesis.params import SynthesisParams

    return from_mapping(SynthesisParams, params, "synthesis")


def as_evaluate_params(params: Mapping[str, Any] | None = None):
    """:class:`~facedyn.evaluate.params.EvaluateParams` from the config's ``evaluate:``
    section."""
    from facedyn.evaluate.params import EvaluateParams

    return from_mapping(EvaluateParams, params, "evaluate")
