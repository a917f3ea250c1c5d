"""What the evaluation stages read: the model's training sequences and one clip's test part.

The baselines get exactly the frames the model was fitted on (``model.metadata
["train_sequences"]``: every training clip cut at its segment boundaries, the model's point
set); a test part holds the tracked truth, the measured samples to score, the speech, the
bootstrap units and, when a landmark detector is installed, the inner-lip opening of every
test frame as an independent truth of the aperture.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray

from facedyn.errors import TrackingError
from facedyn.evaluate.params import EvaluateParams
from facedyn.pipeline._common import PathLike


def as_68(points: NDArray | None) -> NDArray[np.float64] | None:
    """68 landmarks from a stored landmark array: as they are, or the face mesh's vertices
    of the 68 points (the tracker stores the mesh where the backend has it)."""
    if points is None:
        return None
    from facedyn.tracking.landmarks import MESH_TO_68, N_LANDMARKS

    a = np.asarray(points, np.float64)
    return a if a.shape[-2] == N_LANDMARKS else a[..., MESH_TO_68, :]


def model_columns(tracks, model) -> NDArray[np.intp]:
    """Columns of ``tracks`` holding the model's points, in the model's order.

    Raises
    ------
    TrackingError
        Some of the model's points are not in these tracks (tracked with another reference).
    """
    where = {int(v): i for i, v in enumerate(tracks.point_ids)}
    missing = [int(i) for i in model.point_ids if int(i) not in where]
    if missing:
        raise TrackingError(
            f"{len(missing)} of the model's {model.n_points} points (ids {missing[:5]}...) are "
            "not in these tracks; track the clip with the dataset's reference "
            "(`facedyn track --reference`)."
        )
    return np.asarray([where[int(i)] for i in model.point_ids], np.intp)


def training_set(clips: list, model):
    """The model's training sequences as a :class:`facedyn.evaluate.protocol.TrainingSet`.

    ``clips`` are the training clips the model was fitted on (in the same order); the
    sequences are ``model.metadata["train_sequences"]`` (clip, start, stop), or each clip's
    training range when the model predates them.
    """
    from facedyn.evaluate.protocol import TrainingSet
    from facedyn.synthesis.synthesizer import Synthesizer

    seqs = model.metadata.get("train_sequences") or [
        [k, int(c.frames[0]), int(c.frames[1])] for k, c in enumerate(clips)
    ]
    synth = Synthesizer(model, mode="deterministic")
    us, pts, groups, cache = [], [], [], {}
    for k, a, b in seqs:
        c = clips[int(k)]
        if int(k) not in cache:
            n = max(int(s[2]) for s in seqs if int(s[0]) == int(k))  # as the model's features
            cache[int(k)] = (
                synth.speech_input(c.audio, n_frames=n),
                c.tracks.points[:, model_columns(c.tracks, model)].astype(np.float64),
            )
        u, p = cache[int(k)]
        us.append(u[a:b])
        pts.append(p[a:b])
        groups.append(int(k))
    return TrainingSet(u=us, points=pts, groups=groups)


def training_points(train_tracks: list[PathLike], model):
    """The model's training sequences without their speech (a
    :class:`facedyn.evaluate.protocol.TrainingSet` with ``u=None``): what scoring needs once the
    baselines are fitted, read from the tracks alone."""
    from facedyn.evaluate.protocol import TrainingSet
    from facedyn.tracking.params import load_tracks

    seqs = model.metadata.get("train_sequences")
    if not seqs:
        raise TrackingError(
            "the model does not list its training sequences (fitted by an older facedyn); "
            "fit it again."
        )
    cache: dict[int, np.ndarray] = {}
    pts, groups = [], []
    for k, a, b in seqs:
        if int(k) not in cache:
            tr = load_tracks(train_tracks[int(k)])
            cache[int(k)] = tr.points[:, model_columns(tr, model)].astype(np.float64)
        pts.append(cache[int(k)][a:b])
        groups.append(int(k))
    return TrainingSet(u=None, points=pts, groups=groups)


def test_range(tracks, split: Mapping[str, Any]) -> tuple[int, int]:
    """The test frames ``[a, b)`` of a test clip by the split."""
    from facedyn.evaluate.split import held_out_range

    return held_out_range(tracks.points.shape[0], split)


def landmark_opening(
    tracks, video: PathLike | None, a: int, b: int, mode: str = "auto"
) -> tuple[NDArray[np.float64] | None, str]:
    """Inner-lip opening of frames ``[a, b)`` by the landmark detector, px (NaN: no face or
    outside the segments), and where it came from.

    The tracker stores landmarks only on the frames it needed them; when those do not cover
    the test frames inside the segments, the detector runs on the video (``mode`` ``auto``:
    when installed; ``on``: required; ``off``: never).
    """
    from facedyn.errors import LandmarkBackendMissingError
    from facedyn.tracking import landmarks as lmk

    inside = tracks.in_segment[a:b]
    stored = None if tracks.landmarks is None else as_68(tracks.landmarks[a:b])
    if mode == "off":
        return None, "evaluate.landmarks is off"
    if stored is not None and np.isfinite(stored[inside]).all():
        out = np.full(b - a, np.nan)
        for t in np.flatnonzero(inside):
            out[t] = lmk.inner_lip_opening(stored[t])
        return out, "tracks"
    if not lmk.available():
        if mode == "on":
            raise LandmarkBackendMissingError(
                f"evaluate.landmarks is 'on' but no landmark detector is installed; "
                f"{lmk.INSTALL_HINT} or set evaluate.landmarks: auto."
            )
        return None, "no landmark detector installed"
    if video is None:
        return None, "no video to run the landmark detector on"
    from facedyn.io.media import iter_frames

    out = np.full(b - a, np.nan)
    for t, found in enumerate(lmk.track_landmarks(iter_frames(video, start=a, stop=b))):
        if found is not None and inside[t]:
            out[t] = lmk.inner_lip_opening(found)
    return out, "detector"


def test_part(
    model,
    tracks,
    sound: PathLike,
    split: Mapping[str, Any],
    *,
    video: PathLike | None = None,
    block_seconds: float = EvaluateParams.block_seconds,
    landmarks: str = EvaluateParams.landmarks,
):
    """The :class:`facedyn.evaluate.protocol.TestPart` of one test clip and its frame range."""
    from facedyn.evaluate.protocol import TestPart, half_split_units
    from facedyn.evaluate.split import SplitParams, audio_frames, split_audio
    from facedyn.io.media import read_audio

    sound_all = read_audio(sound)
    a, b = test_range(tracks, split)
    b = max(a + 1, audio_frames(sound_all, model.fps, b))  # frames the sound covers
    cols = model_columns(tracks, model)
    pts = tracks.points[a:b][:, cols].astype(np.float64)
    inside = tracks.in_segment[a:b]
    mask = tracks.valid[a:b][:, cols] & inside[:, None] & np.isfinite(pts).all(axis=2)
    if SplitParams.from_config(split).kind == "half":
        units = half_split_units(b - a, model.fps, block_seconds)
    else:
        units = [(0, b - a)]
    opening, source = landmark_opening(tracks, video, a, b, landmarks)
    part = TestPart(
        points=pts,
        mask=mask,
        audio=split_audio(sound_all, model.fps, a, b),
        units=units,
        landmark_opening=opening,
        lips=lips_of(tracks, model),
    )
    return part, (a, b), source


def lips_of(tracks, model):
    """Upper- and lower-lip points of the model's point set, by the landmarks of the
    dataset's reference frame (None without them, or when the points miss the lips)."""
    from facedyn.errors import InvalidSignalError
    from facedyn.evaluate.metrics import lip_points

    if tracks.reference_landmarks is None:
        return None
    try:
        return lip_points(model.reference_points, as_68(tracks.reference_landmarks))
    except InvalidSignalError:
        return None


