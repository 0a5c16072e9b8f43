"""Python's entry to the compiled moves: the bundles arrive as plain tuples and are rebuilt as
their NamedTuples inside compiled code.

Numba types a NamedTuple argument on a slow path on every call (its C fingerprint has a fast
path for plain tuples and arrays, not for NamedTuples): measured 4.1-5.2 us for a NamedTuple of
8 arrays against 2.0-2.6 us for the same arrays as a plain tuple, about 2 us per bundle per
call, 5 % of a sweep of the paper's workload. The sampler therefore keeps each bundle also as a
plain tuple (``tuple(bundle)``, made once; again when the buffers grow) and calls the moves
through these wrappers, which take the same arguments in the same order (bundles.py) and
return what the move returns. The moves themselves keep their named fields.
"""

from __future__ import annotations

from numba import njit

from services.segmenter.bparhmm import feature_moves, gibbs_moves, joint, split_merge
from services.segmenter.bparhmm.bundles import (
    ARSteps,
    BirthSettings,
    ChainBuffers,
    EmissionPrior,
    Hyperparameters,
    SplitMergeSettings,
    SweepScratch,
)


@njit(cache=True)
def shared_moves(data, state, K, hyper, scratch):
    return feature_moves.shared_moves(ARSteps(*data), ChainBuffers(*state), K, Hyperparameters(*hyper), SweepScratch(*scratch))


@njit(cache=True)
def unique_moves(data, prior, state, K, hyper, scratch, settings):
    return feature_moves.unique_moves(ARSteps(*data), EmissionPrior(*prior), ChainBuffers(*state), K, Hyperparameters(*hyper),
                                      SweepScratch(*scratch), BirthSettings(*settings))


@njit(cache=True)
def z_moves(data, state, K):
    return gibbs_moves.z_moves(ARSteps(*data), ChainBuffers(*state), K)


@njit(cache=True)
def eta_moves(data, state, K, hyper):
    return gibbs_moves.eta_moves(ARSteps(*data), ChainBuffers(*state), K, Hyperparameters(*hyper))


@njit(cache=True)
def eta_log_sums(state, K):
    return gibbs_moves.eta_log_sums(ChainBuffers(*state), K)


@njit(cache=True)
def theta_moves(data, prior, state, K, scratch):
    return gibbs_moves.theta_moves(ARSteps(*data), EmissionPrior(*prior), ChainBuffers(*state), K, SweepScratch(*scratch))


@njit(cache=True)
def log_p_features(state, K, hyper):
    return joint.log_p_features(ChainBuffers(*state), K, Hyperparameters(*hyper))


@njit(cache=True)
def collapsed_log_prob(data, prior, state, K, hyper, scratch, have_stats):
    return joint.collapsed_log_prob(ARSteps(*data), EmissionPrior(*prior), ChainBuffers(*state), K, Hyperparameters(*hyper),
                                    SweepScratch(*scratch), have_stats)


@njit(cache=True)
def split_merge_moves(data, prior, state, K, hyper, settings):
    return split_merge.split_merge_moves(ARSteps(*data), EmissionPrior(*prior), ChainBuffers(*state), K, Hyperparameters(*hyper),
                                         SplitMergeSettings(*settings))
