"""The synthesize rules: motion for a sound, and for each test clip's speech."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from facedyn.pipeline._common import PathLike, face_model
from facedyn.pipeline._inputs import _test_part
from facedyn.synthesis.synthesizer import SynthesisParams


def synthesize_audio(
    model_path: PathLike,
    sound: PathLike,
    out: PathLike | None = None,
    *,
    samples: int = SynthesisParams.samples,
    seed: int = SynthesisParams.seed,
    mode: str = "full",
    trajectories: PathLike | None = None,
    n_frames: int | None = None,
    calibrated: bool = SynthesisParams.calibrated,
):
    """Synthesize motion for ``sound`` with a saved model; write the video and/or trajectories.

    The video (``out``) shows the textured face of sample 0 with the speech as its sound
    track; ``trajectories`` gets every sample's points.
    """
    from facedyn.io.media import read_audio
    from facedyn.render.texture import render_video
    from facedyn.synthesis.synthesizer import Synthesizer, load_face_model

    model = load_face_model(model_path)
    audio = read_audio(sound)
    traj = Synthesizer(model, mode=mode, seed=seed, calibrated=calibrated).synthesize(
        audio, samples, n_frames, progress=True
    )
    if trajectories is not None:
        traj.save(trajectories)
    if out is not None:
        render_video(model, traj.points[0], audio, out, progress=True)
    return traj


# --------------------------------------------------------------- synthesis of a test part
def synthesize_test(
    model_path: PathLike,
    tracks: PathLike,
    sound: PathLike,
    out: PathLike,
    *,
    split: Mapping[str, Any],
    samples: int = SynthesisParams.samples,
    seed: int = SynthesisParams.seed,
    mode: str = "full",
    calibrated: bool = SynthesisParams.calibrated,
):
    """Synthesize the test part of a clip from its speech; write the trajectories (.npz)."""
    from facedyn.synthesis.synthesizer import Synthesizer

    model = face_model(model_path)
    _, (a, b), audio = _test_part(model, tracks, sound, split)
    traj = Synthesizer(model, mode=mode, seed=seed, calibrated=calibrated).synthesize(
        audio, samples, n_frames=b - a, progress=True
    )
    traj.save(out)
    return traj
