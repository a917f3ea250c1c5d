"""Tests of facedyn.identify.ica: recovery of known mixtures, the density sampler, Ljung-Box,
errors."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy import stats

from facedyn.errors import (
    FacedynConvergenceWarning,
    IdentificationError,
    InsufficientDataError,
    InvalidSignalError,
    NotFittedError,
)
from facedyn.identify.ica import DynamicICA, amari_index, ljung_box, robust_outliers

T = 5000


def _sources(rng: np.random.Generator, n: int = T) -> np.ndarray:
    """Unit-variance Laplace, uniform and exponential sources, shape (n, 3)."""
    lap = rng.laplace(scale=1 / np.sqrt(2), size=n)
    uni = rng.uniform(-np.sqrt(3), np.sqrt(3), size=n)
    exp = rng.exponential(size=n) - 1.0
    return np.column_stack([lap, uni, exp])


def _mixing(rng: np.random.Generator, p: int = 3) -> np.ndarray:
    while True:
        A = rng.normal(size=(p, p))
        if np.linalg.cond(A) < 10:
            return A


@pytest.fixture
def mixed(rng):
    S = _sources(rng)
    A = _mixing(rng)
    return S, A, S @ A.T + np.array([0.5, -1.0, 2.0])


@pytest.fixture
def fitted(mixed, seed):
    _, _, X = mixed
    return DynamicICA(random_state=seed).fit(X)


# --- recovery --------------------------------------------------------------------------
def test_recovers_mixing_matrix(mixed, fitted):
    _, A, _ = mixed
    assert fitted.converged_
    assert fitted.mixing_.shape == (3, 3) and fitted.unmixing_.shape == (3, 3)
    assert amari_index(fitted.mixing_, A) < 0.05
    assert amari_index(fitted.unmixing_, A, kind="unmixing") < 0.05
    np.testing.assert_allclose(fitted.unmixing_ @ fitted.mixing_, np.eye(3), atol=1e-10)


def test_recovers_sources_up_to_permutation_and_scale(mixed, fitted):
    S, _, X = mixed
    C = np.abs(np.corrcoef(fitted.sources_.T, S.T)[:3, 3:])
    # each recovered source matches exactly one true source
    assert np.all(C.max(axis=1) > 0.98)
    assert sorted(np.argmax(C, axis=1).tolist()) == [0, 1, 2]
    np.testing.assert_allclose(fitted.transform(X), fitted.sources_, atol=1e-10)


def test_conventions_scale_sign_order(mixed, fitted):
    _, _, X = mixed
    v = fitted.sources_
    np.testing.assert_allclose(v.mean(axis=0), 0.0, atol=1e-10)
    np.testing.assert_allclose(v.std(axis=0), 1.0, rtol=1e-10)
    D = fitted.mixing_
    largest = D[np.argmax(np.abs(D), axis=0), np.arange(3)]
    assert np.all(largest > 0)
    assert np.all(np.diff(np.abs(fitted.kurtosis_)) <= 0)
    # exponential (excess kurtosis 6), then Laplace (3), then uniform (-1.2)
    assert fitted.kurtosis_[0] == pytest.approx(6.0, abs=1.5)
    assert fitted.kurtosis_[1] == pytest.approx(3.0, abs=0.8)
    assert fitted.kurtosis_[-1] == pytest.approx(-1.2, abs=0.15)
    np.testing.assert_allclose(fitted.covariance_, D @ D.T, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(fitted.mean_, X.mean(axis=0))


def test_round_trip_transform(mixed, fitted):
    _, _, X = mixed
    np.testing.assert_allclose(fitted.inverse_transform(fitted.transform(X)), X, atol=1e-9)


def test_non_gaussianity_and_whiteness_reported(fitted):
    assert np.all(fitted.normality_pvalue_ < 1e-6)
    lb = fitted.ljung_box_
    assert lb["statistic"].shape == (3,) and lb["pvalue"].shape == (3,) and lb["lags"] == 20
    assert lb["summary"]["min_pvalue"] == pytest.approx(lb["pvalue"].min())
    assert lb["summary"]["bonferroni_pvalue"] > 0.001  # IID sources give white innovations


def test_gaussian_sources_have_high_normality_pvalue(rng, seed):
    X = rng.normal(size=(2000, 2)) @ _mixing(rng, 2).T
    # Gaussian sources have no identifiable rotation: FastICA may wander to max_iter.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FacedynConvergenceWarning)
        m = DynamicICA(random_state=seed).fit(X)
    assert np.all(np.abs(m.kurtosis_) < 0.5)
    assert np.all(m.normality_pvalue_ > 1e-4)


def test_fewer_components(mixed, seed):
    _, _, X = mixed
    m = DynamicICA(n_components=2, random_state=seed).fit(X)
    assert m.mixing_.shape == (3, 2) and m.unmixing_.shape == (2, 3)
    assert m.sources_.shape == (T, 2) and m.sample(10, np.random.default_rng(0)).shape == (10, 2)


def test_deterministic_for_fixed_seed(mixed, seed):
    _, _, X = mixed
    a = DynamicICA(random_state=seed).fit(X)
    b = DynamicICA(random_state=seed).fit(X)
    np.testing.assert_array_equal(a.mixing_, b.mixing_)
    # another seed starts FastICA elsewhere: other iterates, the same separation
    c = DynamicICA(random_state=seed + 1).fit(X)
    assert not np.array_equal(a.mixing_, c.mixing_)
    assert amari_index(c.mixing_, a.mixing_) < 1e-3
    # the sampler draws from the generator it is given, the same for the same seed
    np.testing.assert_array_equal(
        a.sample(50, np.random.default_rng(seed)), b.sample(50, np.random.default_rng(seed))
    )
    assert not np.allclose(
        a.sample(50, np.random.default_rng(seed)), a.sample(50, np.random.default_rng(seed + 1))
    )


# --- densities and sampling -------------------------------------------------------------
def test_densities_are_histograms(fitted):
    assert len(fitted.densities_) == 3
    for i, d in enumerate(fitted.densities_):
        edges, prob = d["bin_edges"], d["probabilities"]
        assert 20 <= prob.size <= 200 and edges.size == prob.size + 1
        assert prob.sum() == pytest.approx(1.0)
        assert edges[0] == fitted.sources_[:, i].min() and edges[-1] == fitted.sources_[:, i].max()


def test_sampler_reproduces_laplace_moments(rng, seed):
    lap = rng.laplace(size=(T, 1)) * 2.0
    m = DynamicICA(random_state=seed).fit(lap)
    data = m.sources_[:, 0]
    v = m.sample(100_000, np.random.default_rng(seed + 1))[:, 0]
    assert abs(v.mean() - data.mean()) < 0.02
    assert v.var() == pytest.approx(data.var(), rel=0.05)
    assert stats.kurtosis(v) == pytest.approx(stats.kurtosis(data), rel=0.2)
    # bounded tails, continuous (no atoms at bin centres)
    assert v.min() >= data.min() and v.max() <= data.max()
    assert np.unique(v).size == v.size
    # samples are distributed as the data
    assert stats.ks_2samp(v[:T], data).pvalue > 0.01


def test_sample_independent_columns_and_innovations(fitted, mixed, seed):
    _, _, X = mixed
    v = fitted.sample(50_000, np.random.default_rng(seed))
    C = np.corrcoef(v.T)
    np.testing.assert_allclose(C, np.eye(3), atol=0.03)
    e = fitted.sample_innovations(50_000, np.random.default_rng(seed))
    np.testing.assert_allclose(e, v @ fitted.mixing_.T + fitted.mean_)
    np.testing.assert_allclose(np.cov(e.T), np.cov(X.T), rtol=0.08, atol=0.05)
    g = fitted.gaussian_sample_innovations(50_000, np.random.default_rng(seed))
    np.testing.assert_allclose(np.cov(g.T), fitted.covariance_, rtol=0.08, atol=0.05)
    assert np.all(np.abs(stats.kurtosis(fitted.transform(g), axis=0)) < 0.1)
    # same seed, same draws
    np.testing.assert_array_equal(v, fitted.sample(50_000, np.random.default_rng(seed)))
    assert fitted.sample_innovations(0, np.random.default_rng(0)).shape == (0, 3)


def test_sampling_frame_by_frame_equals_one_batch(fitted, seed):
    """The streaming synthesizer draws one frame at a time: the draws must be the same."""
    batch = fitted.sample(200, np.random.default_rng(seed))
    rng = np.random.default_rng(seed)
    one_by_one = np.concatenate([fitted.sample(1, rng) for _ in range(200)])
    np.testing.assert_array_equal(one_by_one, batch)
    g_batch = fitted.gaussian_sample_innovations(50, np.random.default_rng(seed))
    rng = np.random.default_rng(seed)
    g_steps = np.concatenate([fitted.gaussian_sample_innovations(1, rng) for _ in range(50)])
    np.testing.assert_allclose(g_steps, g_batch, rtol=0, atol=1e-12)


def test_quantile_is_monotone_and_spans_the_data(fitted):
    u = np.linspace(0, 1, 1001, endpoint=False)[:, None].repeat(3, axis=1)
    q = fitted.quantile(u)
    assert np.all(np.diff(q, axis=0) >= 0)
    lo, hi = fitted.sources_.min(axis=0), fitted.sources_.max(axis=0)
    np.testing.assert_allclose(q[0], lo, atol=1e-9)
    assert np.all(q[-1] <= hi)


# --- Amari index -------------------------------------------------------------------------
def test_amari_index_invariances(rng):
    A = _mixing(rng, 4)
    assert amari_index(A, A) == pytest.approx(0.0, abs=1e-12)
    Pm = np.eye(4)[[2, 0, 3, 1]]
    Lam = np.diag([2.0, -0.5, 3.0, -7.0])
    assert amari_index(A @ Pm @ Lam, A) == pytest.approx(0.0, abs=1e-12)
    assert amari_index(np.linalg.inv(A @ Pm @ Lam), A, kind="unmixing") == pytest.approx(
        0.0, abs=1e-12
    )
    vals = [amari_index(rng.normal(size=(4, 4)), A) for _ in range(20)]
    assert min(vals) > 0.1 and max(vals) <= 1.0
    assert amari_index(np.ones((2, 2)) + np.eye(2) * 1e-9, np.eye(2)) == pytest.approx(1.0, 1e-6)


def test_amari_index_errors(rng):
    with pytest.raises(InvalidSignalError, match="incompatible"):
        amari_index(np.eye(3), np.eye(2))
    with pytest.raises(InvalidSignalError, match="kind"):
        amari_index(np.eye(2), np.eye(2), kind="bad")
    with pytest.raises(InvalidSignalError, match="finite"):
        amari_index(np.full((2, 2), np.nan), np.eye(2))


# --- Ljung-Box --------------------------------------------------------------------------
def test_ljung_box_known_case():
    # x = (1, -1, 1, -1): r_1 = -3/4, Q = 4 * 6 * (9/16) / 3 = 4.5, p = P(chi2_1 > 4.5)
    q, p = ljung_box(np.array([1.0, -1.0, 1.0, -1.0]), lags=1)
    assert q == pytest.approx(4.5, rel=1e-12)
    assert p == pytest.approx(0.0338948535246893, rel=1e-9)
    # two lags on a short sequence, by hand
    x = np.array([2.0, 0.0, 1.0, 3.0, -1.0])
    xc = x - x.mean()
    r = [np.sum(xc[k:] * xc[:-k]) / np.sum(xc**2) for k in (1, 2)]
    expected = 5 * 7 * (r[0] ** 2 / 4 + r[1] ** 2 / 3)
    res = ljung_box(x, lags=2)
    assert res.statistic == pytest.approx(expected, rel=1e-12) and res.lags == 2


def test_ljung_box_white_and_ar1(rng):
    pvals = [ljung_box(rng.normal(size=500), lags=20).pvalue for _ in range(50)]
    assert np.mean(np.array(pvals) > 0.01) >= 0.9
    n = 1000
    w = rng.normal(size=n)
    x = np.empty(n)
    x[0] = w[0]
    for t in range(1, n):
        x[t] = 0.5 * x[t - 1] + w[t]
    assert ljung_box(x, lags=20).pvalue < 1e-6
    q, p = ljung_box(np.column_stack([x, w]), lags=10)
    assert q.shape == (2,) and p[0] < 1e-6 and p[1] > 1e-3


def test_ljung_box_pools_within_sequences(rng):
    """Short white sequences with different means: pooled within them, the test sees white
    noise; concatenated as one sequence, the mean jumps look like autocorrelation."""
    seqs = [rng.normal(size=75) + 3.0 * rng.normal() for _ in range(40)]
    x = np.concatenate([s - s.mean() + 0.0 for s in seqs])  # white within each clip
    lengths = [75] * 40
    assert ljung_box(x, lags=10, lengths=lengths).pvalue > 1e-3
    jumps = np.concatenate(seqs)
    assert ljung_box(jumps, lags=10).pvalue < 1e-6  # boundaries counted as lags
    # one sequence given as lengths=[T] is the plain test, by hand for two sequences
    np.testing.assert_allclose(ljung_box(x, 5, [x.size]).statistic, ljung_box(x, 5).statistic)
    a, b = np.array([2.0, 0.0, 1.0, 3.0]), np.array([-1.0, 1.0, 0.5])
    z = np.concatenate([a, b])
    zc = z - z.mean()
    r1 = (np.sum(zc[1:4] * zc[0:3]) + np.sum(zc[5:7] * zc[4:6])) / np.sum(zc**2)
    assert ljung_box(z, 1, [4, 3]).statistic == pytest.approx(7 * 9 * r1**2 / 5, rel=1e-12)
    with pytest.raises(InvalidSignalError, match="lengths must be positive sequence lengths"):
        ljung_box(z, 1, [4, 4])


def test_ljung_box_errors(rng):
    with pytest.raises(InsufficientDataError, match="more than lags=20"):
        ljung_box(rng.normal(size=10))
    with pytest.raises(InvalidSignalError, match="constant"):
        ljung_box(np.ones(50))
    with pytest.raises(InvalidSignalError, match="NaN/Inf"):
        ljung_box(np.array([1.0, np.nan, 2.0, 3.0]), lags=1)


# --- errors ------------------------------------------------------------------------------
def test_not_fitted():
    m = DynamicICA()
    for call in (
        lambda: m.transform(np.zeros((5, 2))),
        lambda: m.inverse_transform(np.zeros((5, 2))),
        lambda: m.sample(5, np.random.default_rng(0)),
        lambda: m.sample_innovations(5, np.random.default_rng(0)),
        lambda: m.gaussian_sample_innovations(5, np.random.default_rng(0)),
    ):
        with pytest.raises(NotFittedError, match="call fit"):
            call()


def test_bad_input_errors(rng, mixed, fitted):
    _, _, X = mixed
    bad = X.copy()
    bad[7, 1] = np.nan
    with pytest.raises(InvalidSignalError, match=r"NaN/Inf \(first at sample 7, channel 1\)"):
        DynamicICA().fit(bad)
    bad[7, 1] = np.inf
    with pytest.raises(InvalidSignalError, match="NaN/Inf"):
        DynamicICA().fit(bad)
    with pytest.raises(InsufficientDataError, match="at least 50 innovation samples"):
        DynamicICA().fit(X[:49])
    with pytest.raises(InsufficientDataError, match="at least 100 innovation samples"):
        DynamicICA().fit(rng.normal(size=(99, 10)))
    with pytest.raises(InvalidSignalError, match="shape"):
        DynamicICA().fit(np.zeros((100, 2, 2)))
    const = X.copy()
    const[:, 2] = 4.0
    with pytest.raises(InvalidSignalError, match=r"channel 2 .* constant"):
        DynamicICA().fit(const)
    dep = np.column_stack([X[:, :2], X[:, 0] + X[:, 1]])
    with pytest.raises(InvalidSignalError, match="linearly dependent"):
        DynamicICA().fit(dep)
    with pytest.raises(IdentificationError, match="n_components=4"):
        DynamicICA(n_components=4).fit(X)
    with pytest.raises(IdentificationError, match="bins"):
        DynamicICA(bins="auto").fit(X)
    with pytest.raises(InvalidSignalError, match="fitted on 3"):
        fitted.transform(X[:, :2])
    with pytest.raises(InvalidSignalError, match="Generator"):
        fitted.sample(5, 42)
    with pytest.raises(
        InvalidSignalError, match="n=-1 must be an integer >= 0; the number of samples"
    ):
        fitted.sample(-1, np.random.default_rng(0))


def test_non_convergence_warns_facedyn_warning(mixed, seed):
    _, _, X = mixed
    with pytest.warns(FacedynConvergenceWarning, match="did not converge"):
        m = DynamicICA(random_state=seed, max_iter=1, tol=1e-12).fit(X)
    assert m.converged_ is False and m.n_iter_ == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert DynamicICA(random_state=seed).fit(X).converged_ is True


# --- sample mask: robust fits -------------------------------------------------------------
def _with_glitches(rng, X, fraction=0.005, size=60.0):
    """X with gross outliers (``size`` times the channels' scale, random signs) in a
    ``fraction`` of the rows; returns the corrupted copy and the glitch rows."""
    T = X.shape[0]
    rows = rng.choice(T, size=round(fraction * T), replace=False)
    bad = X.copy()
    bad[rows] += size * X.std(axis=0) * rng.choice([-1.0, 1.0], size=(rows.size, X.shape[1]))
    return bad, np.sort(rows)


def _histogram_kurtosis(m, seed):
    """Excess kurtosis of the fitted densities q_i, from draws of their sampler."""
    return stats.kurtosis(m.sample(200_000, np.random.default_rng(seed)), axis=0)


def test_mask_keeps_glitches_out_of_mixing_and_densities(mixed, rng, seed):
    """0.5 % gross outliers: with the mask the fit is as on clean data; without it the
    un-mixing and the histograms' kurtosis are ruined (so the mask is what matters)."""
    S, A, X = mixed
    bad, rows = _with_glitches(rng, X)
    keep = np.ones(T, bool)
    keep[rows] = False
    clean_kurt = np.sort(stats.kurtosis(S, axis=0))  # uniform -1.2, Laplace 3, exponential 6
    m = DynamicICA(random_state=seed).fit(bad, sample_mask=keep)
    assert amari_index(m.mixing_, A) < 0.05
    np.testing.assert_allclose(np.sort(_histogram_kurtosis(m, seed)), clean_kurt, atol=0.6)
    assert m.n_samples_ == T - rows.size and m.sources_.shape == (T - rows.size, 3)
    np.testing.assert_array_equal(m.sample_mask_, keep)
    # the Gaussian mode's covariance comes from the same kept rows
    np.testing.assert_allclose(m.covariance_, np.cov(X[keep].T, bias=True), rtol=1e-10)
    naive = DynamicICA(random_state=seed).fit(bad)
    assert amari_index(naive.mixing_, A) > 0.1
    assert np.max(_histogram_kurtosis(naive, seed)) > 30
    assert np.trace(naive.covariance_) > 5 * np.trace(m.covariance_)


def test_masked_fit_is_the_fit_on_the_kept_rows(mixed, seed):
    _, _, X = mixed
    keep = np.ones(T, bool)
    keep[100:400] = False
    keep[::17] = False
    a = DynamicICA(random_state=seed).fit(X, sample_mask=keep)
    b = DynamicICA(random_state=seed).fit(X[keep])
    np.testing.assert_allclose(a.mixing_, b.mixing_, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(a.sources_, b.sources_, rtol=1e-10, atol=1e-12)
    for da, db in zip(a.densities_, b.densities_, strict=True):
        np.testing.assert_allclose(da["probabilities"], db["probabilities"])
    # an all-True mask is no mask
    c = DynamicICA(random_state=seed).fit(X, sample_mask=np.ones(T, bool))
    d = DynamicICA(random_state=seed).fit(X)
    np.testing.assert_array_equal(c.mixing_, d.mixing_)
    assert c.ljung_box_["lags"] == d.ljung_box_["lags"]
    np.testing.assert_array_equal(c.ljung_box_["statistic"], d.ljung_box_["statistic"])


def test_masked_whiteness_uses_the_kept_runs_only(rng, seed):
    """A strongly autocorrelated stretch removed by the mask leaves white innovations
    white, and no lagged product spans a removed row (the statistic is the pooled test on
    the kept runs, by hand)."""
    x = rng.laplace(size=(3000, 2))
    ar = np.zeros((400, 2))
    for t in range(1, 400):
        ar[t] = 0.95 * ar[t - 1] + rng.normal(size=2)
    x[1000:1400] = ar
    keep = np.ones(3000, bool)
    keep[1000:1400] = False
    keep[[5, 6, 2500]] = False
    lengths = [1500, 1500]
    m = DynamicICA(random_state=seed).fit(x, lengths=lengths, sample_mask=keep)
    assert m.ljung_box_["summary"]["bonferroni_pvalue"] > 0.001
    # first sequence: [0, 5), [7, 1000), [1400, 1500); second: [1500, 2500), [2501, 3000)
    runs = [5, 993, 100, 1000, 499]
    q, _ = ljung_box(x[keep], lags=m.ljung_box_["lags"], lengths=runs)
    np.testing.assert_allclose(m.ljung_box_["statistic"], q, rtol=1e-12)
    assert ljung_box(x, lags=20, lengths=lengths).pvalue.min() < 1e-6  # unmasked: not white


def test_robust_outliers_finds_the_glitches(mixed, rng):
    _, _, X = mixed
    bad, rows = _with_glitches(rng, X)
    flagged = robust_outliers(bad)
    assert set(rows) <= set(np.flatnonzero(flagged))
    # the glitches flag no more ordinary rows than the clean data's own tails (< 0.5 %)
    clean = robust_outliers(X).sum()
    assert clean <= 0.005 * T
    assert flagged.sum() - rows.size <= clean + 3
    # a Gaussian loses (almost) nothing at the default k = 7; a mask defines the reference
    g = rng.normal(size=(20_000, 10)) @ _mixing(rng, 10).T
    assert robust_outliers(g).sum() == 0
    ref = np.ones(20_000, bool)
    ref[:10_000] = False
    assert robust_outliers(g, 3.0, ref).mean() == pytest.approx(1 - (1 - 0.0027) ** 10, abs=0.01)


def test_sample_mask_errors(mixed):
    _, _, X = mixed
    with pytest.raises(InvalidSignalError, match="sample_mask must be a boolean array"):
        DynamicICA().fit(X, sample_mask=np.ones(T))
    with pytest.raises(InvalidSignalError, match="sample_mask must be a boolean array"):
        DynamicICA().fit(X, sample_mask=np.ones(T - 1, bool))
    keep = np.zeros(T, bool)
    keep[:49] = True
    with pytest.raises(InsufficientDataError, match=f"got T=49 kept of {T}"):
        DynamicICA().fit(X, sample_mask=keep)
    with pytest.raises(InvalidSignalError, match="threshold"):
        robust_outliers(X, threshold=0.0)
    with pytest.raises(InvalidSignalError, match="mask must be a boolean"):
        robust_outliers(X, mask=np.ones(3, bool))
