"""The track rules: one clip's registered points, its statistics and its figure."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from facedyn.pipeline._common import PathLike, as_tracking_params


def load_reference(path: PathLike):
    """The point set to reuse: a ``tracks.npz`` or a face model written by ``facedyn fit``."""
    import zipfile

    from facedyn.tracking.params import load_tracks

    try:
        with zipfile.ZipFile(path) as z:
            is_model = "__header__.npy" in z.namelist()
    except (OSError, zipfile.BadZipFile):
        is_model = False
    if is_model:
        from facedyn.synthesis.synthesizer import load_face_model

        return load_face_model(path).tracks_reference()
    return load_tracks(path)


# ------------------------------------------------------------------------------- tracking
def track_clip(
    video: PathLike,
    out: PathLike,
    params: Mapping[str, Any] | None = None,
    *,
    reference: PathLike | None = None,
    figure: PathLike | None = None,
):
    """Track one clip and write ``tracks.npz`` (+ statistics JSON and the Fig. 2 QC figure).

    Parameters
    ----------
    video : path
        The clip's video.
    out : path
        Output ``tracks.npz`` (its statistics are written beside it as ``.json``).
    params : mapping, optional
        Fields of :class:`facedyn.tracking.params.TrackingParams` (the config's ``tracking:``
        section).
    reference : path, optional
        A ``tracks.npz`` of the dataset's reference clip (or a model) whose point set is reused.
    figure : path, optional
        Where to write the tracked-points figure.
    """
    from facedyn.tracking.tracker import track

    ref = load_reference(reference) if reference else None
    tracks = track(video, as_tracking_params(params), reference=ref, progress=True)
    tracks.save(out)
    if figure:
        from facedyn.figures.tracking import plot_tracked_points

        plot_tracked_points(tracks, figure)
    return tracks
