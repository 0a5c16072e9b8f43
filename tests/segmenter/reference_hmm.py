"""Reference HMM kernels the tests compare the sampler's compiled passes against.

Plain textbook forms, compiled with numba only so that the tests run fast: ``ar_loglik``
(the per-step AR log-likelihoods, against hmm.refresh_loglik) and
``backward_sample_from_loglik`` (a log-domain blocked z draw, against hmm.backward_sample on
pre-exponentiated likelihoods). Arguments follow services/segmenter/bparhmm/hmm.py.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.segmenter.bparhmm.hmm import draw_index, row_transitions
from services.segmenter.bparhmm.linalg_jit import FAST

LOG_2PI = math.log(2.0 * math.pi)
NEG_INF = -np.inf


@njit(cache=True)
def ar_loglik(Y, X, A, L_inv, logdet_sigma):
    """Per-step Gaussian AR log-likelihoods.

    Y (T, D) targets, X (T, P) regressors, A (K, D, P), L_inv (K, D, D) lower-triangular
    inverse Cholesky factors of Sigma_k, logdet_sigma (K,). Returns (T, K); NaN -> -inf.
    """
    T, D = Y.shape
    P = X.shape[1]
    K = A.shape[0]
    out = np.empty((T, K))
    r = np.empty(D)
    for k in range(K):
        c = -0.5 * (D * LOG_2PI + logdet_sigma[k])
        for t in range(T):
            for d in range(D):
                s = Y[t, d]
                for p in range(P):
                    s -= A[k, d, p] * X[t, p]
                r[d] = s
            q = 0.0
            for d in range(D):
                s = 0.0
                for e in range(d + 1):
                    s += L_inv[k, d, e] * r[e]
                q += s * s
            v = c - 0.5 * q
            out[t, k] = v if v == v else NEG_INF
    return out


@njit(cache=True, fastmath=FAST)
def backward_sample_from_loglik(ll, eta, own, u):
    """Blocked draw of z (T,) (global feature ids) from p(z | y, eta, theta).

    ll (T, K) log-likelihoods, eta (K, K), own (n,) owned features. Normalised backward
    messages, then forward sampling with the uniforms u (T,).
    """
    T = ll.shape[0]
    n = own.shape[0]
    trans = np.empty((n, n))
    row_transitions(eta, own, trans)
    beta = np.empty((T, n))
    lik = np.empty(n)
    for a in range(n):
        beta[T - 1, a] = 1.0
    for t in range(T - 1, 0, -1):
        m = NEG_INF
        for b in range(n):
            if ll[t, own[b]] > m:
                m = ll[t, own[b]]
        for b in range(n):
            lik[b] = math.exp(ll[t, own[b]] - m) * beta[t, b] if m > NEG_INF else beta[t, b]
        s = 0.0
        for a in range(n):
            acc = 0.0
            for b in range(n):
                acc += trans[a, b] * lik[b]
            beta[t - 1, a] = acc
            s += acc
        if s > 0.0:
            for a in range(n):
                beta[t - 1, a] /= s
        else:
            for a in range(n):
                beta[t - 1, a] = 1.0
    z = np.empty(T, np.int64)
    p = np.empty(n)
    m = NEG_INF
    for a in range(n):
        if ll[0, own[a]] > m:
            m = ll[0, own[a]]
    for a in range(n):
        p[a] = (math.exp(ll[0, own[a]] - m) if m > NEG_INF else 1.0) * beta[0, a]
    prev = draw_index(p, n, u[0])
    z[0] = own[prev]
    for t in range(1, T):
        m = NEG_INF
        for b in range(n):
            if ll[t, own[b]] > m:
                m = ll[t, own[b]]
        for b in range(n):
            e = math.exp(ll[t, own[b]] - m) if m > NEG_INF else 1.0
            p[b] = trans[prev, b] * e * beta[t, b]
        prev = draw_index(p, n, u[t])
        z[t] = own[prev]
    return z
