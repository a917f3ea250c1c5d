"""facedyn._estimator.Estimator gives facedyn's estimators scikit-learn's parameter contract:
get_params / set_params as sklearn.base.BaseEstimator's on the same classes, clone, a repr of
the changed parameters; and loading a model, or the evaluation's protocol, imports no
scikit-learn and no scipy.stats."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from sklearn.base import BaseEstimator, clone
from sklearn.decomposition import PCA

from facedyn._estimator import Estimator
from facedyn.errors import NotFittedError
from facedyn.identify.ica import DynamicICA
from facedyn.identify.sysid import DecoupledSubspaceID
from facedyn.render.texture import TextureRenderer

ESTIMATORS = [
    DynamicICA(n_components=2, random_state=3, max_iter=50, bins=12),
    DecoupledSubspaceID(n_det=2, n_stoch=1, horizon=6, method="n4sid"),
    TextureRenderer(feather_px=2.5, jpeg_quality=None),
]


class Wrapper(Estimator):
    """An estimator with an estimator parameter (scikit-learn's PCA) and an array."""

    def __init__(self, inner=None, weights=None, alpha=1.0):
        self.inner = inner
        self.weights = weights
        self.alpha = alpha


@pytest.mark.parametrize("est", ESTIMATORS, ids=lambda e: type(e).__name__)
def test_params_are_scikit_learns(est):
    for deep in (False, True):
        assert est.get_params(deep=deep) == BaseEstimator.get_params(est, deep=deep)
    twin = clone(est)
    assert type(twin) is type(est) and twin is not est
    assert twin.get_params() == est.get_params()


def test_nested_params_set_and_get_as_in_scikit_learn():
    w = Wrapper(inner=PCA(n_components=2), weights=np.ones(3))
    assert w.get_params(deep=True) == BaseEstimator.get_params(w, deep=True)
    assert w.get_params()["inner__n_components"] == 2
    assert w.set_params(alpha=0.5, inner__n_components=3) is w
    assert w.alpha == 0.5 and w.inner.n_components == 3
    with pytest.raises(ValueError, match="Invalid parameter 'beta' for estimator Wrapper"):
        w.set_params(beta=1)
    c = clone(w)
    assert c.inner is not w.inner and c.inner.n_components == 3


def test_repr_names_the_changed_parameters():
    assert repr(DynamicICA()) == "DynamicICA()"
    assert repr(DynamicICA(max_iter=50, bins=12)) == "DynamicICA(bins=12, max_iter=50)"
    assert repr(Wrapper(weights=np.zeros(2))) == "Wrapper(weights=array([0., 0.]))"
    assert repr(Wrapper(alpha=float("nan"))) == "Wrapper(alpha=nan)"


def test_fitted_check_and_fit_still_hold():
    ica = DynamicICA(random_state=0)
    with pytest.raises(NotFittedError, match="DynamicICA is not fitted yet"):
        ica.transform(np.zeros((10, 2)))
    rng = np.random.default_rng(0)
    S = np.column_stack([rng.laplace(size=800), rng.uniform(-1, 1, 800)])
    assert ica.fit(S @ np.array([[1.0, 0.4], [0.3, 1.0]]).T) is ica
    assert clone(ica).get_params() == ica.get_params() and not hasattr(clone(ica), "mixing_")


@pytest.mark.parametrize(
    ("modules", "absent"),
    [
        # what a job that loads a model imports (render, synthesis, the figures of the fit)
        (
            "facedyn.synthesis.synthesizer, facedyn.pipeline.render, facedyn.figures.identify",
            ("sklearn", "scipy.stats", "pandas", "scipy.signal"),
        ),
        # the evaluation's protocol, which the baselines job and the figure jobs import: its
        # tables are pandas, its scores import scipy where they compute
        ("facedyn.evaluate.protocol", ("sklearn", "scipy.stats", "scipy.signal")),
        # the summary jobs: their tables are HTML and pandas; the intervals need no scipy.stats
        ("facedyn.pipeline.summary", ("matplotlib", "scipy.stats", "sklearn")),
    ],
    ids=["model", "protocol", "summary"],
)
def test_start_up_imports_what_it_uses(modules, absent):
    code = f"import sys, {modules}\nprint(sorted(m for m in {absent!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout
