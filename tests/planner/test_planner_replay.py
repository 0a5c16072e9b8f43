"""The planner's state machine on its ordered inputs, alone and driving the executor's core."""

from __future__ import annotations

import numpy as np
import pytest

from schemas import messages as m
from schemas import topics as T
from schemas.conversions import matrix_from_pose
from services.executor.config import ExecutorConfig
from services.executor.core import ExecutorCore
from services.executor.skill_config import SkillConfig
from services.planner.config import ReplayConfig
from services.planner.replay import PlannerCore


@pytest.fixture()
def inputs(synth):
    s = synth
    demos = [
        s.make_demo("d1", s.block(-0.04, -0.08), s.block(-0.10, 0.08)),
        s.make_demo("d2", s.block(0.0, 0.10), s.block(-0.15, -0.10)),
    ]
    seg = s.segmentation(s.demo_segmentation("d1"), s.demo_segmentation("d2"), demos=demos)
    now_red, now_green = s.block(-0.06, -0.12, 0.25), s.block(-0.12, 0.04, -0.2)
    return demos, seg, now_red, now_green


def _status(stamp_ns: int, state: str, request_id: str, detail: str = "") -> m.ExecutorStatus:
    return m.ExecutorStatus(stamp_ns=stamp_ns, state=state, request_id=request_id, arm="left", detail=detail)  # type: ignore[arg-type]


def _kinds(out):
    return [type(msg).__name__ for _t, msg in out]


def _loaded(inputs, synth, config: ReplayConfig = ReplayConfig()) -> PlannerCore:
    demos, seg, now_red, now_green = inputs
    core = PlannerCore(config)
    for msg in (*demos, seg, synth.object_poses(1, red_block=now_red, green_block=now_green)):
        assert core.handle(msg) == []
    return core


def test_replay_sends_skills_one_at_a_time_until_done(inputs, synth):
    _demos, _seg, now_red, now_green = inputs
    core = _loaded(inputs, synth)
    out = core.handle(m.TeleopEvent(stamp_ns=10, kind="replay_task"))
    assert _kinds(out) == ["TaskFSA", "PlannerStatus", "PlannerDecision", "PlannerStatus", "SkillRequest"]
    fsa, first = out[0][1], out[-1][1]
    assert fsa.variant == "sequence" and fsa.fsa_id == "replay1:d1" and len(fsa.nodes) == 5
    decision = out[2][1]
    assert (decision.node_id, decision.chosen, decision.rule, decision.request_id) == ("start", "s0", "fixed-order", "replay1-0")
    assert out[3][1].state == "running" and out[3][1].node_id == "s0"
    assert first.request_id == "replay1-0" and first.frame == "red_block" and first.stamp_ns == 10
    assert core.handle(_status(20, "executing", "replay1-0")) == []
    assert core.handle(_status(20, "done", "someone-else")) == []
    moved_green = synth.block(-0.14, 0.02, 0.1)
    core.handle(synth.object_poses(25, red_block=now_red, green_block=moved_green))
    out = core.handle(_status(30, "done", "replay1-0"))
    assert _kinds(out) == ["PlannerDecision", "PlannerStatus", "SkillRequest"]
    second = out[2][1]
    assert second.request_id == "replay1-1" and second.stamp_ns == 30
    np.testing.assert_allclose(matrix_from_pose(second.frame_pose_now), moved_green, atol=1e-12)
    third = core.handle(_status(40, "done", "replay1-1"))[2][1]
    assert third.frame == "torso"
    out = core.handle(_status(50, "done", "replay1-2"))
    assert _kinds(out) == ["PlannerDecision", "PlannerStatus"] and out[1][1].state == "done" and out[1][1].fsa_id == "replay1:d1"
    assert out[0][1].chosen == "end"
    again = core.handle(m.TeleopEvent(stamp_ns=60, kind="replay_task"))
    assert again[-1][1].request_id == "replay2-0", "a second replay has fresh request ids"


