"""Under `lfd up`'s supervisor, the segmenter killed (SIGKILL) mid-segmentation is restarted and
re-runs the request that was in flight, with the demonstrations it had assembled, to the
same segmentation an uninterrupted run gives (same seed)."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from schemas import messages as m
from schemas import topics
from schemas.geometry import Pose
from services.bus.config import BusConfig
from services.bus.node import Node
from tests.process_tree import alive, kill_alive, wait_for_chain_workers
from tests.segmenter.test_segmenter_pipeline import _demo
from tools.launcher import REPO_ROOT
from tools.local_bus import free_loopback_port
from tools.supervisor import read_manifest

PERIOD_NS = 100_000_000


def _state(stamp_ns: int, row) -> m.RobotState:
    arm = m.ArmState(torso_from_tool=Pose.from_list(list(row[:7])), gripper_opening_m=float(row[7]))
    other = m.ArmState(torso_from_tool=Pose.from_list([0.3, -0.4, 0.1, 0, 0, 0, 1]), gripper_opening_m=0.0)
    return m.RobotState(stamp_ns=stamp_ns, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=arm, right=other)


def _lfd(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout)


def _until(q: queue.Queue, pred, timeout_s: float, what: str):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            msg = q.get(timeout=max(0.1, deadline - time.monotonic()))
        except queue.Empty:
            break
        if pred(msg):
            return msg
    raise AssertionError(f"{what}: not within {timeout_s:g} s")


def test_a_killed_segmenter_reruns_the_request_in_flight(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    up = _lfd("up", "segmenter", "--router", endpoint, "--logs", str(tmp_path))
    assert up.returncode == 0, up.stdout + up.stderr
    out: queue.Queue = queue.Queue()
    workers: list[int] = []
    try:
        with Node("teleop", BusConfig(connect=[endpoint])) as node:
            node.subscribe(topics.SEGMENTER_PROGRESS, lambda _t, msg: out.put(msg))
            node.subscribe(topics.SEGMENTATION, lambda _t, msg: out.put(msg))
            node.subscribe(topics.DEMONSTRATION, lambda _t, msg: out.put(msg))
            pubs = {t: node.publisher(t) for t in (topics.ROBOT_STATE, topics.TELEOP_EVENT, topics.SEGMENT_REQUEST)}
            for pub in pubs.values():
                assert pub.wait_for_subscribers(60.0)
            rng = np.random.default_rng(4)
            t = 0
            for k in range(2):
                demo = _demo(k, rng)
                pubs[topics.TELEOP_EVENT].publish(m.TeleopEvent(stamp_ns=t, kind="demo_start", arm="left"))
                for row in demo.left:
                    pubs[topics.ROBOT_STATE].publish(_state(t, row))
                    t += PERIOD_NS
                pubs[topics.TELEOP_EVENT].publish(m.TeleopEvent(stamp_ns=t, kind="demo_end"))
                for _ in range(60):  # sim time runs on past perception's wait: the demonstration ends
                    pubs[topics.ROBOT_STATE].publish(_state(t, demo.left[-1]))
                    t += PERIOD_NS
                _until(out, lambda x: isinstance(x, m.Demonstration), 60, f"demonstration {k}")
            pid = read_manifest(tmp_path)["segmenter"]["pid"]
            request = m.SegmentRequest(stamp_ns=t, request_id="r1", chains=2, iterations=250, seed=5)
            pubs[topics.SEGMENT_REQUEST].publish(request)
            _until(out, lambda x: isinstance(x, m.SegmenterProgress) and x.phase == "preprocessing", 60, "the segmentation starting")
            workers = wait_for_chain_workers(pid, 2, timeout_s=120.0)
            assert len(workers) == 2, "the chain workers never started"
            _until(out, lambda x: isinstance(x, m.SegmenterProgress) and x.phase == "sampling", 600, "sampling (a cold start compiles the sampler first)")
            os.kill(pid, signal.SIGKILL)
            again = _until(out, lambda x: isinstance(x, m.SegmenterProgress) and x.phase == "preprocessing", 120, "the restarted segmenter re-running r1")
            assert again.request_id == "r1" and "2 demonstrations" in again.detail, again
            resumed = _until(out, lambda x: isinstance(x, m.Segmentation), 300, "the re-run's segmentation")
            assert resumed.request_id == "r1" and resumed.seed == 5 and len(resumed.demos) == 2
            assert read_manifest(tmp_path)["segmenter"]["restarts"] == 1
            orphans = [w for w in workers if alive(w)]
            # the same request again, uninterrupted: the same segmentation
            pubs[topics.SEGMENT_REQUEST].publish(request.model_copy(update={"request_id": "r2"}))
            reference = _until(out, lambda x: isinstance(x, m.Segmentation), 300, "the uninterrupted segmentation")
    finally:
        kill_alive(workers)
        down = _lfd("down", "--logs", str(tmp_path))
    assert down.returncode == 0, down.stderr
    assert [d.model_dump() for d in resumed.demos] == [d.model_dump() for d in reference.demos]
    assert resumed.log_probability == reference.log_probability
    assert not orphans, f"chain workers {orphans} of the killed segmenter outlived it"
