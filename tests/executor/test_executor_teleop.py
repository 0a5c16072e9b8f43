"""Teleop tracking on the real PR2 kinematics (pinocchio), no bus."""

import numpy as np
import pytest

from robot.kinematics import TOP_DOWN_SEED, Pr2Kinematics
from robot.model import ARM_JOINTS
from schemas import messages as m
from schemas.geometry import Pose
from services.executor.teleop import TeleopTracker


@pytest.fixture(scope="module")
def kin():
    return Pr2Kinematics()


def _state(kin, stamp_ns, arm_q):
    names = list(ARM_JOINTS["left"]) + list(ARM_JOINTS["right"])
    q = list(arm_q["left"]) + list(arm_q["right"])
    arms = {}
    for arm in ("left", "right"):
        T = kin.torso_from_tool(arm, np.asarray(arm_q[arm]))
        from scipy.spatial.transform import Rotation

        pose = Pose.from_list([*T[:3, 3], *Rotation.from_matrix(T[:3, :3]).as_quat()])
        arms[arm] = m.ArmState(torso_from_tool=pose, gripper_opening_m=0.02)
    return m.RobotState(stamp_ns=stamp_ns, joint_names=names, joint_positions_rad=q, joint_velocities_rad_s=[0.0] * 14, **arms)


def _target_at(kin, arm, q, stamp_ns, dz=0.0):
    from scipy.spatial.transform import Rotation

    T = kin.torso_from_tool(arm, q)
    return m.EndEffectorTarget(
        stamp_ns=stamp_ns,
        arm=arm,
        torso_from_tool=Pose.from_list([T[0, 3], T[1, 3], T[2, 3] + dz, *Rotation.from_matrix(T[:3, :3]).as_quat()]),
        gripper_opening_m=0.05,
    )


def test_commands_ramp_to_the_target_and_reach_it(kin):
    q = {a: TOP_DOWN_SEED[a].copy() for a in ("left", "right")}
    tracker = TeleopTracker(kin)
    assert tracker.on_state(_state(kin, 0, q)) is None, "nothing to do before a target"
    assert tracker.on_target(_target_at(kin, "left", q["left"], 0, dz=0.05)) is None
    last = None
    for tick in range(1, 400):
        cmd = tracker.on_state(_state(kin, tick * 10_000_000, q))
        assert cmd is not None and cmd.stamp_ns == (tick + 1) * 10_000_000
        assert cmd.left_gripper_opening_m == 0.05
        new = np.array(cmd.joint_positions_rad)
        if last is not None:
            assert np.max(np.abs(new - last)) <= 3.0 * 0.01 + 1e-9, "joint speed limit"
        last = new
        q["left"] = new  # a perfect robot
    T = kin.torso_from_tool("left", q["left"])
    T0 = kin.torso_from_tool("left", TOP_DOWN_SEED["left"])
    assert abs(T[2, 3] - (T0[2, 3] + 0.05)) < 1e-3
    assert np.linalg.norm(T[:2, 3] - T0[:2, 3]) < 1e-3


def test_the_end_of_a_demonstration_forgets_its_targets(kin):
    """After demo_end nothing is commanded (the robot holds where it is), so a robot put
    elsewhere (a simulator reset: home) is not driven back to the demonstration's last target,
    gripper included; a new target is followed from the measured arm."""
    q = {a: TOP_DOWN_SEED[a].copy() for a in ("left", "right")}
    tracker = TeleopTracker(kin)
    tracker.on_state(_state(kin, 0, q))
    assert tracker.on_target(_target_at(kin, "left", q["left"], 0, dz=0.05)) is None
    for tick in range(1, 100):
        cmd = tracker.on_state(_state(kin, tick * 10_000_000, q))
        q["left"] = np.array(cmd.joint_positions_rad)
    assert tracker.on_event(m.TeleopEvent(stamp_ns=1_000_000_000, kind="demo_end")) is None
    home = {a: TOP_DOWN_SEED[a].copy() for a in ("left", "right")}
    assert tracker.on_state(_state(kin, 1_010_000_000, home)) is None, "nothing commanded: no arm, no gripper"
    assert tracker.on_target(_target_at(kin, "left", home["left"], 1_020_000_000, dz=0.01)) is None
    cmd = tracker.on_state(_state(kin, 1_020_000_000, home))
    assert np.max(np.abs(np.array(cmd.joint_positions_rad) - home["left"])) <= 3.0 * 0.01 + 1e-9, "from the measured arm, not the old command"


def test_unreachable_target_is_refused_and_arm_holds(kin):
    q = {a: TOP_DOWN_SEED[a].copy() for a in ("left", "right")}
    tracker = TeleopTracker(kin)
    tracker.on_state(_state(kin, 0, q))
    far = m.EndEffectorTarget(stamp_ns=0, arm="left", torso_from_tool=Pose.from_list([3.0, 0, 0, 0, 0, 0, 1]), gripper_opening_m=0.0)
    status = tracker.on_target(far)
    assert status is not None and status.state == "refused" and "unreachable" in status.detail
    cmd = tracker.on_state(_state(kin, 10_000_000, q))
    assert cmd is None or not cmd.joint_names


