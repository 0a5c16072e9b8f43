"""Compiled hot loops of the sampler (numba, ``cache=True``).

Conventions: ``ll`` is a (T, K) matrix of per-step AR log-likelihoods of one sequence
(row t = AR step t, column k = feature k, natural log); ``eta`` (K, K) holds the unnormalised
transition weights of that sequence; ``own`` lists the owned feature ids. The initial state
is uniform over owned features. Every forward/backward pass subtracts the per-step maximum
before exponentiating and renormalises its messages at every step, summing the log scales.
All randomness comes in as pre-drawn uniforms, so the numpy Generator stays the only RNG.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.segmenter.bparhmm.linalg_jit import (  # noqa: F401  (lmvgamma re-exported)
    FAST,
    chol_jitter,
    lmvgamma,
    logml_stats,
    posterior_into,
    tril_inv,
)

LOG_2PI = math.log(2.0 * math.pi)
LOG_PI = math.log(math.pi)
LOG_HALF = math.log(0.5)
NEG_INF = -np.inf


# ----------------------------------------------------------------------------- likelihoods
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


# ----------------------------------------------------------------------------- HMM passes
@njit(cache=True)
def _row_trans(eta, own, trans):
    n = own.shape[0]
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += eta[own[a], own[b]]
        for b in range(n):
            trans[a, b] = eta[own[a], own[b]] / s


@njit(cache=True, fastmath=FAST)
def forward_logml(ll, eta, own):
    """log p(y_{1:T} | features `own`, eta, theta) with z summed out (scaled forward pass)."""
    T = ll.shape[0]
    n = own.shape[0]
    if n == 0:
        return NEG_INF
    trans = np.empty((n, n))
    _row_trans(eta, own, trans)
    msg = np.empty(n)
    new = np.empty(n)
    total = 0.0
    m = NEG_INF
    for a in range(n):
        if ll[0, own[a]] > m:
            m = ll[0, own[a]]
    if not (m > NEG_INF):
        return NEG_INF
    s = 0.0
    for a in range(n):
        msg[a] = math.exp(ll[0, own[a]] - m) / n
        s += msg[a]
    total += m + math.log(s)
    for a in range(n):
        msg[a] /= s
    for t in range(1, T):
        m = NEG_INF
        for a in range(n):
            if ll[t, own[a]] > m:
                m = ll[t, own[a]]
        if not (m > NEG_INF):
            return NEG_INF
        s = 0.0
        for b in range(n):
            acc = 0.0
            for a in range(n):
                acc += msg[a] * trans[a, b]
            new[b] = acc * math.exp(ll[t, own[b]] - m)
            s += new[b]
        if not (s > 0.0):
            return NEG_INF
        total += m + math.log(s)
        for b in range(n):
            msg[b] = new[b] / s
    if total != total:
        return NEG_INF
    return total


@njit(cache=True)
def _draw(p, n, u):
    s = 0.0
    for a in range(n):
        s += p[a]
    target = u * s
    acc = 0.0
    for a in range(n):
        acc += p[a]
        if target < acc:
            return a
    for a in range(n - 1, -1, -1):
        if p[a] > 0.0:
            return a
    return n - 1


@njit(cache=True, fastmath=FAST)
def backward_sample(ll, eta, own, u):
    """Blocked draw of z (T,) (global feature ids) from p(z | y, eta, theta).

    Normalised backward messages, then forward sampling with the uniforms u (T,).
    """
    T = ll.shape[0]
    n = own.shape[0]
    trans = np.empty((n, n))
    _row_trans(eta, own, trans)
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
    prev = _draw(p, n, u[0])
    z[0] = own[prev]
    for t in range(1, T):
        m = NEG_INF
        for b in range(n):
            if ll[t, own[b]] > m:
                m = ll[t, own[b]]
        for b in range(n):
            e = math.exp(ll[t, own[b]] - m) if m > NEG_INF else 1.0
            p[b] = trans[prev, b] * e * beta[t, b]
        prev = _draw(p, n, u[t])
        z[t] = own[prev]
    return z


# ----------------------------------------------------------------------------- MNIW (compiled)
# The compiled MNIW log marginal likelihood lives in linalg_jit; these names are kept so the
# split-merge kernel below and the tests read naturally.
logml = logml_stats


@njit(cache=True)
def seq_log_pz(z, own_count, alpha, kappa):
    """Collapsed log p(z_i | F_i): uniform start, Dirichlet-multinomial sticky rows.

    z (T,) global feature ids of one sequence, own_count = number of owned features.
    """
    T = z.shape[0]
    out = -math.log(own_count)
    if T < 2:
        return out
    big = 0
    for t in range(T):
        if z[t] > big:
            big = z[t]
    big += 1
    counts = np.zeros((big, big), np.int64)
    for t in range(1, T):
        counts[z[t - 1], z[t]] += 1
    row_total = alpha * own_count + kappa
    lg_row = math.lgamma(row_total)
    for a in range(big):
        row_n = 0
        for b in range(big):
            cnt = counts[a, b]
            if cnt > 0:
                row_n += cnt
                beta = alpha + (kappa if a == b else 0.0)
                out += math.lgamma(beta + cnt) - math.lgamma(beta)
        if row_n > 0:
            out += lg_row - math.lgamma(row_total + row_n)
    return out


# ----------------------------------------------------------------------------- split-merge
# One candidate posterior (reference form; sequential_allocation uses the paired layout below)
# keeps, per candidate feature c in {0, 1}, the MNIW posterior as
# Kinv[c] = K_N^-1 (P, P), M[c] = M_N (D, P), Sinv[c] = S_N^-1 (D, D) and scal[c] =
# (log|S_N|, nu_N, lgamma((nu_N + 1) / 2) - lgamma((nu_N + 1 - D) / 2), n), updated by
# rank-one (Sherman-Morrison) steps; the predictive of one pair is a matrix-variate t.
# ``lgd`` (n_max + 1,) tabulates the lgamma difference for nu_N = nu0 + n (predictive_table).
@njit(cache=True)
def predictive_table(nu0, D, n_max):
    """lgd[n] = lgamma((nu0 + n + 1) / 2) - lgamma((nu0 + n + 1 - D) / 2), n = 0..n_max."""
    out = np.empty(n_max + 1)
    for n in range(n_max + 1):
        nu = nu0 + n
        out[n] = math.lgamma(0.5 * (nu + 1.0)) - math.lgamma(0.5 * (nu + 1.0 - D))
    return out


@njit(cache=True)
def _post_init(c, Kinv, M, Sinv, scal, K0inv, M0, S0inv, logdetS0, nu0, lgd):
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
    1 + x^T K^-1 x, e^T S^-1 e). Rows are indexed, not sliced, to keep the loop view-free."""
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
def _post_add(c, Y, X, t, Kinv, M, Sinv, scal, v, e, w, lgd):
    """Rank-one update of posterior c with the pair (Y[t], X[t]); returns its log predictive.
    v (2, P), e and w (2, D) are scratch."""
    lp, one_c, q = _predictive(c, Y, X, t, Kinv, M, Sinv, scal, v, e, w)
    _post_update(c, Kinv, M, Sinv, scal, v, e, w, one_c, q, lgd)
    return lp


