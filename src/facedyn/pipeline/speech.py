"""The speech rules: one clip's speech features and their figure."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from facedyn.evaluate.split import SplitParams
from facedyn.pipeline._common import PathLike, as_audio_params, face_model


def audio_features_clip(
    media: PathLike,
    out: PathLike,
    params: Mapping[str, Any] | None = None,
    *,
    tracks: PathLike | None = None,
    fps: float | None = None,
    n_frames: int | None = None,
    train_fraction: float = SplitParams.train_fraction,
    figure: PathLike | None = None,
):
    """Per-frame speech features of one clip on their own: periodograms and a PCA u(t).

    ``facedyn audio-features`` (a look at one clip's speech). The frame rate and count come
    from ``tracks`` (whose motion also drives an automatic lead estimate) or from ``fps`` and
    ``n_frames``; the PCA is fitted on the first ``train_fraction`` of the frames. A fitted
    model has its own basis over every training clip: :func:`speech_figure` shows that one.
    """
    from facedyn.errors import ConfigError
    from facedyn.figures.speech import plot_audio_features
    from facedyn.identify.shape import motion_energy
    from facedyn.io.media import read_audio
    from facedyn.speech.features import extract_features
    from facedyn.tracking.params import load_tracks

    mouth = None
    if tracks is not None:
        tr = load_tracks(tracks)
        fps, n_frames = tr.fps, tr.points.shape[0]
        mouth = motion_energy(tr.points)
    if fps is None or n_frames is None:
        raise ConfigError(
            "audio features need the video's frame rate and length: give --tracks "
            "or both --fps and --frames."
        )
    audio = read_audio(media)
    n_train = max(1, round(train_fraction * n_frames))
    feats = extract_features(
        audio, fps, n_frames, as_audio_params(params), train=(0, n_train), mouth_motion=mouth
    )
    feats.save(out)
    if figure:
        plot_audio_features(feats, audio.samples, audio.rate, figure)
    return feats


def speech_figure(
    model_path: PathLike,
    tracks: PathLike,
    sound: PathLike,
    out: PathLike,
    *,
    split: Mapping[str, Any] | None = None,
    role: str = "train",
) -> None:
    """The speech input of one clip as the fitted model sees it (waveform, periodogram, u(t)).

    The periodogram uses the model's window and lead and u(t) is the projection of the
    model's speech features (the periodogram, or its log-mel or MFCC features) on its own
    basis (fitted on every training clip), so the figure shows the u(t) the model was
    identified from and is driven by. The clip's training frames (by ``split`` and ``role``)
    are shaded; frames after the end of the sound are left out.
    """
    from facedyn.evaluate.split import SplitParams, audio_frames, split_frames
    from facedyn.figures.speech import plot_audio_features
    from facedyn.io.media import read_audio
    from facedyn.speech.features import AudioFeatures, frame_features, frame_periodograms
    from facedyn.tracking.params import load_tracks

    model = face_model(model_path)
    audio = read_audio(sound)
    n = audio_frames(audio, model.fps, load_tracks(tracks).points.shape[0])
    ap = model.audio_params
    P = frame_periodograms(
        audio.samples,
        audio.rate,
        model.fps,
        n,
        ap.window_ms,
        ap.n_coeffs,
        ap.log_power,
        model.lead_ms,
    )
    sp = SplitParams.from_config(split)
    train, _ = split_frames(n, sp.kind, role, sp.train_fraction)
    basis = model.audio_basis
    F = (
        P
        if ap.features == "periodogram"
        else frame_features(audio.samples, audio.rate, model.fps, n, ap, model.lead_ms)
    )
    feats = AudioFeatures(
        periodogram=P,
        u=basis.transform(F),
        basis=basis,
        explained_variance_ratio=basis.explained_variance_ratio_.copy(),
        lead_ms=float(model.lead_ms),
        lead_estimated=bool(model.metadata.get("lead_estimated", False)),
        fps=float(model.fps),
        rate=float(audio.rate),
        window_ms=float(ap.window_ms),
        log_power=bool(ap.log_power),
        train_frames=train or (0, 0),
    )
    plot_audio_features(feats, audio.samples, audio.rate, out)
