"""The chains as tasks on a Dask distributed cluster (``SamplerConfig.executor = "dask"``).

Each chain is one task, given exactly what a local chain is given (the sequences, the config,
its ``SeedSequence`` from :func:`~services.segmenter.bparhmm.chains.chain_seeds`, its index
and the frozen library) and running the same :func:`~services.segmenter.bparhmm.chains.run_chain`,
so its output is bit-for-bit the local one, provided every worker runs the same code on the
same numerical stack and CPU target: that is checked before any chain is submitted
(:func:`worker_environment`). docs/cluster.md says how to set a cluster up.

Progress: a chain's task logs ``(chain, sweeps done, sweeps per chain)`` as a Dask event
(``Worker.log_event``, tagged with its run) every time a local chain would report; this
client subscribes to the topic and calls ``progress`` from the calling thread, as the local
executor does.
Cancellation: when ``progress`` raises (the segmenter is stopping) or anything else
interrupts the run, the run's :class:`distributed.Event` is set, which every chain checks at
its progress points and stops at, and the futures are cancelled.

Failures are :class:`~services.segmenter.errors.ClusterError`: a scheduler not reached within
``dask_connect_timeout_s``, no worker within that time, a worker that cannot import this
project or runs another version of it.
"""

from __future__ import annotations

import hashlib
import logging
import platform
import queue
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from services.segmenter.bparhmm.chains import ChainOutput, ProgressFn, run_chain
from services.segmenter.bparhmm.config import SamplerConfig
from services.segmenter.bparhmm.sampler import FrozenSkills
from services.segmenter.errors import ClusterError

logger = logging.getLogger(__name__)

#: the numerical stack a chain's result depends on (with the sampler's code and the CPU target)
_PACKAGES = ("numpy", "numba", "llvmlite", "scipy")
#: how long (s) the client waits for the inbox before looking again (no busy wait; Ctrl-C works)
_POLL_S = 1.0
#: the Dask event topic of every run's progress, ``[run id, chain, sweeps done, sweeps per chain]``
#: (one topic: the scheduler keeps a bounded log per topic, which a topic per run would grow)
PROGRESS_TOPIC = "lfd-chain-progress"


class ChainStopped(Exception):
    """Raised inside a chain's task when its run was cancelled (the run's Event is set)."""


def worker_environment() -> dict[str, str]:
    """What a chain's result depends on besides its arguments: the sampler's code (a hash of
    ``services/segmenter/bparhmm/*.py``), Python and the numerical packages, and the CPU
    target numba compiles for (``NUMBA_CPU_NAME`` / ``NUMBA_CPU_FEATURES`` or the host's:
    the fast-math reductions vectorise to its width)."""
    import llvmlite.binding as ll
    from numba.core import codegen
    from numba.core import config as numba_config

    digest = hashlib.sha256()
    for path in sorted(Path(__file__).parent.glob("*.py")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes() + b"\0")
    env = {"sampler_sha256": digest.hexdigest(), "python": platform.python_version()}
    for name in _PACKAGES:
        try:
            env[name] = version(name)
        except PackageNotFoundError:
            env[name] = "missing"
    env["cpu_name"] = numba_config.CPU_NAME or ll.get_host_cpu_name()
    env["cpu_features"] = numba_config.CPU_FEATURES or codegen.get_host_cpu_features()
    return env


def _chain_task(payload: tuple[list[np.ndarray], FrozenSkills | None], config: SamplerConfig,
                seed_seq: np.random.SeedSequence, index: int, run_id: str, stop_name: str) -> ChainOutput:
    """One chain on a worker: :func:`run_chain`, reporting progress as Dask events."""
    from distributed import Event, get_worker

    sequences, library = payload
    worker = get_worker()
    stop = Event(stop_name)

    def progress(chain: int, done: int, total: int) -> None:
        worker.log_event(PROGRESS_TOPIC, [run_id, chain, done, total])
        if stop.is_set():
            raise ChainStopped(f"chain {chain} stopped at sweep {done}: its run was cancelled")

    return run_chain(sequences, config, seed_seq, index, library, progress)


def connect(config: SamplerConfig):
    """A :class:`distributed.Client` of the configured scheduler with at least one worker, the
    scheduler and every worker checked (:func:`check_scheduler`, :func:`check_workers`).
    ClusterError within ``dask_connect_timeout_s`` for an unreachable scheduler, twice that for
    one without workers (connecting, then waiting for a worker)."""
    try:
        from distributed import Client
    except ImportError as exc:
        raise ClusterError(f"executor 'dask' needs the dask[distributed] package here: {exc}") from None
    address, timeout_s = config.dask_scheduler, config.dask_connect_timeout_s
    if not address:
        raise ClusterError("executor 'dask' needs dask_scheduler, the scheduler's address (e.g. tcp://host:8786)")
    try:
        client = Client(address, timeout=timeout_s, set_as_default=False)
    except ValueError as exc:
        raise ClusterError(f"invalid Dask scheduler address {address!r}: {exc}") from None
    except (OSError, TimeoutError) as exc:
        raise ClusterError(
            f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s ({type(exc).__name__}: {exc}); "
            "is `dask scheduler` running there and the port open? (docs/cluster.md)") from None
    try:
        check_scheduler(client)
        try:
            client.wait_for_workers(1, timeout=timeout_s)
        except (OSError, TimeoutError) as exc:
            raise ClusterError(f"the Dask scheduler at {address} has no workers after {timeout_s:g} s "
                               f"({type(exc).__name__}); start `dask worker {address}` on the compute hosts") from None
        check_workers(client)
    except BaseException:
        client.close(timeout=timeout_s)
        raise
    return client


