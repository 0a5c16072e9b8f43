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

    `v0` (D,) is the scaled velocity v = tau x' at the first grid point.
    """
    m, d = w.shape
    x = np.empty((m, d))
    v = np.empty((m, d))
    x[0], v[0] = x0, v0
    if m == 1:
        return x, v
    wt = np.ascontiguousarray(w.T)                   # (D, M): time along the last axis
    dw = wt[:, 1:] - wt[:, :-1]
    # q[k] = g0 w[k] + g1 (w[k+1] - w[k]) for each state component, each (D, M-1)
    qx = g0[0] * wt[:, :-1] + g1[0] * dw
    qv = g0[1] * wt[:, :-1] + g1[1] * dw
    x1 = phi[0, 0] * x0 + phi[0, 1] * v0 + qx[:, 0]
    v1 = phi[1, 0] * x0 + phi[1, 1] * v0 + qv[:, 0]
    x[1], v[1] = x1, v1
    if m == 2:
        return x, v
    a1 = float(phi[0, 0] + phi[1, 1])
    det = float(phi[0, 0] * phi[1, 1] - phi[0, 1] * phi[1, 0])
    # r[k] = q[k+1] + (Phi - a1 I) q[k]; z[k+2] - a1 z[k+1] + det z[k] = r[k]
    r = np.empty((2 * d, m - 2))
    r[:d] = qx[:, 1:] + (phi[0, 0] - a1) * qx[:, :-1] + phi[0, 1] * qv[:, :-1]
    r[d:] = qv[:, 1:] + phi[1, 0] * qx[:, :-1] + (phi[1, 1] - a1) * qv[:, :-1]
    z0 = np.concatenate([x0, v0])
    z1 = np.concatenate([x1, v1])
    # initial conditions of the transposed direct form for y[-1] = z1, y[-2] = z0
    zi = np.stack([a1 * z1 - det * z0, -det * z1], axis=1)    # (2D, 2)
    y, _ = scipy.signal.lfilter([1.0], [1.0, -a1, det], r, axis=-1, zi=zi)
    x[2:] = y[:d].T
    v[2:] = y[d:].T
    return x, v
