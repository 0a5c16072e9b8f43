"""Compiled MNIW routines, likelihood and HMM kernels and the paired split-merge posterior against
the numpy reference (mniw.py) and the reference kernels (reference_hmm.py, reference_predictive.py)."""

import math

import numpy as np
import pytest

from services.segmenter.bparhmm import hmm, linalg_jit, mniw, split_merge
from services.segmenter.bparhmm.sampler import build_emission_prior
from tests.segmenter.reference_hmm import ar_loglik, backward_sample_from_loglik
from tests.segmenter.reference_predictive import post_add, post_init


def _prior(D, P, rng):
    return mniw.MNIW(M=rng.standard_normal((D, P)) * 0.1, K=np.eye(P) * 0.5 + 0.05,
                     S=np.eye(D) * 0.7 + 0.1, nu=D + 3.0)


def _data(D, P, n, rng):
    X = rng.standard_normal((n, P))
    Y = X @ rng.standard_normal((P, D)) + 0.3 * rng.standard_normal((n, D))
    return Y, X


def _compiled_posterior(p, st):
    D, P = p.dim, p.regressors
    KN, LK, MN, SN = np.empty((P, P)), np.empty((P, P)), np.empty((D, P)), np.empty((D, D))
    nu = linalg_jit.posterior_into(st.Sxx, st.Syx, st.Syy, float(st.n), p.K, p.M @ p.K, p.M @ p.K @ p.M.T,
                                   p.S, p.nu, KN, LK, MN, SN)
    return nu, KN, LK, MN, SN


