"""Compiled MCMC moves of one BP-AR-HMM sweep (numba, ``cache=True``).

Every function here runs one move over all sequences in a single compiled call and edits the
sampler's capacity buffers in place (no Python per-step loops, no per-sweep reallocation):

- ``F`` (N, Kc) bool ownership, ``eta`` (N, Kc, Kc) transition weights, ``A`` (Kc, D, P),
  ``Sigma`` (Kc, D, D), ``L_inv`` (Kc, D, D) inverse Cholesky factors, ``logdet`` (Kc,),
  ``frozen`` (Kc,) bool, ``lib_counts`` (Kc,) library pseudo-owners, ``ll`` (T, Kc) per-step
  AR log-likelihoods, ``z`` (T,) feature ids. Only the first ``K`` slots are live; moves that
  add features (birth, split) write slot ``K`` and return the new count, so the caller
  guarantees Kc >= K + (features a call can add).
- ``starts`` (N + 1,) offsets of each sequence's AR steps in the stacked Y (T, D), X (T, P).

Randomness: numba's internal generator, seeded by the sampler from the chain's numpy
Generator before every sweep. Prior arguments (MNIW): M0 (D, P), K0 (P, P) column precision,
M0K0 = M0 K0, M0K0M0 = M0 K0 M0^T, S0 (D, D), nu0, and their Cholesky factors / log-dets.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from services.segmenter.bparhmm.kernels import (
    _add_row,
    _draw,
    forward_logml,
    seq_log_pz,
    sequential_allocation,
)
from services.segmenter.bparhmm.linalg_jit import (
    FAST,
    add_point,
    chol_jitter,
    log_density,
    logml_stats,
    posterior_into,
    range_stats,
    sample_into,
)

NEG_INF = -np.inf
#: Smallest transition weight. Gamma draws with a tiny shape (alpha, kappa near 0, which the
#: vague hyperpriors allow on little data) underflow to exactly 0; a row of zeros cannot be
#: normalised, so every eta draw is floored here (the true value is positive anyway).
ETA_FLOOR = 1e-300
LOG_2PI = math.log(2.0 * math.pi)


# ----------------------------------------------------------------------------- likelihoods
@njit(cache=True, fastmath=FAST)
def refresh_loglik(Y, X, A, L_inv, logdet, ll, k_lo, k_hi, t_lo, t_hi):
    """ll[t, k] = log N(y_t; A_k x_t, Sigma_k) for t in [t_lo, t_hi), k in [k_lo, k_hi).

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


