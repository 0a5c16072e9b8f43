"""Compiled HMM passes of one sequence (numba, ``cache=True``): AR likelihoods, forward
filtering with z summed out, backward sampling of z.

Conventions: ``ll`` (T, Kc) holds per-step AR log-likelihoods (row t = AR step t, column k =
feature k, natural log); ``eta`` (Kc, Kc) the unnormalised transition weights of one
sequence; ``own`` (n,) its owned feature ids, which index the local states 0..n-1. The
initial state is uniform over the owned features. Every pass subtracts the per-step maximum
before exponentiating and renormalises its messages at every step, summing the log scales.
Draws take pre-drawn uniforms, so the callers decide where randomness comes from.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.segmenter.bparhmm.linalg_jit import FAST

LOG_2PI = math.log(2.0 * math.pi)
NEG_INF = -np.inf


# ----------------------------------------------------------------------------- likelihoods
@njit(cache=True, fastmath=FAST)
def refresh_loglik(Y, X, A, L_inv, logdet, ll, k_lo, k_hi, t_lo, t_hi):
    """ll[t, k] = log N(y_t; A_k x_t, Sigma_k) for t in [t_lo, t_hi), k in [k_lo, k_hi).

    Y (T, D) targets, X (T, P) regressors, A (Kc, D, P), L_inv (Kc, D, D) inverse lower
    Cholesky factors of Sigma_k, logdet (Kc,) log|Sigma_k|, ll (T, Kc) written in place.
    Uses the whitened residual L_inv (y - A x) = W [y; x] with W = [L_inv, -L_inv A]; the
    inner loop runs over all features' output dims at once so it vectorises. NaN -> -inf.
    """
    D = Y.shape[1]
    P = X.shape[1]
    nk = k_hi - k_lo
    if nk <= 0 or t_hi <= t_lo:
        return
    J = D + P
    W = np.zeros((J, nk * D))  # W[j, c*D + d]
    const = np.empty(nk)
    for c in range(nk):
        k = k_lo + c
        const[c] = -0.5 * (D * LOG_2PI + logdet[k])
        for d in range(D):
            for e in range(d + 1):
                W[e, c * D + d] = L_inv[k, d, e]
            for p in range(P):
                s = 0.0
                for e in range(d + 1):
                    s += L_inv[k, d, e] * A[k, e, p]
                W[D + p, c * D + d] = -s
    zt = np.empty(J)
    acc = np.empty(nk * D)
    for t in range(t_lo, t_hi):
        for d in range(D):
            zt[d] = Y[t, d]
        for p in range(P):
            zt[D + p] = X[t, p]
        acc[:] = 0.0
        for j in range(J):
            v = zt[j]
            for q in range(nk * D):
                acc[q] += W[j, q] * v
        for c in range(nk):
            q2 = 0.0
            for d in range(D):
                r = acc[c * D + d]
                q2 += r * r
            val = const[c] - 0.5 * q2
            ll[t, k_lo + c] = val if val == val else NEG_INF


# ----------------------------------------------------------------------------- state space
@njit(cache=True)
def owned_features(F, i, K, out):
    """Write the features sequence i owns among slots 0..K-1 of F (N, Kc) into out (>= K,);
    returns their number n (out[:n] is the sequence's state space)."""
    n = 0
    for k in range(K):
        if F[i, k]:
            out[n] = k
            n += 1
    return n


@njit(cache=True)
def row_transitions(eta, own, trans):
    """trans[a, b] = eta[own[a], own[b]] / sum_b' eta[own[a], own[b']] (n, n) for own (n,)."""
    n = own.shape[0]
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += eta[own[a], own[b]]
        for b in range(n):
            trans[a, b] = eta[own[a], own[b]] / s


@njit(cache=True)
def draw_index(p, n, u):
    """Index a in 0..n-1 with probability p[a] / sum(p[:n]), by inversion of the uniform u
    in [0, 1); falls back to the last positive entry when rounding overshoots."""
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


# ----------------------------------------------------------------------------- forward filtering
@njit(cache=True, fastmath=FAST)
def forward_logml(ll, eta, own):
    """log p(y_{1:T} | features `own`, eta, theta) with z summed out (scaled forward pass,
    log domain). ll (T, Kc) of one sequence, eta (Kc, Kc), own (n,). -inf when impossible."""
    T = ll.shape[0]
    n = own.shape[0]
    if n == 0:
        return NEG_INF
    trans = np.empty((n, n))
    row_transitions(eta, own, trans)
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


@njit(cache=True, fastmath=FAST)
def forward_exp(E, log_offset, eta, own, trans, msg, new):
    """Scaled forward pass on pre-exponentiated likelihoods E[t, k] = exp(ll[t, k] - m_t).

    E (T, >= K) of one sequence (exp_scaled_rows), ``log_offset`` = sum_t m_t, eta (Kc, Kc),
    own (n,). Returns log p(y | own, eta), or NaN when a step underflows for this feature
    subset (the caller then falls back to the log-domain forward_logml). trans (Kc, Kc),
    msg, new (Kc,) are scratch buffers.
    """
    T = E.shape[0]
    n = own.shape[0]
    if n == 0:
        return NEG_INF
    for a in range(n):
        s = 0.0
        for b in range(n):
            s += eta[own[a], own[b]]
        for b in range(n):
            trans[a, b] = eta[own[a], own[b]] / s
    s = 0.0
    for a in range(n):
        msg[a] = E[0, own[a]] / n
        s += msg[a]
    if not (s > 0.0):
        return np.nan
    total = math.log(s)
    inv = 1.0 / s
    for a in range(n):
        msg[a] *= inv
    # the per-step scale factors are multiplied up and their log taken only when the product
    # nears the end of the double range (or at the end): one log per ~dozens of steps
    prod = 1.0
    for t in range(1, T):
        for b in range(n):
            new[b] = 0.0
        for a in range(n):
            ma = msg[a]
            for b in range(n):
                new[b] += ma * trans[a, b]
        s = 0.0
        for b in range(n):
            new[b] *= E[t, own[b]]
            s += new[b]
        if not (s > 0.0):
            return np.nan
        prod *= s
        if prod < 1e-280 or prod > 1e280:
            total += math.log(prod)
            prod = 1.0
        inv = 1.0 / s
        for b in range(n):
            msg[b] = new[b] * inv
    total += math.log(prod)
    return total + log_offset


@njit(cache=True, fastmath=FAST)
def exp_scaled_rows(ll, lo, hi, K, E):
    """E[:hi-lo, :K] = exp(ll[lo:hi, :K] - row max) (a row all -inf keeps max 0); returns
    the sum of the row maxima (forward_exp's log_offset)."""
    off = 0.0
    for t in range(lo, hi):
        m = NEG_INF
        for k in range(K):
            if ll[t, k] > m:
                m = ll[t, k]
        if not (m > NEG_INF):
            m = 0.0
        off += m
        for k in range(K):
            E[t - lo, k] = math.exp(ll[t, k] - m)
    return off


@njit(cache=True)
def forward_with_fallback(ll, lo, hi, E, off, eta_i, own, trans, msg, new):
    """forward_exp of the sequence owning steps lo..hi-1 of ll, or forward_logml when it
    underflows. E and off from exp_scaled_rows(ll, lo, hi, ...); the rest as forward_exp."""
    v = forward_exp(E, off, eta_i, own, trans, msg, new)
    if v != v:
        v = forward_logml(ll[lo:hi], eta_i, own)
    return v


# ----------------------------------------------------------------------------- backward sampling
@njit(cache=True, fastmath=FAST)
def backward_sample(E, trans, u, out):
    """Blocked draw of local state indices (T,) into out from per-step likelihoods E (T, n)
    (each row scaled to max 1) and the row-normalised transition matrix trans (n, n):
    normalised backward messages, then forward sampling with the uniforms u (T,)."""
    T = E.shape[0]
    n = E.shape[1]
    beta = np.empty((T, n))
    lik = np.empty(n)
    p = np.empty(n)
    for a in range(n):
        beta[T - 1, a] = 1.0
    for t in range(T - 1, 0, -1):
        for b in range(n):
            lik[b] = E[t, b] * beta[t, b]
        s = 0.0
        for a in range(n):
            acc = 0.0
            for b in range(n):
                acc += trans[a, b] * lik[b]
            beta[t - 1, a] = acc
            s += acc
        if s > 0.0:
            inv = 1.0 / s
            for a in range(n):
                beta[t - 1, a] *= inv
        else:
            for a in range(n):
                beta[t - 1, a] = 1.0
    for a in range(n):
        p[a] = E[0, a] * beta[0, a]
    prev = draw_index(p, n, u[0])
    out[0] = prev
    for t in range(1, T):
        for b in range(n):
            p[b] = trans[prev, b] * E[t, b] * beta[t, b]
        prev = draw_index(p, n, u[t])
        out[t] = prev