@njit(cache=True, fastmath=FAST, inline="always")
def _add_row(Sxx, Syx, Syy, c, Y, X, t):
    """Add the pair (Y[t], X[t]) to statistics slot c of Sxx (C, P, P), Syx (C, D, P), Syy (C, D, D)."""
    D = Y.shape[1]
    P = X.shape[1]
    for i in range(P):
        xi = X[t, i]
        for j in range(P):
            Sxx[c, i, j] += xi * X[t, j]
    for d in range(D):
        yd = Y[t, d]
        for i in range(P):
            Syx[c, d, i] += yd * X[t, i]
        for f in range(D):
            Syy[c, d, f] += yd * Y[t, f]


# Paired layout used inside sequential_allocation: both candidate posteriors side by side so
# that every inner loop runs over 2P or 2D entries (better vectorised than two P-loops):
# KK (P, 2P) with KK[j, c P + i] = K_N^-1[j, i] of candidate c; MM (P, 2D) with
# MM[i, c D + d] = M_N[d, i]; SS (D, 2D) with SS[f, c D + d] = S_N^-1[f, d]; scal as above.
@njit(cache=True)
def _pair_init(KK, MM, SS, scal, K0inv, M0, S0inv, logdetS0, nu0, lgd):
    D = M0.shape[0]
    P = M0.shape[1]
    for c in range(2):
        for j in range(P):
            for i in range(P):
                KK[j, c * P + i] = K0inv[j, i]
            for d in range(D):
                MM[j, c * D + d] = M0[d, j]
        for f in range(D):
            for d in range(D):
                SS[f, c * D + d] = S0inv[f, d]
        scal[c, 0] = logdetS0
        scal[c, 1] = nu0
        scal[c, 2] = lgd[0]
        scal[c, 3] = 0.0


