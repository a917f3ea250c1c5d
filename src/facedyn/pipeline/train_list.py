"""The rule train_list: a dataset's training clips as one file that their readers take.

The fit, the baselines, the sweep points and every evaluation batch read all of a dataset's
training clips. When each of them lists the clips' tracks, sounds and videos as its inputs, a
dry run resolves every training file once per reader: on the 34-speaker config that was most
of its 100 000 input files, and looking up their producers was 43 % of the parse. So one job
per dataset lists them (tab-separated: clip, tracks, sound, video) and the readers take that
list as their one input. Snakemake still reruns everything downstream when a track or a
source changes: the list's job has them as inputs, so it reruns and is newer than what was
made from it. The list holds paths only (no digests: a track's file holds its tracking time,
so two identical runs would differ), and its readers check that each track is there.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from facedyn._atomic import atomic_path
from facedyn.errors import ResultsTableError
from facedyn.pipeline._common import PathLike

#: The list's columns, in order.
COLUMNS = ("clip", "tracks", "sound", "video")


@dataclass(frozen=True)
class TrainList:
    """The training clips of a dataset, in the clip table's order."""

    clips: list[str]
    tracks: list[str]
    sounds: list[str]
    videos: list[str]


def _portable(path: PathLike) -> str:
    """``path`` relative to the working folder when it is inside it (a run moved or made in
    another folder lists the same), else absolute."""
    full = os.path.abspath(path)
    rel = os.path.relpath(full)
    return full if rel == ".." or rel.startswith(".." + os.sep) else rel


def write_train_list(
    clips: Sequence[str],
    tracks: Sequence[PathLike],
    sounds: Sequence[PathLike],
    videos: Sequence[PathLike],
    out: PathLike,
) -> None:
    """Write the list of training clips (one row each, :data:`COLUMNS`), atomically.

    Paths inside the working folder are written relative to it, others absolute, so the
    list of a run does not depend on where its folder is."""
    n = len(clips)
    if not n or not len(tracks) == len(sounds) == len(videos) == n:
        raise ResultsTableError(
            f"the training list of {out} needs one tracks file, sound and video per clip; got "
            f"{n} clips, {len(tracks)} tracks, {len(sounds)} sounds and {len(videos)} videos."
        )
    with atomic_path(out) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, delimiter="\t", lineterminator="\n")
        w.writerow(COLUMNS)
        for clip, *files in zip(clips, tracks, sounds, videos, strict=True):
            w.writerow([str(clip), *map(_portable, files)])


def read_train_list(path: PathLike, *, check: bool = True) -> TrainList:
    """The training clips of a list written by :func:`write_train_list`.

    With ``check`` (default), every tracks file it names must exist.

    Raises
    ------
    ResultsTableError
        The list is missing, has other columns or no row, or a track is not there.
    """
    p = Path(path)
    try:
        with open(p, encoding="utf-8", newline="") as fh:
            rows = list(csv.reader(fh, delimiter="\t"))
    except OSError as exc:
        raise ResultsTableError(
            f"cannot read the training list {p} ({exc.strerror}); let Snakemake make it "
            "(rule train_list)."
        ) from exc
    if not rows or tuple(rows[0]) != COLUMNS or len(rows) < 2:
        raise ResultsTableError(
            f"{p} is not a training list with columns {', '.join(COLUMNS)} and at least one "
            "clip; delete it and rerun Snakemake (rule train_list)."
        )
    body = rows[1:]
    bad = [i for i, r in enumerate(body, start=2) if len(r) != len(COLUMNS)]
    if bad:
        raise ResultsTableError(
            f"{p} line {bad[0]} does not have {len(COLUMNS)} fields; delete it and rerun "
            "Snakemake (rule train_list)."
        )
    if check:
        for clip, tracks, *_rest in body:
            if not os.path.isfile(tracks):
                raise ResultsTableError(
                    f"the training list {p} names {tracks} (clip {clip}), which is not there; "
                    "rerun Snakemake to track it again."
                )
    return TrainList(*(list(c) for c in zip(*body, strict=True)))


def with_train_list(path: PathLike, fn, columns: Mapping[str, str], *args, **kwargs):
    """``fn(*args, **kwargs)`` with the training clips of the list at ``path`` as keywords
    (``columns``: the keyword of each column taken, from ``tracks``, ``sounds``,
    ``videos``). A rule's call: the list is read inside it, so that a bad list is reported in
    the rule's log like any other failure."""
    train = read_train_list(path)
    return fn(*args, **{k: getattr(train, c) for k, c in columns.items()}, **kwargs)
