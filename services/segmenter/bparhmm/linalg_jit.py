"""Compiled small dense linear algebra, MNIW routines and AR statistics (numba, ``cache=True``).

The matrices here are tiny (D, P <= a few dozen), so hand-written loops beat LAPACK calls
through numpy. Conventions: ``L`` is always a lower Cholesky factor; functions write into
caller-owned buffers (no allocation in the sampler's inner loops). Randomness comes from
numba's internal generator, which the sampler seeds from the chain's numpy Generator before
every sweep (see sampler.Sampler.sweep), so a chain stays a pure function of its seed; its
seeding and the in-place shuffle the moves share are here too.

MNIW model (see mniw.py): Sigma ~ IW(nu, S) (D, D); A | Sigma ~ MN(M, Sigma, K^-1) (D, P),
K the (P, P) column precision.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

LOG_2PI = math.log(2.0 * math.pi)
LOG_PI = math.log(math.pi)
LOG_2 = math.log(2.0)
NEG_INF = -np.inf
_JITTER = 1e-9

#: numba fast-math flags of the hot loops: reassociation and FMA contraction only (so loops
#: with reductions vectorise), never no-NaN/no-inf, whose checks the numerics rely on.
FAST = {"reassoc", "contract"}


@njit(cache=True)
def seed(value):
    """Seed numba's internal generator (per thread) with an int in [0, 2**32)."""
    np.random.seed(value)


@njit(cache=True)
def shuffle_prefix(a, n):
    """Shuffle a[:n] in place (Fisher-Yates with numba's generator)."""
    for j in range(n - 1, 0, -1):
        r = np.random.randint(0, j + 1)
        tmp = a[j]
        a[j] = a[r]
        a[r] = tmp


@njit(cache=True)
def chol_inplace(a, n):
    """In-place lower Cholesky of a[:n, :n] (upper part zeroed); returns log|a| or -inf."""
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
    for j in range(n):
        for i in range(j):
            a[i, j] = 0.0
    return logdet


@njit(cache=True)
def chol_jitter(src, L):
    """L = chol(sym(src)) with growing diagonal jitter (relative 1e-9 .. 1e-3 of the mean
    diagonal) if needed; returns log|src|, or -inf if even that fails (not positive definite)."""
    n = src.shape[0]
    scale = 0.0
    for i in range(n):
        scale += abs(src[i, i])
    scale = max(scale / n, 1e-300)
    jitter = 0.0
    for attempt in range(5):
        for i in range(n):
            for j in range(n):
                L[i, j] = 0.5 * (src[i, j] + src[j, i])
            L[i, i] += jitter
        ld = chol_inplace(L, n)
        if ld > NEG_INF:
            return ld
        jitter = scale * _JITTER if jitter == 0.0 else jitter * 100.0
    return NEG_INF


@njit(cache=True)
def tril_inv(L, out):
    """out = L^-1 for lower-triangular L (out lower-triangular)."""
    n = L.shape[0]
    for j in range(n):
        for i in range(n):
            out[i, j] = 0.0
        out[j, j] = 1.0 / L[j, j]
        for i in range(j + 1, n):
            s = 0.0
            for q in range(j, i):
                s -= L[i, q] * out[q, j]
            out[i, j] = s / L[i, i]


@njit(cache=True)
def lmvgamma(x, D):
    """log multivariate gamma Gamma_D(x)."""
    s = 0.25 * D * (D - 1) * LOG_PI
    for j in range(D):
        s += math.lgamma(x - 0.5 * j)
    return s


@njit(cache=True)
def posterior_into(Sxx, Syx, Syy, n, K0, M0K0, M0K0M0, S0, nu0, KN, LK, MN, SN):
    """Conjugate MNIW update from statistics into buffers; returns nu_N.

    K_N = K0 + Sxx (P, P) with LK = chol(K_N); M_N = (Syx + M0 K0) K_N^-1 (D, P);
    S_N = S0 + Syy + M0 K0 M0^T - M_N (Syx + M0 K0)^T (D, D), symmetrised.
    """
    D = S0.shape[0]
    P = K0.shape[0]
    for i in range(P):
        for j in range(P):
            KN[i, j] = K0[i, j] + Sxx[i, j]
    chol_jitter(KN, LK)
    # M_N^T = K_N^-1 B^T: forward then backward substitution, per output dim d
    for d in range(D):
        for i in range(P):
            s = Syx[d, i] + M0K0[d, i]
            for q in range(i):
                s -= LK[i, q] * MN[d, q]
            MN[d, i] = s / LK[i, i]
        for i in range(P - 1, -1, -1):
            s = MN[d, i]
            for q in range(i + 1, P):
                s -= LK[q, i] * MN[d, q]
            MN[d, i] = s / LK[i, i]
    for d in range(D):
        for e in range(d + 1):
            s = S0[d, e] + Syy[d, e] + M0K0M0[d, e]
            for i in range(P):
                s -= MN[d, i] * (Syx[e, i] + M0K0[e, i])
            SN[d, e] = s
    for d in range(D):
        for e in range(d + 1):
            SN[e, d] = SN[d, e]
    return nu0 + n