def test_stop_freezes_within_one_tick_and_ignores_targets(kin):
    q = {a: TOP_DOWN_SEED[a].copy() for a in ("left", "right")}
    tracker = TeleopTracker(kin)
    tracker.on_state(_state(kin, 0, q))
    tracker.on_target(_target_at(kin, "left", q["left"], 0, dz=0.1))
    for tick in range(1, 5):
        q["left"] = np.array(tracker.on_state(_state(kin, tick * 10_000_000, q)).joint_positions_rad)
    frozen = q["left"].copy()
    status = tracker.on_event(m.TeleopEvent(stamp_ns=50_000_000, kind="stop"))
    assert status.state == "stopped"
    cmd = tracker.on_state(_state(kin, 50_000_000, q))
    assert cmd.source == "hold"
    np.testing.assert_allclose(cmd.joint_positions_rad, frozen)
    assert tracker.on_target(_target_at(kin, "left", q["left"], 60_000_000, dz=0.1)).state == "refused"
    for tick in range(6, 10):
        cmd = tracker.on_state(_state(kin, tick * 10_000_000, q))
        np.testing.assert_allclose(cmd.joint_positions_rad, frozen)
    tracker.on_event(m.TeleopEvent(stamp_ns=100_000_000, kind="resume"))
    assert tracker.on_target(_target_at(kin, "left", q["left"], 100_000_000, dz=0.05)) is None


def test_a_correction_stop_then_demo_start_hands_the_arm_to_the_person(kin):
    q = {a: TOP_DOWN_SEED[a].copy() for a in ("left", "right")}
    tracker = TeleopTracker(kin)
    tracker.on_state(_state(kin, 0, q))
    tracker.on_event(m.TeleopEvent(stamp_ns=10_000_000, kind="stop", is_correction=True))
    assert tracker.on_target(_target_at(kin, "left", q["left"], 20_000_000, dz=0.05)).state == "refused"
    status = tracker.on_event(m.TeleopEvent(stamp_ns=30_000_000, kind="demo_start", is_correction=True))
    assert status is not None and status.state == "teleop"
    assert tracker.on_target(_target_at(kin, "left", q["left"], 40_000_000, dz=0.05)) is None
    assert tracker.on_state(_state(kin, 50_000_000, q)).source == "teleop"


def _wrapped(q_right: np.ndarray) -> np.ndarray:
    """The arm as the simulator reports it: continuous rolls wrapped into [-2 pi, 2 pi] (PhysX)."""
    out = np.asarray(q_right, dtype=float).copy()
    for i in (4, 6):  # forearm and wrist roll
        out[i] = (out[i] + 2.0 * np.pi) % (4.0 * np.pi) - 2.0 * np.pi
    return out


def test_a_takeover_after_the_wrist_turned_several_times_does_not_spin_it_back(kin):
    # A teacher screws with the right wrist (four turns in sixths), then a correction takes
    # over: stop and demo_start arrive with no tick between them. The person's first target is
    # where the arm is; the wrist must stay put, not unwind the four turns at the speed limit.
    q = {a: TOP_DOWN_SEED[a].copy() for a in ("left", "right")}
    tracker = TeleopTracker(kin)
    stamp = 0
    commanded = q["right"].copy()

    def tick():
        nonlocal stamp, commanded
        stamp += 10_000_000
        seen = {"left": q["left"], "right": _wrapped(commanded)}
        cmd = tracker.on_state(_state(kin, stamp, seen))
        if cmd is not None and cmd.joint_names:
            names = list(cmd.joint_names)
            commanded = np.array([cmd.joint_positions_rad[names.index(n)] for n in ARM_JOINTS["right"]])
        return cmd

    tick()
    for k in range(1, 25):
        turned = TOP_DOWN_SEED["right"].copy()
        turned[6] += k * np.pi / 3.0
        assert tracker.on_target(_target_at(kin, "right", turned, stamp)) is None
        for _ in range(40):
            tick()
    assert commanded[6] - TOP_DOWN_SEED["right"][6] > 7.0 * np.pi, "about four turns, continuous"
    assert abs(_wrapped(commanded)[6] - commanded[6]) > 6.0, "the simulator's reading is turns away from the command"
    tracker.on_event(m.TeleopEvent(stamp_ns=stamp, kind="stop", is_correction=True))
    tracker.on_event(m.TeleopEvent(stamp_ns=stamp, kind="demo_start", is_correction=True))
    measured = _wrapped(commanded)
    assert tracker.on_target(_target_at(kin, "right", measured, stamp)) is None
    first = tick()
    names = list(first.joint_names)
    np.testing.assert_allclose([first.joint_positions_rad[names.index(n)] for n in ARM_JOINTS["right"]], measured, atol=0.031,
                               err_msg="the person's commands start from the measured arm")
    start = commanded.copy()
    for _ in range(100):
        tick()
    assert np.max(np.abs(commanded - start)) < 0.05, f"the arm moved {np.round(commanded - start, 3)} rad for a target where it is"
