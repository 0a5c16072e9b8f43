"""Compiled moves of the feature ownership F (numba, ``cache=True``): MH flips of shared
features and reversible-jump birth/death of unique ones, both with z summed out by a forward
pass (docs/algorithms.md section 3, sweep steps 1 and 2).

Each move runs over all sequences in one compiled call and edits ``state``
(bundles.ChainBuffers, live slots 0..K-1) in place; a birth writes slot K, so the caller
guarantees Kc >= K + N. Randomness: numba's internal generator, seeded by the sampler before
every sweep.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.segmenter.bparhmm.gibbs_moves import draw_eta_feature
from services.segmenter.bparhmm.hmm import (
    NEG_INF,
    exp_scaled_rows,
    forward_logml,
    forward_with_fallback,
    owned_features,
    refresh_loglik,
)
from services.segmenter.bparhmm.linalg_jit import (
    chol_jitter,
    log_density,
    posterior_into,
    range_stats,
    sample_into,
    shuffle_prefix,
)


# ----------------------------------------------------------------------------- shared features
@njit(cache=True)
def shared_moves(data, state, K, hyper, scratch):
    """MH flips of every feature also used elsewhere, per sequence in order (z summed out).

    Prior ratio m / (denom - m) for 0 -> 1 (inverse for 1 -> 0), denom = ibp_rows + c - 1,
    m the owners among the other sequences (library pseudo-owners included). Edits state.F;
    fills scratch.seq_loglik (N,) with each sequence's final log-likelihood.
    Returns (accepted, proposed).
    """
    ll = state.ll
    starts = data.starts
    eta = state.eta
    F = state.F
    lib_counts = state.lib_counts
    denom = hyper.ibp_rows + hyper.c - 1.0
    seq_ll = scratch.seq_loglik
    N = F.shape[0]
    Kc = eta.shape[1]
    T_max = 0
    for i in range(N):
        T_max = max(T_max, starts[i + 1] - starts[i])
    E = np.empty((T_max, K))
    m = np.zeros(K)
    for k in range(K):
        m[k] = lib_counts[k]
        for i in range(N):
            if F[i, k]:
                m[k] += 1.0
    cand = np.empty(K, np.int64)
    own = np.empty(Kc, np.int64)
    trans = np.empty((Kc, Kc))
    msg = np.empty(Kc)
    new = np.empty(Kc)
    accepted = 0
    proposed = 0
    for i in range(N):
        lo = starts[i]
        hi = starts[i + 1]
        Ei = E[: hi - lo]
        off = exp_scaled_rows(ll, lo, hi, K, Ei)
        nc = 0
        for k in range(K):
            mo = m[k] - (1.0 if F[i, k] else 0.0)
            if mo > 0.0:
                cand[nc] = k
                nc += 1
        shuffle_prefix(cand, nc)
        n_own = owned_features(F, i, K, own)
        cur = forward_with_fallback(ll, lo, hi, Ei, off, eta[i], own[:n_own], trans, msg, new)
        for j in range(nc):
            k = cand[j]
            log_u = math.log(np.random.random())
            mo = m[k] - (1.0 if F[i, k] else 0.0)
            if F[i, k]:
                if n_own <= 1:
                    continue
                log_prior = math.log(denom - mo) - math.log(mo)
            else:
                log_prior = math.log(mo) - math.log(denom - mo)
            F[i, k] = not F[i, k]
            n_prop = owned_features(F, i, K, own)
            prop = forward_with_fallback(ll, lo, hi, Ei, off, eta[i], own[:n_prop], trans, msg, new)
            proposed += 1
            if log_u < prop - cur + log_prior:
                cur = prop
                n_own = n_prop
                m[k] += 1.0 if F[i, k] else -1.0
                accepted += 1
            else:
                F[i, k] = not F[i, k]
        seq_ll[i] = cur
    return accepted, proposed


# ----------------------------------------------------------------------------- unique features
@njit(cache=True)
def _logaddexp(a, b):
    if a == NEG_INF:
        return b
    if b == NEG_INF:
        return a
    m = max(a, b)
    return m + math.log(math.exp(a - m) + math.exp(b - m))


@njit(cache=True)
def unique_moves(data, prior, state, K, hyper, scratch, settings):
    """Reversible-jump birth/death of unique features, one proposal per sequence.

    Birth: a random window of settings.window_min_steps..window_max_steps steps; theta from
    the mixture prior_mix * prior + (1 - prior_mix) * MNIW posterior on the window; eta
    entries of the new feature from their prior. Death: a uniformly chosen unique feature.
    Acceptance uses the Poisson(lam = gamma c / (c + ibp_rows - 1)) prior on the number of
    unique features, the marginal likelihood with z summed out, and the mixture density as
    Hastings term. scratch.seq_loglik (N,) holds each sequence's current log-likelihood
    (NaN: compute it) and is kept up to date. Needs Kc >= K + N.
    Returns (K, births accepted, births proposed, deaths accepted, deaths proposed).
    """
    Y = data.Y
    X = data.X
    starts = data.starts
    ll = state.ll
    eta = state.eta
    F = state.F
    A = state.A
    Sigma = state.Sigma
    L_inv = state.L_inv
    logdet = state.logdet_sigma
    frozen = state.frozen
    lib_counts = state.lib_counts
    lib_index = state.lib_index
    n_all = hyper.ibp_rows
    gamma = hyper.gamma
    c = hyper.c
    alpha = hyper.alpha
    kappa = hyper.kappa
    seq_ll = scratch.seq_loglik
    win_lo = settings.window_min_steps
    win_hi = settings.window_max_steps
    prior_mix = settings.prior_mix
    M0 = prior.M0
    K0 = prior.K0
    M0K0 = prior.M0K0
    M0K0M0 = prior.M0K0M0
    S0 = prior.S0
    nu0 = prior.nu0
    LK0 = prior.chol_K0
    ldK0 = prior.logdet_K0
    LS0 = prior.chol_S0
    ldS0 = prior.logdet_S0
    N = F.shape[0]
    Kc = eta.shape[1]
    D = Y.shape[1]
    P = X.shape[1]
    T = Y.shape[0]
    Sxx = np.empty((P, P))
    Syx = np.empty((D, P))
    Syy = np.empty((D, D))
    KN = np.empty((P, P))
    LK = np.empty((P, P))
    MN = np.empty((D, P))
    SN = np.empty((D, D))
    LS = np.empty((D, D))
    wB = np.empty((D, D))
    wBi = np.empty((D, D))
    wC = np.empty((D, D))
    wLS = np.empty((D, D))
    own = np.empty(Kc, np.int64)
    uniq = np.empty(Kc, np.int64)
    m = np.zeros(Kc)
    lam = gamma * c / (c + n_all - 1.0)
    log_lam = math.log(lam)
    b_acc = b_prop = d_acc = d_prop = 0
    for i in range(N):
        lo = starts[i]
        hi = starts[i + 1]
        n = hi - lo
        for k in range(K):
            m[k] = lib_counts[k]
            for j in range(N):
                if F[j, k]:
                    m[k] += 1.0
        n_u = 0
        for k in range(K):
            if F[i, k] and m[k] == 1.0 and not frozen[k] and lib_counts[k] == 0.0:
                uniq[n_u] = k
                n_u += 1
        n_own = owned_features(F, i, K, own)
        cur = seq_ll[i]
        if cur != cur:
            cur = forward_logml(ll[lo:hi], eta[i], own[:n_own])
        birth = np.random.random() < 0.5
        length = min(n, np.random.randint(win_lo, win_hi + 1))
        w0 = lo + np.random.randint(0, n - length + 1)
        range_stats(Y, X, w0, w0 + length, Sxx, Syx, Syy)
        nuw = posterior_into(Sxx, Syx, Syy, float(length), K0, M0K0, M0K0M0, S0, nu0, KN, LK, MN, SN)
        ldS = chol_jitter(SN, LS)
        ldK = 0.0
        for p in range(P):
            ldK += 2.0 * math.log(LK[p, p])
        if birth and K < Kc:
            slot = K
            if np.random.random() < prior_mix:
                logdet[slot] = sample_into(M0, LK0, S0, nu0, A[slot], Sigma[slot], L_inv[slot], wLS, wB, wBi, wC)
            else:
                logdet[slot] = sample_into(MN, LK, SN, nuw, A[slot], Sigma[slot], L_inv[slot], wLS, wB, wBi, wC)
            lp0 = log_density(M0, LK0, ldK0, LS0, ldS0, nu0, A[slot], L_inv[slot], logdet[slot])
            lpw = log_density(MN, LK, ldK, LS, ldS, nuw, A[slot], L_inv[slot], logdet[slot])
            lq0 = math.log(prior_mix) + lp0 if prior_mix > 0.0 else NEG_INF
            lqw = math.log(1.0 - prior_mix) + lpw if prior_mix < 1.0 else NEG_INF
            log_q = _logaddexp(lq0, lqw)
            refresh_loglik(Y, X, A, L_inv, logdet, ll, k_lo=slot, k_hi=slot + 1, t_lo=lo, t_hi=hi)
            draw_eta_feature(eta, i, slot, alpha, kappa)
            own[n_own] = slot
            new = forward_logml(ll[lo:hi], eta[i], own[: n_own + 1])
            log_r = new - cur + log_lam - math.log(n_u + 1.0) + lp0 - log_q
            b_prop += 1
            if math.log(np.random.random()) < log_r:
                b_acc += 1
                F[i, slot] = True
                frozen[slot] = False
                lib_counts[slot] = 0.0
                lib_index[slot] = -1
                refresh_loglik(Y, X, A, L_inv, logdet, ll, k_lo=slot, k_hi=slot + 1, t_lo=0, t_hi=lo)
                refresh_loglik(Y, X, A, L_inv, logdet, ll, k_lo=slot, k_hi=slot + 1, t_lo=hi, t_hi=T)
                for j in range(N):
                    if j != i:
                        draw_eta_feature(eta, j, slot, alpha, kappa)
                K += 1
                seq_ll[i] = new
        elif not birth:
            if n_u == 0 or n_own <= 1:
                continue
            k = uniq[np.random.randint(0, n_u)]
            lp0 = log_density(M0, LK0, ldK0, LS0, ldS0, nu0, A[k], L_inv[k], logdet[k])
            lpw = log_density(MN, LK, ldK, LS, ldS, nuw, A[k], L_inv[k], logdet[k])
            lq0 = math.log(prior_mix) + lp0 if prior_mix > 0.0 else NEG_INF
            lqw = math.log(1.0 - prior_mix) + lpw if prior_mix < 1.0 else NEG_INF
            log_q = _logaddexp(lq0, lqw)
            r = 0
            for a in range(n_own):
                if own[a] != k:
                    own[r] = own[a]
                    r += 1
            new = forward_logml(ll[lo:hi], eta[i], own[:r])
            log_r = new - cur - log_lam + math.log(float(n_u)) - lp0 + log_q
            d_prop += 1
            if math.log(np.random.random()) < log_r:
                d_acc += 1
                F[i, k] = False
                seq_ll[i] = new
    return K, b_acc, b_prop, d_acc, d_prop
