"""Compiled HMM passes and the reference kernels against naive enumeration and scipy on tiny inputs."""

import itertools
import math

import numpy as np
import pytest
from scipy.special import gammaln, logsumexp

from services.segmenter.bparhmm import hmm, joint
from tests.segmenter.reference_hmm import ar_loglik, backward_sample_from_loglik


def _naive(ll, eta, own):
    n = len(own)
    trans = eta[np.ix_(own, own)]
    trans = trans / trans.sum(1, keepdims=True)
    logs = {}
    for path in itertools.product(range(n), repeat=ll.shape[0]):
        lp = -math.log(n) + ll[0, own[path[0]]]
        for t in range(1, ll.shape[0]):
            lp += math.log(trans[path[t - 1], path[t]]) + ll[t, own[path[t]]]
        logs[path] = lp
    return logs


def test_forward_matches_enumeration():
    rng = np.random.default_rng(0)
    ll = rng.normal(-3, 4, size=(5, 4))
    eta = rng.gamma(1.0, size=(4, 4)) + 3 * np.eye(4)
    own = np.array([0, 2, 3])
    logs = _naive(ll, eta, own)
    assert hmm.forward_logml(ll, eta, own) == pytest.approx(logsumexp(list(logs.values())), rel=1e-10)


def test_forward_handles_huge_loglik_and_neg_inf():
    ll = np.array([[-1e4, -1e4 - 1.0], [-2e4, -np.inf]])
    eta = np.ones((2, 2))
    v = hmm.forward_logml(ll, eta, np.array([0, 1]))
    assert math.isfinite(v)
    assert hmm.forward_logml(np.full((2, 1), -np.inf), eta[:1, :1], np.array([0])) == -np.inf


def test_backward_sampling_matches_exact_posterior():
    rng = np.random.default_rng(1)
    T, K = 4, 3
    ll = rng.normal(0, 1.5, size=(T, K))
    eta = rng.gamma(1.0, size=(K, K)) + 2 * np.eye(K)
    own = np.arange(K)
    logs = _naive(ll, eta, own)
    paths = list(logs)
    exact = np.exp(np.array(list(logs.values())) - logsumexp(list(logs.values())))
    n = 20000
    u = rng.random((n, T))
    counts = {}
    for r in range(n):
        key = tuple(backward_sample_from_loglik(ll, eta, own, u[r]))
        counts[key] = counts.get(key, 0) + 1
    emp = np.array([counts.get(p, 0) / n for p in paths])
    assert np.max(np.abs(emp - exact)) < 0.015


def test_seq_log_pz_matches_dirichlet_multinomial():
    z = np.array([0, 0, 2, 2, 2, 0, 5, 5])
    own_count, alpha, kappa = 4, 0.7, 3.0
    ref = -math.log(own_count)
    for j in (0, 2, 5):
        nxt = [z[t + 1] for t in range(len(z) - 1) if z[t] == j]
        beta_sum = own_count * alpha + kappa
        ref += gammaln(beta_sum) - gammaln(beta_sum + len(nxt))
        for k in set(nxt):
            b = alpha + (kappa if k == j else 0.0)
            ref += gammaln(b + nxt.count(k)) - gammaln(b)
    assert joint.seq_log_pz(z, own_count, alpha, kappa) == pytest.approx(ref, rel=1e-12)


def test_ar_loglik_matches_gaussian():
    from scipy.stats import multivariate_normal

    rng = np.random.default_rng(2)
    T, D, P = 6, 2, 4
    Y, X = rng.standard_normal((T, D)), rng.standard_normal((T, P))
    A = rng.standard_normal((1, D, P))
    S = np.array([[1.0, 0.3], [0.3, 0.5]])
    L = np.linalg.cholesky(S)
    out = ar_loglik(Y, X, A, np.linalg.inv(L)[None], np.array([np.linalg.slogdet(S)[1]]))
    ref = [multivariate_normal(A[0] @ X[t], S).logpdf(Y[t]) for t in range(T)]
    np.testing.assert_allclose(out[:, 0], ref, rtol=1e-10)
