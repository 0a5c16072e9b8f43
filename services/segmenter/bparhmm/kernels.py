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

LOG_2PI = math.log(2.0 * math.pi)
LOG_PI = math.log(math.pi)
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


@njit(cache=True)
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


@njit(cache=True)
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


@njit(cache=True)
def shared_feature_flips(ll, eta, own_mask, m_other, denom, candidates, log_u, current):
    """MH flips of the shared features of one sequence (z summed out), in place on own_mask.

    own_mask (K,) bool, m_other (K,) owners among the other sequences (library pseudo-counts
    included), denom = N + c - 1, candidates: feature ids in visiting order, log_u: one
    log-uniform per candidate, current: log p(y | own_mask) at entry. Returns the final
    log-likelihood and the number of accepted flips.
    """
    K = own_mask.shape[0]
    accepted = 0
    for j in range(candidates.shape[0]):
        k = candidates[j]
        m = m_other[k]
        if m <= 0.0:
            continue
        n_own = 0
        for q in range(K):
            if own_mask[q]:
                n_own += 1
        if own_mask[k]:
            if n_own <= 1:
                continue
            own = np.empty(n_own - 1, np.int64)
            log_prior = math.log(denom - m) - math.log(m)
        else:
            own = np.empty(n_own + 1, np.int64)
            log_prior = math.log(m) - math.log(denom - m)
        i = 0
        for q in range(K):
            if (own_mask[q] and q != k) or (q == k and not own_mask[k]):
                own[i] = q
                i += 1
        proposed = forward_logml(ll, eta, own)
        if log_u[j] < proposed - current + log_prior:
            own_mask[k] = not own_mask[k]
            current = proposed
            accepted += 1
    return current, accepted


# ----------------------------------------------------------------------------- MNIW (compiled)
@njit(cache=True)
def _chol_logdet(a, n):
    """In-place lower Cholesky of a[:n, :n]; returns log|a| or -inf if not positive definite."""
    logdet = 0.0
    for j in range(n):
        s = a[j, j]
        for q in range(j):
            s -= a[j, q] * a[j, q]
        if not (s > 0.0):
            return NEG_INF
        d = math.sqrt(s)
        a[j, j] = d
        logdet += 2.0 * math.log(d)
        for i in range(j + 1, n):
            s = a[i, j]
            for q in range(j):
                s -= a[i, q] * a[j, q]
            a[i, j] = s / d
    return logdet


@njit(cache=True)
def lmvgamma(x, D):
    """log multivariate gamma Gamma_D(x)."""
    s = 0.25 * D * (D - 1) * LOG_PI
    for j in range(D):
        s += math.lgamma(x - 0.5 * j)
    return s


@njit(cache=True)
def logml(Sxx, Syx, Syy, n, K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD):
    """Compiled MNIW log marginal likelihood from statistics (same as mniw.log_marginal).

    const0 = D/2 log|K0| + nu0/2 log|S0| - log Gamma_D(nu0/2); wP (P, P), wV (P, D), wD (D, D)
    are scratch buffers.
    """
    D = S0.shape[0]
    P = K0.shape[0]
    for i in range(P):
        for j in range(P):
            wP[i, j] = K0[i, j] + Sxx[i, j]
    ldk = _chol_logdet(wP, P)
    if not (ldk > NEG_INF):
        return NEG_INF
    # wV = L^-1 B^T with B = Syx + M0K0 (D, P)
    for d in range(D):
        for i in range(P):
            s = Syx[d, i] + M0K0[d, i]
            for q in range(i):
                s -= wP[i, q] * wV[q, d]
            wV[i, d] = s / wP[i, i]
    for d in range(D):
        for e in range(d + 1):
            s = S0[d, e] + Syy[d, e] + M0K0M0[d, e]
            for i in range(P):
                s -= wV[i, d] * wV[i, e]
            wD[d, e] = s
            wD[e, d] = s
    lds = _chol_logdet(wD, D)
    if not (lds > NEG_INF):
        return NEG_INF
    nun = nu0 + n
    return -0.5 * n * D * LOG_PI - 0.5 * D * ldk - 0.5 * nun * lds + lmvgamma(0.5 * nun, D) + const0


