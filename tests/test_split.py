"""Tests of facedyn.evaluate.split: which frames of a clip are scored."""

from __future__ import annotations

import numpy as np


def test_frames_after_the_end_of_the_sound_are_not_scored():
    from facedyn.evaluate.split import audio_frames
    from facedyn.io.media import Audio

    # the kitchen video: 20.039 s of sound under 502 frames at 25 fps (20.08 s)
    sound = Audio(np.zeros(int(20.039 * 44100), np.float32), 44100)
    assert audio_frames(sound, 25.0, 502) == 501
    assert audio_frames(sound, 25.0, 400) == 400
    exact = Audio(np.zeros(44100 * 2, np.float32), 44100)
    assert audio_frames(exact, 25.0, 51) == 51  # up to one frame period short is accepted
