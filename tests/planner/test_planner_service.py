"""The planner service over a real Zenoh router: a subprocess that replays on request, sends the
first skill, fails the replay when the executor refuses it, and exits cleanly on SIGINT."""

from __future__ import annotations

import queue
import subprocess
import sys
from pathlib import Path

from schemas import messages as m
from schemas import topics
from services.bus.config import BusConfig
from services.bus.node import Node
from tests.conftest import interrupt

REPO_ROOT = Path(__file__).resolve().parents[2]


def test_planner_service_end_to_end(router_endpoint: str, synth, tmp_path: Path) -> None:
    s = synth
    red, green = s.block(-0.05, -0.10), s.block(-0.10, 0.06)
    demo = s.make_demo("d1", red, green)
    seg = s.segmentation(s.demo_segmentation("d1"), demos=[demo])
    objects = s.object_poses(1, red_block=red, green_block=green)
    received: queue.Queue = queue.Queue()

    stderr_path = tmp_path / "planner.stderr"
    with Node("test-planner", BusConfig(connect=[router_endpoint])) as node:
        for t in (topics.TASK_FSA, topics.SKILL_REQUEST, topics.PLANNER_STATUS):
            node.subscribe(t, lambda _topic, msg: received.put(msg))
        with stderr_path.open("wb") as stderr:
            proc = subprocess.Popen(
                [sys.executable, "-m", "services.planner", "--connect", router_endpoint],
                cwd=REPO_ROOT,
                stdout=subprocess.DEVNULL,
                stderr=stderr,
            )
            try:
                pubs = {t: node.publisher(t) for t in (topics.DEMONSTRATION, topics.SEGMENTATION, topics.OBJECT_POSES, topics.TELEOP_EVENT, topics.EXECUTOR_STATUS)}
                for pub in pubs.values():
                    assert pub.wait_for_subscribers(60.0), f"the planner never subscribed to {pub.topic.key}"
                pubs[topics.DEMONSTRATION].publish(demo)
                pubs[topics.SEGMENTATION].publish(seg)
                pubs[topics.OBJECT_POSES].publish(objects)
                request = None
                for attempt in range(20):  # inputs on different keys may overtake each other: ask again
                    pubs[topics.TELEOP_EVENT].publish(m.TeleopEvent(stamp_ns=10 + attempt, kind="replay_task"))
                    while True:
                        msg = received.get(timeout=30.0)
                        if isinstance(msg, m.SkillRequest):
                            request = msg
                            break
                        if isinstance(msg, m.PlannerStatus) and msg.state == "failed":
                            break
                    if request is not None:
                        break
                assert request is not None and request.request_id.endswith("-0") and request.frame == "red_block"
                pubs[topics.EXECUTOR_STATUS].publish(
                    m.ExecutorStatus(stamp_ns=50, state="refused", request_id=request.request_id, arm="left", detail="goal unreachable")
                )
                while True:
                    msg = received.get(timeout=30.0)
                    if isinstance(msg, m.PlannerStatus) and msg.state == "failed":
                        break
                assert "goal unreachable" in msg.detail and msg.stamp_ns == 50
            finally:
                code = interrupt(proc)
    log = stderr_path.read_text()
    assert code == 0, log
    assert "Traceback" not in log
