"""BP-AR-HMM segmentation (beta-process autoregressive HMM, Fox et al. 2009; Hughes et al. 2012).

Public API::

    from services.segmenter.bparhmm import SamplerConfig, fit
    result = fit([y1, y2], SamplerConfig(iterations=500), seed=7, chains=4)
    result.labels[0]      # (T_0,) int label of every step of sequence 0
    result.segments[0]    # [Segment(start, end, label), ...], end exclusive
    result.features       # learned skills: A (D, D*r), Sigma (D, D), library id if recognised

Input: a list of (T_i, D) float arrays (1-D arrays are read as D = 1), all with the same D,
finite, T_i > order. Dimensions with zero first-difference variance over all sequences
(constant channels) carry no dynamics and would make the IW scale singular: they are dropped
before fitting and listed in ``result.dropped_dims``; all labels still cover every step.
Labels are canonical: numbered 0, 1, ... by first appearance over the sequences in order.
The first r steps of a sequence (conditioned on, not modelled) copy the label of step r.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from services.segmenter.bparhmm.chains import ChainOutput, ProgressFn, chain_seeds, run_chains
from services.segmenter.bparhmm.config import SamplerConfig, ar_regressors
from services.segmenter.bparhmm.sampler import FrozenSkills
from services.segmenter.errors import InputDataError

__all__ = [
    "ChainChooser",
    "ChainTrace",
    "FrozenSkills",
    "LearnedFeature",
    "SamplerConfig",
    "Segment",
    "SegmentationResult",
    "fit",
    "segments_from_labels",
    "validate_sequences",
]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Segment:
    """Steps [start, end) of one sequence carrying one label."""

    start: int
    end: int
    label: int


@dataclass(frozen=True)
class LearnedFeature:
    """One behaviour: y_t = A x_t + N(0, Sigma), x_t = [y_{t-1} .. y_{t-r}] (then 1 with the
    config's intercept).

    A (D, D * r) or (D, D * r + 1), Sigma (D, D) in the (kept) input dims; ``library_id`` is the id of the
    frozen library skill it is, or None for a new skill; ``owners`` the sequences owning it.
    """

    label: int
    A: np.ndarray
    Sigma: np.ndarray
    library_id: str | None
    owners: tuple[int, ...]
    n_steps: int


@dataclass(frozen=True)
class ChainTrace:
    """One chain's record: joint log prob (and feature count) per recorded sweep."""

    index: int
    log_prob: float
    kept_sweep: int
    log_probs: np.ndarray
    n_features: np.ndarray
    acceptance: dict[str, tuple[int, int]]
    #: (sweep, joint log prob, labels per sequence) of the chain's kept sample at every
    #: config.checkpoints sweep; labels are raw feature ids (compare after Hungarian matching)
    checkpoints: tuple[tuple[int, float, list[np.ndarray]], ...] = ()


@dataclass(frozen=True)
class SegmentationResult:
    """The kept chain's segmentation plus every chain's trace."""

    labels: list[np.ndarray]
    segments: list[list[Segment]]
    features: list[LearnedFeature]
    log_prob: float
    chosen_chain: int
    traces: list[ChainTrace]
    seed: int
    config: SamplerConfig
    hyperparameters: dict[str, float]
    dropped_dims: tuple[int, ...] = field(default_factory=tuple)
    kept_dims: tuple[int, ...] = field(default_factory=tuple)


def segments_from_labels(labels: np.ndarray) -> list[Segment]:
    """Maximal runs of equal labels of a (T,) array, as [start, end) segments."""
    labels = np.asarray(labels)
    if labels.shape[0] == 0:
        return []
    cuts = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], cuts])
    ends = np.concatenate([cuts, [labels.shape[0]]])
    return [Segment(int(s), int(e), int(labels[s])) for s, e in zip(starts, ends)]


