"""Cross-validation of synthesized motion, in seven modules (this one re-exports them).

- :mod:`facedyn.metrics`: metrics of synthesized motion against the tracked truth;
- :mod:`facedyn.scores`: scores of sampled motion (energy and variogram scores, interval
  coverage and PIT, log-spectral and Wasserstein distances);
- :mod:`facedyn.baselines`: mean shape, nearest neighbour, lagged ridge, ARX, SIPPY's N4SID,
  each also sampled with Gaussian noise of its residual covariance;
- :mod:`facedyn.protocol`: the paper's protocol on a test part (:func:`evaluate_split`);
- :mod:`facedyn.bootstrap`: paired bootstrap intervals of every comparison;
- :mod:`facedyn.claims`: the paper's claims as measured true/false statements;
- :mod:`facedyn.truth`: the identified model against the demo clip's generating system.

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, section 6 (cross-validation, Fig. 3).
"""

from facedyn import baselines, bootstrap, claims, metrics, protocol, scores, truth
from facedyn.baselines import *  # noqa: F403
from facedyn.bootstrap import *  # noqa: F403
from facedyn.claims import *  # noqa: F403
from facedyn.metrics import *  # noqa: F403
from facedyn.protocol import *  # noqa: F403
from facedyn.scores import *  # noqa: F403
from facedyn.truth import *  # noqa: F403

__all__ = [
    *baselines.__all__,
    *bootstrap.__all__,
    *claims.__all__,
    *metrics.__all__,
    *protocol.__all__,
    *scores.__all__,
    *truth.__all__,
]