@njit(cache=True)
def _add_point(Sxx, Syx, Syy, y, x, sign):
    D = y.shape[0]
    P = x.shape[0]
    for i in range(P):
        for j in range(P):
            Sxx[i, j] += sign * x[i] * x[j]
    for d in range(D):
        for i in range(P):
            Syx[d, i] += sign * y[d] * x[i]
        for e in range(D):
            Syy[d, e] += sign * y[d] * y[e]


@njit(cache=True)
def feature_stats(Y, X, z, K):
    """Per-feature statistics: Sxx (K, P, P), Syx (K, D, P), Syy (K, D, D), n (K,)."""
    T, D = Y.shape
    P = X.shape[1]
    Sxx = np.zeros((K, P, P))
    Syx = np.zeros((K, D, P))
    Syy = np.zeros((K, D, D))
    n = np.zeros(K, np.int64)
    for t in range(T):
        k = z[t]
        _add_point(Sxx[k], Syx[k], Syy[k], Y[t], X[t], 1.0)
        n[k] += 1
    return Sxx, Syx, Syy, n


@njit(cache=True)
def seq_log_pz(z, own_count, alpha, kappa):
    """Collapsed log p(z_i | F_i): uniform start, Dirichlet-multinomial sticky rows.

    z (T,) global feature ids of one sequence, own_count = number of owned features.
    """
    T = z.shape[0]
    out = -math.log(own_count)
    if T < 2:
        return out
    # transitions sorted by (from, to) to count without a K x K table
    keys = np.empty(T - 1, np.int64)
    big = 0
    for t in range(T):
        if z[t] > big:
            big = z[t]
    big += 1
    for t in range(1, T):
        keys[t - 1] = z[t - 1] * big + z[t]
    keys.sort()
    row_total = alpha * own_count + kappa
    lg_row = math.lgamma(row_total)
    i = 0
    cur_row = -1
    row_n = 0
    while i < T - 1:
        j = i
        while j < T - 1 and keys[j] == keys[i]:
            j += 1
        cnt = j - i
        a = keys[i] // big
        b = keys[i] % big
        if a != cur_row:
            if cur_row >= 0:
                out += lg_row - math.lgamma(row_total + row_n)
            cur_row = a
            row_n = 0
        row_n += cnt
        beta = alpha + (kappa if a == b else 0.0)
        out += math.lgamma(beta + cnt) - math.lgamma(beta)
        i = j
    if cur_row >= 0:
        out += lg_row - math.lgamma(row_total + row_n)
    return out


# ----------------------------------------------------------------------------- split-merge
@njit(cache=True)
def _post_init(c, Kinv, M, Sinv, scal, K0inv, M0, S0inv, logdetS0, nu0):
    Kinv[c, :, :] = K0inv
    M[c, :, :] = M0
    Sinv[c, :, :] = S0inv
    scal[c, 0] = logdetS0
    scal[c, 1] = nu0


@njit(cache=True)
def _predictive(c, y, x, Kinv, M, Sinv, scal, v, e):
    """log p(y | x, data so far) of posterior c (multivariate t), filling v = K^-1 x, e = y - M x.

    Returns (log predictive, 1 + x^T K^-1 x, e^T S^-1 e).
    """
    D = y.shape[0]
    P = x.shape[0]
    cc = 0.0
    for i in range(P):
        s = 0.0
        for j in range(P):
            s += Kinv[c, i, j] * x[j]
        v[i] = s
        cc += s * x[i]
    for d in range(D):
        s = y[d]
        for i in range(P):
            s -= M[c, d, i] * x[i]
        e[d] = s
    q = 0.0
    for d in range(D):
        s = 0.0
        for f in range(D):
            s += Sinv[c, d, f] * e[f]
        q += s * e[d]
    one_c = 1.0 + cc
    nu = scal[c, 1]
    lp = (-0.5 * D * LOG_PI - 0.5 * D * math.log(one_c) - 0.5 * scal[c, 0]
          - 0.5 * (nu + 1.0) * math.log1p(q / one_c)
          + math.lgamma(0.5 * (nu + 1.0)) - math.lgamma(0.5 * (nu + 1.0 - D)))
    return lp, one_c, q