def check_scheduler(client) -> None:
    """ClusterError unless the scheduler imports this project (it unpickles every task)."""
    try:
        client.run_on_scheduler(worker_environment)
    except Exception as exc:
        raise ClusterError(f"the Dask scheduler at {client.scheduler.address} cannot import this project "
                           f"({type(exc).__name__}: {exc}); it unpickles every task: start `dask scheduler` from this "
                           "project's venv (docs/cluster.md)") from None


def check_workers(client) -> None:
    """ClusterError unless every worker imports this project and matches this process's
    :func:`worker_environment` (otherwise its chains could differ from local ones)."""
    want = worker_environment()
    found = client.run(worker_environment, on_error="return")
    problems = []
    for address, env in sorted(found.items()):
        if isinstance(env, BaseException):
            problems.append(f"{address} cannot run the sampler ({type(env).__name__}: {env}); install this project "
                            "there (pip install -e . with deploy/requirements.lock, or PYTHONPATH) and start the worker again")
            continue
        differ = [f"{k} {env.get(k)!r} (here {v!r})" for k, v in want.items() if env.get(k) != v and k != "cpu_features"]
        if env.get("cpu_features") != want["cpu_features"]:
            differ.append("cpu_features (see NUMBA_CPU_FEATURES)")
        if differ:
            problems.append(f"{address} differs: " + ", ".join(differ))
    if problems:
        raise ClusterError("the Dask workers cannot give the chains a local run would: " + "; ".join(problems)
                           + " (docs/cluster.md: the same checkout and lock on every host, the same NUMBA_CPU_NAME)")


def run_chains_on_dask(sequences: list[np.ndarray], config: SamplerConfig, seeds: list[np.random.SeedSequence], *,
                       library: FrozenSkills | None = None, progress: ProgressFn | None = None) -> list[ChainOutput]:
    """Run chain j with ``seeds[j]`` as a task on the cluster; outputs ordered by index."""
    client = connect(config)
    try:
        info = client.scheduler_info()
        logger.info("running %d chains on the Dask cluster at %s (%d workers)", len(seeds), config.dask_scheduler,
                    len(info.get("workers", {})))
        return _run(client, sequences, config, seeds, library, progress)
    finally:
        client.close(timeout=config.dask_connect_timeout_s)


def _run(client, sequences, config: SamplerConfig, seeds, library, progress: ProgressFn | None) -> list[ChainOutput]:
    from distributed import Event

    run_id = client.id  # one client per run
    stop = Event(f"lfd-chain-stop-{run_id}", client=client)
    inbox: queue.SimpleQueue = queue.SimpleQueue()

    def on_event(event) -> None:  # (scheduler time, message), on the client's event loop
        if event[1][0] == run_id:
            inbox.put(("progress", tuple(event[1][1:])))

    client.subscribe_topic(PROGRESS_TOPIC, on_event)
    [payload] = client.scatter([(sequences, library)], hash=False)
    futures = [client.submit(_chain_task, payload, config, s, j, run_id, stop.name, key=f"lfd-chain-{j}-{run_id}", pure=False)
               for j, s in enumerate(seeds)]
    for f in futures:
        f.add_done_callback(lambda f: inbox.put(("done", f)))
    outputs: dict[int, ChainOutput] = {}
    try:
        while len(outputs) < len(futures):
            try:
                kind, item = inbox.get(timeout=_POLL_S)
            except queue.Empty:
                continue
            if kind == "progress":
                if progress is not None:
                    progress(*item)
            else:
                out = _result(item, config)
                outputs[out.index] = out
    except BaseException:
        # stopping (progress raised), interrupted, or a chain failed: stop the other chains
        try:
            stop.set()
            client.cancel(futures, force=True)
        except Exception as exc:  # the scheduler may be the reason we are here
            logger.warning("could not cancel the chains on the cluster: %s", exc)
        raise
    finally:
        try:
            client.unsubscribe_topic(PROGRESS_TOPIC)
        except Exception as exc:  # a closed connection: nothing left to unsubscribe from
            logger.debug("unsubscribing from %s: %s", PROGRESS_TOPIC, exc)
    if progress is not None:
        # as the local executor: a chain's last event may arrive after its result
        for j in range(len(seeds)):
            progress(j, config.iterations, config.iterations)
    return [outputs[j] for j in range(len(seeds))]


def _result(future, config: SamplerConfig) -> ChainOutput:
    from distributed.client import FutureCancelledError
    from distributed.scheduler import KilledWorker

    try:
        return future.result()
    except (FutureCancelledError, KilledWorker, OSError) as exc:
        raise ClusterError(f"a chain was lost on the Dask cluster at {config.dask_scheduler} "
                           f"({type(exc).__name__}: {exc})") from None
    except (ImportError, RuntimeError) as exc:
        cause = exc if isinstance(exc, ImportError) else exc.__cause__
        if not isinstance(cause, ImportError):
            raise
        raise ClusterError(f"the Dask cluster at {config.dask_scheduler} cannot import the sampler ({cause}); install "
                           "this project on the scheduler's and every worker's host (docs/cluster.md)") from None
