"""Reproduction-error measures between a demonstration and a rollout, both (T, D).

- RMSE: root of the mean squared Euclidean distance between samples at the same times.
- Swept error area (Khansari-Zadeh and Billard 2014): the area between the two curves,
  summed over the quadrilaterals (a_k, a_k+1, b_k+1, b_k), each split into two triangles
  (exact for planar curves, a close surrogate in higher dimensions).
- DTW: dynamic-time-warping distance with Euclidean local cost, normalised by the length of
  the warping path so it is in the data's units (a time-shift-tolerant shape error).
"""

from __future__ import annotations

import numba
import numpy as np


def _pair(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if a.ndim == 1:
        a = a[:, None]
    if b.ndim == 1:
        b = b[:, None]
    if a.ndim != 2 or b.ndim != 2 or a.shape[1] != b.shape[1]:
        raise ValueError(f"trajectories must be (T, D) with equal D, got {a.shape} and {b.shape}")
    return a, b


def rmse(reference: np.ndarray, trajectory: np.ndarray) -> float:
    """RMS Euclidean error between (T, D) arrays sampled at the same times."""
    a, b = _pair(reference, trajectory)
    if a.shape != b.shape:
        raise ValueError(f"RMSE needs equal shapes, got {a.shape} and {b.shape}")
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def _triangle_area(p: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    u = q - p
    v = r - p
    uu = np.einsum("ij,ij->i", u, u)
    vv = np.einsum("ij,ij->i", v, v)
    uv = np.einsum("ij,ij->i", u, v)
    return 0.5 * np.sqrt(np.maximum(uu * vv - uv * uv, 0.0))


def swept_error_area(reference: np.ndarray, trajectory: np.ndarray) -> float:
    """Swept error area between (T, D) arrays at the same times (units^2)."""
    a, b = _pair(reference, trajectory)
    if a.shape != b.shape:
        raise ValueError(f"swept error area needs equal shapes, got {a.shape} and {b.shape}")
    a0, a1, b0, b1 = a[:-1], a[1:], b[:-1], b[1:]
    return float(np.sum(_triangle_area(a0, a1, b1) + _triangle_area(a0, b1, b0)))


@numba.njit(cache=True)
def _dtw(a: np.ndarray, b: np.ndarray) -> tuple[float, int]:
    n, m = a.shape[0], b.shape[0]
    inf = np.inf
    cost = np.full((n + 1, m + 1), inf)
    steps = np.zeros((n + 1, m + 1), dtype=np.int64)
    cost[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            d = 0.0
            for k in range(a.shape[1]):
                diff = a[i - 1, k] - b[j - 1, k]
                d += diff * diff
            d = np.sqrt(d)
            best = cost[i - 1, j - 1]
            bs = steps[i - 1, j - 1]
            if cost[i - 1, j] < best:
                best = cost[i - 1, j]
                bs = steps[i - 1, j]
            if cost[i, j - 1] < best:
                best = cost[i, j - 1]
                bs = steps[i, j - 1]
            cost[i, j] = best + d
            steps[i, j] = bs + 1
    return cost[n, m], steps[n, m]


def dtw_distance(reference: np.ndarray, trajectory: np.ndarray) -> float:
    """Mean local cost along the optimal DTW alignment of (T1, D) and (T2, D) (data units)."""
    a, b = _pair(reference, trajectory)
    total, n_steps = _dtw(np.ascontiguousarray(a), np.ascontiguousarray(b))
    return float(total / max(n_steps, 1))
