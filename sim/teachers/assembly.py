"""Scripted teacher of ``assembly``: both arms, and the paper's two corrections.

Standard script (section 4.3.1): the left arm grasps the lying leg top-down at its middle,
lifts it, turns it screw-end down and inserts the screw into the hole until the thread
engages, releases it and backs off, then presses on the table top to hold it steady. Arm
switch: the right arm grasps the leg near its top, top-down, and screws it in by wrist
rotation (120-degree turns, descending one thread lead per turn, until seated), releases it
and returns home. Arm switch: the left arm lets go of the top and returns home.

Corrections, as a person at the teleop console gives them (a ``stop`` then a
``demo_start`` event, both with ``is_correction``, like ``lfd teleop keys``; the demonstration
from there on is the correction, ended by ``demo_end``):

- ``difficult-angle``: the standard grasp (wrist turned at most ``STANDARD_MAX_GRASP_YAW_RAD``
  from straight) comes down with its fingers on the leg lying across them, closes over the
  leg's top and lifts an empty gripper (the physics decides: the leg stays on the table);
  the correction re-grasps with the wrist turned to the leg, then the task goes on as usual.
- ``far``: the standard reach for the leg's middle stops short with the arm stretched out
  (the IK's closest pose); the correction grasps the leg near its screw end (within reach),
  pulls it about 0.3 m towards the robot over the table, releases it and re-grasps it at its
  middle.

The teacher plans from the configuration (as a person sees the table) and the first robot
observation; it never reads object poses during the run. Every segment moves a tool or a
gripper (no idle pauses); durations and a few offsets vary with the seed.
"""

from __future__ import annotations

import logging

import numpy as np

from robot.model import Arm
from robot.transforms import rot_z, yaw_of
from sim.errors import TeacherError
from sim.tasks.assembly import (
    FAMILIES,
    HOLD_POINT_IN_TOP_M,
    LEG_HALF_M,
    SCREW_LENGTH_M,
    THREAD_LEAD_M,
    TOP_HALF_M,
    leg_from_tip,
    top_from_hole,
)
from sim.tasks.base import TABLE_TOP_Z_TORSO_M, TaskConfig
from sim.teachers.base import CLOSED_M, OPEN_M, ObservedRobot, Segment, Teacher, register_teacher
from sim.teachers.pick_place import top_down_pose

logger = logging.getLogger(__name__)

#: The standard grasp turns the wrist at most this far from straight (rad).
STANDARD_MAX_GRASP_YAW_RAD = 0.25
#: Tool frame below the lying leg's centre at a grasp (m), as for the pick-place blocks.
GRASP_TOOL_BELOW_CENTRE_M = 0.003
#: Height of the tool above the table when carrying the leg before turning it (m).
CARRY_HEIGHT_M = 0.21
#: Screw tip above the top's surface before the insertion (m), and its depth at the end of it.
HOVER_TIP_M = 0.03
INSERT_TIP_DEPTH_M = 0.004
#: Direction (yaw, rad) the left tool points at the insertion: forward and a little to the
#: left, which keeps the elbow off its limit when the tool backs off the inserted leg.
INSERT_APPROACH_YAW_RAD = 0.55
#: The right arm grasps the upright leg this far below its top (tool frame, m).
SCREW_GRASP_BELOW_TOP_M = 0.03
#: Wrist rotation per screwing segment (rad) and the extra turn past the seat.
TURN_STEP_RAD = 2.0 * np.pi / 3.0
EXTRA_TURN_RAD = 2.0 * np.pi / 3.0
#: How far the left tool backs off the inserted leg along its approach (m).
BACK_OFF_M = 0.07
#: Holding the top: the closed fingertips reach about 19 mm below the tool frame, so the tool
#: frame goes this far above the top's surface (about 1.5 mm of press, some 50-100 N, m).
HOLD_TOOL_ABOVE_SURFACE_M = 0.0175
#: The open fingertips reach about 7.5 mm below the tool frame: a grasp landing on the leg
#: (the missed standard grasp) stops with the tool frame this far above the leg's top (m).
FINGERS_ON_LEG_TOOL_ABOVE_TOP_M = 0.008
#: Wrist yaw of the holding gripper relative to the top: fingers across the top's x axis,
#: so the narrow side of the gripper faces the leg.
HOLD_YAW_RAD = np.pi / 2
#: The far leg's pull grasp: this far from the leg body's screw end (m).
PULL_GRASP_FROM_END_M = 0.03


