"""Data-driven split-merge anchors (Hughes, Fox, Sudderth 2012): the window embedding.

The first anchor t1 is uniform over all AR steps; the second is chosen from the similarity of
its data window to t1's (moves.draw_anchor_partner): with probability 1/2 a merge partner in
another feature, proportionally to the similarity, else a split partner in t1's own feature,
proportionally to the dissimilarity (plus a small uniform share that keeps every pair
reachable). Because the choice depends on the current labels, its probability is evaluated
in the current and in the proposed state and enters the Metropolis-Hastings ratio
(moves.anchor_log_q).

This module computes the similarity's data-only ingredients once per chain: a Gaussian
kernel on a per-step embedding, the ridge AR estimate A_hat_t (D, P) of a window of
2 * half + 1 steps centred on t (clipped to its sequence), with the channels scaled to unit
variance, flattened and projected on its leading principal components. The kernel bandwidth
is a fraction of the median squared distance between embeddings.
"""

from __future__ import annotations

import logging

import numpy as np
from numba import njit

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
