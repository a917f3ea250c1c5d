"""The cross-validation split: which frames of a clip train and which test.

The paper trains on the first half of a recording and synthesizes the second half from its
speech (``kind="half"``). Multi-clip datasets name training and test clips instead
(``kind="clips"``, the clip table's ``role`` column). The workflow, the command line and the
sweep all take their frame ranges from :func:`split_frames`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from facedyn._params import check_params, from_mapping, param
from facedyn.errors import ConfigError

__all__ = [
    "SplitParams",
    "audio_frames",
    "held_out_range",
    "split_audio",
    "split_frames",
    "train_range",
]


@dataclass(frozen=True)
class SplitParams:
    """The config's ``split:`` section.

    Parameters
    ----------
    kind : {"half", "clips"}, default "half"
        ``half``: the first ``train_fraction`` of each clip trains, the rest tests (the paper).
        ``clips``: a training clip trains on all its frames, a test clip tests on all of them.
    train_fraction : float, default 0.5
        Fraction of the frames that train with ``kind="half"``; 1 trains on every frame (what
        ``facedyn fit`` does without a config), which leaves no test part, so the workflow's
        schema stops below 1.
    """

    kind: str = param("half", choices=("half", "clips"))
    train_fraction: float = param(0.5, gt=0, le=1)

    def __post_init__(self) -> None:
        check_params(self, "split")

    @classmethod
    def from_config(cls, split: SplitParams | Mapping[str, Any] | None) -> SplitParams:
        """A ``SplitParams`` from the config's section (or itself; None: the defaults)."""
        if isinstance(split, SplitParams):
            return split
        return from_mapping(cls, split, "split")


def split_frames(
    n_frames: int, kind: str, role: str, train_fraction: float
) -> tuple[tuple[int, int] | None, tuple[int, int] | None]:
    """(train range, test range) of one clip's frames for the split ``kind``.

    ``half``: the first ``train_fraction`` trains, the rest tests (the paper); a fraction of 1
    trains on every frame. ``clips``: a clip whose role is ``train`` trains on all its frames,
    a ``test`` clip tests on all of them. A range is ``(start, stop)``; None where there is
    none.
    """
    if kind == "half":
        if train_fraction >= 1.0:
            return (0, n_frames), None
        n_train = max(2, round(train_fraction * n_frames))
        return (0, n_train), (n_train, n_frames)
    if role == "train":
        return (0, n_frames), None
    return None, (0, n_frames)


def train_range(n_frames: int, split: SplitParams | Mapping[str, Any] | None) -> tuple[int, int]:
    """The training range of a training clip of ``n_frames`` frames."""
    sp = SplitParams.from_config(split)
    rng, _ = split_frames(n_frames, sp.kind, "train", sp.train_fraction)
    assert rng is not None  # a training clip always trains
    return rng


def held_out_range(n_frames: int, split: SplitParams | Mapping[str, Any] | None) -> tuple[int, int]:
    """The test range of a test clip of ``n_frames`` frames."""
    sp = SplitParams.from_config(split)
    _, rng = split_frames(n_frames, sp.kind, "test", sp.train_fraction)
    if rng is None:
        raise ConfigError(
            "this split leaves no test frames (train_fraction 1): lower split.train_fraction."
        )
    return rng


def split_audio(audio, fps: float, start: int, stop: int | None):
    """The part of ``audio`` (a :class:`facedyn.io.media.Audio`) under video frames [start,
    stop)."""
    from facedyn.io.media import Audio

    a = round(start / fps * audio.rate)
    b = None if stop is None else round(stop / fps * audio.rate)
    return Audio(audio.samples[a:b], audio.rate)


def audio_frames(audio, fps: float, n_frames: int) -> int:
    """How many of a clip's first ``n_frames`` video frames its sound covers.

    The speech features accept a sound up to one frame period shorter than the frames
    (:func:`facedyn.speech.features.frame_periodograms`); a recording whose sound stops a little
    earlier
    (the kitchen video: 20.039 s of sound under 502 frames, 20.08 s) keeps its frames up to
    there, and the frames after it have no speech to be driven by.
    """
    import math

    samples = audio.samples.shape[0] if hasattr(audio, "samples") else len(audio)
    covered = math.floor((samples / float(audio.rate) + 1.0 / fps) * fps + 1e-9)
    return int(max(0, min(int(n_frames), covered)))
