"""One progress and logging layer for every stage.

- :class:`Progress` is a tqdm bar with a total, a rate and an ETA. It is drawn only when
  standard error is a terminal; in a log file or CI (not a TTY) the bar stays silent and one
  INFO line (``what: N units in S s``) is logged when it closes instead.
- Messages go through Python :mod:`logging` under the ``facedyn`` logger
  (:func:`get_logger`); :func:`configure_logging` sets the level (``-q``: warnings only and
  no bars, default: info, ``-v``: debug) and is called once by the command line and by the
  workflow's scripts (:func:`facedyn.pipeline._common.run_logged`).

Use in a stage::

    with Progress(n_frames, "render", unit="frame", enabled=progress) as bar:
        for t in range(n_frames):
            ...
            bar.update()
"""

from __future__ import annotations

import logging
import sys
import time
import warnings
from collections.abc import Iterable, Iterator
from typing import IO, Any, TypeVar

from tqdm import tqdm

__all__ = ["Progress", "configure_logging", "get_logger", "progress_iter"]

T = TypeVar("T")

#: Bars are drawn on a terminal unless ``configure_logging(verbosity=-1)`` (``-q``) said not to.
_BARS = {"enabled": True}


#: How Python formats a warning (kept for the warnings that are not facedyn's).
_PY_FORMATWARNING = warnings.formatwarning


def _format_warning(message, category, filename, lineno, line=None) -> str:
    """facedyn's own warnings as one line, ``FacedynWarning: what happened and what to do``,
    without the source location and line that a user cannot act on; any other warning as
    Python formats it (a library's location helps a bug report)."""
    from facedyn.errors import FacedynWarning

    if isinstance(category, type) and issubclass(category, FacedynWarning):
        return f"{category.__name__}: {message}\n"
    return _PY_FORMATWARNING(message, category, filename, lineno, line)


def get_logger(name: str) -> logging.Logger:
    """The logger of a facedyn module (``facedyn.<name>``)."""
    return logging.getLogger(name if name.startswith("facedyn") else f"facedyn.{name}")


_log = get_logger("progress")


class _StderrHandler(logging.StreamHandler):
    """Writes to ``sys.stderr`` as it is at each record (redirections and captures apply)."""

    def __init__(self, stream: IO[str] | None = None) -> None:
        super().__init__(stream)  # (StreamHandler stores sys.stderr when given None)
        self._fixed = stream

    @property
    def stream(self) -> IO[str]:  # type: ignore[override]
        return self._fixed if self._fixed is not None else sys.stderr

    @stream.setter
    def stream(self, value: IO[str] | None) -> None:
        self._fixed = value


def configure_logging(verbosity: int = 0, stream: IO[str] | None = None) -> logging.Logger:
    """Send facedyn's log records to ``stream`` (default: standard error), and print
    facedyn's warnings as one line each (:class:`facedyn.errors.FacedynWarning` and its
    subclasses: ``Name: message``, without the source line).

    Parameters
    ----------
    verbosity : int
        ``-1`` warnings only and no progress bars (``-q``), ``0`` info (default), ``1`` or
        more debug (``-v``).
    stream : text stream, optional
        Where records go (default: ``sys.stderr`` at the time of each record); replaces the
        handler a previous call installed.

    Returns
    -------
    logging.Logger
        The ``facedyn`` logger.
    """
    logger = logging.getLogger("facedyn")
    for h in [h for h in logger.handlers if getattr(h, "_facedyn", False)]:
        logger.removeHandler(h)
    handler = _StderrHandler(stream)
    handler._facedyn = True  # type: ignore[attr-defined]
    fmt = "%(levelname)s %(name)s: %(message)s" if verbosity > 0 else "%(message)s"
    handler.setFormatter(logging.Formatter(fmt))
    logger.addHandler(handler)
    logger.setLevel(
        logging.WARNING if verbosity < 0 else (logging.DEBUG if verbosity else logging.INFO)
    )
    logger.propagate = False
    _BARS["enabled"] = verbosity >= 0
    warnings.formatwarning = _format_warning
    return logger


class Progress:
    """A progress bar with a known total (rate and ETA), silent where no terminal looks.

    Parameters
    ----------
    total : int or None
        Number of steps (frames, samples, grid points); None when unknown (no ETA).
    desc : str
        What is counted, shown before the bar and in the closing log line.
    unit : str, default "frame"
        Unit of one step.
    enabled : bool, default True
        False draws nothing and logs nothing (a caller that reports on its own).
    file : text stream, optional
        Where the bar is drawn (default: standard error at the time of the call).
    """

    def __init__(
        self,
        total: int | None,
        desc: str,
        unit: str = "frame",
        enabled: bool = True,
        file: IO[str] | None = None,
    ) -> None:
        self.desc, self.unit, self.total, self.enabled = desc, unit, total, bool(enabled)
        self.n = 0
        self._t0 = time.perf_counter()
        stream = file if file is not None else sys.stderr
        show = self.enabled and _BARS["enabled"]
        # disable=None: tqdm draws only when the stream is a terminal (quiet in logs and CI).
        self._bar = tqdm(
            total=total,
            desc=desc,
            unit=unit,
            file=stream,
            disable=None if show else True,
            dynamic_ncols=True,
            leave=True,
        )
        self._drawn = not self._bar.disable

    @property
    def drawn(self) -> bool:
        """Whether a bar is drawn (a terminal is looking)."""
        return self._drawn

    def update(self, n: int = 1) -> None:
        """Advance by ``n`` steps."""
        self.n += n
        self._bar.update(n)

    def close(self) -> None:
        """Close the bar; where none was drawn, log one summary line instead."""
        self._bar.close()
        if self.enabled and not self.drawn:
            seconds = time.perf_counter() - self._t0
            of = f"/{self.total}" if self.total is not None else ""
            _log.info("%s: %d%s %s(s) in %.1f s", self.desc, self.n, of, self.unit, seconds)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def progress_iter(
    iterable: Iterable[T],
    desc: str,
    total: int | None = None,
    unit: str = "frame",
    enabled: bool = True,
) -> Iterator[T]:
    """Yield from ``iterable`` with a :class:`Progress` bar (``total`` defaults to its len)."""
    if total is None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    with Progress(total, desc, unit=unit, enabled=enabled) as bar:
        for item in iterable:
            yield item
            bar.update()
