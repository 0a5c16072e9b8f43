"""Scripted teacher of ``pick-place``: one arm picks the red block and stacks it on the green one.

Script: reach above the red block, descend, grasp, lift, return home, move above the green
block, descend, release, lift, return home. Each step names the skill of the paper's
section 3.3.1 it belongs to (reach; grasp-and-lift; return home; place: reach toward the
green block, descend, release, lift; return home), to score segmentations against. Grasps are top-down with the fingers closing
across the block's faces (block yaw taken modulo 90 degrees).
"""

from __future__ import annotations

import numpy as np

from robot.transforms import rot_z, yaw_of
from sim.tasks.pick_place import GREEN_HALF_M, RED_HALF_M
from sim.teachers.base import CLOSED_M, OPEN_M, ObservedRobot, Segment, Teacher, register_teacher

#: Tool orientation of a top-down grasp at yaw 0: approach (tool x) down, fingers closing
#: along the torso y axis (tool y), tool z forward.
TOP_DOWN_ROTATION = np.column_stack([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
#: Tool frame height relative to the grasped block's centre (m): the tool frame is ~1.5 cm
#: beyond the pad centres, so the pads close about 12 mm above the centre; lower, the
#: fingertips (which swing down as they close) stall on the table before touching the block.
GRASP_TOOL_BELOW_CENTRE_M = 0.003
#: Clearance of the held block's bottom above the green block's top when released (m).
RELEASE_CLEARANCE_M = 0.004


def top_down_pose(position: np.ndarray, yaw_rad: float) -> np.ndarray:
    """(4, 4) top-down tool pose at ``position`` (3,), rotated by ``yaw_rad`` about z."""
    pose = np.eye(4)
    pose[:3, :3] = rot_z(yaw_rad) @ TOP_DOWN_ROTATION
    pose[:3, 3] = position
    return pose


def grasp_yaw(object_yaw_rad: float) -> float:
    """The block's yaw modulo 90 degrees, in [-45, 45) degrees (a cube grasps alike on all sides)."""
    quarter = np.pi / 2
    return float((object_yaw_rad + quarter / 2) % quarter - quarter / 2)


@register_teacher("pick-place")
class PickPlaceTeacher(Teacher):
    """See the module docstring."""

    def plan(self, robot: ObservedRobot) -> list[Segment]:
        arm = self.config.arm
        home = np.asarray(robot.torso_from_tool[arm], dtype=float).copy()
        red = self.config.pose("red_block")
        green = self.config.pose("green_block")
        yaw = grasp_yaw(yaw_of(red))
        approach_m = float(self.rng.uniform(0.08, 0.12))
        grasp_z = red[2, 3] - GRASP_TOOL_BELOW_CENTRE_M
        grasp = top_down_pose(np.array([red[0, 3], red[1, 3], grasp_z]), yaw)
        above_red = top_down_pose(grasp[:3, 3] + [0.0, 0.0, approach_m], yaw)
        release_centre_z = green[2, 3] + GREEN_HALF_M + RED_HALF_M + RELEASE_CLEARANCE_M
        place = top_down_pose(np.array([green[0, 3], green[1, 3], release_centre_z - GRASP_TOOL_BELOW_CENTRE_M]), yaw)
        above_green = top_down_pose(place[:3, 3] + [0.0, 0.0, approach_m], yaw)
        d = self.duration
        return [
            Segment(arm, d(2.2), above_red, OPEN_M, label="reach above red", skill="reach"),
            Segment(arm, d(1.2), grasp, label="descend to red", skill="grasp-and-lift"),
            Segment(arm, d(0.8), None, CLOSED_M, wait_gripper=True, label="grasp", skill="grasp-and-lift"),
            Segment(arm, d(1.2), above_red, label="lift", skill="grasp-and-lift"),
            Segment(arm, d(2.0), home, label="return home", skill="return home"),
            Segment(arm, d(2.2), above_green, label="move above green", skill="place"),
            Segment(arm, d(1.2), place, label="descend to green", skill="place"),
            Segment(arm, d(0.6), None, OPEN_M, wait_gripper=True, label="release", skill="place"),
            Segment(arm, d(1.0), above_green, label="lift", skill="place"),
            Segment(arm, d(2.0), home, label="return home", skill="return home"),
        ]