@njit(cache=True)
def _post_add(c, y, x, Kinv, M, Sinv, scal, v, e, w):
    """Rank-one update of posterior c with the pair (y, x) (Sherman-Morrison)."""
    D = y.shape[0]
    P = x.shape[0]
    lp, one_c, q = _predictive(c, y, x, Kinv, M, Sinv, scal, v, e)
    for i in range(P):
        for j in range(P):
            Kinv[c, i, j] -= v[i] * v[j] / one_c
    for d in range(D):
        for i in range(P):
            M[c, d, i] += e[d] * v[i] / one_c
    for d in range(D):
        s = 0.0
        for f in range(D):
            s += Sinv[c, d, f] * e[f]
        w[d] = s
    den = one_c + q
    for d in range(D):
        for f in range(D):
            Sinv[c, d, f] -= w[d] * w[f] / den
    scal[c, 0] += math.log1p(q / one_c)
    scal[c, 1] += 1.0
    return lp


@njit(cache=True)
def sequential_allocation(
    Y, X, steps, seq_ptr, opt_mask, in_set, is_first, alloc, forced, forced_opt,
    anchor_a, anchor_b, alpha, kappa, u, K0, M0K0, M0K0M0, S0, nu0, const0,
    K0inv, M0, S0inv, logdetS0,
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
    Kinv = np.empty((2, P, P))
    M = np.empty((2, D, P))
    Sinv = np.empty((2, D, D))
    scal = np.empty((2, 2))
    v = np.empty(P)
    e = np.empty(D)
    w = np.empty(D)
    Sxx = np.zeros((3, P, P))
    Syx = np.zeros((3, D, P))
    Syy = np.zeros((3, D, D))
    nn = np.zeros(3)
    for c in range(2):
        _post_init(c, Kinv, M, Sinv, scal, K0inv, M0, S0inv, logdetS0, nu0)
    _post_add(0, Y[anchor_a], X[anchor_a], Kinv, M, Sinv, scal, v, e, w)
    _add_point(Sxx[0], Syx[0], Syy[0], Y[anchor_a], X[anchor_a], 1.0)
    nn[0] += 1
    _post_add(1, Y[anchor_b], X[anchor_b], Kinv, M, Sinv, scal, v, e, w)
    _add_point(Sxx[1], Syx[1], Syy[1], Y[anchor_b], X[anchor_b], 1.0)
    nn[1] += 1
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
        for j in range(lo, hi):
            t = steps[j]
            pa = _predictive(0, Y[t], X[t], Kinv, M, Sinv, scal, v, e)[0]
            pb = _predictive(1, Y[t], X[t], Kinv, M, Sinv, scal, v, e)[0]
            score[0] += pa
            score[1] += pb
            mx = max(pa, pb)
            score[2] += mx + math.log(0.5 * math.exp(pa - mx) + 0.5 * math.exp(pb - mx))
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
                w0 = _predictive(0, Y[t], X[t], Kinv, M, Sinv, scal, v, e)[0] + math.log(
                    alpha + cnt[prev, 0] + (kappa if prev == 0 else 0.0))
                w1 = _predictive(1, Y[t], X[t], Kinv, M, Sinv, scal, v, e)[0] + math.log(
                    alpha + cnt[prev, 1] + (kappa if prev == 1 else 0.0))
                mx = max(w0, w1)
                p0 = math.exp(w0 - mx)
                p1 = math.exp(w1 - mx)
                pa = p0 / (p0 + p1)
                if forced:
                    lab = alloc[t]
                else:
                    lab = 0 if u[ui] < pa else 1
                ui += 1
                pl = pa if lab == 0 else 1.0 - pa
                logq += math.log(max(pl, 1e-300))
                cnt[prev, lab] += 1.0
            else:
                lab = opt
            alloc[t] = lab
            _post_add(lab, Y[t], X[t], Kinv, M, Sinv, scal, v, e, w)
            _add_point(Sxx[lab], Syx[lab], Syy[lab], Y[t], X[t], 1.0)
            nn[lab] += 1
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