def _carry_rotation(approach_yaw_rad: float) -> np.ndarray:
    """(3, 3) tool orientation holding the leg upright: tool x forward at ``approach_yaw_rad``,
    tool z (the leg's axis, as grasped) up."""
    return rot_z(approach_yaw_rad)


@register_teacher("assembly")
class AssemblyTeacher(Teacher):
    """See the module docstring."""

    def __init__(self, config: TaskConfig, *, seed: int = 0, speed: float = 1.0) -> None:
        super().__init__(config, seed=seed, speed=speed)
        family = str(config.params.get("family", "straight"))
        if family not in FAMILIES:
            raise TeacherError(f"unknown assembly family '{family}' (known: {', '.join(FAMILIES)})")
        self.family = family
        self._approach_yaw_rad = INSERT_APPROACH_YAW_RAD + float(self.rng.uniform(-0.05, 0.05))

    # -------------------------------------------------------------- geometry

    @staticmethod
    def grasp_pose(leg: np.ndarray, *, yaw_rad: float, along_m: float = 0.0) -> np.ndarray:
        """Top-down tool pose grasping the lying ``leg`` (4, 4) ``along_m`` from its centre
        along its axis, wrist at ``yaw_rad``."""
        centre = leg @ np.array([0.0, 0.0, along_m, 1.0])
        return top_down_pose(np.array([centre[0], centre[1], centre[2] - GRASP_TOOL_BELOW_CENTRE_M]), yaw_rad)

    def _plan_pick(self, arm: Arm, leg: np.ndarray, *, yaw_rad: float, reach_label: str = "reach above leg",
                   events: tuple[tuple[str, bool], ...] = (), lands_on_leg: bool = False) -> tuple[list[Segment], np.ndarray]:
        """Reach, descend, grasp, lift: the segments and the grasp pose. ``lands_on_leg``: the
        fingers come down on the leg (it lies across them), so the descent stops there."""
        d = self.duration
        grasp = self.grasp_pose(leg, yaw_rad=yaw_rad)
        if lands_on_leg:
            leg_top_z = leg[2, 3] + LEG_HALF_M[0]
            grasp[2, 3] = leg_top_z + FINGERS_ON_LEG_TOOL_ABOVE_TOP_M
        above = top_down_pose(grasp[:3, 3] + [0.0, 0.0, float(self.rng.uniform(0.07, 0.10))], yaw_rad)
        # lifted with the leg turned straight (wrist roll): the turn over the hole then starts alike
        carry_yaw = float(np.clip(yaw_rad, -STANDARD_MAX_GRASP_YAW_RAD, STANDARD_MAX_GRASP_YAW_RAD))
        lifted = top_down_pose(np.array([grasp[0, 3], grasp[1, 3], TABLE_TOP_Z_TORSO_M + CARRY_HEIGHT_M]), carry_yaw)
        return [
            Segment(arm, d(2.2), above, OPEN_M, events=events, label=reach_label, skill="reach"),
            Segment(arm, d(1.2), grasp, label="descend to leg", skill="grasp-and-lift"),
            Segment(arm, d(0.8), None, CLOSED_M, wait_gripper=True, label="grasp leg", skill="grasp-and-lift"),
            Segment(arm, d(1.2 + 0.5 * abs(carry_yaw - yaw_rad)), lifted, label="lift leg", skill="grasp-and-lift"),
        ], grasp

    def plan(self, robot: ObservedRobot) -> list[Segment]:
        left: Arm = "left"
        right: Arm = "right"
        homes = {arm: np.asarray(robot.torso_from_tool[arm], dtype=float).copy() for arm in (left, right)}
        leg = self.config.pose("leg")
        leg_yaw = float(np.arctan2(leg[1, 2], leg[0, 2]))  # direction of the leg's free end
        segments: list[Segment] = []

        # ---- pick the leg (with the family's contingency)
        if self.family == "difficult-angle":
            standard_yaw = float(np.clip(leg_yaw, -STANDARD_MAX_GRASP_YAW_RAD, STANDARD_MAX_GRASP_YAW_RAD))
            attempt, _ = self._plan_pick(left, leg, yaw_rad=standard_yaw, lands_on_leg=True)
            segments += attempt  # closes beside the leg and lifts an empty gripper
            correction, grasp = self._plan_pick(
                left, leg, yaw_rad=leg_yaw, reach_label="re-grasp: reach above leg",
                events=(("stop", True), ("demo_start", True)),
            )
            segments += correction
        elif self.family == "far":
            standard_yaw = float(np.clip(leg_yaw, -STANDARD_MAX_GRASP_YAW_RAD, STANDARD_MAX_GRASP_YAW_RAD))
            middle = self.grasp_pose(leg, yaw_rad=standard_yaw)
            d = self.duration
            segments.append(Segment(left, d(2.6), top_down_pose(middle[:3, 3] + [0.0, 0.0, 0.08], standard_yaw), OPEN_M,
                                    max_wait_s=0.0, label="reach above leg (stops short)", skill="reach"))
            pulled, pull_segments = self._plan_pull(left, leg, yaw_rad=leg_yaw)
            segments += pull_segments
            leg = pulled
            pick, grasp = self._plan_pick(left, leg, yaw_rad=leg_yaw, reach_label="re-grasp: reach above leg")
            segments += pick
        else:
            pick, grasp = self._plan_pick(left, leg, yaw_rad=leg_yaw)
            segments += pick
        return segments + self._plan_after_pick(grasp, leg, homes)

    def _plan_after_pick(self, grasp: np.ndarray, leg: np.ndarray, homes: dict[Arm, np.ndarray]) -> list[Segment]:
        """Everything after the leg is held at ``grasp`` (it lay at ``leg``): insert, hold the
        top, the right arm screws, the left arm lets go and both return to ``homes``."""
        left: Arm = "left"
        right: Arm = "right"
        top = self.config.pose("top")
        hole = top @ top_from_hole()
        segments: list[Segment] = []
        tool_from_tip = np.linalg.inv(grasp) @ leg @ leg_from_tip()

        # ---- insert the screw end
        segments += self._plan_insert(left, hole, tool_from_tip)

        # ---- hold the top steady
        segments += self._plan_hold(left, top)

        # ---- right arm: screw it in
        segments += self._plan_screw(right, hole, homes[right])

        # ---- left arm lets go of the top
        d = self.duration
        hold = self._hold_pose(top)
        segments += [
            Segment(left, d(0.8), top_down_pose(hold[:3, 3] + [0.0, 0.0, 0.06], yaw_of(hold)), OPEN_M, label="let go of top", skill="let go"),
            Segment(left, d(2.0), homes[left], label="return home", skill="return home"),
        ]
        return segments

    # -------------------------------------------------------------- phases

    def _plan_pull(self, arm: Arm, leg: np.ndarray, *, yaw_rad: float) -> tuple[np.ndarray, list[Segment]]:
        """Correction for a far leg: grasp near the screw end, pull it closer, release."""
        d = self.duration
        along = -(LEG_HALF_M[2] - PULL_GRASP_FROM_END_M)
        grasp = self.grasp_pose(leg, yaw_rad=yaw_rad, along_m=along)
        pull_m = float(self.rng.uniform(0.28, 0.31))
        direction = np.array([-1.0, 0.0, 0.0])
        pulled_tool = grasp.copy()
        pulled_tool[:3, 3] += pull_m * direction + [0.0, 0.0, 0.004]
        pulled_leg = leg.copy()
        pulled_leg[:3, 3] += pull_m * direction
        above = top_down_pose(grasp[:3, 3] + [0.0, 0.0, 0.06], yaw_rad)
        segments = [
            Segment(arm, d(1.6), above, events=(("stop", True), ("demo_start", True)), label="reach above leg end", skill="pull leg"),
            Segment(arm, d(1.0), grasp, label="descend to leg end", skill="pull leg"),
            Segment(arm, d(0.8), None, CLOSED_M, wait_gripper=True, label="grasp leg end", skill="pull leg"),
            Segment(arm, d(2.4), pulled_tool, label="pull leg closer", skill="pull leg"),
            Segment(arm, d(0.6), None, OPEN_M, wait_gripper=True, label="release leg", skill="pull leg"),
        ]
        return pulled_leg, segments

    def _plan_insert(self, arm: Arm, hole: np.ndarray, tool_from_tip: np.ndarray) -> list[Segment]:
        d = self.duration
        rotation = _carry_rotation(self._approach_yaw_rad)

        def tool_for_tip(height_m: float) -> np.ndarray:
            tip = hole[:3, 3] + [0.0, 0.0, height_m]
            pose = np.eye(4)
            pose[:3, :3] = rotation
            pose[:3, 3] = tip - rotation @ tool_from_tip[:3, 3]
            return pose

        hover = tool_for_tip(HOVER_TIP_M)
        inserted = tool_for_tip(-INSERT_TIP_DEPTH_M)
        back = inserted.copy()
        back[:3, 3] -= BACK_OFF_M * rotation[:, 0]
        return [
            Segment(arm, d(2.8), hover, label="turn leg over the hole", skill="insert"),
            Segment(arm, d(1.4), inserted, label="insert screw", skill="insert"),
            Segment(arm, d(0.6), None, OPEN_M, wait_gripper=True, label="release leg", skill="insert"),
            Segment(arm, d(1.0), back, label="back off", skill="insert"),
        ]

    @staticmethod
    def _hold_pose(top: np.ndarray) -> np.ndarray:
        point = top @ np.array([HOLD_POINT_IN_TOP_M[0], HOLD_POINT_IN_TOP_M[1], TOP_HALF_M[2], 1.0])
        return top_down_pose(point[:3] + [0.0, 0.0, HOLD_TOOL_ABOVE_SURFACE_M], yaw_of(top) + HOLD_YAW_RAD)

    def _plan_hold(self, arm: Arm, top: np.ndarray) -> list[Segment]:
        d = self.duration
        hold = self._hold_pose(top)
        above = top_down_pose(hold[:3, 3] + [0.0, 0.0, 0.07], yaw_of(hold))
        return [
            Segment(arm, d(1.8), above, CLOSED_M, label="move above top", skill="hold top"),
            Segment(arm, d(1.0), hold, label="hold top", skill="hold top"),
        ]

    def _plan_screw(self, arm: Arm, hole: np.ndarray, home: np.ndarray) -> list[Segment]:
        d = self.duration
        leg_top_z = hole[2, 3] - INSERT_TIP_DEPTH_M + SCREW_LENGTH_M + 2.0 * LEG_HALF_M[2]
        yaw = self._approach_yaw_rad
        grasp = top_down_pose(np.array([hole[0, 3], hole[1, 3], leg_top_z - SCREW_GRASP_BELOW_TOP_M]), yaw)
        above = top_down_pose(grasp[:3, 3] + [0.0, 0.0, 0.08], yaw)
        segments = [
            Segment(arm, d(2.4), above, OPEN_M, label="reach above leg top", skill="grasp leg top"),
            Segment(arm, d(1.0), grasp, label="descend to leg top", skill="grasp leg top"),
            Segment(arm, d(0.8), None, CLOSED_M, wait_gripper=True, label="grasp leg top", skill="grasp leg top"),
        ]
        travel_m = SCREW_LENGTH_M - INSERT_TIP_DEPTH_M
        total_rad = travel_m / THREAD_LEAD_M * 2.0 * np.pi + EXTRA_TURN_RAD
        n_turns = int(np.ceil(total_rad / TURN_STEP_RAD))
        pose = grasp
        for k in range(n_turns):
            turned_rad = (k + 1) * TURN_STEP_RAD
            descent = min(travel_m, THREAD_LEAD_M * turned_rad / (2.0 * np.pi))
            pose = top_down_pose(grasp[:3, 3] - [0.0, 0.0, descent], yaw - turned_rad)
            segments.append(Segment(arm, d(0.9), pose, label=f"screw {k + 1}/{n_turns}", skill="screw"))
        segments += [
            Segment(arm, d(0.6), None, OPEN_M, wait_gripper=True, label="release leg top", skill="let go"),
            Segment(arm, d(1.0), top_down_pose(pose[:3, 3] + [0.0, 0.0, 0.08], yaw_of(pose)), label="lift off leg", skill="let go"),
            Segment(arm, d(2.2), home, label="return home", skill="return home"),
        ]
        return segments