def _present_model_points(tracks, model) -> tuple[np.ndarray, np.ndarray]:
    """The model's points that these tracks kept: points (T, l', 2) and their model indices."""
    from facedyn.errors import TrackingError

    where = {int(v): i for i, v in enumerate(tracks.point_ids)}
    idx = np.asarray([k for k, i in enumerate(model.point_ids) if int(i) in where], np.intp)
    if idx.size < 3:
        raise TrackingError(
            f"only {idx.size} of the model's {model.n_points} points were tracked in this clip; "
            "check the tracks (a different speaker or camera?)."
        )
    cols = [where[int(model.point_ids[k])] for k in idx]
    return tracks.points[:, cols].astype(np.float64), idx


def _test_part(model, tracks_path: PathLike, sound: PathLike, split: Mapping[str, Any]):
    """Tracks, test frame range and the speech under it of one test clip."""
    from facedyn.evaluate.split import audio_frames, held_out_range, split_audio
    from facedyn.io.media import read_audio
    from facedyn.tracking.params import load_tracks

    tr = load_tracks(tracks_path)
    a, b = held_out_range(tr.points.shape[0], split)
    audio = read_audio(sound)
    b = max(a + 1, audio_frames(audio, model.fps, b))  # frames the sound covers
    return tr, (a, b), split_audio(audio, model.fps, a, b)
