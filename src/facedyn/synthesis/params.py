"""Synthesis's parameters (:class:`SynthesisParams`, the config's ``synthesis:`` section).

Its own module, so that the rules that only default to them (the sweep's summary) do not import
the model and scikit-learn; :mod:`facedyn.synthesis.synthesizer` imports it from here.
"""

from __future__ import annotations

from dataclasses import dataclass

from facedyn._params import check_params, param

__all__ = ["SynthesisParams"]


@dataclass(frozen=True)
class SynthesisParams:
    """Parameters of synthesis from speech (the config's ``synthesis:`` section).

    Parameters
    ----------
    samples : int, default 1
        Independent motions drawn for the same speech (the sampled modes ``full`` and
        ``gaussian``). The shipped configs ask for 5, over which the evaluation averages its
        metrics; one is what a single synthesized video needs.
    seed : int, default 0
        Seed of the innovations; sample ``i`` uses the ``i``-th child seed.
    calibrated : bool, default True
        Start each sample of the sampled modes from a drawn clip offset and a stationary
        stochastic state (see :class:`~facedyn.synthesis.synthesizer.Synthesizer`); False starts
        them at the typical clip's offset and ``x_s = 0`` (the behaviour before; for ablations).
    """

    samples: int = param(1, ge=1, le=100)
    seed: int = param(0, ge=0)
    calibrated: bool = True

    def __post_init__(self) -> None:
        check_params(self, "synthesis")
