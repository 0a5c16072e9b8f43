"""Synthetic pick-and-place demonstrations for the planner tests (no simulator, no download).

A demonstration (left arm, 10 Hz) has three segments: reach above the red block (frame
red_block), carry to above the green block (frame green_block), return home (frame torso).
Waypoints are relative to the blocks' poses at the demonstration's start, so frame
detection's premise holds exactly. Home is the left tool pose at ``TOP_DOWN_SEED``, and every
waypoint is within the PR2's reach from there.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.kinematics import TOP_DOWN_SEED, Pr2Kinematics
from schemas import messages as m
from schemas.conversions import pose_from_matrix

SEGMENT_SAMPLES = 12
#: tool goal relative to each block (object frame), m
ABOVE_RED_M = np.array([0.0, 0.0, 0.06])
ABOVE_GREEN_M = np.array([0.0, 0.0, 0.09])


@pytest.fixture(scope="session")
def kin() -> Pr2Kinematics:
    return Pr2Kinematics()


@pytest.fixture(scope="session")
def home(kin) -> np.ndarray:
    """(4, 4) the left tool's home pose."""
    return kin.torso_from_tool("left", TOP_DOWN_SEED["left"])


def block(home: np.ndarray, dx: float, dy: float, yaw: float = 0.0) -> np.ndarray:
    """(4, 4) a block pose on a plane 12 cm below home, offset (dx, dy) and yawed."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("z", yaw).as_matrix()
    out[:3, 3] = home[:3, 3] + [dx, dy, -0.12]
    return out


def tool_goal(torso_from_block: np.ndarray, home: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """(4, 4) the tool above a block: home orientation turned with the block, offset in its frame."""
    block_from_tool = np.eye(4)
    block_from_tool[:3, :3] = home[:3, :3]
    block_from_tool[:3, 3] = offset_m
    return torso_from_block @ block_from_tool


def _sample(pose: np.ndarray, gripper_m: float) -> np.ndarray:
    return np.array([*pose[:3, 3], *Rotation.from_matrix(pose[:3, :3]).as_quat(), gripper_m])


def _segment(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    """(n, 8) from sample a to sample b (both included), cosine timing, slerp orientation."""
    s = (1.0 - np.cos(np.pi * np.arange(n) / (n - 1))) / 2.0
    rot = Rotation.from_quat([a[3:7], b[3:7]])
    rel = (rot[1] * rot[0].inv()).as_rotvec()
    out = np.empty((n, 8))
    out[:, :3] = a[:3] + s[:, None] * (b[:3] - a[:3])
    out[:, 3:7] = (Rotation.from_rotvec(s[:, None] * rel) * rot[0]).as_quat()
    out[:, 7] = a[7] + s * (b[7] - a[7])
    return out


def make_demo(
    demo_id: str, home: np.ndarray, red: np.ndarray, green: np.ndarray, *, red_first_seen: int = 0, is_correction: bool = False
) -> m.Demonstration:
    """A 3-segment demonstration (3 * SEGMENT_SAMPLES samples) with static blocks; each
    segment ends exactly at its waypoint (the next one starts there at rest)."""
    waypoints = [
        _sample(home, 0.08),
        _sample(tool_goal(red, home, ABOVE_RED_M), 0.08),
        _sample(tool_goal(green, home, ABOVE_GREEN_M), 0.04),
        _sample(home, 0.08),
    ]
    left = np.vstack([_segment(a, b, SEGMENT_SAMPLES) for a, b in zip(waypoints, waypoints[1:])])
    n = left.shape[0]
    right = np.tile(_sample(home, 0.08), (n, 1))
    red_series = [None if t < red_first_seen else pose_from_matrix(red).as_list() for t in range(n)]
    return m.Demonstration(
        stamp_ns=0,
        demo_id=demo_id,
        is_correction=is_correction,
        start_ns=0,
        end_ns=(n - 1) * 100_000_000,
        times_ns=[t * 100_000_000 for t in range(n)],
        left=left.tolist(),
        right=right.tolist(),
        active_arm=["left"] * n,
        object_poses={"red_block": red_series, "green_block": [pose_from_matrix(green).as_list()] * n},
    )


def demo_segmentation(demo_id: str, frames=("red_block", "green_block", "torso")):
    """The demonstration's three segments, SEGMENT_SAMPLES each."""
    bounds = [(k * SEGMENT_SAMPLES, (k + 1) * SEGMENT_SAMPLES) for k in range(3)]
    segments = [
        m.Segment(start=s, end=e, label=k, skill=f"left/{k}" + (f"@{f}" if f else ""), frame=f)
        for k, ((s, e), f) in enumerate(zip(bounds, frames))
    ]
    labels = [k for k, (s, e) in enumerate(bounds) for _ in range(s, e)]
    return m.DemoSegmentation(demo_id=demo_id, arm="left", labels=labels, segments=segments)