# ----------------------------------------------------------------------------- forward pass
@njit(cache=True, fastmath=FAST)
def forward_exp(E, log_offset, eta, own, trans, msg, new):
    """Scaled forward pass on pre-exponentiated likelihoods E[t, k] = exp(ll[t, k] - m_t).

    ``log_offset`` = sum_t m_t. Returns log p(y | own, eta), or NaN when a step underflows
    for this feature subset (the caller then falls back to the log-domain forward_logml).
    trans (Kc, Kc), msg, new (Kc,) are scratch buffers.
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
def _seq_exp(ll, lo, hi, K, E):
    """E[:hi-lo, :K] = exp(ll[lo:hi, :K] - row max); returns sum of the row maxima."""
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
def _seq_forward(ll, lo, hi, E, off, eta_i, own, trans, msg, new):
    v = forward_exp(E, off, eta_i, own, trans, msg, new)
    if v != v:
        v = forward_logml(ll[lo:hi], eta_i, own)
    return v


@njit(cache=True)
def _owned(F, i, K, out):
    n = 0
    for k in range(K):
        if F[i, k]:
            out[n] = k
            n += 1
    return n


@njit(cache=True)
def _shuffle(a, n):
    for j in range(n - 1, 0, -1):
        r = np.random.randint(0, j + 1)
        tmp = a[j]
        a[j] = a[r]
        a[r] = tmp


@njit(cache=True)
def seq_logliks(ll, starts, eta, F, K, out):
    """out[i] = log p(y_i | F_i, eta_i, theta) with z summed out, for every sequence."""
    N = F.shape[0]
    Kc = eta.shape[1]
    own = np.empty(Kc, np.int64)
    for i in range(N):
        n = _owned(F, i, K, own)
        out[i] = forward_logml(ll[starts[i]:starts[i + 1]], eta[i], own[:n])


# ----------------------------------------------------------------------------- shared features
@njit(cache=True)
def shared_moves(ll, starts, eta, F, K, lib_counts, denom, seq_ll):
    """MH flips of every feature also used elsewhere, per sequence in order (z summed out).

    Prior ratio m / (denom - m) for 0 -> 1 (inverse for 1 -> 0), denom = N_all + c - 1, m the
    owners among the other sequences (library pseudo-owners included). Fills seq_ll (N,)
    with each sequence's final log-likelihood. Returns (accepted, proposed).
    """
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
        off = _seq_exp(ll, lo, hi, K, Ei)
        nc = 0
        for k in range(K):
            mo = m[k] - (1.0 if F[i, k] else 0.0)
            if mo > 0.0:
                cand[nc] = k
                nc += 1
        _shuffle(cand, nc)
        n_own = _owned(F, i, K, own)
        cur = _seq_forward(ll, lo, hi, Ei, off, eta[i], own[:n_own], trans, msg, new)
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
            n_prop = _owned(F, i, K, own)
            prop = _seq_forward(ll, lo, hi, Ei, off, eta[i], own[:n_prop], trans, msg, new)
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
def _gamma_weight(shape):
    """A Gamma(shape, 1) transition weight, floored at ETA_FLOOR."""
    return max(np.random.gamma(shape, 1.0), ETA_FLOOR)


@njit(cache=True)
def _draw_eta_feature(eta, j, k, alpha, kappa):
    """Prior draws of the row and column of feature k in eta[j] (live slots 0..k)."""
    for b in range(k):
        eta[j, k, b] = _gamma_weight(alpha)
        eta[j, b, k] = _gamma_weight(alpha)
    eta[j, k, k] = _gamma_weight(alpha + kappa)


@njit(cache=True)
def _logaddexp(a, b):
    if a == NEG_INF:
        return b
    if b == NEG_INF:
        return a
    m = max(a, b)
    return m + math.log(math.exp(a - m) + math.exp(b - m))


@njit(cache=True)
def unique_moves(Y, X, starts, ll, eta, F, A, Sigma, L_inv, logdet, frozen, lib_counts, lib_index,
                 K, n_all, gamma, c, alpha, kappa, seq_ll, win_lo, win_hi, prior_mix,
                 M0, K0, M0K0, M0K0M0, S0, nu0, LK0, ldK0, LS0, ldS0):
    """Reversible-jump birth/death of unique features, one proposal per sequence.

    Birth: a random window of win_lo..win_hi steps; theta from the mixture prior_mix * prior +
    (1 - prior_mix) * MNIW posterior on the window; eta entries of the new feature from their
    prior. Death: a uniformly chosen unique feature. Acceptance uses the Poisson(lam =
    gamma c / (c + n_all - 1)) prior on the number of unique features, the marginal likelihood
    with z summed out, and the mixture density as Hastings term. seq_ll (N,) holds each
    sequence's current log-likelihood (NaN: compute it). Needs Kc >= K + N.
    Returns (K, births accepted, births proposed, deaths accepted, deaths proposed).
    """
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
        n_own = _owned(F, i, K, own)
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
            refresh_loglik(Y, X, A, L_inv, logdet, ll, slot, slot + 1, lo, hi)
            _draw_eta_feature(eta, i, slot, alpha, kappa)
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
                refresh_loglik(Y, X, A, L_inv, logdet, ll, slot, slot + 1, 0, lo)
                refresh_loglik(Y, X, A, L_inv, logdet, ll, slot, slot + 1, hi, T)
                for j in range(N):
                    if j != i:
                        _draw_eta_feature(eta, j, slot, alpha, kappa)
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


# ----------------------------------------------------------------------------- z
@njit(cache=True, fastmath=FAST)
def _backward_sample_lik(E, trans, u, out):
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
    prev = _draw(p, n, u[0])
    out[0] = prev
    for t in range(1, T):
        for b in range(n):
            p[b] = trans[prev, b] * E[t, b] * beta[t, b]
        prev = _draw(p, n, u[t])
        out[t] = prev


@njit(cache=True)
def z_moves(ll, starts, eta, F, K, z):
    """Blocked draw of every z_i from p(z_i | y_i, F_i, eta_i, theta) (uniform initial state).

    The likelihoods of the owned features are exponentiated once per step (row maximum
    subtracted; a row with every owned feature at -inf counts as uninformative)."""
    N = F.shape[0]
    Kc = eta.shape[1]
    own = np.empty(Kc, np.int64)
    for i in range(N):
        lo = starts[i]
        hi = starts[i + 1]
        n = _owned(F, i, K, own)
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
        _backward_sample_lik(E, trans, u, loc)
        for t in range(T):
            z[lo + t] = own[loc[t]]


# ----------------------------------------------------------------------------- eta
@njit(cache=True)
def eta_moves(z, starts, F, K, eta, alpha, kappa):
    """eta_i | z_i: per owned row pi ~ Dir(counts + alpha + kappa delta), scale ~
    Gamma(n_i alpha + kappa), eta = scale * pi (floored at ETA_FLOOR); entries of unowned
    features are prior draws Gamma(alpha + kappa delta)."""
    N = F.shape[0]
    Kc = eta.shape[1]
    own = np.empty(Kc, np.int64)
    pos = np.full(Kc, -1, np.int64)
    counts = np.zeros((Kc, Kc))
    g = np.empty(Kc)
    for i in range(N):
        for a in range(K):
            for b in range(K):
                eta[i, a, b] = _gamma_weight(alpha + (kappa if a == b else 0.0))
        n = _owned(F, i, K, own)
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
                g[b] = _gamma_weight(counts[a, b] + alpha + (kappa if a == b else 0.0))
                s += g[b]
            scale = np.random.gamma(n * alpha + kappa, 1.0)
            for b in range(n):
                eta[i, own[a], own[b]] = max(scale * g[b] / s, ETA_FLOOR)
        for a in range(n):
            pos[own[a]] = -1


@njit(cache=True)
def eta_log_sums(F, K, eta):
    """Sums of log eta over owned diagonal / off-diagonal entries and their counts."""
    N = F.shape[0]
    Kc = eta.shape[1]
    own = np.empty(Kc, np.int64)
    sd = 0.0
    so = 0.0
    nd = 0
    no = 0
    for i in range(N):
        n = _owned(F, i, K, own)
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
def feature_stats_into(Y, X, z, K, Sxx, Syx, Syy, cnt):
    """Per-feature statistics of the current z into buffers (first K slots overwritten)."""
    for k in range(K):
        Sxx[k] = 0.0
        Syx[k] = 0.0
        Syy[k] = 0.0
        cnt[k] = 0.0
    for t in range(Y.shape[0]):
        _add_row(Sxx, Syx, Syy, z[t], Y, X, t)
        cnt[z[t]] += 1.0


@njit(cache=True)
def theta_moves(Y, X, z, K, frozen, A, Sigma, L_inv, logdet, ll, Sxx, Syx, Syy, cnt,
                K0, M0K0, M0K0M0, S0, nu0):
    """theta_k | z, y from the MNIW posterior for every unfrozen feature, then the per-step
    log-likelihood columns of the resampled features are recomputed."""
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
    feature_stats_into(Y, X, z, K, Sxx, Syx, Syy, cnt)
    for k in range(K):
        if frozen[k]:
            continue
        nu = posterior_into(Sxx[k], Syx[k], Syy[k], cnt[k], K0, M0K0, M0K0M0, S0, nu0, KN, LK, MN, SN)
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
        refresh_loglik(Y, X, A, L_inv, logdet, ll, k, j, 0, Y.shape[0])
        k = j


# ----------------------------------------------------------------------------- log p(F)
@njit(cache=True)
def _lpf_term(m, n_all, c):
    return math.lgamma(m) + math.lgamma(n_all - m + c) - math.lgamma(n_all + c)


@njit(cache=True)
def log_p_features(F, K, lib_counts, n_all, gamma, c):
    """log p(F) of the unordered feature set under the two-parameter IBP (library rows included)."""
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
            total += log_gc + _lpf_term(m, n_all, c)
    return total


# ----------------------------------------------------------------------------- split-merge
@njit(cache=True, fastmath=FAST)
def anchor_similarity(t1, emb, bandwidth2, w, u):
    """Data-only similarity of every step to t1: w[t] = exp(-|emb_t - emb_t1|^2 / bandwidth2)
    and the dissimilarity u[t] = 1 - w[t], both floored at 1e-12 (T,)."""
    T = emb.shape[0]
    E = emb.shape[1]
    for t in range(T):
        s = 0.0
        for e in range(E):
            d = emb[t, e] - emb[t1, e]
            s += d * d
        v = math.exp(-s / bandwidth2)
        w[t] = v + 1e-12
        u[t] = (1.0 - v) + 1e-12


@njit(cache=True)
def _anchor_families(t1, z, w, u):
    """Sums of w over steps in another feature than t1's (merge partners) and of u over the
    other steps of t1's feature (split partners), with their counts."""
    k = z[t1]
    WM = 0.0
    US = 0.0
    nM = 0
    nS = 0
    for t in range(z.shape[0]):
        if t == t1:
            continue
        if z[t] == k:
            US += u[t]
            nS += 1
        else:
            WM += w[t]
            nM += 1
    return WM, US, nM, nS


