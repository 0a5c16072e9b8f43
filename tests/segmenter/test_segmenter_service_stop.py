"""The segmenter service stops promptly on SIGTERM in the middle of a long segmentation: it
reports the request failed (cancelled), stops its chain workers and exits 0, as
``docker compose stop`` expects within its 10 s grace period."""

from __future__ import annotations

import queue
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np

from schemas import messages as m
from schemas import topics
from schemas.geometry import Pose
from services.bus.config import BusConfig
from services.bus.node import Node
from tests.process_tree import all_gone, kill_alive, wait_for_chain_workers
from tests.segmenter.test_segmenter_pipeline import _demo

REPO_ROOT = Path(__file__).resolve().parents[2]
PERIOD_NS = 100_000_000


def _state(stamp_ns: int, row) -> m.RobotState:
    arm = m.ArmState(torso_from_tool=Pose.from_list(list(row[:7])), gripper_opening_m=float(row[7]))
    other = m.ArmState(torso_from_tool=Pose.from_list([0.3, -0.4, 0.1, 0, 0, 0, 1]), gripper_opening_m=0.0)
    return m.RobotState(stamp_ns=stamp_ns, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=arm, right=other)


def _next(q: queue.Queue, what: str, timeout_s: float = 60.0):
    try:
        return q.get(timeout=timeout_s)
    except queue.Empty:
        raise AssertionError(f"no {what} within {timeout_s:.0f} s") from None


def test_sigterm_cancels_a_running_segmentation(router_endpoint: str, tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    progress: queue.Queue = queue.Queue()
    demonstrations: queue.Queue = queue.Queue()
    stderr_path = tmp_path / "segmenter.stderr"
    with Node("test-segmenter-stop", BusConfig(connect=[router_endpoint])) as node:
        node.subscribe(topics.SEGMENTER_PROGRESS, lambda _topic, msg: progress.put(msg))
        node.subscribe(topics.DEMONSTRATION, lambda _topic, msg: demonstrations.put(msg))
        with stderr_path.open("wb") as stderr:
            proc = subprocess.Popen([sys.executable, "-m", "services.segmenter", "--connect", router_endpoint],
                                    cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=stderr)
            workers: list[int] = []
            try:
                pubs = {t: node.publisher(t) for t in (topics.ROBOT_STATE, topics.TELEOP_EVENT, topics.SEGMENT_REQUEST)}
                for pub in pubs.values():
                    assert pub.wait_for_subscribers(60.0), f"the segmenter never subscribed to {pub.topic.key}"
                t = 0
                # The segmenter assembles by sim-time stamps, whatever the interleaving of topics
                # (services/segmenter/assembly.py); each demonstration is waited for as it comes out.
                for k in range(2):
                    demo = _demo(k, rng)
                    pubs[topics.TELEOP_EVENT].publish(m.TeleopEvent(stamp_ns=t, kind="demo_start", arm="left"))
                    for row in demo.left:
                        pubs[topics.ROBOT_STATE].publish(_state(t, row))
                        t += PERIOD_NS
                    pubs[topics.TELEOP_EVENT].publish(m.TeleopEvent(stamp_ns=t, kind="demo_end"))
                    for _ in range(60):  # sim time runs on past perception's wait: the demonstration finishes
                        pubs[topics.ROBOT_STATE].publish(_state(t, demo.left[-1]))
                        t += PERIOD_NS
                    done = _next(demonstrations, f"Demonstration {k + 1}")
                    assert len(done.times_ns) == len(demo.times_ns), (len(done.times_ns), len(demo.times_ns))
                # The first sampling report is the gate's 10 % (3000 sweeps of both chains, about a
                # second on one free core): the chains are sampling, and 9 times that is left to run.
                iterations = 30_000
                pubs[topics.SEGMENT_REQUEST].publish(m.SegmentRequest(stamp_ns=t, request_id="long", chains=2, iterations=iterations))
                msg = _next(progress, "progress")
                assert msg.phase == "preprocessing" and msg.request_id == "long", msg
                assert msg.detail.startswith("2 demonstrations"), msg
                msg = _next(progress, "sampling progress", timeout_s=300.0)  # both chains are sampling
                assert (msg.phase, msg.iteration, msg.total_iterations) == ("sampling", iterations // 10, iterations), msg
                workers = wait_for_chain_workers(proc.pid, 2, timeout_s=10.0)
                assert len(workers) == 2, f"the chains report progress but the chain workers are {workers}"
                proc.send_signal(signal.SIGTERM)
                code = proc.wait(timeout=15.0)
                while True:  # any sampling reports already sent, then the cancellation
                    msg = _next(progress, "the failed report", timeout_s=10.0)
                    assert msg.phase in ("sampling", "failed"), msg
                    if msg.phase == "failed":
                        break
                assert "cancelled" in msg.detail
                assert all_gone(workers, timeout_s=10.0), "chain workers outlived the service"
            finally:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()
                kill_alive(workers)  # never leave sampling workers behind, even on failure
    log = stderr_path.read_text()
    assert code == 0, log
    assert "Traceback" not in log
