"""Forcing-term features and the linear regression of the weights.

The forcing term of every DMP here is f(u) = s(u) * sum_i w_i psi_i(u) on scaled time
u = t / tau in [0, 1], with s(u) = exp(-alpha u) the canonical phase and psi_i the univariate
Fourier (cosine) basis of Konidaris et al. (2011): psi_i(u) = cos(pi i u), i = 0..N-1.
Writing psi_i as a function of u rather than of s is the same function of the phase
(u = -ln(s) / alpha) and spaces the features evenly in time, as the authors' code does.
After u = 1 the forcing term is switched off, so every plan ends in the pure spring-damper.
"""

from __future__ import annotations

import logging

import numpy as np
import scipy.linalg

from .config import DmpConfig

logger = logging.getLogger(__name__)


def phase(u: np.ndarray, *, alpha: float) -> np.ndarray:
    """Canonical phase s = exp(-alpha u) for scaled times u (M,) -> (M,)."""
    return np.exp(-alpha * np.asarray(u, dtype=float))


def fourier_features(u: np.ndarray, n_bases: int) -> np.ndarray:
    """Cosine features cos(pi i u) for scaled times u (M,) -> (M, n_bases).

    Built with the Chebyshev recurrence cos((i+1)a) = 2 cos(a) cos(ia) - cos((i-1)a), which
    is exact to rounding for |cos a| <= 1 and avoids M * n_bases cosine evaluations.
    """
    u = np.asarray(u, dtype=float)
    rows = np.empty((n_bases, u.shape[0]))          # one contiguous row per basis
    rows[0] = 1.0
    if n_bases > 1:
        rows[1] = np.cos(np.pi * u)
        two_c1 = 2.0 * rows[1]
        for i in range(2, n_bases):
            np.multiply(two_c1, rows[i - 1], out=rows[i])
            rows[i] -= rows[i - 2]
    return rows.T


def forcing_values(u: np.ndarray, weights: np.ndarray, *, alpha: float) -> np.ndarray:
    """f at scaled times u (M,) for weights (N, D) -> (M, D); zero where u >= 1."""
    u = np.asarray(u, dtype=float)
    out = np.zeros((u.shape[0], weights.shape[1]))
    active = u < 1.0
    if np.any(active):
        ua = u[active]
        out[active] = (fourier_features(ua, weights.shape[0]) @ weights) * phase(ua, alpha=alpha)[:, None]
    return out


def fit_weights(u: np.ndarray, f_target: np.ndarray, config: DmpConfig) -> np.ndarray:
    """Least-squares weights (N, D) so that f(u) matches f_target (M, D) at scaled times u (M,).

    `config.regression.target` 'forcing' regresses f_target on psi_i(u) s(u);
    'phase_divided' regresses f_target / s on psi_i(u) (the reference code).
    """
    n = config.n_bases
    psi = fourier_features(u, n)
    s = phase(u, alpha=config.alpha)
    if config.regression.target == "phase_divided":
        return solve_weights(psi, f_target / s[:, None], config)
    return solve_weights(psi * s[:, None], f_target, config)


def solve_weights(design: np.ndarray, rhs: np.ndarray, config: DmpConfig) -> np.ndarray:
    """Regularised least squares: design (M, N) @ weights (N, D) ~ rhs (M, D).

    With more bases than samples the solution is the minimum-norm one (as the reference's
    pseudo-inverse), in the smoothness-weighted norm of `config.regression.smoothness`;
    `config.regression.ridge` adds a relative Tikhonov term.
    """
    reg = config.regression
    m, n = design.shape
    # Smoothness prior: solve for w~ = w * (1 + i)^p, i.e. the minimum-norm (or ridge)
    # solution in a Sobolev-like norm that charges high frequencies more. Exact least squares
    # with more samples than bases does not change; with more bases than samples it picks the
    # smoothest fit instead of one that aliases energy into high orders.
    col_scale = (1.0 + np.arange(n)) ** (-reg.smoothness)
    design = design * col_scale
    if reg.ridge > 0.0:
        lam = reg.ridge * float(np.einsum("ij,ij->", design, design)) / n
        try:
            if m >= n:
                gram = design.T @ design
                gram[np.diag_indices_from(gram)] += lam
                w = _spd_solve(gram, design.T @ rhs)
            else:
                gram = design @ design.T
                gram[np.diag_indices_from(gram)] += lam
                w = design.T @ _spd_solve(gram, rhs)
            return w * col_scale[:, None]
        except (np.linalg.LinAlgError, scipy.linalg.LinAlgError):
            logger.debug("ridge solve not positive definite; falling back to SVD least squares")
    weights, *_ = scipy.linalg.lstsq(design, rhs, cond=reg.rcond, check_finite=False,
                                     lapack_driver="gelsd")
    return weights * col_scale[:, None]


def _spd_solve(gram: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve gram @ x = rhs for a symmetric positive definite gram by Cholesky."""
    factor = scipy.linalg.cho_factor(gram, check_finite=False)
    return scipy.linalg.cho_solve(factor, rhs, check_finite=False)