def validate_sequences(sequences, order: int) -> list[np.ndarray]:
    """Check and normalise the input: list of finite (T_i, D) float64 arrays, T_i > order."""
    if isinstance(sequences, np.ndarray):
        raise InputDataError("pass a list of (T, D) arrays, one per sequence, not a single array")
    seqs = []
    for i, y in enumerate(sequences):
        try:
            a = np.asarray(y, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputDataError(f"sequence {i} is not numeric: {exc}") from None
        if a.ndim == 1:
            a = a[:, None]
        if a.ndim != 2:
            raise InputDataError(f"sequence {i} has shape {a.shape}; expected (T, D)")
        if not np.all(np.isfinite(a)):
            bad = np.argwhere(~np.isfinite(a))[0]
            raise InputDataError(f"sequence {i} has a NaN or infinite value at step {bad[0]}, dim {bad[1]}")
        if a.shape[0] <= order:
            raise InputDataError(
                f"sequence {i} has {a.shape[0]} steps; the AR order {order} needs at least {order + 1}")
        seqs.append(np.ascontiguousarray(a))
    if not seqs:
        raise InputDataError("no sequences given")
    dims = {a.shape[1] for a in seqs}
    if len(dims) != 1:
        raise InputDataError(f"sequences have different numbers of dims: {sorted(dims)}")
    return seqs


def _constant_dims(seqs: list[np.ndarray]) -> np.ndarray:
    diffs = np.vstack([np.diff(a, axis=0) for a in seqs])
    if diffs.shape[0] == 0:
        return np.zeros(seqs[0].shape[1], bool)
    scale = np.maximum(np.abs(np.vstack(seqs)).max(axis=0), 1.0)
    return np.all(np.abs(diffs) <= 1e-12 * scale, axis=0)


def _canonical(state, data_starts, raw_lengths, order):
    z = state.z
    labels_feat = []
    for i in range(raw_lengths.shape[0]):
        zi = z[data_starts[i]: data_starts[i + 1]]
        labels_feat.append(np.concatenate([np.repeat(zi[:1], order), zi]))
    first_seen: dict[int, int] = {}
    for lf in labels_feat:
        for k in lf[np.sort(np.unique(lf, return_index=True)[1])]:
            first_seen.setdefault(int(k), len(first_seen))
    return labels_feat, first_seen


#: choose(candidates) -> the index of the chain to keep; candidates: (chain index, joint log
#: prob, canonical labels per sequence, the library id of each label or None) of every chain's
#: kept sample
ChainChooser = Callable[[list[tuple[int, float, list[np.ndarray], list[str | None]]]], int]


def fit(sequences, config: SamplerConfig | None = None, seed: int = 0, *, chains: int | None = None,
        iterations: int | None = None, progress: ProgressFn | None = None,
        library: FrozenSkills | None = None, mp_context: str = "spawn",
        choose: ChainChooser | None = None) -> SegmentationResult:
    """Segment ``sequences`` with the BP-AR-HMM; returns the best chain's segmentation.

    ``chains``/``iterations`` override the config fields; ``library`` holds frozen known skills
    (see services.segmenter.library), which are recognised but not re-estimated; ``progress``
    is called as progress(chain, sweeps_done, sweeps_per_chain) from this process. ``choose``
    picks the chain to keep from every chain's labels (default: the highest joint log prob).
    """
    config = config or SamplerConfig()
    updates = {}
    if chains is not None:
        updates["chains"] = chains
    if iterations is not None:
        updates["iterations"] = iterations
    if updates:
        config = config.model_copy(update=updates)
    seqs = validate_sequences(sequences, config.order)
    const = _constant_dims(seqs)
    kept = np.flatnonzero(~const)
    if kept.shape[0] == 0:
        raise InputDataError("every dimension is constant: nothing to segment")
    if const.any():
        logger.warning("dropping constant dims %s before segmentation", np.flatnonzero(const).tolist())
        if library is not None:
            raise InputDataError("constant dims cannot be dropped when segmenting against a library")
        seqs = [np.ascontiguousarray(a[:, kept]) for a in seqs]
    if library is not None:
        D = seqs[0].shape[1]
        want = (D, ar_regressors(D, config.order, config.intercept))
        if library.A.shape[1:] != want:
            raise InputDataError(
                f"library skills have A of shape {library.A.shape[1:]}, data needs {want} "
                f"(order {config.order}, intercept {config.intercept})")
    outputs: list[ChainOutput] = run_chains(seqs, config, seed, library=library, progress=progress,
                                            mp_context=mp_context)
    from services.segmenter.bparhmm.sampler import build_ar_data  # local: cheap, avoids cycles
    data = build_ar_data(seqs, config.order, config.intercept)
    if choose is None:
        best = max(outputs, key=lambda o: (o.log_prob, -o.index))
    else:
        candidates = []
        for o in outputs:
            feats, seen = _canonical(o.state, data.starts, data.raw_lengths, config.order)
            ids = [library.ids[int(o.state.lib_index[k])] if library is not None and o.state.lib_index[k] >= 0 else None
                   for k, _ in sorted(seen.items(), key=lambda kv: kv[1])]
            candidates.append((o.index, o.log_prob, [np.array([seen[int(k)] for k in lf], np.int64) for lf in feats], ids))
        chosen = int(choose(candidates))
        best = next((o for o in outputs if o.index == chosen), None)
        if best is None:
            raise InputDataError(f"the chain chooser returned {chosen}, not a chain index")
    st = best.state
    labels_feat, first_seen = _canonical(st, data.starts, data.raw_lengths, config.order)
    labels = [np.array([first_seen[int(k)] for k in lf], np.int64) for lf in labels_feat]
    features = []
    for k, lab in sorted(first_seen.items(), key=lambda kv: kv[1]):
        lib_id = None
        if library is not None and st.lib_index[k] >= 0:
            lib_id = library.ids[int(st.lib_index[k])]
        features.append(LearnedFeature(
            label=lab, A=st.A[k].copy(), Sigma=st.Sigma[k].copy(), library_id=lib_id,
            owners=tuple(int(i) for i in np.flatnonzero(st.F[:, k])), n_steps=int(np.sum(st.z == k))))
    def _split(z: np.ndarray) -> list[np.ndarray]:
        return [np.concatenate([np.repeat(z[a:b][:1], config.order), z[a:b]])
                for a, b in zip(data.starts[:-1], data.starts[1:])]

    traces = [ChainTrace(index=o.index, log_prob=o.log_prob, kept_sweep=o.kept_sweep,
                         log_probs=o.log_probs, n_features=o.n_features, acceptance=o.acceptance,
                         checkpoints=tuple((n, lp, _split(z)) for n, lp, z in o.checkpoints))
              for o in outputs]
    return SegmentationResult(
        labels=labels, segments=[segments_from_labels(l) for l in labels], features=features,
        log_prob=best.log_prob, chosen_chain=best.index, traces=traces, seed=int(seed), config=config,
        hyperparameters={"alpha": st.alpha, "kappa": st.kappa, "gamma": st.gamma, "c": st.c},
        dropped_dims=tuple(int(d) for d in np.flatnonzero(const)), kept_dims=tuple(int(d) for d in kept))


# re-exported for callers that want the seeds of each chain
chain_seeds = chain_seeds