@njit(cache=True, fastmath=FAST, inline="always")
def _predictive_pair(Y, X, t, KK, MM, SS, scal, v2, e2, w2):
    """Log predictives of (Y[t], X[t]) under both candidates, filling v2 = K^-1 x, e2 = y - M x,
    w2 = S^-1 e for both. Returns (lp0, lp1, 1 + cc0, 1 + cc1, q0, q1)."""
    D = Y.shape[1]
    P = X.shape[1]
    P2 = 2 * P
    D2 = 2 * D
    for i in range(P2):
        v2[i] = 0.0
    for j in range(P):
        xj = X[t, j]
        for i in range(P2):
            v2[i] += KK[j, i] * xj
    for d in range(D):
        e2[d] = Y[t, d]
        e2[D + d] = Y[t, d]
    for i in range(P):
        xi = X[t, i]
        for q in range(D2):
            e2[q] -= MM[i, q] * xi
    for q in range(D2):
        w2[q] = 0.0
    for f in range(D):
        e0 = e2[f]
        e1 = e2[D + f]
        for d in range(D):
            w2[d] += SS[f, d] * e0
        for d in range(D):
            w2[D + d] += SS[f, D + d] * e1
    c0 = 1.0
    c1 = 1.0
    for i in range(P):
        xi = X[t, i]
        c0 += v2[i] * xi
        c1 += v2[P + i] * xi
    q0 = 0.0
    q1 = 0.0
    for d in range(D):
        q0 += w2[d] * e2[d]
        q1 += w2[D + d] * e2[D + d]
    k = -0.5 * D * LOG_PI
    lp0 = (k - 0.5 * D * math.log(c0) - 0.5 * scal[0, 0]
           - 0.5 * (scal[0, 1] + 1.0) * math.log1p(q0 / c0) + scal[0, 2])
    lp1 = (k - 0.5 * D * math.log(c1) - 0.5 * scal[1, 0]
           - 0.5 * (scal[1, 1] + 1.0) * math.log1p(q1 / c1) + scal[1, 2])
    return lp0, lp1, c0, c1, q0, q1


@njit(cache=True, fastmath=FAST, inline="always")
def _pair_update(c, KK, MM, SS, scal, v2, e2, w2, one_c, q, lgd):
    """Rank-one update of candidate c with the pair whose _predictive_pair filled v2, e2, w2."""
    D = SS.shape[0]
    P = KK.shape[0]
    oP = c * P
    oD = c * D
    inv_c = 1.0 / one_c
    for i in range(P):
        vi = v2[oP + i] * inv_c
        for j in range(P):
            KK[i, oP + j] -= vi * v2[oP + j]
    for i in range(P):
        vi = v2[oP + i] * inv_c
        for d in range(D):
            MM[i, oD + d] += vi * e2[oD + d]
    inv_den = 1.0 / (one_c + q)
    for f in range(D):
        wf = w2[oD + f] * inv_den
        for d in range(D):
            SS[f, oD + d] -= wf * w2[oD + d]
    scal[c, 0] += math.log1p(q / one_c)
    scal[c, 1] += 1.0
    n = scal[c, 3] + 1.0
    scal[c, 3] = n
    scal[c, 2] = lgd[int(n)]


