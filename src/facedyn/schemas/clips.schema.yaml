$schema: "https://json-schema.org/draft/2020-12/schema"
title: facedyn clip table (one row per clip)
description: >
  Tab-separated, one row per clip of one speaker. The first row trains and is the reference
  of the shared point set.
type: object
additionalProperties: false
properties:
  clip:
    type: string
    pattern: "^[A-Za-z0-9][A-Za-z0-9_.-]*$"
    description: Clip id, unique within its table, used in output paths results/{dataset}/clips/{clip}/.
  video:
    type: string
    minLength: 1
    description: Path of the video (with its sound track unless audio is given).
  audio:
    type: string
    description: Optional separate sound file (wav, flac, mp3 ...); empty = the video's sound track.
  role:
    enum: [train, test, ""]
    description: "With split kind 'clips': train or test. Ignored by the half split."
  truth:
    type: string
    description: Optional ground truth (the demo clip's truth.npz) to compare the identified model with.
required: [clip, video]
