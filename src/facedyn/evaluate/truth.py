"""Comparison of an identified face model with the system that generated the demo clip.

Only quantities that survive the change of coordinates are compared: the poles (eigenvalues
of A_d and A_s) and orders, and the non-Gaussianity (sorted excess kurtosis) of the
innovations' independent sources.

References
----------
P. Saisan, A. Bissacco, A. Chiuso, S. Soatto, "Modeling and Synthesis of Facial Motion Driven
by Speech", ECCV 2004, section 6 (cross-validation, Fig. 3).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike
from scipy import stats
from scipy.optimize import linear_sum_assignment

__all__ = ["compare_to_truth"]


def _eig_record(lam: complex, fps: float) -> dict[str, float]:
    return {
        "re": float(lam.real),
        "im": float(lam.imag),
        "modulus": float(abs(lam)),
        "freq_hz": float(abs(np.angle(lam)) * fps / (2.0 * np.pi)),
    }


def _match(true_A: ArrayLike, est_A: ArrayLike, fps: float) -> dict[str, Any]:
    lt = np.linalg.eigvals(np.atleast_2d(np.asarray(true_A, dtype=np.float64)))
    le = np.linalg.eigvals(np.atleast_2d(np.asarray(est_A, dtype=np.float64)))
    if np.asarray(true_A).size == 0:
        lt = lt[:0]
    if np.asarray(est_A).size == 0:
        le = le[:0]
    pairs = []
    if lt.size and le.size:
        rows, cols = linear_sum_assignment(np.abs(lt[:, None] - le[None, :]))
        for i, j in zip(rows, cols, strict=True):
            pairs.append(
                {
                    "true": _eig_record(lt[i], fps),
                    "identified": _eig_record(le[j], fps),
                    "abs_error": float(abs(lt[i] - le[j])),
                    "modulus_error": float(abs(le[j]) - abs(lt[i])),
                }
            )
        mt, me = set(rows.tolist()), set(cols.tolist())
    else:
        mt, me = set(), set()
    pairs.sort(key=lambda p: -p["true"]["modulus"])
    return {
        "order_true": int(lt.size),
        "order_identified": int(le.size),
        "matched": pairs,
        "unmatched_true": [_eig_record(lt[i], fps) for i in range(lt.size) if i not in mt],
        "unmatched_identified": [_eig_record(le[j], fps) for j in range(le.size) if j not in me],
    }


def compare_to_truth(model: Any, truth: Any) -> dict[str, Any]:
    """Compare an identified face model with the system that generated the demo clip.

    Parameters
    ----------
    model : facedyn.synthesis.synthesizer.FaceModel
    truth : facedyn.data.demo.DemoTruth or any object with attributes ``A_d``, ``A_s`` (true state
        matrices), ``v`` (T, p) true independent sources, and optionally ``fps``.

    Returns
    -------
    dict (JSON-serialisable)
        ``deterministic`` and ``stochastic``: true and identified orders, eigenvalue pairs
        matched by minimum total distance (Hungarian assignment on ``|lambda_true -
        lambda_id|``) with modulus and frequency ``|arg lambda| fps / 2 pi`` (Hz), and the
        eigenvalues left unmatched when the orders differ. ``innovations``: excess kurtosis of
        each true source ``v_i`` and of each recovered source (``model.ica.kurtosis_``), both
        sorted by decreasing ``|kurtosis|``, with their means. ``notes``: what is and is not
        comparable.

    Notes
    -----
    The identified model of eq. (3) lives in other coordinates than the truth: its outputs are
    the shape coordinates (eq. 2) of tracked points, not the true displacement coefficients,
    and its inputs the PCA of speech periodograms, not the true drive. States are defined up
    to a similarity transform, so only similarity invariants are compared: the eigenvalues of
    ``A_d`` and ``A_s`` (the poles) and the orders. Poles agree only to the extent that the
    map from true drive to ``u`` and from true outputs to ``y`` is static and linear; the
    truncated shape PCA and tracking noise may hide weak modes (fewer identified poles). ICA
    sources are identified up to scale, sign and order (eq. 10): their kurtosis is scale and
    sign invariant, so the sorted kurtosis values are compared, not individual sources.
    """
    fps = float(getattr(truth, "fps", model.fps))
    sysd = model.system
    v = np.asarray(truth.v, dtype=np.float64)
    # v[0] = 0 in the demo (rest frame); exclude it so it does not bias the kurtosis
    v_use = v[1:] if v.shape[0] > 1 and np.all(v[0] == 0) else v
    kt = np.asarray(stats.kurtosis(v_use, axis=0, fisher=True, bias=True), dtype=np.float64)
    ke = np.asarray(model.ica.kurtosis_, dtype=np.float64)
    kt = kt[np.argsort(-np.abs(kt), kind="stable")]
    ke = ke[np.argsort(-np.abs(ke), kind="stable")]
    return {
        "fps": fps,
        "deterministic": _match(truth.A_d, sysd.A_d_, fps),
        "stochastic": _match(truth.A_s, sysd.A_s_, fps),
        "innovations": {
            "kurtosis_true": [float(x) for x in kt],
            "kurtosis_identified": [float(x) for x in ke],
            "mean_kurtosis_true": float(kt.mean()) if kt.size else math.nan,
            "mean_kurtosis_identified": float(ke.mean()) if ke.size else math.nan,
            "n_sources_true": int(kt.size),
            "n_sources_identified": int(ke.size),
        },
        "notes": (
            "Compared: poles (eigenvalues of A_d, A_s; similarity invariant) and orders, "
            "and the sorted excess kurtosis of the sources (scale/sign/order invariant). "
            "Not compared: B, C, D, K and the mixing, which depend on the coordinates of u "
            "(speech PCA) and y (shape PCA of tracked points), unlike the truth's."
        ),
    }