@njit(cache=True)
def sample_into(MN, LK, SN, nu, A, Sigma, L_inv, wLS, wB, wBi, wC):
    """One MNIW draw (Bartlett) into A (D, P), Sigma (D, D) and L_inv = chol(Sigma)^-1.

    LK = chol(K_N) (column precision). Returns log|Sigma|. w*: (D, D) scratch buffers.
    """
    D = SN.shape[0]
    P = LK.shape[0]
    chol_jitter(SN, wLS)
    # Bartlett factor of a Wishart(nu, I): diag sqrt(chi2(nu - j)), N(0, 1) below
    for i in range(D):
        for j in range(D):
            if j < i:
                wB[i, j] = np.random.standard_normal()
            elif j == i:
                wB[i, j] = math.sqrt(np.random.chisquare(nu - i))
            else:
                wB[i, j] = 0.0
    tril_inv(wB, wBi)
    # Sigma = C C^T with C = L_S B^-T
    for i in range(D):
        for j in range(D):
            s = 0.0
            for q in range(D):
                s += wLS[i, q] * wBi[j, q]
            wC[i, j] = s
    for i in range(D):
        for j in range(i + 1):
            s = 0.0
            for q in range(D):
                s += wC[i, q] * wC[j, q]
            Sigma[i, j] = s
            Sigma[j, i] = s
    logdet = chol_jitter(Sigma, wC)  # wC = chol(Sigma)
    tril_inv(wC, L_inv)
    # A = M + chol(Sigma) Z LK^-1: rows of W = Z LK^-1 solve W LK = Z (back substitution)
    W = np.empty(P)
    for d in range(D):
        for i in range(P):
            W[i] = np.random.standard_normal()
        for i in range(P - 1, -1, -1):
            s = W[i]
            for q in range(i + 1, P):
                s -= W[q] * LK[q, i]
            W[i] = s / LK[i, i]
        for i in range(P):
            A[d, i] = W[i]
    for d in range(D - 1, -1, -1):
        for i in range(P):
            s = 0.0
            for q in range(d + 1):
                s += wC[d, q] * A[q, i]
            A[d, i] = MN[d, i] + s
    return logdet


@njit(cache=True)
def log_density(M, LK, ldK, LS, ldS, nu, A, L_inv, ld_sigma):
    """log MNIW(A, Sigma; M, K, S, nu) given chol(K) = LK, log|K| = ldK, chol(S) = LS,
    log|S| = ldS, and for Sigma its inverse Cholesky factor L_inv and log|Sigma|."""
    D = M.shape[0]
    P = M.shape[1]
    # tr(Sigma^-1 S) = ||L_inv L_S||_F^2
    tr_s = 0.0
    for i in range(D):
        for j in range(D):
            s = 0.0
            for q in range(j, i + 1):
                s += L_inv[i, q] * LS[q, j]
            tr_s += s * s
    # tr(Sigma^-1 R K R^T) = ||L_inv R L_K||_F^2, R = A - M
    G = np.empty(P)
    tr_m = 0.0
    for i in range(D):
        for q in range(P):
            acc = 0.0
            for e in range(i + 1):
                acc += L_inv[i, e] * (A[e, q] - M[e, q])
            G[q] = acc
        for j in range(P):
            s = 0.0
            for q in range(j, P):
                s += G[q] * LK[q, j]
            tr_m += s * s
    log_iw = (0.5 * nu * ldS - 0.5 * nu * D * LOG_2 - lmvgamma(0.5 * nu, D)
              - 0.5 * (nu + D + 1) * ld_sigma - 0.5 * tr_s)
    log_mn = -0.5 * D * P * LOG_2PI - 0.5 * P * ld_sigma + 0.5 * D * ldK - 0.5 * tr_m
    return log_iw + log_mn


@njit(cache=True)
def logml_stats(Sxx, Syx, Syy, n, K0, M0K0, M0K0M0, S0, nu0, const0, wP, wV, wD):
    """MNIW log marginal likelihood of n AR pairs from their statistics (natural log).

    const0 = D/2 log|K0| + nu0/2 log|S0| - log Gamma_D(nu0/2); wP (P, P), wV (P, D),
    wD (D, D) are scratch buffers.
    """
    D = S0.shape[0]
    P = K0.shape[0]
    for i in range(P):
        for j in range(P):
            wP[i, j] = K0[i, j] + Sxx[i, j]
    ldk = chol_inplace(wP, P)
    if not (ldk > NEG_INF):
        return NEG_INF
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
    lds = chol_inplace(wD, D)
    if not (lds > NEG_INF):
        return NEG_INF
    nun = nu0 + n
    return -0.5 * n * D * LOG_PI - 0.5 * D * ldk - 0.5 * nun * lds + lmvgamma(0.5 * nun, D) + const0


@njit(cache=True, fastmath=FAST)
def add_point(Sxx, Syx, Syy, y, x, sign):
    """Add (sign = +1) or remove (-1) one AR pair y (D,), x (P,) to/from the statistics."""
    D = y.shape[0]
    P = x.shape[0]
    for i in range(P):
        xi = sign * x[i]
        for j in range(P):
            Sxx[i, j] += xi * x[j]
    for d in range(D):
        yd = sign * y[d]
        for i in range(P):
            Syx[d, i] += yd * x[i]
        for e in range(D):
            Syy[d, e] += yd * y[e]


@njit(cache=True, fastmath=FAST)
def range_stats(Y, X, lo, hi, Sxx, Syx, Syy):
    """Statistics of the AR pairs lo..hi-1 into zeroed-on-entry buffers (overwritten)."""
    Sxx[:, :] = 0.0
    Syx[:, :] = 0.0
    Syy[:, :] = 0.0
    for t in range(lo, hi):
        add_point(Sxx, Syx, Syy, Y[t], X[t], 1.0)


@njit(cache=True, fastmath=FAST, inline="always")
def add_step_to_slot(Sxx, Syx, Syy, c, Y, X, t):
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