@njit(cache=True)
def _pair_from_stats(c, Sxx, Syx, Syy, n, K0, M0K0, M0K0M0, S0, nu0, lgd, KK, MM, SS, scal,
                     wKN, wLK, wMN, wSN, wLi, wLs, wLsi):
    """Candidate c of the paired layout recomputed exactly from its statistics slot c."""
    D = S0.shape[0]
    P = K0.shape[0]
    nu = posterior_into(Sxx[c], Syx[c], Syy[c], n, K0, M0K0, M0K0M0, S0, nu0, wKN, wLK, wMN, wSN)
    tril_inv(wLK, wLi)  # K_N^-1 = LK^-T LK^-1
    for i in range(P):
        for j in range(P):
            acc = 0.0
            for q in range(max(i, j), P):
                acc += wLi[q, i] * wLi[q, j]
            KK[i, c * P + j] = acc
        for d in range(D):
            MM[i, c * D + d] = wMN[d, i]
    ld = chol_jitter(wSN, wLs)
    tril_inv(wLs, wLsi)
    for f in range(D):
        for d in range(D):
            acc = 0.0
            for q in range(max(f, d), D):
                acc += wLsi[q, f] * wLsi[q, d]
            SS[f, c * D + d] = acc
    scal[c, 0] = ld
    scal[c, 1] = nu
    scal[c, 3] = n
    scal[c, 2] = lgd[int(n)]


@njit(cache=True, fastmath=FAST)
def _pair_add(c, Y, X, t, KK, MM, SS, scal, v2, e2, w2, lgd):
    """Add (Y[t], X[t]) to candidate c; returns its log predictive."""
    lp0, lp1, c0, c1, q0, q1 = _predictive_pair(Y, X, t, KK, MM, SS, scal, v2, e2, w2)
    if c == 0:
        _pair_update(0, KK, MM, SS, scal, v2, e2, w2, c0, q0, lgd)
        return lp0
    _pair_update(1, KK, MM, SS, scal, v2, e2, w2, c1, q1, lgd)
    return lp1


