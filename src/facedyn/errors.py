"""Named exceptions raised by facedyn.

Every failure a user can cause (a bad file, a bad config, data that cannot support the
requested model) raises a subclass of :class:`FacedynError` whose message says what was
wrong, which file or key it concerns, and what to do about it.

The command line maps them to distinct exit codes (:func:`exit_code`, listed in
``facedyn --help`` and the README):

====  =============================================================================
code  meaning
====  =============================================================================
0     success
1     internal error: a bug in facedyn or a library (a traceback is printed; report it)
2     usage error: a bad command line, option value or config file (:class:`ConfigError`)
3     data error: an input that cannot be used (media, tracks, model file, too little
      data for the model; every other :class:`FacedynError`)
130   interrupted (Ctrl-C)
====  =============================================================================
"""

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_DATA = 3
EXIT_INTERRUPTED = 130

#: One line per exit code, for ``--help`` and the README.
EXIT_CODES_HELP = (
    "exit status: 0 success; 1 internal error (a bug: please report the traceback); "
    "2 usage error (bad command line, option value or config file); 3 data error (an input "
    "that cannot be used: media, tracks, model file, too little data); 130 interrupted."
)


def exit_code(exc: BaseException) -> int:
    """The command line's exit status for ``exc`` (see the table above)."""
    if isinstance(exc, KeyboardInterrupt):
        return EXIT_INTERRUPTED
    if isinstance(exc, ConfigError):
        return EXIT_USAGE
    if isinstance(exc, FacedynError):
        return EXIT_DATA
    return EXIT_INTERNAL


class FacedynError(Exception):
    """Base class of every error facedyn raises on purpose."""


# --- configuration -------------------------------------------------------------------
class ConfigError(FacedynError, ValueError):
    """The configuration or the clip table is invalid (names the key and the fix)."""


# --- results tables ------------------------------------------------------------------
class ResultsTableError(FacedynError, ValueError):
    """A metrics or units table given to a summary is empty or unreadable (names the file)."""


# --- media ---------------------------------------------------------------------------
class MediaError(FacedynError):
    """A media file cannot be used."""


class MediaNotFoundError(MediaError, FileNotFoundError):
    """The media path does not exist (or is a directory)."""


class NotAMediaFileError(MediaError):
    """The file is not a readable media file, or it is corrupt or truncated."""


class NoVideoStreamError(MediaError):
    """The file has no video stream."""


class NoAudioStreamError(MediaError):
    """The file has no audio stream and no separate audio file was given."""


class EmptyMediaError(MediaError):
    """The file has a stream but it decodes to zero frames or zero samples."""


# --- features ------------------------------------------------------------------------
class TrackingError(FacedynError):
    """Point tracking could not produce usable trajectories."""


class NoFaceFoundError(TrackingError):
    """The face detector found no face (the message suggests giving a mask)."""


class TooFewPointsError(TrackingError):
    """Fewer points than ``min_points`` survived detection or tracking."""


class AudioFeatureError(FacedynError):
    """Speech features cannot be computed from the given audio."""


class AudioTooShortError(AudioFeatureError):
    """The audio is shorter than the video by more than one frame."""


# --- facial landmarks (added with facedyn.tracking.landmarks) -----------------------------------
class LandmarkError(FacedynError):
    """Facial landmarks cannot be computed or used."""


class LandmarkBackendMissingError(LandmarkError, ImportError):
    """The optional landmark detector is not installed (the message gives the install command)."""


class LandmarkInputError(LandmarkError, ValueError):
    """An image or a landmark set given to facedyn.tracking.landmarks is unusable (says which and
    why)."""


# --- identification ------------------------------------------------------------------
class IdentificationError(FacedynError, ValueError):
    """The data cannot support the requested identification."""


class InvalidSignalError(IdentificationError):
    """Input or output signals contain NaN/Inf, are constant, or have mismatched shapes."""


class InsufficientDataError(IdentificationError):
    """Too few samples for the requested horizon and orders."""


class NotFittedError(FacedynError, AttributeError):
    """An estimator was used before ``fit``."""


# --- model files ---------------------------------------------------------------------
class ModelFileError(FacedynError):
    """A model file cannot be loaded."""


class ModelVersionError(ModelFileError):
    """The model file was written by an incompatible format version."""


class CorruptModelError(ModelFileError):
    """The file is truncated, corrupt, or not a facedyn model."""


# --- model files (continued) and warnings (added with facedyn.identify.ica / facedyn.io.modelfile)
# ----
class ModelNotFoundError(ModelFileError, FileNotFoundError):
    """The model path does not exist (or is a directory)."""


class ModelSerializationError(FacedynError, TypeError):
    """A component or the metadata cannot be written to a model file (names it and the fix)."""


class FacedynWarning(UserWarning):
    """Base class of every warning facedyn issues on purpose."""


class FacedynConvergenceWarning(FacedynWarning):
    """An iterative fit stopped at its iteration limit; the result is recorded as unconverged."""


# --- rendering (added with facedyn.render.texture) ---------------------------------------------
class RenderError(FacedynError, ValueError):
    """Image, mesh points or triangles given to the warp or renderer are unusable (says which)."""


class MediaArgumentError(MediaError, ValueError):
    """Arguments given to a media reader or writer are invalid (frame shape, odd size, range)."""


# --- demo clip (added with facedyn.data.demo) -----------------------------------------------
class DemoError(FacedynError, ValueError):
    """The demo clip cannot be made or its truth file read (bad size/duration, missing keys)."""


class PointOutsideMeshError(DemoError):
    """Points given to ``facedyn.data.demo.project_points`` lie outside the demo mesh."""


# --- robustness (added with the robustness tests) --------------------------------------
class InvalidSamplesError(MediaError, ValueError):
    """A sound file decodes, but some samples are NaN or Inf (names the file and the sample)."""


# --- getting the data (added with facedyn.data.grid) ------------------------------------------
class DownloadError(FacedynError):
    """A corpus file could not be downloaded or unpacked (names the URL or file and the fix)."""


class ChecksumError(DownloadError):
    """An unpacked file's SHA-256 differs from the sum kept in the repository."""


# --- live (added with facedyn.synthesis.live)
# ------------------------------------------------------
class PcmFormatError(MediaError, ValueError):
    """Raw PCM on standard input does not fit its declared rate, channels or sample format."""
