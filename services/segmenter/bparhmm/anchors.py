"""Data-driven split-merge anchors (Hughes, Fox, Sudderth 2012): the window embedding and
the partner proposal.

The first anchor t1 is uniform over all AR steps; the second is chosen from the similarity of
its data window to t1's (draw_anchor_partner): with probability 1/2 a merge partner in
another feature, proportionally to the similarity, else a split partner in t1's own feature,
proportionally to the dissimilarity (plus a small uniform share that keeps every pair
reachable). Because the choice depends on the current labels, its probability is evaluated
in the current and in the proposed state and enters the Metropolis-Hastings ratio
(anchor_log_q; split_merge.split_merge_moves does both).

The similarity's data-only ingredients are computed once per chain (anchor_embedding): a
Gaussian kernel on a per-step embedding, the ridge AR estimate A_hat_t (D, P) of a window of
2 * half + 1 steps centred on t (clipped to its sequence), with the channels scaled to unit
variance, flattened and projected on its leading principal components. The kernel bandwidth
is a fraction of the median squared distance between embeddings. The proposal functions
are compiled (numba, ``cache=True``) and draw from numba's internal generator.
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numba import njit

from services.segmenter.bparhmm.linalg_jit import FAST

logger = logging.getLogger(__name__)


@njit(cache=True)
def _window_ridge(Y, X, starts, half, ridge, out):
    """out[t] = vec(Syx (Sxx + ridge I)^-1) over the window of t within its sequence."""
    D = Y.shape[1]
    P = X.shape[1]
    N = starts.shape[0] - 1
    Sxx = np.empty((P, P))
    Syx = np.empty((D, P))
    L = np.empty((P, P))
    row = np.empty(P)
    for i in range(N):
        lo = starts[i]
        hi = starts[i + 1]
        for t in range(lo, hi):
            a = max(lo, t - half)
            b = min(hi, t + half + 1)
            Sxx[:, :] = 0.0
            Syx[:, :] = 0.0
            for s in range(a, b):
                for p in range(P):
                    xp = X[s, p]
                    for q in range(P):
                        Sxx[p, q] += xp * X[s, q]
                    for d in range(D):
                        Syx[d, p] += Y[s, d] * xp
            for p in range(P):
                Sxx[p, p] += ridge
            # Cholesky of Sxx (SPD thanks to the ridge)
            for j in range(P):
                v = Sxx[j, j]
                for q in range(j):
                    v -= L[j, q] * L[j, q]
                dj = np.sqrt(max(v, 1e-300))
                L[j, j] = dj
                for r in range(j + 1, P):
                    v = Sxx[r, j]
                    for q in range(j):
                        v -= L[r, q] * L[j, q]
                    L[r, j] = v / dj
            for d in range(D):
                for p in range(P):
                    v = Syx[d, p]
                    for q in range(p):
                        v -= L[p, q] * row[q]
                    row[p] = v / L[p, p]
                for p in range(P - 1, -1, -1):
                    v = row[p]
                    for q in range(p + 1, P):
                        v -= L[q, p] * row[q]
                    row[p] = v / L[p, p]
                for p in range(P):
                    out[t, d * P + p] = row[p]


def anchor_embedding(Y: np.ndarray, X: np.ndarray, starts: np.ndarray, *, half: int,
                     ridge: float, components: int, bandwidth_frac: float) -> tuple[np.ndarray, float]:
    """Per-step window embedding (T, E) and the kernel bandwidth^2 (0 when degenerate).

    Y (T, D) targets, X (T, P) regressors, starts (N + 1,) sequence offsets; ``half`` steps
    either side; ``ridge`` the prior precision of A; ``components`` <= E kept principal axes;
    bandwidth^2 = bandwidth_frac * median squared distance over a fixed subsample.
    """
    T, D = Y.shape
    P = X.shape[1]
    # whiten the dims so that every channel weighs alike
    scale = np.sqrt(np.maximum(np.var(Y, axis=0), 1e-12))
    Yw = np.ascontiguousarray(Y / scale)
    x_scale = np.tile(scale, P // D)
    if P % D:  # the intercept's constant column stays as it is
        x_scale = np.concatenate([x_scale, np.ones(P % D)])
    Xw = np.ascontiguousarray(X / x_scale)
    raw = np.empty((T, D * P))
    _window_ridge(Yw, Xw, np.asarray(starts, np.int64), int(half), float(ridge), raw)
    raw -= raw.mean(axis=0)
    if components < raw.shape[1]:
        _, _, vt = np.linalg.svd(raw[:: max(1, T // 2000)], full_matrices=False)
        emb = raw @ vt[:components].T
    else:
        emb = raw
    emb = np.ascontiguousarray(emb)
    # median squared distance over a deterministic subsample of pairs
    idx = np.linspace(0, T - 1, num=min(T, 400)).astype(np.int64)
    sub = emb[idx]
    d2 = ((sub[:, None, :] - sub[None, :, :]) ** 2).sum(-1)
    med = float(np.median(d2[np.triu_indices(idx.shape[0], 1)])) if idx.shape[0] > 1 else 0.0
    if not np.isfinite(med) or med <= 0.0:
        return emb, 0.0
    return emb, bandwidth_frac * med


# ----------------------------------------------------------------------------- partner proposal
@njit(cache=True, fastmath=FAST)
def anchor_similarity(t1, emb, bandwidth2, w, u):
    """Data-only similarity of every step to t1: w[t] = exp(-|emb_t - emb_t1|^2 / bandwidth2)
    and the dissimilarity u[t] = 1 - w[t], both floored at 1e-12 (T,). emb (T, E)."""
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