@njit(cache=True)
def _merge_share(nM, nS):
    if nM > 0 and nS > 0:
        return 0.5
    return 1.0 if nM > 0 else 0.0


@njit(cache=True)
def anchor_log_q(t2, t1, z, w, u, uniform_mix):
    """log q(t2 | t1, z) of the state-aware partner proposal (see draw_anchor_partner)."""
    T = z.shape[0]
    WM, US, nM, nS = _anchor_families(t1, z, w, u)
    rho = _merge_share(nM, nS)
    if z[t2] != z[t1]:
        fam = rho * w[t2] / WM
    else:
        fam = (1.0 - rho) * u[t2] / US
    return math.log(uniform_mix / (T - 1) + (1.0 - uniform_mix) * fam)


@njit(cache=True)
def draw_anchor_partner(t1, z, w, u, uniform_mix):
    """Second anchor given t1 (Hughes et al. 2012, data-driven): with prob uniform_mix
    uniform over the other steps; else, with prob 1/2 each (when both exist), a merge partner
    in another feature drawn proportionally to its data similarity w to t1, or a split partner
    in t1's own feature drawn proportionally to its dissimilarity u. The probability depends
    on z, so anchor_log_q enters the acceptance ratio, evaluated in both states."""
    T = z.shape[0]
    if np.random.random() < uniform_mix:
        t2 = np.random.randint(0, T - 1)
        return t2 + 1 if t2 >= t1 else t2
    WM, US, nM, nS = _anchor_families(t1, z, w, u)
    rho = _merge_share(nM, nS)
    merge = np.random.random() < rho
    k = z[t1]
    target = np.random.random() * (WM if merge else US)
    acc = 0.0
    last = -1
    for t in range(T):
        if t == t1:
            continue
        if (z[t] != k) == merge:
            acc += w[t] if merge else u[t]
            last = t
            if target < acc:
                return t
    return last