@njit(cache=True)
def sequential_allocation(
    Y, X, steps, seq_ptr, opt_mask, in_set, is_first, alloc, forced, forced_opt,
    anchor_a, anchor_b, alpha, kappa, u, K0, M0K0, M0K0M0, S0, nu0, const0,
    K0inv, M0, S0inv, logdetS0, lgd,
):
    """Sequential allocation of the steps of one feature into two (Hughes et al. 2012).

    steps: AR step indices (global, anchors excluded) grouped by sequence in visiting order,
    sequence s owning steps[seq_ptr[s]:seq_ptr[s+1]] in time order. opt_mask (S, 3): allowed
    ownership options per sequence (0 a only, 1 b only, 2 both). in_set (T,) marks every
    step of the feature (anchors included), is_first (T,) the first AR step of a sequence.
    alloc (T,) int8: 0/1 for the anchors on entry; filled with 0 (a) / 1 (b) on exit; in
    forced mode it already holds the labels to score. forced_opt (S,): options to score.
    The proposal uses exact MNIW predictives, updated by rank-one steps after every step.
    Returns (log q, options (S,), logml a, logml b, logml merged).
    """
    D = Y.shape[1]
    P = X.shape[1]
    KK = np.empty((P, 2 * P))
    MM = np.empty((P, 2 * D))
    SS = np.empty((D, 2 * D))
    scal = np.empty((2, 4))
    v2 = np.empty(2 * P)
    e2 = np.empty(2 * D)
    w2 = np.empty(2 * D)
    Sxx = np.zeros((3, P, P))
    Syx = np.zeros((3, D, P))
    Syy = np.zeros((3, D, D))
    nn = np.zeros(3)
    _pair_init(KK, MM, SS, scal, K0inv, M0, S0inv, logdetS0, nu0, lgd)
    _pair_add(0, Y, X, anchor_a, KK, MM, SS, scal, v2, e2, w2, lgd)
    _add_row(Sxx, Syx, Syy, 0, Y, X, anchor_a)
    nn[0] += 1
    _pair_add(1, Y, X, anchor_b, KK, MM, SS, scal, v2, e2, w2, lgd)
    _add_row(Sxx, Syx, Syy, 1, Y, X, anchor_b)
    nn[1] += 1
    wKN = np.empty((P, P))
    wLK = np.empty((P, P))
    wMN = np.empty((D, P))
    wSN = np.empty((D, D))
    wLi = np.empty((P, P))
    wLs = np.empty((D, D))
    wLsi = np.empty((D, D))
    S = seq_ptr.shape[0] - 1
    options = np.empty(S, np.int64)
    logq = 0.0
    ui = 0
    score = np.zeros(3)
    prob = np.zeros(3)
    cnt = np.zeros((3, 2))
    for s in range(S):
        lo = seq_ptr[s]
        hi = seq_ptr[s + 1]
        # ---- ownership option, scored with the statistics before this sequence
        score[:] = 0.0
        n_opt = 0
        for o in range(3):
            if opt_mask[s, o]:
                n_opt += 1
        for j in range(lo, hi if n_opt > 1 else lo):
            t = steps[j]
            pa, pb, _c0, _c1, _q0, _q1 = _predictive_pair(Y, X, t, KK, MM, SS, scal, v2, e2, w2)
            score[0] += pa
            score[1] += pb
            score[2] += max(pa, pb) + LOG_HALF + math.log1p(math.exp(-abs(pa - pb)))
        n_allowed = 0
        mx = NEG_INF
        for o in range(3):
            if opt_mask[s, o]:
                n_allowed += 1
                if score[o] > mx:
                    mx = score[o]
        tot = 0.0
        for o in range(3):
            prob[o] = math.exp(score[o] - mx) if opt_mask[s, o] else 0.0
            tot += prob[o]
        for o in range(3):
            if opt_mask[s, o]:
                prob[o] = 0.9 * prob[o] / tot + 0.1 / n_allowed
        if forced:
            opt = forced_opt[s]
        else:
            opt = _draw(prob, 3, u[ui])
        ui += 1
        options[s] = opt
        logq += math.log(prob[opt])
        # ---- allocation of the steps of this sequence
        cnt[:, :] = 0.0
        for j in range(lo, hi):
            t = steps[j]
            if opt == 2:
                if is_first[t] or not in_set[t - 1]:
                    prev = 2
                else:
                    prev = alloc[t - 1]
                p0, p1, c0, c1, q0, q1 = _predictive_pair(Y, X, t, KK, MM, SS, scal, v2, e2, w2)
                w0 = p0 + math.log(alpha + cnt[prev, 0] + (kappa if prev == 0 else 0.0))
                w1 = p1 + math.log(alpha + cnt[prev, 1] + (kappa if prev == 1 else 0.0))
                # p(a) = 1 / (1 + exp(w1 - w0)) and both log-probabilities, overflow-free
                dw = w1 - w0
                ex = math.exp(-abs(dw))
                l1p = math.log1p(ex)
                if dw > 0.0:
                    pa = ex / (1.0 + ex)
                    log_pa = -dw - l1p
                    log_pb = -l1p
                else:
                    pa = 1.0 / (1.0 + ex)
                    log_pa = -l1p
                    log_pb = dw - l1p
                if forced:
                    lab = alloc[t]
                else:
                    lab = 0 if u[ui] < pa else 1
                ui += 1
                logq += log_pa if lab == 0 else log_pb
                cnt[prev, lab] += 1.0
                if lab == 0:
                    _pair_update(0, KK, MM, SS, scal, v2, e2, w2, c0, q0, lgd)
                else:
                    _pair_update(1, KK, MM, SS, scal, v2, e2, w2, c1, q1, lgd)
            else:
                lab = opt
            alloc[t] = lab
            _add_row(Sxx, Syx, Syy, lab, Y, X, t)
            nn[lab] += 1
        if opt != 2 and hi > lo:
            # a whole sequence went to one side: refresh that posterior from its statistics
            # in one block instead of one rank-one step per pair
            _pair_from_stats(opt, Sxx, Syx, Syy, nn[opt], K0, M0K0, M0K0M0, S0, nu0, lgd,
                             KK, MM, SS, scal, wKN, wLK, wMN, wSN, wLi, wLs, wLsi)
    wP = np.empty((P, P))
    wV = np.empty((P, D))
    wD = np.empty((D, D))
    Sxx[2] = Sxx[0] + Sxx[1]
    Syx[2] = Syx[0] + Syx[1]
    Syy[2] = Syy[0] + Syy[1]
    nn[2] = nn[0] + nn[1]
    out = np.empty(3)
    for c in range(3):
        out[c] = logml(Sxx[c], Syx[c], Syy[c], nn[c], K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD)
    return logq, options, out[0], out[1], out[2]
