"""Algorithm 1 and the learned FSA (one demonstration: a chain) on the SAPIEN PR2: a hand-built
pick-and-place demonstration (in ``demo-1``) is replayed by the planner and executor cores in a
novel configuration, and the task's own success predicate holds. No perception or segmenter: object poses are the simulator's, the segments and
their frames are given (reach and grasp-and-lift in the red block's frame, place and release
in the green block's, return home in the torso's). The gripper is recorded as a measured
demonstration would be: the block's width while it is held.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from schemas import messages as m
from schemas import topics as T
from schemas.conversions import matrix_from_pose, pose_from_matrix
from services.executor.config import ExecutorConfig
from services.executor.core import ExecutorCore
from services.executor.skill_config import SkillConfig
from services.planner.replay import PlannerCore

SAMPLES_PER_STEP = 12
HELD_OPENING_M = 0.045  # the red block's width
OPEN_M = 0.08
#: (from waypoint, to waypoint, frame) of each segment
SEGMENTS = [(0, 2, "red_block"), (2, 4, "red_block"), (4, 6, "green_block"), (6, 7, "green_block"), (7, 9, "torso")]

sapien_world = pytest.importorskip("sim.world")


def _sample(pose: np.ndarray, gripper_m: float) -> np.ndarray:
    return np.array([*pose[:3, 3], *Rotation.from_matrix(pose[:3, :3]).as_quat(), gripper_m])


def _top_down(position) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("y", np.pi / 2).as_matrix()  # tool x (approach) pointing down
    out[:3, 3] = position
    return out


def build_demonstration(home: np.ndarray, red: np.ndarray, green: np.ndarray) -> tuple[m.Demonstration, m.Segmentation]:
    """Waypoints of a scripted pick-and-place, joined by cosine-timed segments at 10 Hz."""
    rc, gc = red[:3, 3], green[:3, 3]
    place_z = gc[2] + 0.035 + 0.0225 + 0.004
    waypoints = [
        (home, OPEN_M),
        (_top_down(rc + [0, 0, 0.10]), OPEN_M),
        (_top_down(rc), OPEN_M),
        (_top_down(rc), HELD_OPENING_M),
        (_top_down(rc + [0, 0, 0.15]), HELD_OPENING_M),
        (_top_down([gc[0], gc[1], place_z + 0.10]), HELD_OPENING_M),
        (_top_down([gc[0], gc[1], place_z]), HELD_OPENING_M),
        (_top_down([gc[0], gc[1], place_z]), OPEN_M),
        (_top_down([gc[0], gc[1], place_z + 0.10]), OPEN_M),
        (home, OPEN_M),
    ]
    rows = [_sample(*waypoints[0])]
    bounds = [0]
    for (a, ga), (b, gb) in zip(waypoints, waypoints[1:]):
        x0, x1 = _sample(a, ga), _sample(b, gb)
        q0 = Rotation.from_quat(x0[3:7])
        rel = (Rotation.from_quat(x1[3:7]) * q0.inv()).as_rotvec()
        for k in range(1, SAMPLES_PER_STEP + 1):
            s = (1 - np.cos(np.pi * k / SAMPLES_PER_STEP)) / 2
            x = x0 + s * (x1 - x0)
            x[3:7] = (Rotation.from_rotvec(s * rel) * q0).as_quat()
            rows.append(x)
        bounds.append(len(rows) - 1)
    n = len(rows)
    demo = m.Demonstration(
        stamp_ns=0, demo_id="d1", start_ns=0, end_ns=(n - 1) * 100_000_000, times_ns=[k * 100_000_000 for k in range(n)],
        left=np.array(rows).tolist(), right=[_sample(home, OPEN_M).tolist()] * n, active_arm=["left"] * n,
        object_poses={"red_block": [pose_from_matrix(red).as_list()] * n, "green_block": [pose_from_matrix(green).as_list()] * n},
    )  # fmt: skip
    segments = [
        m.Segment(start=bounds[a], end=bounds[b] + (1 if b == len(waypoints) - 1 else 0), label=i, skill=f"left/{i}@{f}", frame=f)
        for i, (a, b, f) in enumerate(SEGMENTS)
    ]
    seg = m.Segmentation(
        stamp_ns=0, request_id="s", demos=[m.DemoSegmentation(demo_id="d1", arm="left", labels=[0] * n, segments=segments)],
        seed=0, chains=1, iterations=1, log_probability=0.0, chain_log_probabilities=[0.0],
        object_poses_at_start={"d1": demo.first_seen_object_poses()},
    )  # fmt: skip
    return demo, seg


@pytest.mark.slow
@pytest.mark.parametrize("method", ["sequence", "fsa-split"])
def test_pick_place_replays_in_a_novel_configuration(kin, method):
    from services.simulator.core import SimulatorCore

    world = sapien_world.World()
    sim = SimulatorCore(world, camera_rate_hz=0, ground_truth_rate_hz=0)
    first = sim.reset("pick-place", config="demo-1")
    home = matrix_from_pose(next(x for _t, x in first if isinstance(x, m.RobotState)).left.torso_from_tool)
    demo, seg = build_demonstration(home, world.object_pose("red_block"), world.object_pose("green_block"))

    outputs = sim.reset("pick-place", seed=3)
    planner = PlannerCore()
    executor = ExecutorCore(kin, ExecutorConfig(), SkillConfig())
    planner.handle(demo)
    planner.handle(seg)
    ends: list[m.PlannerStatus] = []
    done: list[m.ExecutorStatus] = []

    def objects() -> m.ObjectPoses:
        return m.ObjectPoses(
            stamp_ns=sim.now_ns,
            objects=[m.ObjectPose(name=n, torso_from_object=pose_from_matrix(world.object_pose(n)), visible=True) for n in ("red_block", "green_block")],
        )

    def route(out, from_executor: bool) -> None:
        for topic, msg in out:
            if topic is T.JOINT_COMMAND:
                sim.enqueue(msg)
            elif topic is T.SKILL_REQUEST:
                route(executor.handle(msg), True)
            elif topic is T.EXECUTOR_STATUS and from_executor:
                done.extend([msg] if msg.state == "done" else [])
                route(planner.handle(msg), False)
            elif topic is T.PLANNER_STATUS and msg.state in ("done", "failed", "stopped"):
                ends.append(msg)

    for _t, msg in outputs:
        planner.handle(msg)
        route(executor.handle(msg), True)
    planner.handle(objects())
    route(planner.handle(m.TeleopEvent(stamp_ns=sim.now_ns, kind="replay_task", method=method)), False)
    for tick in range(4000):
        if ends:
            break
        if tick % 10 == 0:
            route(planner.handle(objects()), False)  # perception at 10 Hz (an FSA decision may wait for it)
        for _t, msg in sim.tick():
            route(planner.handle(msg), False)
            route(executor.handle(msg), True)
    for _ in range(100):  # let the block come to rest
        sim.tick()
    assert ends and ends[0].state == "done", ends
    assert len(done) == len(SEGMENTS) and all("settled" in s.detail and "not settled" not in s.detail for s in done)
    assert world.success()
