"""Exact integration of the linear transformation system under a known input.

Per dimension the transformation system tau v' = K (w(t) - x) - D v, tau x' = v is linear
and time invariant; all time variation sits in the input
w(t) = g - (g - x0) s(t) + a f(s(t)), which does not depend on the state. With w linear
between grid points (first-order hold), the state z = (x, v) advances exactly as
z[k+1] = Phi z[k] + g0 w[k] + g1 (w[k+1] - w[k]). By Cayley-Hamilton each component of z
then obeys a second-order scalar recurrence, which `scipy.signal.lfilter` runs in C for all
dimensions at once: no explicit-Euler stability limit, no Python loop over time.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.signal


def hold_discretisation(*, stiffness: float, damping: float, tau_s: float, step_s: float
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Phi (2, 2), g0 (2,), g1 (2,)) of the first-order-hold discretisation at step_s."""
    a = np.array([[0.0, 1.0], [-stiffness, -damping]]) / tau_s
    b = np.array([0.0, stiffness / tau_s])
    aug = np.zeros((4, 4))
    aug[:2, :2] = a
    aug[:2, 2] = b
    aug[2, 3] = 1.0 / step_s
    e = scipy.linalg.expm(aug * step_s)
    return e[:2, :2], e[:2, 2], e[:2, 3]


def simulate_linear(*, phi: np.ndarray, g0: np.ndarray, g1: np.ndarray, x0: np.ndarray,
                    v0: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """States on the grid for input samples w (M, D) -> positions (M, D), v (M, D).

    `v0` is the scaled velocity v = tau x' at the first grid point.
    """
    m, d = w.shape
    x = np.empty((m, d))
    v = np.empty((m, d))
    x[0], v[0] = x0, v0
    if m == 1:
        return x, v
    dw = w[1:] - w[:-1]
    # q[k] = g0 w[k] + g1 (w[k+1] - w[k]) for each state component: (M-1, 2, D)
    q = g0[None, :, None] * w[:-1, None, :] + g1[None, :, None] * dw[:, None, :]
    z0 = np.stack([x0, v0])                     # (2, D)
    z1 = phi @ z0 + q[0]
    x[1], v[1] = z1
    if m == 2:
        return x, v
    a1 = float(np.trace(phi))
    det = float(np.linalg.det(phi))
    r = q[1:] + np.einsum("ij,kjd->kid", phi - a1 * np.eye(2), q[:-1])   # (M-2, 2, D)
    den = np.array([1.0, -a1, det])
    # initial conditions of the transposed direct form for y[-1] = z1, y[-2] = z0
    zi = np.stack([a1 * z1 - det * z0, -det * z1])   # (2, 2, D)
    y, _ = scipy.signal.lfilter([1.0], den, r, axis=0, zi=zi)
    x[2:], v[2:] = y[:, 0], y[:, 1]
    return x, v