@njit(cache=True)
def split_merge_moves(Y, X, starts, is_first, seq_of, z, F, K, frozen, lib_counts, lib_index,
                      A, Sigma, L_inv, logdet, ll, eta, n_all, alpha, kappa, gamma, c, tries,
                      data_anchors, emb, bandwidth2, uniform_mix,
                      K0, M0K0, M0K0M0, S0, nu0, const0, K0inv, M0, S0inv, logdetS0, lgd):
    """Split-merge with sequential allocation (Hughes et al. 2012), ``tries`` proposals.

    Anchors: t1 uniform; t2 from draw_anchor_partner when data_anchors (its proposal
    probability, which depends on z, enters the ratio for both directions), else uniform
    (cancels). Equal features -> split proposal by
    sequential allocation of the feature's steps (sequences in random order, steps in time
    order, exact MNIW predictives); different -> merge, scored with the reverse split's
    allocation probability. Accepted on the collapsed log p(F, z, y) (eta, theta integrated
    out). Frozen features are never split or merged. lgd = kernels.predictive_table(nu0, D, T).
    Needs Kc >= K + tries.
    Returns (K, splits accepted, splits proposed, merges accepted, merges proposed).
    """
    N = F.shape[0]
    T = Y.shape[0]
    D = Y.shape[1]
    P = X.shape[1]
    wP = np.empty((P, P))
    wV = np.empty((P, D))
    wD = np.empty((D, D))
    w = np.ones(T)
    uw = np.ones(T)
    order = np.empty(N, np.int64)
    others = np.empty(N, np.int64)
    opt_mask = np.ones((N, 3), np.bool_)
    forced_opt = np.zeros(N, np.int64)
    in_set = np.zeros(T, np.bool_)
    alloc = np.full(T, -1, np.int8)
    z_new = np.empty(T, np.int64)
    steps = np.empty(T, np.int64)
    ptr = np.empty(N + 1, np.int64)
    own_old = np.empty(N, np.int64)
    own_new = np.empty(N, np.int64)
    S1xx = np.empty((P, P))
    S1yx = np.empty((D, P))
    S1yy = np.empty((D, D))
    S2xx = np.empty((P, P))
    S2yx = np.empty((D, P))
    S2yy = np.empty((D, D))
    log_gc = math.log(gamma * c)
    s_acc = s_prop = m_acc = m_prop = 0
    if T < 2:
        tries = 0  # a move needs two anchor steps
    for _ in range(tries):
        t1 = np.random.randint(0, T)
        if data_anchors:
            anchor_similarity(t1, emb, bandwidth2, w, uw)
            t2 = draw_anchor_partner(t1, z, w, uw, uniform_mix)
            if t2 < 0:
                continue
        else:
            t2 = np.random.randint(0, T - 1)
            if t2 >= t1:
                t2 += 1
        k1 = z[t1]
        k2 = z[t2]
        if frozen[k1] or frozen[k2] or (k1 == k2 and K >= eta.shape[1]):
            continue  # (the capacity guard never fires when the caller sized the buffers)
        i1 = seq_of[t1]
        i2 = seq_of[t2]
        split = k1 == k2
        n_ord = 1
        order[0] = i1
        if i2 != i1:
            order[1] = i2
            n_ord = 2
        n_oth = 0
        for i in range(N):
            if (F[i, k1] or F[i, k2]) and i != i1 and i != i2:
                others[n_oth] = i
                n_oth += 1
        _shuffle(others, n_oth)
        for r in range(n_oth):
            order[n_ord] = others[r]
            n_ord += 1
        for r in range(n_ord):
            i = order[r]
            opt_mask[r, 0] = i != i2
            opt_mask[r, 1] = i != i1
            opt_mask[r, 2] = True
            cnt_own = 0
            for k in range(K):
                if F[i, k]:
                    cnt_own += 1
            own_old[r] = cnt_own
        m1 = 0.0
        m2 = 0.0
        for i in range(N):
            if F[i, k1]:
                m1 += 1.0
            if F[i, k2]:
                m2 += 1.0
        for t in range(T):
            in_set[t] = z[t] == k1 or z[t] == k2
            z_new[t] = z[t]
        log_u = 0.0
        bound = 0.0
        if not split:
            # the merged state is deterministic: score it first and skip the reverse
            # allocation when even q_rev = 1 could not make the move acceptable (exact)
            range_stats(Y, X, 0, 0, S1xx, S1yx, S1yy)
            range_stats(Y, X, 0, 0, S2xx, S2yx, S2yy)
            n1 = 0.0
            n2 = 0.0
            for t in range(T):
                if z[t] == k1:
                    add_point(S1xx, S1yx, S1yy, Y[t], X[t], 1.0)
                    n1 += 1.0
                elif z[t] == k2:
                    add_point(S2xx, S2yx, S2yy, Y[t], X[t], 1.0)
                    n2 += 1.0
                    z_new[t] = k1
            l1 = logml_stats(S1xx, S1yx, S1yy, n1, K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD)
            l2 = logml_stats(S2xx, S2yx, S2yy, n2, K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD)
            S1xx += S2xx
            S1yx += S2yx
            S1yy += S2yy
            l12 = logml_stats(S1xx, S1yx, S1yy, n1 + n2, K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD)
            delta = _lpf_term(float(n_ord), n_all, c) - _lpf_term(m1, n_all, c) - _lpf_term(m2, n_all, c) - log_gc
            for r in range(n_ord):
                i = order[r]
                own_new[r] = own_old[r] + (0 if F[i, k1] else 1) - (1 if F[i, k2] else 0)
                lo = starts[i]
                hi = starts[i + 1]
                delta += seq_log_pz(z_new[lo:hi], own_new[r], alpha, kappa)
                delta -= seq_log_pz(z[lo:hi], own_old[r], alpha, kappa)
            bound = l12 - l1 - l2 + delta
            if data_anchors:
                bound += anchor_log_q(t2, t1, z_new, w, uw, uniform_mix) - anchor_log_q(t2, t1, z, w, uw, uniform_mix)
            log_u = math.log(np.random.random())
            m_prop += 1
            if log_u >= bound:
                continue
        # steps of the feature(s), grouped by sequence in visiting order, anchors excluded
        n_steps = 0
        ptr[0] = 0
        for r in range(n_ord):
            i = order[r]
            for t in range(starts[i], starts[i + 1]):
                if in_set[t] and t != t1 and t != t2:
                    steps[n_steps] = t
                    n_steps += 1
            ptr[r + 1] = n_steps
        for t in range(T):
            alloc[t] = -1
        if not split:
            for t in range(T):
                if in_set[t]:
                    alloc[t] = 1 if z[t] == k2 else 0
            for r in range(n_ord):
                i = order[r]
                fa = F[i, k1]
                fb = F[i, k2]
                forced_opt[r] = 2 if (fa and fb) else (0 if fa else 1)
        alloc[t1] = 0
        alloc[t2] = 1
        u = np.empty(n_ord + n_steps)
        for q in range(n_ord + n_steps):
            u[q] = np.random.random()
        logq, options, lml_a, lml_b, lml_ab = sequential_allocation(
            Y, X, steps[:n_steps], ptr[: n_ord + 1], opt_mask[:n_ord], in_set, is_first,
            alloc, not split, forced_opt[:n_ord], t1, t2, alpha, kappa, u,
            K0, M0K0, M0K0M0, S0, nu0, const0, K0inv, M0, S0inv, logdetS0, lgd)
        if split:
            s_prop += 1
            knew = K
            ma = 0.0
            mb = 0.0
            for r in range(n_ord):
                o = options[r]
                if o == 0 or o == 2:
                    ma += 1.0
                if o == 1 or o == 2:
                    mb += 1.0
            delta = _lpf_term(ma, n_all, c) + _lpf_term(mb, n_all, c) + log_gc - _lpf_term(m1, n_all, c)
            for t in range(T):
                if in_set[t] and alloc[t] == 1:
                    z_new[t] = knew
            for r in range(n_ord):
                i = order[r]
                o = options[r]
                own_new[r] = own_old[r] - (0 if (o == 0 or o == 2) else 1) + (1 if (o == 1 or o == 2) else 0)
                lo = starts[i]
                hi = starts[i + 1]
                delta += seq_log_pz(z_new[lo:hi], own_new[r], alpha, kappa)
                delta -= seq_log_pz(z[lo:hi], own_old[r], alpha, kappa)
            log_r = lml_a + lml_b - lml_ab - logq + delta
            if data_anchors:
                log_r += anchor_log_q(t2, t1, z_new, w, uw, uniform_mix) - anchor_log_q(t2, t1, z, w, uw, uniform_mix)
            if math.log(np.random.random()) < log_r:
                s_acc += 1
                for r in range(n_ord):
                    i = order[r]
                    o = options[r]
                    F[i, k1] = o == 0 or o == 2
                    F[i, knew] = o == 1 or o == 2
                for t in range(T):
                    z[t] = z_new[t]
                # theta/eta of the new feature are redrawn by the eta and theta moves that follow
                A[knew] = A[k1]
                Sigma[knew] = Sigma[k1]
                L_inv[knew] = L_inv[k1]
                logdet[knew] = logdet[k1]
                frozen[knew] = False
                lib_counts[knew] = 0.0
                lib_index[knew] = -1
                for t in range(T):
                    ll[t, knew] = ll[t, k1]
                for j in range(N):
                    _draw_eta_feature(eta, j, knew, alpha, kappa)
                K += 1
        else:
            if log_u < bound + logq:
                m_acc += 1
                for r in range(n_ord):
                    i = order[r]
                    F[i, k1] = True
                    F[i, k2] = False
                for t in range(T):
                    z[t] = z_new[t]
    return K, s_acc, s_prop, m_acc, m_prop


