"""The chains on a Dask cluster (SamplerConfig.executor = "dask", bparhmm/dask_chains.py).

A local cluster of two single-threaded worker processes stands in for other hosts: the same
small segmentation run here and through it gives bit-identical labels, traces and learned
skills (with and without a frozen library), and the segmenter service's core emits the same
messages; a stopped run (and a stopped service) stops its chains on the workers;
an unreachable scheduler, a scheduler without workers and a worker without this project fail
fast with a ClusterError, and so does a scheduler without it. Warm (the numba cache
compiled): 40-70 s on two shared cores under load.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from services.segmenter.bparhmm import SamplerConfig, SegmentationResult, fit
from services.segmenter.bparhmm.synthetic import ar_switching_set
from services.segmenter.errors import ClusterError, SegmentationCancelled
from services.segmenter.library import library_from_result, segment_with_library

distributed = pytest.importorskip("distributed")

#: a little above what connecting needs on loopback; every failure below must come within it
TIMEOUT_S = 3.0


def _local_cluster(**kwargs):
    """A LocalCluster, its start tried up to three times: distributed gives its IO-loop thread
    10 s to start and raises a bare AssertionError when a loaded machine is slower (seen once in
    a clean-clone CI; the test passed alone in 16 s). What these tests check starts after it."""
    for attempt in range(3):
        try:
            return distributed.LocalCluster(**kwargs)
        except AssertionError:
            if attempt == 2:
                raise
            time.sleep(2.0)


@pytest.fixture(scope="module")
def cluster():
    with _local_cluster(n_workers=2, processes=True, threads_per_worker=1, dashboard_address=":0") as c:
        yield c


@pytest.fixture(scope="module")
def sequences():
    seqs, _ = ar_switching_set(5, n_seq=3, T=150, D=2, n_states=3, per_seq=2, self_p=0.97)
    return seqs


def _on(cluster, config: SamplerConfig) -> SamplerConfig:
    return config.model_copy(update={"executor": "dask", "dask_scheduler": cluster.scheduler_address,
                                     "dask_connect_timeout_s": 30.0})


def _assert_identical(a: SegmentationResult, b: SegmentationResult) -> None:
    assert a.chosen_chain == b.chosen_chain and a.log_prob == b.log_prob
    assert len(a.labels) == len(b.labels) and all(np.array_equal(x, y) for x, y in zip(a.labels, b.labels))
    assert a.segments == b.segments and a.hyperparameters == b.hyperparameters
    for ta, tb in zip(a.traces, b.traces, strict=True):
        assert ta.kept_sweep == tb.kept_sweep and ta.acceptance == tb.acceptance
        np.testing.assert_array_equal(ta.log_probs, tb.log_probs)
        np.testing.assert_array_equal(ta.n_features, tb.n_features)
    for fa, fb in zip(a.features, b.features, strict=True):
        assert fa.library_id == fb.library_id and fa.owners == fb.owners
        np.testing.assert_array_equal(fa.A, fb.A)
        np.testing.assert_array_equal(fa.Sigma, fb.Sigma)


def test_dask_chains_are_bit_identical_to_local(cluster, sequences):
    config = SamplerConfig(chains=2, iterations=20, workers=1)
    reports: dict[str, list] = {"local": [], "dask": []}
    local = fit(sequences, config, seed=3, progress=lambda *r: reports["local"].append(r))
    remote = fit(sequences, _on(cluster, config), seed=3, progress=lambda *r: reports["dask"].append(r))
    _assert_identical(local, remote)
    assert set(reports["local"]) == set(reports["dask"])  # the same points (order across chains, repeats may differ)
    # against a frozen library: the skills travel to the workers too
    library = library_from_result(local)
    lib_local = segment_with_library(sequences[:1], library, config, seed=4, chains=2)
    lib_remote = segment_with_library(sequences[:1], library, _on(cluster, config), seed=4, chains=2)
    _assert_identical(lib_local, lib_remote)
    assert any(f.library_id for f in lib_remote.features)


def test_a_stopped_run_stops_its_chains_on_the_workers(cluster, sequences):
    long = _on(cluster, SamplerConfig(chains=2, iterations=5000))

    def stop(chain: int, done: int, total: int) -> None:
        raise SegmentationCancelled("cancelled: the segmenter is stopping")

    started = time.monotonic()
    with pytest.raises(SegmentationCancelled):
        fit(sequences, long, seed=1, progress=stop)
    assert time.monotonic() - started < 20.0
    # both single-threaded workers are free again: 5000 sweeps would hold them for minutes
    started = time.monotonic()
    fit(sequences, _on(cluster, SamplerConfig(chains=2, iterations=5)), seed=1)
    assert time.monotonic() - started < 20.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_unreachable_scheduler_fails_fast_and_clearly(sequences):
    address = f"tcp://127.0.0.1:{_free_port()}"
    config = SamplerConfig(chains=2, iterations=5, executor="dask", dask_scheduler=address, dask_connect_timeout_s=TIMEOUT_S)
    started = time.monotonic()
    with pytest.raises(ClusterError, match=f"cannot reach the Dask scheduler at {address} within 3 s"):
        fit(sequences, config, seed=1)
    assert time.monotonic() - started < TIMEOUT_S + 5.0  # margin for a loaded machine
    with pytest.raises(ClusterError, match="invalid Dask scheduler address"):
        fit(sequences, config.model_copy(update={"dask_scheduler": "nowhere://x"}), seed=1)
    with pytest.raises(ValueError, match="needs dask_scheduler"):
        SamplerConfig(executor="dask")


def _host_without_the_project(directory) -> dict[str, str]:
    """The environment of a process that cannot import this project, whatever the venv's
    editable install does: a ``sitecustomize`` on its PYTHONPATH refuses ``services``."""
    (directory / "sitecustomize.py").write_text(
        "import sys\n"
        "class _NoProject:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'services' or name.startswith('services.'):\n"
        "            raise ModuleNotFoundError(f'No module named {name!r} (this host lacks the project)')\n"
        "        return None\n"
        "sys.meta_path.insert(0, _NoProject())\n"
    )
    return dict(os.environ, PYTHONPATH=str(directory))


def test_no_workers_and_a_worker_without_the_project_fail_clearly(tmp_path, sequences):
    # a host that cannot import this project: the check says so
    with _local_cluster(n_workers=0, processes=True, dashboard_address=":0") as empty:
        config = SamplerConfig(chains=2, iterations=5, executor="dask", dask_scheduler=empty.scheduler_address,
                               dask_connect_timeout_s=TIMEOUT_S)
        started = time.monotonic()
        with pytest.raises(ClusterError, match="has no workers"):
            fit(sequences, config, seed=1)
        assert time.monotonic() - started < 2 * TIMEOUT_S + 5.0
        env = _host_without_the_project(tmp_path)
        worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", empty.scheduler_address,
                                   "--nthreads", "1", "--no-dashboard", "--no-nanny"],
                                  env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        try:
            with pytest.raises(ClusterError, match="cannot run the sampler.*install this project"):
                fit(sequences, config.model_copy(update={"dask_connect_timeout_s": 30.0}), seed=1)
        finally:
            worker.terminate()
            worker.wait(timeout=30)


def test_a_scheduler_without_the_project_fails_clearly(tmp_path, sequences):
    # the scheduler unpickles every task, so it needs this project too
    scheduler_file = tmp_path / "scheduler.json"
    env = _host_without_the_project(tmp_path)
    scheduler = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--port", "0", "--dashboard-address", ":0",
                                  "--scheduler-file", str(scheduler_file)],
                                 env=env, cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60.0
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(scheduler_file.read_text())["address"]
        config = SamplerConfig(chains=2, iterations=5, executor="dask", dask_scheduler=address, dask_connect_timeout_s=30.0)
        with pytest.raises(ClusterError, match="scheduler at .* cannot import this project"):
            fit(sequences, config, seed=1)
    finally:
        scheduler.terminate()
        scheduler.wait(timeout=30)


def _service_run(demos, sampler_update: dict, *, stop_when_sampling: bool = False) -> list:
    """What the segmenter service's core emits for one request over ``demos``."""
    from schemas import messages as m
    from services.segmenter.config import SegmenterConfig
    from services.segmenter.service import SegmenterCore

    cfg = SegmenterConfig()
    cfg.sampler = cfg.sampler.model_copy(update=sampler_update)
    out: list = []

    def emit(_topic, msg) -> None:
        out.append(msg)
        if stop_when_sampling and isinstance(msg, m.SegmenterProgress) and msg.phase == "sampling":
            core.stop.set()  # as SIGTERM does

    core = SegmenterCore(cfg, emit=emit)
    core.demos = list(demos)
    core.segment(m.SegmentRequest(stamp_ns=0, request_id="r1", seed=5))
    return out


def test_the_segmenter_service_gives_the_same_messages_and_stops_its_chains(cluster):
    from tests.segmenter.test_segmenter_pipeline import _demo

    rng = np.random.default_rng(3)
    demos = [_demo(k, rng) for k in range(3)]
    dask = {"executor": "dask", "dask_scheduler": cluster.scheduler_address}
    local = _service_run(demos, {"chains": 2, "iterations": 20, "workers": 1})
    remote = _service_run(demos, {"chains": 2, "iterations": 20, **dask})
    assert local[-1].phase == "done"
    assert [msg.model_dump() for msg in remote] == [msg.model_dump() for msg in local]  # progress, segmentation, done
    started = time.monotonic()
    stopped = _service_run(demos, {"chains": 2, "iterations": 5000, **dask}, stop_when_sampling=True)
    assert stopped[-1].phase == "failed" and "cancelled" in stopped[-1].detail
    assert time.monotonic() - started < 20.0
    started = time.monotonic()  # its chains have left the workers
    fit([np.cumsum(np.random.default_rng(0).normal(size=(60, 2)), axis=0)], _on(cluster, SamplerConfig(chains=2, iterations=5)), seed=1)
    assert time.monotonic() - started < 20.0
