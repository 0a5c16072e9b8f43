"""The executor service over a real Zenoh router: a skill request becomes a published DMP plan,
'executing' status and skill joint commands; a stop event gives a 'stopped' status and a hold
command; SIGINT exits cleanly."""

from __future__ import annotations

import queue
import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from robot.kinematics import TOP_DOWN_SEED, Pr2Kinematics
from robot.model import ARM_JOINTS
from schemas import messages as m
from schemas import topics
from schemas.conversions import pose_from_matrix
from services.bus.config import BusConfig
from services.bus.node import Node
from tests.conftest import interrupt

REPO_ROOT = Path(__file__).resolve().parents[2]
PERIOD_NS = 10_000_000


def _state(kin: Pr2Kinematics, stamp_ns: int) -> m.RobotState:
    arms = {a: m.ArmState(torso_from_tool=pose_from_matrix(kin.torso_from_tool(a, TOP_DOWN_SEED[a])), gripper_opening_m=0.08) for a in m.ARMS}
    return m.RobotState(
        stamp_ns=stamp_ns,
        joint_names=[*ARM_JOINTS["left"], *ARM_JOINTS["right"]],
        joint_positions_rad=[*TOP_DOWN_SEED["left"], *TOP_DOWN_SEED["right"]],
        joint_velocities_rad_s=[0.0] * 14,
        **arms,
    )


def _request(kin: Pr2Kinematics, request_id: str) -> m.SkillRequest:
    t0 = kin.torso_from_tool("left", TOP_DOWN_SEED["left"])
    times = np.linspace(0.0, 1.0, 11)
    s = (1.0 - np.cos(np.pi * times)) / 2.0
    traj = np.column_stack([t0[:3, 3] + s[:, None] * [0.0, -0.1, 0.0], np.tile(Rotation.from_matrix(t0[:3, :3]).as_quat(), (11, 1)), np.full(11, 0.08)])
    return m.SkillRequest(
        stamp_ns=0, request_id=request_id, arm="left", skill="left/0", exemplar=m.ExemplarRef(demo_id="d", arm="left", segment_index=0),
        times_s=times.tolist(), trajectory=traj.tolist(), frame="torso",
    )  # fmt: skip


def _next(received: queue.Queue, kind: type, timeout_s: float = 30.0):
    while True:
        msg = received.get(timeout=timeout_s)
        if isinstance(msg, kind):
            return msg


def test_executor_service_runs_and_stops_a_skill(router_endpoint: str, tmp_path: Path) -> None:
    kin = Pr2Kinematics()
    plans: queue.Queue = queue.Queue()
    statuses: queue.Queue = queue.Queue()
    commands: queue.Queue = queue.Queue()
    stderr_path = tmp_path / "executor.stderr"
    with Node("test-executor", BusConfig(connect=[router_endpoint])) as node:
        node.subscribe(topics.DMP_PLAN, lambda _t, msg: plans.put(msg))
        node.subscribe(topics.EXECUTOR_STATUS, lambda _t, msg: statuses.put(msg))
        node.subscribe(topics.JOINT_COMMAND, lambda _t, msg: commands.put(msg))
        with stderr_path.open("wb") as stderr:
            proc = subprocess.Popen(
                [sys.executable, "-m", "services.executor", "--connect", router_endpoint], cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=stderr
            )
            try:
                pubs = {t: node.publisher(t) for t in (topics.ROBOT_STATE, topics.SKILL_REQUEST, topics.TELEOP_EVENT)}
                for pub in pubs.values():
                    assert pub.wait_for_subscribers(60.0), f"the executor never subscribed to {pub.topic.key}"
                stamp = 0
                started = None
                for attempt in range(20):  # the state may arrive after the request (different keys): ask again
                    pubs[topics.ROBOT_STATE].publish(_state(kin, stamp))
                    pubs[topics.SKILL_REQUEST].publish(_request(kin, f"r{attempt}"))
                    status = _next(statuses, m.ExecutorStatus)
                    if status.state == "executing":
                        started = status
                        break
                    assert status.state == "refused" and "no robot state" in status.detail, status
                assert started is not None
                plan = _next(plans, m.DmpPlan)
                assert plan.request_id == started.request_id and plan.converged and len(plan.trajectory) >= 11
                for _ in range(5):
                    stamp += PERIOD_NS
                    pubs[topics.ROBOT_STATE].publish(_state(kin, stamp))
                    cmd = _next(commands, m.JointCommand)
                    assert cmd.source == "skill" and cmd.stamp_ns == stamp + PERIOD_NS
                pubs[topics.TELEOP_EVENT].publish(m.TeleopEvent(stamp_ns=stamp, kind="stop"))
                stopped = _next(statuses, m.ExecutorStatus)
                assert stopped.state == "stopped" and stopped.request_id == started.request_id
                stamp += PERIOD_NS
                pubs[topics.ROBOT_STATE].publish(_state(kin, stamp))
                hold = _next(commands, m.JointCommand)
                assert hold.source == "hold"
                np.testing.assert_allclose(hold.joint_positions_rad, TOP_DOWN_SEED["left"])
            finally:
                code = interrupt(proc)
    log = stderr_path.read_text()
    assert code == 0, log
    assert "Traceback" not in log