def test_posterior_into_matches_numpy():
    rng = np.random.default_rng(0)
    p = _prior(3, 4, rng)
    st = mniw.suff_stats(*_data(3, 4, 25, rng))
    ref = mniw.posterior(p, st)
    nu, KN, LK, MN, SN = _compiled_posterior(p, st)
    assert nu == ref.nu
    np.testing.assert_allclose(KN, ref.K, rtol=1e-12)
    np.testing.assert_allclose(LK @ LK.T, ref.K, rtol=1e-10)
    np.testing.assert_allclose(MN, ref.M, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(SN, ref.S, rtol=1e-9, atol=1e-12)


def test_log_density_and_logml_match_numpy():
    rng = np.random.default_rng(1)
    D, P = 2, 4
    p = _prior(D, P, rng)
    A, Sigma = mniw.sample(p, rng)
    L = np.linalg.cholesky(Sigma)
    LK, LS = np.linalg.cholesky(p.K), np.linalg.cholesky(p.S)
    got = linalg_jit.log_density(p.M, LK, mniw.logdet_pd(p.K), LS, mniw.logdet_pd(p.S), p.nu, A,
                                 np.linalg.inv(L), 2 * np.log(np.diag(L)).sum())
    assert got == pytest.approx(mniw.log_density(p, A, Sigma), rel=1e-10)
    st = mniw.suff_stats(*_data(D, P, 9, rng))
    const0 = 0.5 * D * mniw.logdet_pd(p.K) + 0.5 * p.nu * mniw.logdet_pd(p.S) - mniw.multigammaln(0.5 * p.nu, D)
    lm = linalg_jit.logml_stats(st.Sxx, st.Syx, st.Syy, float(st.n), p.K, p.M @ p.K, p.M @ p.K @ p.M.T, p.S,
                                p.nu, const0, np.empty((P, P)), np.empty((P, D)), np.empty((D, D)))
    assert lm == pytest.approx(mniw.log_marginal(p, st), rel=1e-10)


def test_compiled_sampler_moments_match_posterior():
    D, P = 2, 2
    p = mniw.MNIW(M=np.array([[0.5, -0.2], [0.1, 0.3]]), K=np.eye(P) * 4.0, S=np.eye(D) * 2.0, nu=8.0)
    LK = np.linalg.cholesky(p.K)
    A, Sigma, L_inv = np.empty((D, P)), np.empty((D, D)), np.empty((D, D))
    w = [np.empty((D, D)) for _ in range(4)]
    linalg_jit.seed(7)
    As, Ss = [], []
    for _ in range(4000):
        ld = linalg_jit.sample_into(p.M, LK, p.S, p.nu, A, Sigma, L_inv, *w)
        assert ld == pytest.approx(np.linalg.slogdet(Sigma)[1], rel=1e-9, abs=1e-12)
        np.testing.assert_allclose(L_inv @ Sigma @ L_inv.T, np.eye(D), atol=1e-9)
        As.append(A.copy())
        Ss.append(Sigma.copy())
    np.testing.assert_allclose(np.mean(Ss, axis=0), p.S / (p.nu - D - 1), atol=0.04)
    np.testing.assert_allclose(np.mean(As, axis=0), p.M, atol=0.03)
    # Var(A_dp) = E[Sigma_dd] * (K^-1)_pp
    np.testing.assert_allclose(np.var(np.array(As)[:, 0, 0]), (p.S[0, 0] / (p.nu - D - 1)) / 4.0, rtol=0.15)


def test_chol_jitter_handles_singular_matrix():
    a = np.ones((3, 3))  # rank one
    L = np.empty((3, 3))
    ld = linalg_jit.chol_jitter(a, L)
    assert math.isfinite(ld)
    np.testing.assert_allclose(L @ L.T, a, atol=1e-5)
    assert linalg_jit.chol_jitter(-np.eye(2), np.empty((2, 2))) == -np.inf


def test_refresh_loglik_matches_reference_kernel():
    rng = np.random.default_rng(3)
    T, D, P, K = 40, 3, 6, 4
    Y, X = rng.standard_normal((T, D)), rng.standard_normal((T, P))
    A = rng.standard_normal((K, D, P))
    Sig = np.stack([np.eye(D) * (0.5 + k) + 0.1 for k in range(K)])
    L = np.linalg.cholesky(Sig)
    L_inv = np.linalg.inv(L)
    logdet = 2 * np.log(np.diagonal(L, axis1=1, axis2=2)).sum(1)
    ref = ar_loglik(Y, X, A, L_inv, logdet)
    ll = np.full((T, K + 2), 7.0)
    hmm.refresh_loglik(Y, X, A, L_inv, logdet, ll, k_lo=1, k_hi=K, t_lo=5, t_hi=30)
    np.testing.assert_allclose(ll[5:30, 1:K], ref[5:30, 1:K], rtol=1e-11)
    assert np.all(ll[:5] == 7.0) and np.all(ll[:, 0] == 7.0) and np.all(ll[:, K:] == 7.0)


def test_scaled_forward_matches_log_domain_and_falls_back():
    rng = np.random.default_rng(4)
    T, K = 50, 5
    ll = rng.normal(-5, 3, size=(T, K))
    eta = rng.gamma(1.0, size=(K, K)) + 5 * np.eye(K)
    own = np.array([0, 2, 3])
    E = np.empty((T, K))
    off = hmm.exp_scaled_rows(ll, 0, T, K, E)
    bufs = (np.empty((K, K)), np.empty(K), np.empty(K))
    got = hmm.forward_exp(E, off, eta, own, *bufs)
    assert got == pytest.approx(hmm.forward_logml(ll, eta, own), rel=1e-11)
    # an owned subset far below the row maximum underflows: NaN signals the fallback
    ll2 = ll.copy()
    ll2[:, 1] = 2000.0
    off2 = hmm.exp_scaled_rows(ll2, 0, T, K, E)
    assert math.isnan(hmm.forward_exp(E, off2, eta, own, *bufs))
    v = hmm.forward_with_fallback(ll2, 0, T, E, off2, eta, own, *bufs)
    assert v == pytest.approx(hmm.forward_logml(ll2, eta, own), rel=1e-11)


def test_paired_posteriors_match_single_form_and_block_refresh():
    rng = np.random.default_rng(5)
    D, P = 3, 3
    p = _prior(D, P, rng)
    Y, X = _data(D, P, 30, rng)
    prior = build_emission_prior(p, n_steps=38)
    lgd = prior.predictive_lgamma
    assert lgd.shape == (41,)
    # reference: single-candidate rank-one form
    bufs = [np.empty((2, P, P)), np.empty((2, D, P)), np.empty((2, D, D)), np.empty((2, 4))]
    v, e, w = np.empty((2, P)), np.empty((2, D)), np.empty((2, D))
    post_init(0, *bufs, prior.K0_inv, prior.M0, prior.S0_inv, prior.logdet_S0, prior.nu0, lgd)
    ref = [post_add(0, Y, X, t, *bufs, v, e, w, lgd) for t in range(30)]
    # paired form: candidate 1 gets the same pairs; predictives must agree step by step
    pair = split_merge.PairedPosterior(
        K_inv=np.empty((P, 2 * P)), M_T=np.empty((P, 2 * D)), S_inv=np.empty((D, 2 * D)), scal=np.empty((2, 4)),
        v=np.empty(2 * P), e=np.empty(2 * D), w=np.empty(2 * D))
    KK, MM, SS, scal = pair.K_inv, pair.M_T, pair.S_inv, pair.scal
    split_merge.pair_init(pair, prior)
    got = [split_merge.pair_add(1, Y, X, t, pair, lgd) for t in range(30)]
    np.testing.assert_allclose(got, ref, rtol=1e-10)
    assert sum(got) == pytest.approx(mniw.log_marginal(p, mniw.suff_stats(Y, X)), rel=1e-9)
    # block refresh of candidate 0 from statistics equals 30 rank-one steps of candidate 1
    st = mniw.suff_stats(Y, X)
    Sxx, Syx, Syy = np.zeros((2, P, P)), np.zeros((2, D, P)), np.zeros((2, D, D))
    Sxx[0], Syx[0], Syy[0] = st.Sxx, st.Syx, st.Syy
    work = split_merge.PosteriorWork(
        KN=np.empty((P, P)), LK=np.empty((P, P)), LK_inv=np.empty((P, P)), MN=np.empty((D, P)),
        SN=np.empty((D, D)), LS=np.empty((D, D)), LS_inv=np.empty((D, D)))
    split_merge.pair_from_stats(0, Sxx, Syx, Syy, 30.0, prior, pair, work)
    np.testing.assert_allclose(KK[:, :P], KK[:, P:], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(MM[:, :D], MM[:, D:], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(SS[:, :D], SS[:, D:], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(scal[0], scal[1], rtol=1e-9)


def test_z_draw_on_exponentiated_likelihoods_matches_log_domain_sampler():
    rng = np.random.default_rng(6)
    T, K = 30, 4
    ll = rng.normal(-4, 3, size=(T, K))
    eta = rng.gamma(1.0, size=(K, K)) + 4 * np.eye(K)
    own = np.array([0, 1, 3])
    E = np.exp(ll[:, own] - ll[:, own].max(1, keepdims=True))
    trans = eta[np.ix_(own, own)] / eta[np.ix_(own, own)].sum(1, keepdims=True)
    same = 0
    for _ in range(200):
        u = rng.random(T)
        loc = np.empty(T, np.int64)
        hmm.backward_sample(E, trans, u, loc)
        same += np.array_equal(own[loc], backward_sample_from_loglik(ll, eta, own, u))
    assert same >= 198  # identical up to rounding at a draw boundary