# ----------------------------------------------------------------------------- joint
@njit(cache=True)
def collapsed_log_prob(Y, X, starts, z, F, K, frozen, lib_counts, ll, n_all, alpha, kappa, gamma, c,
                       Sxx, Syx, Syy, cnt, have_stats, K0, M0K0, M0K0M0, S0, nu0, const0):
    """log p(F, z, y | hyper): eta and theta integrated out, frozen features scored with their
    fixed theta (ll column). Sxx.. (Kc, ...) hold the per-feature statistics of z when
    have_stats, else they are recomputed into them."""
    D = Y.shape[1]
    P = X.shape[1]
    wP = np.empty((P, P))
    wV = np.empty((P, D))
    wD = np.empty((D, D))
    total = log_p_features(F, K, lib_counts, n_all, gamma, c)
    for i in range(F.shape[0]):
        n = 0
        for k in range(K):
            if F[i, k]:
                n += 1
        total += seq_log_pz(z[starts[i]:starts[i + 1]], n, alpha, kappa)
    if not have_stats:
        feature_stats_into(Y, X, z, K, Sxx, Syx, Syy, cnt)
    for k in range(K):
        if frozen[k]:
            for t in range(Y.shape[0]):
                if z[t] == k:
                    total += ll[t, k]
        elif cnt[k] > 0:
            total += logml_stats(Sxx[k], Syx[k], Syy[k], cnt[k], K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD)
    return total
