"""Matrix-normal inverse-Wishart (MNIW) prior of the vector AR emissions.

Model of one AR behaviour with D output dims and P = D * r regressor dims::

    Sigma ~ IW(nu, S)                 (D, D)
    A | Sigma ~ MN(M, Sigma, K^-1)    (D, P), K is the (P, P) column precision
    y_t = A x_t + e_t,  e_t ~ N(0, Sigma)

All functions are pure numpy and serve as the reference: the sampler uses the compiled twins
in `linalg_jit.py` (posterior, Bartlett sampling, density, log marginal), which the tests
check against these.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

logger = logging.getLogger(__name__)

_JITTER = 1e-9


@dataclass(frozen=True)
class MNIW:
    """Parameters of an MNIW distribution: M (D, P), K (P, P) precision, S (D, D), nu > D - 1."""

    M: np.ndarray
    K: np.ndarray
    S: np.ndarray
    nu: float

    @property
    def dim(self) -> int:
        return int(self.M.shape[0])

    @property
    def regressors(self) -> int:
        return int(self.M.shape[1])


@dataclass(frozen=True)
class SuffStats:
    """Sufficient statistics of n AR pairs: Sxx = X^T X (P, P), Syx = Y^T X (D, P), Syy = Y^T Y (D, D)."""

    Sxx: np.ndarray
    Syx: np.ndarray
    Syy: np.ndarray
    n: int


def suff_stats(Y: np.ndarray, X: np.ndarray) -> SuffStats:
    """Statistics of targets Y (n, D) against regressors X (n, P)."""
    return SuffStats(Sxx=X.T @ X, Syx=Y.T @ X, Syy=Y.T @ Y, n=int(Y.shape[0]))


def multigammaln(x: float, D: int) -> float:
    """log multivariate gamma Gamma_D(x) (scalar; faster than scipy's for small D)."""
    return 0.25 * D * (D - 1) * math.log(math.pi) + sum(math.lgamma(x - 0.5 * j) for j in range(D))


def _sym(a: np.ndarray) -> np.ndarray:
    return 0.5 * (a + a.T)


def chol(a: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of a symmetric positive-definite matrix, with growing jitter."""
    try:
        return np.linalg.cholesky(a)
    except np.linalg.LinAlgError:
        pass
    a = _sym(a)
    jitter = 0.0
    scale = max(float(np.mean(np.abs(np.diag(a)))), 1e-300)
    for _ in range(8):
        try:
            return np.linalg.cholesky(a + jitter * np.eye(a.shape[0]))
        except np.linalg.LinAlgError:
            jitter = scale * _JITTER if jitter == 0.0 else jitter * 100.0
    raise np.linalg.LinAlgError("matrix is not positive definite even with jitter")


def logdet_pd(a: np.ndarray) -> float:
    """log |a| of a symmetric positive-definite matrix."""
    return float(2.0 * np.sum(np.log(np.diag(chol(a)))))


def posterior(prior: MNIW, stats: SuffStats) -> MNIW:
    """Conjugate update: K_N = K0 + Sxx; M_N = (Syx + M0 K0) K_N^-1;
    S_N = S0 + Syy + M0 K0 M0^T - M_N (Syx + M0 K0)^T (symmetrised); nu_N = nu0 + n."""
    K_n = prior.K + stats.Sxx
    B = stats.Syx + prior.M @ prior.K
    M_n = np.linalg.solve(K_n.T, B.T).T
    S_n = prior.S + stats.Syy + prior.M @ prior.K @ prior.M.T - M_n @ B.T
    return MNIW(M=M_n, K=_sym(K_n), S=_sym(S_n), nu=prior.nu + stats.n)


def log_marginal(prior: MNIW, stats: SuffStats) -> float:
    """log p(Y | X) with A and Sigma integrated out (natural log, density of the n x D targets)."""
    post = posterior(prior, stats)
    D = prior.dim
    return float(
        -0.5 * stats.n * D * math.log(math.pi)
        + 0.5 * D * (logdet_pd(prior.K) - logdet_pd(post.K))
        + 0.5 * prior.nu * logdet_pd(prior.S)
        - 0.5 * post.nu * logdet_pd(post.S)
        + multigammaln(0.5 * post.nu, D)
        - multigammaln(0.5 * prior.nu, D)
    )


def log_density(dist: MNIW, A: np.ndarray, Sigma: np.ndarray) -> float:
    """log of the joint MNIW density at A (D, P), Sigma (D, D)."""
    D, P = dist.dim, dist.regressors
    L_sigma = chol(Sigma)
    logdet_sigma = 2.0 * float(np.sum(np.log(np.diag(L_sigma))))
    sigma_inv_S = np.linalg.solve(Sigma, dist.S)
    log_iw = (
        0.5 * dist.nu * logdet_pd(dist.S)
        - 0.5 * dist.nu * D * math.log(2.0)
        - multigammaln(0.5 * dist.nu, D)
        - 0.5 * (dist.nu + D + 1) * logdet_sigma
        - 0.5 * float(np.trace(sigma_inv_S))
    )
    R = A - dist.M
    W = np.linalg.solve(L_sigma, R)  # L^-1 (A - M)
    log_mn = (
        -0.5 * D * P * math.log(2.0 * math.pi)
        - 0.5 * P * logdet_sigma
        + 0.5 * D * logdet_pd(dist.K)
        - 0.5 * float(np.sum((W @ dist.K) * W))
    )
    return log_iw + log_mn


def sample(dist: MNIW, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """One draw (A (D, P), Sigma (D, D)) by the Bartlett decomposition."""
    D, P = dist.dim, dist.regressors
    B = np.tril(rng.standard_normal((D, D)), -1)
    B[np.diag_indices(D)] = np.sqrt(rng.chisquare(dist.nu - np.arange(D)))
    # Sigma = L_S (B B^T)^-1 L_S^T with L_S = chol(S)
    C = np.linalg.solve(B, chol(dist.S).T).T  # L_S B^-T
    Sigma = _sym(C @ C.T)
    Z = rng.standard_normal((D, P))
    L_K = chol(dist.K)
    # A = M + chol(Sigma) Z chol(K^-1)^T, chol(K^-1) = L_K^-T
    A = dist.M + chol(Sigma) @ np.linalg.solve(L_K.T, Z.T).T
    return A, Sigma
