"""Conjugate MNIW math against brute-force computations."""


import numpy as np
import pytest
from scipy.stats import invwishart, matrix_normal

from services.segmenter.bparhmm import linalg_jit, mniw, split_merge
from tests.segmenter.reference_predictive import post_add, post_init


def _prior(D, P, rng):
    S = np.eye(D) * 0.7 + 0.1
    return mniw.MNIW(M=rng.standard_normal((D, P)) * 0.1, K=np.eye(P) * 0.5 + 0.05, S=S, nu=D + 3.0)


def _data(D, P, n, rng):
    X = rng.standard_normal((n, P))
    Y = X @ rng.standard_normal((P, D)) + 0.3 * rng.standard_normal((n, D))
    return Y, X


def test_log_density_matches_scipy():
    rng = np.random.default_rng(0)
    p = _prior(3, 2, rng)
    A, Sigma = mniw.sample(p, rng)
    ref = invwishart(df=p.nu, scale=p.S).logpdf(Sigma) + matrix_normal(
        mean=p.M, rowcov=Sigma, colcov=np.linalg.inv(p.K)).logpdf(A)
    assert mniw.log_density(p, A, Sigma) == pytest.approx(ref, rel=1e-10)


def test_posterior_is_prior_times_likelihood():
    """log post(theta1) - log post(theta2) == [log lik + log prior] difference (brute force)."""
    rng = np.random.default_rng(1)
    D, P = 2, 3
    p = _prior(D, P, rng)
    Y, X = _data(D, P, 20, rng)
    post = mniw.posterior(p, mniw.suff_stats(Y, X))

    def unnorm(A, Sigma):
        R = Y - X @ A.T
        ll = -0.5 * np.sum(R @ np.linalg.inv(Sigma) * R) - 0.5 * Y.shape[0] * np.linalg.slogdet(2 * np.pi * Sigma)[1]
        return ll + mniw.log_density(p, A, Sigma)

    th = [mniw.sample(p, rng) for _ in range(3)]
    for (A1, S1), (A2, S2) in zip(th, th[1:]):
        lhs = mniw.log_density(post, A1, S1) - mniw.log_density(post, A2, S2)
        assert lhs == pytest.approx(unnorm(A1, S1) - unnorm(A2, S2), rel=1e-8, abs=1e-8)


def test_marginal_likelihood_identity():
    """Bayes: log p(Y) = log p(Y|theta) + log p(theta) - log p(theta|Y) at any theta."""
    rng = np.random.default_rng(2)
    D, P = 3, 3
    p = _prior(D, P, rng)
    Y, X = _data(D, P, 15, rng)
    st = mniw.suff_stats(Y, X)
    post = mniw.posterior(p, st)
    A, Sigma = mniw.sample(post, rng)
    R = Y - X @ A.T
    ll = -0.5 * np.sum(R @ np.linalg.inv(Sigma) * R) - 0.5 * Y.shape[0] * np.linalg.slogdet(2 * np.pi * Sigma)[1]
    brute = ll + mniw.log_density(p, A, Sigma) - mniw.log_density(post, A, Sigma)
    assert mniw.log_marginal(p, st) == pytest.approx(brute, rel=1e-9)


def test_compiled_logml_and_rank_one_predictives_agree():
    rng = np.random.default_rng(3)
    D, P = 2, 4
    p = _prior(D, P, rng)
    Y, X = _data(D, P, 12, rng)
    st = mniw.suff_stats(Y, X)
    const0 = 0.5 * D * mniw.logdet_pd(p.K) + 0.5 * p.nu * mniw.logdet_pd(p.S) - linalg_jit.lmvgamma(0.5 * p.nu, D)
    args = (p.K, p.M @ p.K, p.M @ p.K @ p.M.T, p.S, p.nu, const0, np.empty((P, P)), np.empty((P, D)), np.empty((D, D)))
    compiled = linalg_jit.logml_stats(st.Sxx, st.Syx, st.Syy, float(st.n), *args)
    assert compiled == pytest.approx(mniw.log_marginal(p, st), rel=1e-10)
    # chain rule: the sum of sequential rank-one predictives is the marginal likelihood
    Kinv = np.empty((2, P, P)); M = np.empty((2, D, P)); Sinv = np.empty((2, D, D)); scal = np.empty((2, 4))
    lgd = split_merge.predictive_table(p.nu, D, Y.shape[0] + 1)
    post_init(0, Kinv, M, Sinv, scal, np.linalg.inv(p.K), p.M, np.linalg.inv(p.S), mniw.logdet_pd(p.S), p.nu, lgd)
    v, e, w = np.empty((2, P)), np.empty((2, D)), np.empty((2, D))
    total = sum(post_add(0, Y, X, t, Kinv, M, Sinv, scal, v, e, w, lgd) for t in range(Y.shape[0]))
    assert total == pytest.approx(mniw.log_marginal(p, st), rel=1e-9)
    post = mniw.posterior(p, st)
    np.testing.assert_allclose(M[0], post.M, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(Sinv[0], np.linalg.inv(post.S), rtol=1e-7, atol=1e-10)


def test_sample_moments():
    rng = np.random.default_rng(4)
    D, P = 2, 2
    p = mniw.MNIW(M=np.array([[0.5, -0.2], [0.1, 0.3]]), K=np.eye(P) * 4.0, S=np.eye(D) * 2.0, nu=8.0)
    draws = [mniw.sample(p, rng) for _ in range(3000)]
    mean_sigma = np.mean([s for _, s in draws], axis=0)
    mean_A = np.mean([a for a, _ in draws], axis=0)
    np.testing.assert_allclose(mean_sigma, p.S / (p.nu - D - 1), atol=0.05)
    np.testing.assert_allclose(mean_A, p.M, atol=0.03)
