"""The ``assembly`` task: configurations, the physical thread, the predicate, markers, and its
two-arm teacher with the paper's corrections."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from robot.model import ARM_JOINTS
from robot.transforms import rot_z
from schemas.messages import EndEffectorTarget, TeleopEvent
from sim.errors import TeacherError
from sim.fiducials import aruco_dictionary, detector_parameters
from sim.objects import check_unique_marker_ids
from sim.tasks import make_task, task_names
from sim.tasks.assembly import (
    FAMILIES,
    SCREW_LENGTH_M,
    TABLE_TOP_Z_TORSO_M,
    leg_from_tip,
    screw_state,
    top_from_hole,
)
from sim.teachers import make_teacher
from sim.teachers.assembly import INSERT_TIP_DEPTH_M, AssemblyTeacher
from sim.teachers.runner import run_teacher
from sim.world import JointTargets


def _upright_leg_in_hole(top: np.ndarray, *, tip_depth_m: float, yaw_rad: float) -> np.ndarray:
    """(4, 4) torso_from_leg standing in the hole of ``top`` with its screw tip ``tip_depth_m`` deep,
    its +x face turned to ``yaw_rad`` + pi (as the teacher leaves it)."""
    hole = top @ top_from_hole()
    leg = np.eye(4)
    leg[:3, :3] = rot_z(yaw_rad + np.pi)
    leg[:3, 3] = hole[:3, 3] + [0.0, 0.0, -tip_depth_m - leg_from_tip()[2, 3]]
    return leg


def _longest_still_s(messages: list) -> float:
    """Longest span (s) over which no commanded pose or gripper opening changes."""
    targets = [m for m in messages if isinstance(m, EndEffectorTarget)]
    values = np.array([m.torso_from_tool.as_list() + [m.gripper_opening_m] for m in targets])
    stamps = np.array([m.stamp_ns for m in targets]) * 1e-9
    moving = np.any(np.abs(np.diff(values, axis=0)) > 1e-6, axis=1)
    still_since, longest = stamps[0], 0.0
    for t, m in zip(stamps[1:], moving):
        if m:
            still_since = t
        longest = max(longest, t - still_since)
    return longest


# ------------------------------------------------------------------ configurations


def test_task_is_registered_with_families_and_sets():
    assert "assembly" in task_names()
    task = make_task("assembly")
    sets = task.configuration_sets()
    assert len(sets["demo"]) == 8 and len(sets["novel"]) == 20
    assert sets["straight"] == ("straight-1", "straight-2", "straight-3", "straight-4")
    assert len(sets["far"]) == 3 and len(sets["difficult-angle"]) == 3
    for family in FAMILIES:
        for name in sets[family]:
            assert task.configuration(name).params["family"] == family
    assert {task.sample(s).params["family"] for s in range(20)} == set(FAMILIES)
    a, b = task.sample(7), task.sample(7)
    assert all(np.array_equal(a.pose(n), b.pose(n)) for n in ("leg", "top"))
    far, straight = task.configuration("far-1"), task.configuration("straight-1")
    assert far.pose("leg")[0, 3] > straight.pose("leg")[0, 3] + 0.25
    angle = abs(float(task.configuration("difficult-angle-1").params["leg_yaw_rad"]))
    assert angle > np.radians(60)


def test_marker_ids_are_not_used_by_any_other_task():
    specs = []
    for name in task_names():
        task = make_task(name)
        specs += task.objects(task.configuration(task.configuration_sets()["demo"][0]))
    check_unique_marker_ids(specs)  # raises on a clash across tasks
    own = {f.marker_id for s in make_task("assembly").objects(make_task("assembly").sample(0)) for f in s.fiducials}
    assert own == {40, 41, 42, 43}


# ------------------------------------------------------------------ physics: thread and predicate


def test_predicate_is_false_after_a_do_nothing_run(physics_world):
    physics_world.reset("assembly", config="straight-1")
    physics_world.step(ticks=200)
    assert not physics_world.success()
    assert physics_world.task_state["joint"] is None


def test_a_leg_standing_unscrewed_in_the_hole_is_not_seated(physics_world):
    physics_world.reset("assembly", config="demo-1")
    top = physics_world.object_pose("top")
    physics_world.set_object_pose("leg", _upright_leg_in_hole(top, tip_depth_m=0.006, yaw_rad=0.0))
    physics_world.step(ticks=100)
    assert physics_world.task_state["joint"] is not None  # the thread engaged
    depth, offset, tilt, _ = screw_state(physics_world.object_pose("top"), physics_world.object_pose("leg"))
    assert depth == pytest.approx(0.006, abs=0.0015) and offset < 1e-3 and tilt < np.radians(1.0)
    assert not physics_world.success()


class _ScrewOnlyTeacher(AssemblyTeacher):
    """The teacher's screwing phase alone (right arm), or the same path without the wrist
    rotation (``turn=False``): pushing the leg down as far as screwing would take it."""

    def __init__(self, config, *, turn: bool, seed: int = 0) -> None:
        super().__init__(config, seed=seed)
        self.turn = turn

    def plan(self, robot):
        hole = self.config.pose("top") @ top_from_hole()
        segments = self._plan_screw("right", hole, np.asarray(robot.torso_from_tool["right"]))
        if self.turn:
            return segments
        grasp = next(s.target for s in segments if s.label == "descend to leg top")
        out = []
        for seg in segments:
            if seg.label.startswith("screw") and seg.target is not None:
                pushed = grasp.copy()  # the grasp orientation, never turned
                pushed[:3, 3] = seg.target[:3, 3] - [0.0, 0.0, 0.004]  # and pressed a little deeper
                seg = type(seg)(seg.arm, seg.duration_s, pushed, seg.gripper_m, label=seg.label.replace("screw", "push"))
            out.append(seg)
        return out


@pytest.mark.parametrize("turn", [False, True], ids=["push", "turn"])
def test_only_turning_seats_the_leg(physics_world, kinematics, turn):
    """The same right-arm motion with and without the wrist rotation, on a leg whose thread has
    just engaged: pushing moves it by force / thread stiffness only, turning screws it down."""
    config = physics_world.reset("assembly", config="demo-1")
    teacher = _ScrewOnlyTeacher(config, turn=turn, seed=1)
    top = physics_world.object_pose("top")
    physics_world.set_object_pose("leg", _upright_leg_in_hole(top, tip_depth_m=INSERT_TIP_DEPTH_M, yaw_rad=teacher._approach_yaw_rad))
    physics_world.step(ticks=30)
    assert physics_world.task_state["joint"] is not None
    deepest = [0.0]

    def track(world):
        deepest[0] = max(deepest[0], world.task_state["depth_m"])

    run = run_teacher(physics_world, teacher, kinematics, on_tick=track)
    depth, _offset, tilt, _ = screw_state(physics_world.object_pose("top"), physics_world.object_pose("leg"))
    if turn:
        assert run.success and depth >= SCREW_LENGTH_M - 0.002 and tilt < np.radians(3.0)
        assert physics_world.task_state["twist_rad"] < -2.0 * np.pi  # more than a turn, clockwise
    else:
        assert not run.success
        assert deepest[0] < INSERT_TIP_DEPTH_M + 0.004  # a few mm of thread compliance, not 12 mm
        assert abs(physics_world.task_state["twist_rad"]) < 0.3


class _MisaimedTeacher(AssemblyTeacher):
    """The teacher, aiming the screw ``offset_m`` (x, y) off the hole's axis."""

    def __init__(self, *args, offset_m: tuple[float, float], **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._offset_m = offset_m

    def _plan_insert(self, arm, hole, tool_from_tip):
        misaimed = hole.copy()
        misaimed[:2, 3] += self._offset_m
        return super()._plan_insert(arm, misaimed, tool_from_tip)


@pytest.mark.parametrize("offset_mm", [(4.5, 0.0), (0.0, -5.0)], ids=["4.5mm-x", "5mm-y"])
def test_the_chamfered_hole_takes_a_screw_aimed_off_its_axis(physics_world, kinematics, offset_mm):
    """Replays bring the tip a few mm off the axis (the leg tilts in the fingers): the round
    screw has 4 mm of room in the square hole and the rim's chamfer leads it in from further."""
    config = physics_world.reset("assembly", config="straight-2")
    teacher = _MisaimedTeacher(config, seed=3, offset_m=(offset_mm[0] * 1e-3, offset_mm[1] * 1e-3))
    run = run_teacher(physics_world, teacher, kinematics)
    assert run.success and physics_world.task_state["engagements"] >= 1


def test_wrist_turns_through_several_revolutions(physics_world):
    """Continuous-joint targets beyond +-2 pi (PhysX wraps the angle there) still track."""
    physics_world.reset("assembly", config="demo-1")
    name = ARM_JOINTS["right"][6]
    index = physics_world.joint_names.index(name)
    start = float(physics_world.robot_state().joint_positions_rad[index])
    for k in range(1, 601):  # 3 turns at 3 rad/s
        physics_world.step(JointTargets.of([name], [start - 0.03 * k]))
        if k % 100 == 0:
            measured = float(physics_world.robot_state().joint_positions_rad[index])
            error = (measured - (start - 0.03 * k) + np.pi) % (2 * np.pi) - np.pi
            assert abs(error) < 0.1, (k, measured)


def test_predicate_needs_the_top_on_the_table(physics_world):
    physics_world.reset("assembly", config="demo-1")
    top = physics_world.object_pose("top")
    physics_world.set_object_pose("leg", _upright_leg_in_hole(top, tip_depth_m=SCREW_LENGTH_M - 0.0005, yaw_rad=0.0))
    physics_world.step(ticks=60)
    assert physics_world.success()
    lifted = physics_world.object_pose("top")
    lifted[2, 3] += 0.05  # the whole assembly held in the air: not standing on the table
    assert lifted[2, 3] > TABLE_TOP_Z_TORSO_M + 0.05
    leg = physics_world.object_pose("leg")
    leg[2, 3] += 0.05
    physics_world.set_object_pose("top", lifted)
    physics_world.set_object_pose("leg", leg)
    assert not physics_world.success()


# ------------------------------------------------------------------ camera


@pytest.mark.parametrize("config", ["demo-1", "far-2", "difficult-angle-1"])
def test_every_marker_is_detected_in_a_render(camera_world, config):
    camera_world.reset("assembly", config=config)
    camera_world.step(ticks=20)
    frame = camera_world.render()
    detector = cv2.aruco.ArucoDetector(aruco_dictionary(), detector_parameters())
    _corners, ids, _ = detector.detectMarkers(cv2.cvtColor(frame.color, cv2.COLOR_RGB2GRAY))
    expected = {f.marker_id for fids in camera_world.fiducials().values() for f in fids}
    assert expected == {40, 41, 42, 43}
    assert ids is not None and set(ids.ravel().tolist()) >= expected


# ------------------------------------------------------------------ teacher


@pytest.fixture(scope="module")
def straight_run(shared_physics_world, kinematics):
    physics_world = shared_physics_world  # reset here; the fixture keeps only the run's outcome
    config = physics_world.reset("assembly", config="straight-2")
    return run_teacher(physics_world, make_teacher("assembly", config, seed=3), kinematics)


def test_teacher_assembles_a_straight_configuration(straight_run):
    assert straight_run.success and not straight_run.timed_out


def test_teacher_uses_both_arms_with_arm_switches(straight_run):
    events = straight_run.events
    assert events[0].kind == "demo_start" and events[-1].kind == "demo_end"
    assert straight_run.messages[0] is events[0] and straight_run.messages[-1] is events[-1]
    switches = [e.arm for e in events if e.kind == "arm_switch"]
    assert switches == ["right", "left"]
    assert not any(e.is_correction for e in events)
    arms = {m.arm for m in straight_run.messages if isinstance(m, EndEffectorTarget)}
    assert arms == {"left", "right"}
    stamps = [m.stamp_ns for m in straight_run.messages]
    assert stamps == sorted(stamps)


def test_teacher_never_idles(straight_run):
    assert _longest_still_s(straight_run.messages) < 0.3


def _events_of_correction(run) -> list[TeleopEvent]:
    return [e for e in run.events if e.is_correction]


def test_difficult_angle_standard_grasp_misses_then_a_correction_regrasps(physics_world, kinematics):
    config = physics_world.reset("assembly", config="difficult-angle-2")
    teacher = make_teacher("assembly", config, seed=5)
    at_correction = {}

    def watch(world):
        if teacher.current_label.startswith("re-grasp") and not at_correction:
            at_correction["leg_z"] = float(world.object_pose("leg")[2, 3])
            at_correction["opening"] = world.gripper_opening("left")
            at_correction["held"] = world.in_contact("leg", "gripper:left")

    run = run_teacher(physics_world, teacher, kinematics, on_tick=watch)
    # the standard grasp closed on nothing: the gripper shut, the leg still on the table
    assert at_correction["opening"] < 0.01 and not at_correction["held"]
    assert at_correction["leg_z"] == pytest.approx(config.pose("leg")[2, 3], abs=0.005)
    corrections = _events_of_correction(run)
    assert [e.kind for e in corrections] == ["stop", "demo_start"]
    assert all(e.arm == "left" for e in corrections)
    assert run.success
    assert _longest_still_s(run.messages) < 0.3


def test_far_leg_is_pulled_closer_then_regrasped(physics_world, kinematics):
    config = physics_world.reset("assembly", config="far-1")
    teacher = make_teacher("assembly", config, seed=2)
    reach = {}

    def watch(world):
        label = teacher.current_label
        if label.startswith("reach above leg (stops short)"):
            tool = world.robot_state().torso_from_tool["left"]
            reach["x"] = max(reach.get("x", 0.0), float(tool[0, 3]))
        if label.startswith("re-grasp") and "leg_x" not in reach:
            reach["leg_x"] = float(world.object_pose("leg")[0, 3])

    run = run_teacher(physics_world, teacher, kinematics, on_tick=watch)
    assert reach["x"] < config.pose("leg")[0, 3] - 0.03  # the standard reach stopped short
    assert reach["leg_x"] < config.pose("leg")[0, 3] - 0.2  # pulled closer
    assert [e.kind for e in _events_of_correction(run)] == ["stop", "demo_start"]
    assert run.success
    assert _longest_still_s(run.messages) < 0.3


def test_teacher_rejects_an_unknown_family():
    from dataclasses import replace

    config = make_task("assembly").configuration("demo-1")
    with pytest.raises(TeacherError, match="family"):
        make_teacher("assembly", replace(config, params={"family": "sideways"}))
