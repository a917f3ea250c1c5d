"""The evaluation's parameters (:class:`EvaluateParams`, the config's ``evaluate:`` section).

Its own module, so that the bootstrap, the claims and the summary rules default to them
without importing the protocol and its baselines.
"""

from __future__ import annotations

from dataclasses import dataclass

from facedyn._params import check_params, param

__all__ = ["EvaluateParams"]


@dataclass(frozen=True)
class EvaluateParams:
    """Parameters of the evaluation and its figures (the config's ``evaluate:`` section).

    Parameters
    ----------
    point : int or None, default None
        Point whose error over time is drawn (Fig. 3 right); None: index 100 when there are
        more than 100 points (as in the paper), else the mouth point that moves most.
    sippy : bool, default True
        Add SIPPY's joint N4SID baseline when the bench extra is installed.
    filmstrip_frames : int, default 6
        Frames shown in the Fig. 4 filmstrip.
    samples : int, default 20
        Motions drawn per test clip by every sampled method (the model's ``full`` and
        ``gaussian``, and each baseline's ``*_sampled``); the scoring rules need at least 20.
    block_seconds : float, default 1.0
        Length of the units of a half split (the paired bootstrap resamples these blocks of
        the test part; a split into clips resamples the test clips).
    bootstrap : int, default 2000
        Paired bootstrap resamples of every comparison with the paper's model.
    bootstrap_seed : int, default 0
        Seed of the resampling (fixed: reruns give identical intervals).
    cv_folds : int, default 5
        Folds of the baselines' cross-validation (over training clips; over time blocks when
        the training frames come from fewer clips).
    variogram_points : int or None, default 24
        The variogram score uses the pairs of coordinates of this many mouth points (those
        that move most in training); None: every point (cost grows with its square).
    landmarks : {"auto", "on", "off"}, default "auto"
        The landmark detector's inner-lip opening on every test frame as an independent truth
        of the aperture (``aperture_corr_landmarks``): when installed (``auto``), always
        (``on``, an error if missing) or never (``off``).
    """

    point: int | None = param(None, ge=0)
    sippy: bool = True
    filmstrip_frames: int = param(6, ge=2, le=12)
    samples: int = param(20, ge=1, le=200)
    block_seconds: float = param(1.0, gt=0, le=60)
    bootstrap: int = param(2000, ge=100, le=100000)
    bootstrap_seed: int = param(0, ge=0)
    cv_folds: int = param(5, ge=2, le=20)
    variogram_points: int | None = param(24, ge=2)
    landmarks: str = param("auto", choices=("auto", "on", "off"))

    def __post_init__(self) -> None:
        check_params(self, "evaluate")
