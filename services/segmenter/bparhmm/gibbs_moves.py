"""Compiled Gibbs moves of one sweep (numba, ``cache=True``): z, eta and theta from their
exact conditionals, plus the eta sums the alpha/kappa MH (in sampler.py) needs and the
prior draws of a new feature's transition weights (birth and split use them).

Each move runs over all sequences in one compiled call and edits ``state``
(bundles.ChainBuffers, live slots 0..K-1) in place. Randomness: numba's internal generator,
seeded by the sampler before every sweep.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.segmenter.bparhmm.hmm import NEG_INF, backward_sample, owned_features, refresh_loglik
from services.segmenter.bparhmm.linalg_jit import FAST, add_step_to_slot, posterior_into, sample_into

#: Smallest transition weight. Gamma draws with a tiny shape (alpha, kappa near 0, which the
#: vague hyperpriors allow on little data) underflow to exactly 0; a row of zeros cannot be
#: normalised, so every eta draw is floored here (the true value is positive anyway).
ETA_FLOOR = 1e-300


# ----------------------------------------------------------------------------- z
@njit(cache=True)
def z_moves(data, state, K):
    """Blocked draw of every z_i from p(z_i | y_i, F_i, eta_i, theta) (uniform initial state)
    into state.z.

    The likelihoods of the owned features are exponentiated once per step (row maximum
    subtracted; a row with every owned feature at -inf counts as uninformative)."""
    ll = state.ll
    eta = state.eta
    F = state.F
    z = state.z
    starts = data.starts
    N = F.shape[0]
    Kc = eta.shape[1]
    own = np.empty(Kc, np.int64)
    for i in range(N):
        lo = starts[i]
        hi = starts[i + 1]
        n = owned_features(F, i, K, own)
        T = hi - lo
        u = np.empty(T)
        for t in range(T):
            u[t] = np.random.random()
        E = np.empty((T, n))
        for t in range(T):
            m = NEG_INF
            for a in range(n):
                v = ll[lo + t, own[a]]
                if v > m:
                    m = v
            for a in range(n):
                E[t, a] = math.exp(ll[lo + t, own[a]] - m) if m > NEG_INF else 1.0
        trans = np.empty((n, n))
        for a in range(n):
            s = 0.0
            for b in range(n):
                s += eta[i, own[a], own[b]]
            for b in range(n):
                trans[a, b] = eta[i, own[a], own[b]] / s
        loc = np.empty(T, np.int64)
        backward_sample(E, trans, u, loc)
        for t in range(T):
            z[lo + t] = own[loc[t]]


# ----------------------------------------------------------------------------- eta
@njit(cache=True)
def gamma_weight(shape):
    """A Gamma(shape, 1) transition weight, floored at ETA_FLOOR."""
    return max(np.random.gamma(shape, 1.0), ETA_FLOOR)


@njit(cache=True)
def draw_eta_feature(eta, j, k, alpha, kappa):
    """Prior draws of the row and column of feature k in eta[j] (eta (N, Kc, Kc), live slots
    0..k)."""
    for b in range(k):
        eta[j, k, b] = gamma_weight(alpha)
        eta[j, b, k] = gamma_weight(alpha)
    eta[j, k, k] = gamma_weight(alpha + kappa)


@njit(cache=True)
def eta_moves(data, state, K, hyper):
    """eta_i | z_i into state.eta: per owned row pi ~ Dir(counts + alpha + kappa delta),
    scale ~ Gamma(n_i alpha + kappa), eta = scale * pi (floored at ETA_FLOOR); entries of
    unowned features are prior draws Gamma(alpha + kappa delta)."""
    z = state.z
    starts = data.starts
    F = state.F
    eta = state.eta
    alpha = hyper.alpha
    kappa = hyper.kappa
    N = F.shape[0]
    Kc = eta.shape[1]
    own = np.empty(Kc, np.int64)
    pos = np.full(Kc, -1, np.int64)
    counts = np.zeros((Kc, Kc))
    g = np.empty(Kc)
    for i in range(N):
        for a in range(K):
            for b in range(K):
                eta[i, a, b] = gamma_weight(alpha + (kappa if a == b else 0.0))
        n = owned_features(F, i, K, own)
        for a in range(n):
            pos[own[a]] = a
        for a in range(n):
            for b in range(n):
                counts[a, b] = 0.0
        lo = starts[i]
        hi = starts[i + 1]
        for t in range(lo + 1, hi):
            pa = pos[z[t - 1]]
            pb = pos[z[t]]
            if pa >= 0 and pb >= 0:
                counts[pa, pb] += 1.0
        for a in range(n):
            s = 0.0
            for b in range(n):
                g[b] = gamma_weight(counts[a, b] + alpha + (kappa if a == b else 0.0))
                s += g[b]
            scale = np.random.gamma(n * alpha + kappa, 1.0)
            for b in range(n):
                eta[i, own[a], own[b]] = max(scale * g[b] / s, ETA_FLOOR)
        for a in range(n):
            pos[own[a]] = -1


@njit(cache=True)
def eta_log_sums(state, K):
    """Sums of log eta over the owned diagonal / off-diagonal entries of every sequence and
    their counts: (sum diagonal, n diagonal, sum off-diagonal, n off-diagonal)."""
    F = state.F
    eta = state.eta
    N = F.shape[0]
    Kc = eta.shape[1]
    own = np.empty(Kc, np.int64)
    sd = 0.0
    so = 0.0
    nd = 0
    no = 0
    for i in range(N):
        n = owned_features(F, i, K, own)
        for a in range(n):
            for b in range(n):
                v = math.log(eta[i, own[a], own[b]])
                if a == b:
                    sd += v
                else:
                    so += v
        nd += n
        no += n * (n - 1)
    return sd, nd, so, no


# ----------------------------------------------------------------------------- theta
@njit(cache=True, fastmath=FAST)
def feature_stats_into(data, z, K, scratch):
    """Per-feature statistics of the labels z (T,) into scratch.Sxx, Syx, Syy, count (first
    K slots overwritten)."""
    Y = data.Y
    X = data.X
    Sxx = scratch.Sxx
    Syx = scratch.Syx
    Syy = scratch.Syy
    cnt = scratch.count
    for k in range(K):
        Sxx[k] = 0.0
        Syx[k] = 0.0
        Syy[k] = 0.0
        cnt[k] = 0.0
    for t in range(Y.shape[0]):
        add_step_to_slot(Sxx, Syx, Syy, z[t], Y, X, t)
        cnt[z[t]] += 1.0


@njit(cache=True)
def theta_moves(data, prior, state, K, scratch):
    """theta_k | z, y from the MNIW posterior for every unfrozen feature (state.A, Sigma,
    L_inv, logdet_sigma), then the columns of state.ll of the resampled features are
    recomputed. Leaves the statistics of the current z in scratch."""
    Y = data.Y
    X = data.X
    z = state.z
    frozen = state.frozen
    A = state.A
    Sigma = state.Sigma
    L_inv = state.L_inv
    logdet = state.logdet_sigma
    ll = state.ll
    Sxx = scratch.Sxx
    Syx = scratch.Syx
    Syy = scratch.Syy
    cnt = scratch.count
    D = Y.shape[1]
    P = X.shape[1]
    KN = np.empty((P, P))
    LK = np.empty((P, P))
    MN = np.empty((D, P))
    SN = np.empty((D, D))
    wB = np.empty((D, D))
    wBi = np.empty((D, D))
    wC = np.empty((D, D))
    wLS = np.empty((D, D))
    feature_stats_into(data, z, K, scratch)
    for k in range(K):
        if frozen[k]:
            continue
        nu = posterior_into(Sxx[k], Syx[k], Syy[k], cnt[k], prior.K0, prior.M0K0, prior.M0K0M0,
                            prior.S0, prior.nu0, KN, LK, MN, SN)
        logdet[k] = sample_into(MN, LK, SN, nu, A[k], Sigma[k], L_inv[k], wLS, wB, wBi, wC)
    # contiguous runs of unfrozen features share one vectorised pass
    k = 0
    while k < K:
        if frozen[k]:
            k += 1
            continue
        j = k
        while j < K and not frozen[j]:
            j += 1
        refresh_loglik(Y, X, A, L_inv, logdet, ll, k_lo=k, k_hi=j, t_lo=0, t_hi=Y.shape[0])
        k = j
