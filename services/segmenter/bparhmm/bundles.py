"""The typed bundles the compiled moves take (numba-compiled NamedTuples of arrays and scalars).

Every compiled move has the signature ``move(data, prior, state, K, hyper, scratch, settings)``,
or the subset of it that it reads, always in this order:

- ``data`` (:class:`ARSteps`): the stacked AR steps of all sequences, fixed for a chain.
- ``prior`` (:class:`EmissionPrior`): the MNIW emission prior in the forms the moves use,
  fixed for a chain.
- ``state`` (:class:`ChainBuffers`): the chain's capacity buffers, edited in place. Only
  the first ``K`` feature slots are live; a move that adds features (birth, split) writes
  slot ``K`` and returns the new count, so the caller guarantees Kc >= K + (features one call
  can add). ``K`` is passed beside the bundle because a NamedTuple is immutable.
- ``hyper`` (:class:`Hyperparameters`): the scalar hyperparameters, read only (the sampler
  updates them in Python between moves).
- ``scratch`` (:class:`SweepScratch`): caller-owned work buffers that carry results from
  one move to the next within a sweep (per-sequence log-likelihoods, per-feature statistics).
  Short-lived temporaries of one call (a few (D, D) or (T,) arrays) stay local to the move.
- ``settings`` (:class:`BirthSettings`, :class:`SplitMergeSettings`): the move's knobs.

Why NamedTuples: numba compiles them as plain structs (field access is free, no boxing in
the loops), and functions taking them are cached on disk (``cache=True``) like functions
taking arrays. Functions taking jitclass instances are not: the instance type carries the
class's id, which differs in every process, so each process would compile them again (and
add one more cache file). Structured arrays cannot hold arrays of different shapes.

The cache index pickles the bundle classes by module and name, so they live at module level;
after renaming or moving one, numba fails to load the stale index (AttributeError, not a
cache miss): delete the ``*.nbi`` / ``*.nbc`` files in ``__pycache__`` then. A bundle's type
is part of a compiled signature: keep field dtypes and layouts fixed (C-contiguous float64
arrays unless a field says otherwise, Python floats / ints for scalars), or numba compiles
another specialisation. Compiled functions take positional-or-keyword parameters only
(numba 0.68 cannot bind a call from compiled code to keyword-only parameters); call sites
name the arguments a reader could not tell apart, e.g. ``refresh_loglik(..., k_lo=k,
k_hi=j, t_lo=0, t_hi=T)``.

Shapes: N sequences, T stacked AR steps, D output dims, P regressors, Kc feature capacity,
E anchor-embedding dims.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class ARSteps(NamedTuple):
    """The AR steps of all sequences, stacked in sequence order (fixed for a chain)."""

    #: (T, D) targets y_t
    Y: np.ndarray
    #: (T, P) regressors x_t = [y_{t-1} .. y_{t-r}] (then 1 with an intercept)
    X: np.ndarray
    #: (N + 1,) int64: sequence i owns steps starts[i]:starts[i + 1]
    starts: np.ndarray
    #: (T,) bool: the step is its sequence's first AR step
    is_first: np.ndarray
    #: (T,) int64: the sequence each step belongs to
    seq_of: np.ndarray


class EmissionPrior(NamedTuple):
    """The MNIW emission prior Sigma ~ IW(nu0, S0), A | Sigma ~ MN(M0, Sigma, K0^-1), with
    the products, factors and constants the moves need precomputed (fixed for a chain)."""

    #: (D, P) prior mean of A
    M0: np.ndarray
    #: (P, P) column precision of A
    K0: np.ndarray
    #: (D, P) M0 K0
    M0K0: np.ndarray
    #: (D, D) M0 K0 M0^T
    M0K0M0: np.ndarray
    #: (D, D) IW scale
    S0: np.ndarray
    #: IW degrees of freedom
    nu0: float
    #: (P, P) lower Cholesky factor of K0, and log|K0|
    chol_K0: np.ndarray
    logdet_K0: float
    #: (D, D) lower Cholesky factor of S0, and log|S0|
    chol_S0: np.ndarray
    logdet_S0: float
    #: (P, P) K0^-1 and (D, D) S0^-1 (start of the rank-one predictive posteriors)
    K0_inv: np.ndarray
    S0_inv: np.ndarray
    #: D/2 log|K0| + nu0/2 log|S0| - log Gamma_D(nu0/2), the prior's part of log p(y | z)
    logml_const: float
    #: (T + 3,) lgamma((nu0 + n + 1) / 2) - lgamma((nu0 + n + 1 - D) / 2) for n = 0..T + 2
    #: (split_merge.predictive_table)
    predictive_lgamma: np.ndarray


class ChainBuffers(NamedTuple):
    """The chain's state as capacity buffers (live feature slots 0..K-1), edited in place."""

    #: (N, Kc) bool: sequence i owns feature k
    F: np.ndarray
    #: (N, Kc, Kc) unnormalised transition weights of each sequence
    eta: np.ndarray
    #: (Kc, D, P) AR matrices
    A: np.ndarray
    #: (Kc, D, D) noise covariances
    Sigma: np.ndarray
    #: (Kc, D, D) inverse lower Cholesky factors of Sigma
    L_inv: np.ndarray
    #: (Kc,) log|Sigma_k|
    logdet_sigma: np.ndarray
    #: (Kc,) bool: a library skill whose theta is never re-estimated
    frozen: np.ndarray
    #: (Kc,) library sequences owning the feature (IBP pseudo-owners)
    lib_counts: np.ndarray
    #: (Kc,) int64 index into the library, -1 for a new feature
    lib_index: np.ndarray
    #: (T, Kc) natural-log AR likelihood log N(y_t; A_k x_t, Sigma_k) of every step
    ll: np.ndarray
    #: (T,) int64 feature id of every step
    z: np.ndarray


class Hyperparameters(NamedTuple):
    """The scalar hyperparameters (floats) and the IBP's row count."""

    #: transition concentration
    alpha: float
    #: sticky self-transition bonus
    kappa: float
    #: IBP mass
    gamma: float
    #: IBP concentration
    c: float
    #: rows of the IBP: the data's sequences plus the library's
    ibp_rows: float


class SweepScratch(NamedTuple):
    """Work buffers that carry results between the moves of one sweep."""

    #: (N,) log p(y_i | F_i, eta_i, theta) with z summed out, as the shared-feature moves
    #: leave it (NaN: unknown, the birth/death move computes it)
    seq_loglik: np.ndarray
    #: (Kc, P, P) sum x x^T, (Kc, D, P) sum y x^T, (Kc, D, D) sum y y^T and (Kc,) count of
    #: the steps z assigns to each feature, as the theta move last computed them
    Sxx: np.ndarray
    Syx: np.ndarray
    Syy: np.ndarray
    count: np.ndarray


class BirthSettings(NamedTuple):
    """Unique-feature birth proposal."""

    #: inclusive range of the random data window's length (steps)
    window_min_steps: int
    window_max_steps: int
    #: weight of the prior in the theta proposal mixture (the rest: the window's posterior)
    prior_mix: float


class SplitMergeSettings(NamedTuple):
    """Split-merge proposals and their anchors."""

    #: proposals per sweep
    tries: int
    #: second anchor from the data similarity (anchors.draw_anchor_partner), else uniform
    data_anchors: bool
    #: (T, E) per-step window embedding (anchors.anchor_embedding)
    anchor_embedding: np.ndarray
    #: squared bandwidth of the similarity kernel exp(-|e_t - e_t1|^2 / bandwidth2)
    anchor_bandwidth2: float
    #: probability of a uniform second anchor instead
    anchor_uniform_mix: float
