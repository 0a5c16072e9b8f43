"""The collapsed joint log p(F, z, y | hyper) and its terms (numba, ``cache=True``).

eta and theta are integrated out: log p(F) under the two-parameter IBP (library rows
included), log p(z_i | F_i) with the sticky Dirichlet-multinomial transitions, and the MNIW
marginal likelihood of each feature's steps (frozen features: their fixed theta). The chain
keeps the sample with the highest joint; split-merge accepts on the difference of its terms.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.segmenter.bparhmm.gibbs_moves import feature_stats_into
from services.segmenter.bparhmm.linalg_jit import logml_stats


@njit(cache=True)
def ibp_feature_term(m, n_all, c):
    """The per-feature part of log p(F) without log(gamma c): lgamma(m) + lgamma(n_all - m + c)
    - lgamma(n_all + c) for a feature with m of n_all owners."""
    return math.lgamma(m) + math.lgamma(n_all - m + c) - math.lgamma(n_all + c)


@njit(cache=True)
def log_p_features(state, K, hyper):
    """log p(F) of the unordered feature set (live slots 0..K-1 of state.F, plus the library
    pseudo-owners state.lib_counts) under the two-parameter IBP(hyper.gamma, hyper.c) with
    hyper.ibp_rows rows."""
    F = state.F
    lib_counts = state.lib_counts
    n_all = hyper.ibp_rows
    gamma = hyper.gamma
    c = hyper.c
    H = 0.0
    for n in range(int(n_all)):
        H += c / (c + n)
    total = -gamma * H
    log_gc = math.log(gamma * c)
    for k in range(K):
        m = lib_counts[k]
        for i in range(F.shape[0]):
            if F[i, k]:
                m += 1.0
        if m > 0.0:
            total += log_gc + ibp_feature_term(m, n_all, c)
    return total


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


@njit(cache=True)
def collapsed_log_prob(data, prior, state, K, hyper, scratch, have_stats):
    """log p(F, z, y | hyper): eta and theta integrated out, frozen features scored with their
    fixed theta (state.ll column). scratch.Sxx.. (Kc, ...) hold the per-feature statistics of
    state.z when have_stats, else they are recomputed into them."""
    Y = data.Y
    X = data.X
    starts = data.starts
    z = state.z
    F = state.F
    frozen = state.frozen
    ll = state.ll
    alpha = hyper.alpha
    kappa = hyper.kappa
    Sxx = scratch.Sxx
    Syx = scratch.Syx
    Syy = scratch.Syy
    cnt = scratch.count
    D = Y.shape[1]
    P = X.shape[1]
    wP = np.empty((P, P))
    wV = np.empty((P, D))
    wD = np.empty((D, D))
    total = log_p_features(state, K, hyper)
    for i in range(F.shape[0]):
        n = 0
        for k in range(K):
            if F[i, k]:
                n += 1
        total += seq_log_pz(z[starts[i]:starts[i + 1]], n, alpha, kappa)
    if not have_stats:
        feature_stats_into(data, z, K, scratch)
    for k in range(K):
        if frozen[k]:
            for t in range(Y.shape[0]):
                if z[t] == k:
                    total += ll[t, k]
        elif cnt[k] > 0:
            total += logml_stats(Sxx[k], Syx[k], Syy[k], cnt[k], prior.K0, prior.M0K0, prior.M0K0M0,
                                 prior.S0, prior.nu0, prior.logml_const, wP, wV, wD)
    return total
