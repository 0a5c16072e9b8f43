"""Reference single-candidate form of the split-merge's rank-one MNIW predictive.

The sampler keeps both candidates of a sequential allocation side by side
(split_merge.PairedPosterior); the tests check that layout step by step against this
one-candidate form, and this form against the MNIW marginal likelihood (chain rule).

Per candidate c in {0, 1} the posterior is Kinv[c] = K_N^-1 (P, P), M[c] = M_N (D, P),
Sinv[c] = S_N^-1 (D, D) and scal[c] = (log|S_N|, nu_N, lgamma((nu_N + 1) / 2) -
lgamma((nu_N + 1 - D) / 2), n), updated by Sherman-Morrison steps; ``lgd`` is
split_merge.predictive_table(nu0, D, n_max).
"""

from __future__ import annotations

import math

from numba import njit

from services.segmenter.bparhmm.linalg_jit import FAST

LOG_PI = math.log(math.pi)


@njit(cache=True)
def post_init(c, Kinv, M, Sinv, scal, K0inv, M0, S0inv, logdetS0, nu0, lgd):
    """Candidate c at the prior."""
    Kinv[c, :, :] = K0inv
    M[c, :, :] = M0
    Sinv[c, :, :] = S0inv
    scal[c, 0] = logdetS0
    scal[c, 1] = nu0
    scal[c, 2] = lgd[0]
    scal[c, 3] = 0.0


@njit(cache=True, fastmath=FAST, inline="always")
def _predictive(c, Y, X, t, Kinv, M, Sinv, scal, v, e, w):
    """log p(y_t | x_t, data so far) of posterior c, filling v[c] = K^-1 x, e[c] = y - M x,
    w[c] = S^-1 e (v (2, P), e and w (2, D) scratch). Returns (log predictive,
    1 + x^T K^-1 x, e^T S^-1 e)."""
    D = Y.shape[1]
    P = X.shape[1]
    for i in range(P):
        v[c, i] = 0.0
    for j in range(P):
        xj = X[t, j]
        for i in range(P):
            v[c, i] += Kinv[c, j, i] * xj
    cc = 0.0
    for i in range(P):
        cc += v[c, i] * X[t, i]
    for d in range(D):
        e[c, d] = Y[t, d]
    for i in range(P):
        xi = X[t, i]
        for d in range(D):
            e[c, d] -= M[c, d, i] * xi
    for d in range(D):
        w[c, d] = 0.0
    for f in range(D):
        ef = e[c, f]
        for d in range(D):
            w[c, d] += Sinv[c, f, d] * ef
    q = 0.0
    for d in range(D):
        q += w[c, d] * e[c, d]
    one_c = 1.0 + cc
    nu = scal[c, 1]
    lp = (-0.5 * D * LOG_PI - 0.5 * D * math.log(one_c) - 0.5 * scal[c, 0]
          - 0.5 * (nu + 1.0) * math.log1p(q / one_c) + scal[c, 2])
    return lp, one_c, q


@njit(cache=True, fastmath=FAST, inline="always")
def _post_update(c, Kinv, M, Sinv, scal, v, e, w, one_c, q, lgd):
    """Rank-one update of posterior c with a pair whose _predictive filled v[c], e[c], w[c]."""
    D = e.shape[1]
    P = v.shape[1]
    inv_c = 1.0 / one_c
    for i in range(P):
        vi = v[c, i] * inv_c
        for j in range(P):
            Kinv[c, i, j] -= vi * v[c, j]
    for d in range(D):
        ed = e[c, d] * inv_c
        for i in range(P):
            M[c, d, i] += ed * v[c, i]
    inv_den = 1.0 / (one_c + q)
    for d in range(D):
        wd = w[c, d] * inv_den
        for f in range(D):
            Sinv[c, d, f] -= wd * w[c, f]
    scal[c, 0] += math.log1p(q / one_c)
    scal[c, 1] += 1.0
    n = scal[c, 3] + 1.0
    scal[c, 3] = n
    scal[c, 2] = lgd[int(n)]


@njit(cache=True)
def post_add(c, Y, X, t, Kinv, M, Sinv, scal, v, e, w, lgd):
    """Rank-one update of posterior c with the pair (Y[t], X[t]); returns its log predictive.
    v (2, P), e and w (2, D) are scratch."""
    lp, one_c, q = _predictive(c, Y, X, t, Kinv, M, Sinv, scal, v, e, w)
    _post_update(c, Kinv, M, Sinv, scal, v, e, w, one_c, q, lgd)
    return lp
