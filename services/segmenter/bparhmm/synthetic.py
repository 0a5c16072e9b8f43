"""Synthetic AR-HMM data sets with known segmentations (for tests and benchmarks).

`fox_protocol` follows Fox et al. (2009): 1-D AR(1) behaviours a_k = -1 + 0.2 k.
`synth_ar` follows Hughes et al. (2012) "SynthAR": D = 2, 8 AR(1) behaviours (stable
rotations), many short sequences. `ar_switching_set` draws a generic D-dim set.
All take a numpy Generator seed and return (sequences [(T, D)], true labels [(T,)]).
"""

from __future__ import annotations

import numpy as np


def _simulate(A: np.ndarray, Sigma: np.ndarray, owned: np.ndarray, T: int, self_p: float,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    D = A.shape[1]
    y = np.zeros((T, D))
    z = np.zeros(T, np.int64)
    z[0] = rng.choice(owned)
    L = np.linalg.cholesky(Sigma)
    for t in range(1, T):
        if rng.random() < self_p or owned.shape[0] == 1:
            z[t] = z[t - 1]
        else:
            z[t] = rng.choice(owned[owned != z[t - 1]])
        y[t] = A[z[t]] @ y[t - 1] + L[z[t]] @ rng.standard_normal(D)
    return y, z


def fox_protocol(seed: int = 0, *, n_seq: int = 5, T: int = 1000, per_seq: int = 5,
                 self_p: float = 0.95) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Fox's protocol: 9 1-D behaviours a_k = -1 + 0.2 k, each sequence using `per_seq` of them."""
    rng = np.random.default_rng(seed)
    A = np.array([-1.0 + 0.2 * k for k in range(1, 10)]).reshape(9, 1, 1)
    Sigma = rng.uniform(0.05, 1.0, size=9).reshape(9, 1, 1)
    seqs, labels = [], []
    for _ in range(n_seq):
        owned = np.sort(rng.choice(9, size=per_seq, replace=False))
        y, z = _simulate(A, Sigma, owned, T, self_p, rng)
        seqs.append(y)
        labels.append(z)
    return seqs, labels


def synth_ar(seed: int = 0, *, n_seq: int = 50, T: int = 100, n_states: int = 8, per_seq: int = 4,
             self_p: float = 0.95) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Hughes-style SynthAR: D = 2, `n_states` stable rotation dynamics with distinct angles."""
    rng = np.random.default_rng(seed)
    angles = np.linspace(-np.pi * 0.8, np.pi * 0.8, n_states)
    radii = rng.uniform(0.85, 0.99, size=n_states)
    A = np.stack([r * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
                  for a, r in zip(angles, radii)])
    Sigma = np.stack([np.eye(2) * v for v in rng.uniform(0.5, 2.0, size=n_states)])
    seqs, labels = [], []
    for _ in range(n_seq):
        owned = np.sort(rng.choice(n_states, size=per_seq, replace=False))
        y, z = _simulate(A, Sigma, owned, T, self_p, rng)
        seqs.append(y)
        labels.append(z)
    return seqs, labels


def ar_switching_set(seed: int = 0, *, n_seq: int = 7, T: int = 300, D: int = 8, n_states: int = 5,
                     per_seq: int = 3, self_p: float = 0.97) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Generic set: `n_states` random stable D-dim AR(1) behaviours (spectral radius <= 0.9)."""
    rng = np.random.default_rng(seed)
    A = []
    for _ in range(n_states):
        M = rng.standard_normal((D, D))
        M *= 0.9 / max(1e-9, np.max(np.abs(np.linalg.eigvals(M))))
        A.append(M)
    A = np.stack(A)
    Sigma = np.stack([np.eye(D) * v for v in rng.uniform(0.2, 1.0, size=n_states)])
    seqs, labels = [], []
    for _ in range(n_seq):
        owned = np.sort(rng.choice(n_states, size=min(per_seq, n_states), replace=False))
        y, z = _simulate(A, Sigma, owned, T, self_p, rng)
        seqs.append(y)
        labels.append(z)
    return seqs, labels
