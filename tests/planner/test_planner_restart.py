"""Under `lfd up`'s supervisor: the executor killed (SIGKILL) mid-replay fails the replay at once
(the router reports it left the bus), and the planner killed mid-replay, once restarted,
reports the replay it lost as failed."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import sys
import time
from pathlib import Path

from schemas import messages as m
from schemas import topics
from services.bus.config import BusConfig
from services.bus.node import Node
from tools.local_bus import free_loopback_port
from tools.supervisor import read_manifest

REPO_ROOT = Path(__file__).resolve().parents[2]

STAND_IN_EXECUTOR = "import sys, time; from services.bus import BusConfig, Node; n = Node('executor', BusConfig(connect=[sys.argv[1]])); print('up', flush=True); time.sleep(600)"


def _lfd(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout)


def _next(received: queue.Queue, kind: type, timeout_s: float = 60.0, where=lambda msg: True):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            msg = received.get(timeout=max(0.1, deadline - time.monotonic()))
        except queue.Empty:
            break
        if isinstance(msg, kind) and where(msg):
            return msg
    raise AssertionError(f"no {kind.__name__} within {timeout_s:g} s")


def test_a_killed_executor_fails_the_replay_and_a_restarted_planner_reports_the_lost_one(synth, tmp_path: Path) -> None:
    s = synth
    red, green = s.block(-0.05, -0.10), s.block(-0.10, 0.06)
    demo = s.make_demo("d1", red, green)
    seg = s.segmentation(s.demo_segmentation("d1"), demos=[demo])
    objects = s.object_poses(1, red_block=red, green_block=green)
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    up = _lfd("up", "planner", "--router", endpoint, "--logs", str(tmp_path))
    assert up.returncode == 0, up.stdout + up.stderr
    received: queue.Queue = queue.Queue()
    executor = None
    try:
        with Node("test-planner", BusConfig(connect=[endpoint])) as node:
            for t in (topics.SKILL_REQUEST, topics.PLANNER_STATUS, topics.PRESENCE):
                node.subscribe(t, lambda _topic, msg: received.put(msg))
            pubs = {t: node.publisher(t) for t in (topics.DEMONSTRATION, topics.SEGMENTATION, topics.OBJECT_POSES, topics.TELEOP_EVENT)}
            for pub in pubs.values():
                assert pub.wait_for_subscribers(60.0), f"the planner never subscribed to {pub.topic.key}"

            def start_replay(stamp_ns: int) -> m.SkillRequest:
                pubs[topics.DEMONSTRATION].publish(demo)
                pubs[topics.SEGMENTATION].publish(seg)
                pubs[topics.OBJECT_POSES].publish(objects)
                for attempt in range(20):  # inputs on different keys may overtake each other: ask again
                    pubs[topics.TELEOP_EVENT].publish(m.TeleopEvent(stamp_ns=stamp_ns + attempt, kind="replay_task"))
                    msg = _next(received, (m.SkillRequest, m.PlannerStatus), where=lambda x: isinstance(x, m.SkillRequest) or x.state == "failed")
                    if isinstance(msg, m.SkillRequest):
                        return msg
                raise AssertionError("the planner never started the replay")

            # 1. the executor (a stand-in holding its liveliness token) is killed mid-replay
            executor = subprocess.Popen([sys.executable, "-c", STAND_IN_EXECUTOR, endpoint], cwd=REPO_ROOT, stdout=subprocess.PIPE, text=True)
            assert executor.stdout is not None and executor.stdout.readline().strip() == "up"
            _next(received, m.Presence, where=lambda p: p.service == "executor" and p.alive)
            start_replay(10)
            executor.kill()
            executor.wait(10)
            failed = _next(received, m.PlannerStatus, 30, where=lambda p: p.state == "failed")
            assert "executor left the bus mid-replay" in failed.detail, failed

            # 2. the planner is killed mid-replay; restarted, it reports the replay lost
            running = start_replay(100)
            pid = read_manifest(tmp_path)["planner"]["pid"]
            os.kill(pid, signal.SIGKILL)
            gone = _next(received, m.Presence, 30, where=lambda p: p.service == "planner" and not p.alive)
            assert gone.stamp_ns == 0
            lost = _next(received, m.PlannerStatus, 90, where=lambda p: p.state == "failed")
            assert "lost: the planner restarted mid-replay" in lost.detail and lost.fsa_id and running.request_id.startswith(lost.fsa_id.split(":")[0]), lost
            assert read_manifest(tmp_path)["planner"]["restarts"] == 1
    finally:
        if executor is not None and executor.poll() is None:
            executor.kill()
        down = _lfd("down", "--logs", str(tmp_path))
    assert down.returncode == 0, down.stderr
    assert "planner crashed (killed by SIGKILL)" in (tmp_path / "supervisor.log").read_text()