def test_refusal_fails_the_replay_and_stop_stops_it(inputs, synth):
    core = _loaded(inputs, synth)
    core.handle(m.TeleopEvent(stamp_ns=10, kind="replay_task"))
    out = core.handle(_status(20, "refused", "replay1-0", "goal unreachable: 40 mm off"))
    assert out[0][1].state == "failed" and "goal unreachable" in out[0][1].detail
    assert core.handle(_status(30, "done", "replay1-0")) == []

    core.handle(m.TeleopEvent(stamp_ns=40, kind="replay_task"))
    out = core.handle(m.TeleopEvent(stamp_ns=50, kind="stop"))
    assert [(type(msg).__name__, msg.state) for _t, msg in out] == [("PlannerStatus", "stopped")]
    assert core.handle(_status(60, "stopped", "replay2-0")) == []
    assert core.handle(_status(60, "done", "replay2-0")) == [], "nothing more is sent after a stop"


def test_no_answer_from_the_executor_times_out(inputs, synth, robot):
    core = _loaded(inputs, synth, ReplayConfig(skill_timeout_s=1.0))
    core.handle(m.TeleopEvent(stamp_ns=0, kind="replay_task"))
    robot.stamp_ns = 900_000_000
    assert core.handle(robot.state()) == []
    robot.stamp_ns = 1_100_000_000
    out = core.handle(robot.state())
    assert out[0][1].state == "failed" and "no answer" in out[0][1].detail


def test_replay_is_refused_with_the_reason(inputs, synth):
    demos, seg, now_red, _green = inputs
    core = PlannerCore()
    out = core.handle(m.TeleopEvent(stamp_ns=1, kind="replay_task"))
    assert _kinds(out) == ["PlannerStatus"] and out[0][1].state == "failed" and "no segmentation" in out[0][1].detail
    for msg in (*demos, seg, synth.object_poses(2, red_block=now_red, green_block=None)):
        core.handle(msg)
    out = core.handle(m.TeleopEvent(stamp_ns=3, kind="replay_task"))
    assert out[0][1].state == "failed" and "never seen by perception" in out[0][1].detail
    assert core.run is None


def test_planner_drives_the_executor_to_goals_moved_with_the_objects(inputs, synth, kin, robot):
    """Algorithm 1 end to end on the real PR2 kinematics: every skill ends at its frame-shifted goal."""
    demos, seg, now_red, now_green = inputs
    planner = _loaded(inputs, synth)
    executor = ExecutorCore(kin, ExecutorConfig(), SkillConfig())
    objects = synth.object_poses(0, red_block=now_red, green_block=now_green)
    expected = {
        "replay1-0": synth.tool_goal(now_red, synth.above_red)[:3, 3],
        "replay1-1": synth.tool_goal(now_green, synth.above_green)[:3, 3],
        "replay1-2": synth.home[:3, 3],
    }
    reached: dict[str, np.ndarray] = {}
    planner_status: list[m.PlannerStatus] = []

    def route(outputs, to_planner: bool) -> None:
        for topic, msg in outputs:
            if topic is T.JOINT_COMMAND:
                robot.apply(msg)
            elif topic is T.SKILL_REQUEST:
                route(executor.handle(msg), to_planner=True)
            elif topic is T.EXECUTOR_STATUS and to_planner:
                if msg.state == "done":
                    reached[msg.request_id] = robot.kin.torso_from_tool("left", robot.q["left"])[:3, 3]
                route(planner.handle(msg), to_planner=False)
            elif topic is T.PLANNER_STATUS:
                planner_status.append(msg)

    route(executor.handle(robot.state()), to_planner=True)
    planner.handle(objects)
    route(planner.handle(m.TeleopEvent(stamp_ns=robot.stamp_ns, kind="replay_task")), to_planner=False)
    for _ in range(3000):
        if planner.run is None:
            break
        state = robot.state()
        route(planner.handle(state), to_planner=False)
        route(executor.handle(state), to_planner=True)
        robot.step()
    assert planner_status[-1].state == "done", planner_status[-1].detail
    assert set(reached) == set(expected)
    for request_id, goal in expected.items():
        assert np.linalg.norm(reached[request_id] - goal) < 2e-3, request_id
    # The red block moved 4.5 cm from the demonstration: the reach followed it.
    assert np.linalg.norm(expected["replay1-0"] - np.asarray(demos[0].left[11][:3])) > 0.03
