"""Hand-built demonstrations, segmentations and a fake executor for the planner's FSA tests
(no simulator): the left tool moving through waypoints, a block that stays put, every segment
framed in the torso."""

from __future__ import annotations

import numpy as np

from schemas import messages as m
from schemas import topics as T
from schemas.geometry import Pose
from services.planner.config import ReplayConfig
from services.planner.replay import PlannerCore

HOME = [0.5, 0.2, 0.0, 0.0, 0.0, 0.0, 1.0, 0.08]
BLOCK = [0.6, 0.0, -0.2, 0.0, 0.0, 0.0, 1.0]


def state(stamp_ns: int, left: list[float]) -> m.RobotState:
    arm = lambda s: m.ArmState(torso_from_tool=Pose.from_list(s[:7]), gripper_opening_m=s[7])  # noqa: E731
    return m.RobotState(stamp_ns=stamp_ns, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=arm(left), right=arm(HOME))


def objects(stamp_ns: int, block=BLOCK) -> m.ObjectPoses:
    return m.ObjectPoses(stamp_ns=stamp_ns, objects=[m.ObjectPose(name="block", torso_from_object=Pose.from_list(block), visible=True)])


def demo(demo_id: str, waypoints: list[list[float]], per_segment: int = 5, block=BLOCK) -> tuple[m.Demonstration, list[tuple[int, int]]]:
    """The left tool going from home through each waypoint in turn, one segment per waypoint
    (its first sample the previous waypoint, its last this one)."""
    rows = []
    for a, b in zip([HOME, *waypoints], waypoints):
        rows += [list(np.asarray(a) + j / (per_segment - 1) * (np.asarray(b) - np.asarray(a))) for j in range(per_segment)]
    n = len(rows)
    demo = m.Demonstration(
        stamp_ns=0, demo_id=demo_id, start_ns=0, end_ns=(n - 1) * 100_000_000, times_ns=[k * 100_000_000 for k in range(n)],
        left=rows, right=[HOME] * n, active_arm=["left"] * n, object_poses={"block": [block] * n},
    )  # fmt: skip
    return demo, [(k * per_segment, (k + 1) * per_segment) for k in range(len(waypoints))]


def at(dx: float, gripper: float = 0.08) -> list[float]:
    return [HOME[0] + dx, *HOME[1:7], gripper]


def segmentation(rows: dict[str, tuple[m.Demonstration, list[tuple[int, int]], list[int]]], frame: str = "torso") -> m.Segmentation:
    """Every segment framed in ``frame`` (the torso by default)."""
    demos = []
    for demo_id, (_demo_msg, bounds, labels) in rows.items():
        segments = [m.Segment(start=s, end=e, label=lab, skill=f"left/{lab}@{frame}", frame=frame) for (s, e), lab in zip(bounds, labels)]
        demos.append(m.DemoSegmentation(demo_id=demo_id, arm="left", labels=[], segments=segments))
    return m.Segmentation(
        stamp_ns=0, request_id="seg1", demos=demos, seed=0, chains=1, iterations=1, log_probability=0.0, chain_log_probabilities=[],
        object_poses_at_start={d: r[0].first_seen_object_poses() for d, r in rows.items()},
    )  # fmt: skip


def observe(planner: PlannerCore, stamp_ns: int, left: list[float], block=BLOCK) -> list:
    """A robot state and object poses stamped ``stamp_ns`` (what a decision waits for); the outputs."""
    return planner.handle(state(stamp_ns, left)) + planner.handle(objects(stamp_ns, block))


class FakeExecutor:
    """Answers every skill request 'done' one second later; with ``moves`` the tool ends at the
    exemplar's last sample (subclasses decide otherwise in :meth:`tool_after`). The block stays put."""

    def __init__(self, moves: bool = True, block=BLOCK) -> None:
        self.moves, self.block, self.requests = moves, block, []

    def tool_after(self, request: m.SkillRequest, left: list[float]) -> list[float] | None:
        """The left arm's 8-D sample once ``request`` is done (``left`` before it); None stops answering."""
        return request.trajectory[-1] if self.moves else left

    def run(self, planner: PlannerCore, event: m.TeleopEvent, left: list[float]) -> list:
        """Send ``event``, then answer the planner until the replay ends; every output, in order."""
        stamp_ns = event.stamp_ns
        pending = planner.handle(event) + observe(planner, stamp_ns, left, self.block)
        seen = []
        while pending:
            topic, msg = pending.pop(0)
            seen.append((topic, msg))
            if topic is T.SKILL_REQUEST:
                self.requests.append(msg)
                stamp_ns += 1_000_000_000
                after = self.tool_after(msg, left)
                if after is None:
                    break
                left = after
                pending += planner.handle(state(stamp_ns, left))
                pending += planner.handle(m.ExecutorStatus(stamp_ns=stamp_ns, state="done", request_id=msg.request_id, arm="left"))
                pending += planner.handle(objects(stamp_ns, self.block))
        return seen


def core(rows, **config) -> PlannerCore:
    core = PlannerCore(ReplayConfig(**config))
    for demo, _b, _l in rows.values():
        assert core.handle(demo) == []
    core.handle(segmentation(rows))
    core.handle(objects(1))
    core.handle(state(1, HOME))
    return core