def segmentation(*entries: m.DemoSegmentation, demos=()) -> m.Segmentation:
    """A segmentation of ``entries``, carrying the start poses of ``demos`` as the segmenter does."""
    return m.Segmentation(
        stamp_ns=0, request_id="seg", demos=list(entries), seed=0, chains=1, iterations=1, log_probability=0.0,
        chain_log_probabilities=[0.0], object_poses_at_start={d.demo_id: d.first_seen_object_poses() for d in demos},
    )


def object_poses(stamp_ns: int, **poses: np.ndarray | None) -> m.ObjectPoses:
    return m.ObjectPoses(
        stamp_ns=stamp_ns,
        objects=[
            m.ObjectPose(name=name, torso_from_object=None if p is None else pose_from_matrix(p), visible=p is not None)
            for name, p in poses.items()
        ],
    )


@pytest.fixture(scope="session")
def synth(home):
    """The helpers above as one object (test modules cannot import a conftest under importlib mode)."""
    from types import SimpleNamespace

    return SimpleNamespace(
        home=home,
        block=lambda dx, dy, yaw=0.0: block(home, dx, dy, yaw),
        tool_goal=lambda b, offset: tool_goal(b, home, offset),
        make_demo=lambda demo_id, red, green, **kw: make_demo(demo_id, home, red, green, **kw),
        demo_segmentation=demo_segmentation,
        segmentation=segmentation,
        object_poses=object_poses,
        above_red=ABOVE_RED_M,
        above_green=ABOVE_GREEN_M,
        segment_samples=SEGMENT_SAMPLES,
    )


class LagRobot:
    """Both PR2 arms at 10 ms ticks: each tick the joints cover half of the way to the last
    command (commands must be stamped for the next tick)."""

    PERIOD_NS = 10_000_000

    def __init__(self, kin: Pr2Kinematics, stamp_ns: int = 0) -> None:
        from robot.model import ARM_JOINTS

        self.kin, self.joints = kin, ARM_JOINTS
        self.q = {a: TOP_DOWN_SEED[a].copy() for a in m.ARMS}
        self.target = {a: self.q[a].copy() for a in m.ARMS}
        self.gripper = {a: 0.08 for a in m.ARMS}
        self.stamp_ns = stamp_ns

    def state(self) -> m.RobotState:
        arms = {
            a: m.ArmState(torso_from_tool=pose_from_matrix(self.kin.torso_from_tool(a, self.q[a])), gripper_opening_m=self.gripper[a])
            for a in m.ARMS
        }
        return m.RobotState(
            stamp_ns=self.stamp_ns,
            joint_names=[*self.joints["left"], *self.joints["right"]],
            joint_positions_rad=[*self.q["left"], *self.q["right"]],
            joint_velocities_rad_s=[0.0] * 14,
            **arms,
        )

    def apply(self, cmd: m.JointCommand) -> None:
        assert cmd.stamp_ns == self.stamp_ns + self.PERIOD_NS
        for a in m.ARMS:
            if self.joints[a][0] in cmd.joint_names:
                i = cmd.joint_names.index(self.joints[a][0])
                self.target[a] = np.asarray(cmd.joint_positions_rad[i : i + 7])
        for a, g in (("left", cmd.left_gripper_opening_m), ("right", cmd.right_gripper_opening_m)):
            if g is not None:
                self.gripper[a] = g

    def step(self) -> None:
        for a in m.ARMS:
            self.q[a] = self.q[a] + 0.5 * (self.target[a] - self.q[a])
        self.stamp_ns += self.PERIOD_NS


@pytest.fixture()
def robot(kin) -> LagRobot:
    return LagRobot(kin)
