"""Several independent chains in parallel processes, each seeded from the run seed.

Chain j's generator is ``np.random.default_rng(np.random.SeedSequence(seed).spawn(chains)[j])``,
and a chain depends on nothing else (the compiled moves draw from numba's generator, which the
sampler reseeds from the chain's Generator before every sweep), so the result is bit-for-bit
identical for the same seed whatever the number of worker processes (1 runs the chains in
this process), and whether they run here or on a Dask cluster (dask_chains.py). Worker processes load (or compile) every numba kernel in their initializer
(sampler.warmup), so no chain's time includes it.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import multiprocessing as mp
import os
import queue
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from services.segmenter.bparhmm.config import SamplerConfig
from services.segmenter.bparhmm.sampler import ARData, ChainState, FrozenSkills, Sampler, build_ar_data, warmup

logger = logging.getLogger(__name__)

#: progress(chain index, sweeps done by that chain, sweeps per chain)
ProgressFn = Callable[[int, int, int], None]

_PROGRESS_EVERY = 10
_worker_queue = None


@dataclass(frozen=True)
class ChainOutput:
    """What one chain hands back: its representative state and its trace.

    ``log_probs`` (iterations // trace_every,) joint log prob per recorded sweep,
    ``n_features`` the matching feature counts, ``kept_sweep`` the sweep of ``state``.
    """

    index: int
    state: ChainState
    log_prob: float
    kept_sweep: int
    log_probs: np.ndarray
    n_features: np.ndarray
    acceptance: dict[str, tuple[int, int]]
    #: (sweep, joint log prob, z (T,)) of the chain's kept sample at each config.checkpoints sweep
    checkpoints: tuple[tuple[int, float, np.ndarray], ...] = ()


def chain_seeds(seed: int, chains: int) -> list[np.random.SeedSequence]:
    """The per-chain seed sequences derived from the run seed."""
    return np.random.SeedSequence(int(seed)).spawn(chains)


def run_chain(sequences: list[np.ndarray], config: SamplerConfig, seed_seq: np.random.SeedSequence,
              index: int, library: FrozenSkills | None = None,
              progress: ProgressFn | None = None) -> ChainOutput:
    """Run one chain for ``config.iterations`` sweeps (pure: depends only on its arguments)."""
    data: ARData = build_ar_data(sequences, config.order, config.intercept)
    sampler = Sampler(data, config, np.random.default_rng(seed_seq), library=library)
    best_state, best_lp, best_sweep = None, -math.inf, -1
    lps, nfs = [], []
    marks = set(config.checkpoints)
    checkpoints = []
    for sweep in range(config.iterations):
        sampler.sweep()
        record = (sweep + 1) % config.trace_every == 0
        need_lp = record or (config.keep == "best" and sweep >= config.burn_in)
        lp = sampler.joint_log_prob() if need_lp else math.nan
        if record:
            lps.append(lp)
            nfs.append(sampler.K)
        if config.keep == "best" and sweep >= config.burn_in and lp > best_lp:
            best_state, best_lp, best_sweep = sampler.state.copy(), lp, sweep
        if sweep + 1 in marks:
            if best_state is None:
                checkpoints.append((sweep + 1, sampler.joint_log_prob(), sampler.z.copy()))
            else:
                checkpoints.append((sweep + 1, float(best_lp), best_state.z.copy()))
        if progress is not None and ((sweep + 1) % _PROGRESS_EVERY == 0 or sweep + 1 == config.iterations):
            progress(index, sweep + 1, config.iterations)
    if best_state is None:
        best_state, best_lp, best_sweep = sampler.state.copy(), sampler.joint_log_prob(), config.iterations - 1
    acceptance = {k: (sampler.moves.accepted.get(k, 0), v) for k, v in sampler.moves.proposed.items()}
    return ChainOutput(index=index, state=best_state, log_prob=float(best_lp), kept_sweep=best_sweep,
                       log_probs=np.asarray(lps), n_features=np.asarray(nfs, np.int64),
                       acceptance=acceptance, checkpoints=tuple(checkpoints))


def _init_worker(q) -> None:
    global _worker_queue
    _worker_queue = q
    warmup()  # compile / load every kernel once per process, before any chain starts


def _queue_progress(index: int, done: int, total: int) -> None:
    if _worker_queue is not None:
        _worker_queue.put((index, done, total))


def _worker(args) -> ChainOutput:
    sequences, config, seed_seq, index, library = args
    return run_chain(sequences, config, seed_seq, index, library, _queue_progress)


def run_chains(sequences: list[np.ndarray], config: SamplerConfig, seed: int, *,
               library: FrozenSkills | None = None, progress: ProgressFn | None = None,
               mp_context: str = "spawn") -> list[ChainOutput]:
    """Run ``config.chains`` chains, in ``config.workers`` processes, or as tasks on a Dask
    cluster (``config.executor = "dask"``: bparhmm/dask_chains.py); outputs ordered by index."""
    seeds = chain_seeds(seed, config.chains)
    if config.executor == "dask":
        from services.segmenter.bparhmm.dask_chains import run_chains_on_dask  # only then is distributed imported

        return run_chains_on_dask(sequences, config, seeds, library=library, progress=progress)
    workers = config.workers or min(config.chains, os.cpu_count() or 1)
    workers = max(1, min(workers, config.chains))
    if workers == 1:
        return [run_chain(sequences, config, s, j, library, progress) for j, s in enumerate(seeds)]
    ctx = mp.get_context(mp_context)
    q = ctx.Queue()
    outputs: dict[int, ChainOutput] = {}
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_init_worker,
                                initargs=(q,)) as pool:
        futures = [pool.submit(_worker, (sequences, config, s, j, library)) for j, s in enumerate(seeds)]
        pending = set(futures)
        latest = dict.fromkeys(range(config.chains), 0)  # sweeps each chain last reported
        try:
            while pending:
                done, pending = cf.wait(pending, timeout=0.2)
                if not _drain(q, progress, latest) and progress is not None:
                    # nothing new (the workers are still starting, or compiling on a first run):
                    # repeat a chain's last report, so a caller stopping (its progress raises)
                    # is not kept waiting until the first real one
                    progress(0, latest[0], config.iterations)
                for f in done:
                    out = f.result()
                    outputs[out.index] = out
        except BaseException:
            # interrupted (Ctrl-C, SIGTERM) or a chain failed: do not wait for the other chains
            for f in pending:
                f.cancel()
            for child in ctx.active_children():
                child.terminate()
            raise
        _drain(q, progress, latest)
    if progress is not None:
        # A worker's last report can still be in its queue's feeder when its result arrives;
        # report every chain's end from here, so the sequence of reports never depends on it.
        for j in range(config.chains):
            progress(j, config.iterations, config.iterations)
    return [outputs[j] for j in range(config.chains)]


def _drain(q, progress: ProgressFn | None, latest: dict[int, int]) -> bool:
    """Pass the workers' queued reports on; whether there were any."""
    any_item = False
    while True:
        try:
            item = q.get_nowait()
        except queue.Empty:
            return any_item
        any_item = True
        index, done, _total = item
        latest[index] = max(latest[index], done)
        if progress is not None:
            progress(*item)
