"""Scripted teacher of ``whiteboard``: pick the pen, draw an X in the "robot" box, put it back.

The pen is grasped top-down near its top, so the end of its body sits ``tool_to_tip`` below
the tool frame; strokes are drawn with the spring-loaded tip pushed ``PRESS_M`` into its travel
(``TIP_TRAVEL_M``): the pen settles about 0.7 mm lower in the fingers than the grasp aims, so
the tip is pushed in about 4.2 mm, and a replay of the strokes drawn up to 4 mm higher or lower
still draws (lower still, the pen's body meets the board and slides up in the fingers). What a
replay is off by, measured in the whiteboard experiment: perception's height of the box, 1-2 mm
between sessions, and where the fingers close on the pen, about 1 mm. The
steps name the skills of the paper's section 3.3.3: reach (above the pen), grasp-and-lift,
draw X (the transit to the box and both strokes), then put back and return home. In the
overhead configuration (the paper's seventh demonstration) the pen is lifted above the
robot's head instead of drawing (skill "lift overhead"), the tool turned to point forward (a
top-down grasp cannot reach that high), and the demonstration ends there.
"""

from __future__ import annotations

import numpy as np

from sim.tasks.whiteboard import BOARD_HALF_M, BOX_HALF_M, HOLDER_HEIGHT_M, PEN_HALF_M, TIP_TRAVEL_M, WhiteboardTask
from sim.teachers.base import CLOSED_M, OPEN_M, ObservedRobot, Segment, Teacher, register_teacher
from sim.teachers.pick_place import top_down_pose

GRASP_BELOW_TOP_M = 0.03
PRESS_M = 0.0035
HOVER_M = 0.03
#: Stroke half length along each box axis, as a fraction of the box half side.
STROKE_FRACTION = 0.85
#: Tool position above the head (torso frame, m) in the overhead configuration, the tool
#: pointing forward and up (pitched OVERHEAD_PITCH_RAD from horizontal), and a top-down
#: waypoint on the way up.
OVERHEAD_TOOL_M = (0.45, 0.25, 0.58)
OVERHEAD_PITCH_RAD = 1.0
OVERHEAD_WAYPOINT_M = (0.45, 0.25, 0.10)


@register_teacher("whiteboard")
class WhiteboardTeacher(Teacher):
    """See the module docstring."""

    def plan(self, robot: ObservedRobot) -> list[Segment]:
        arm = self.config.arm
        home = np.asarray(robot.torso_from_tool[arm], dtype=float).copy()
        pen = self.config.pose("pen")
        board = self.config.pose("board")
        holder = self.config.pose("holder")
        pen_top_z = pen[2, 3] + PEN_HALF_M[2]
        grasp_z = pen_top_z - GRASP_BELOW_TOP_M
        tool_to_tip = grasp_z - (pen[2, 3] - PEN_HALF_M[2])
        surface_z = board[2, 3] + BOARD_HALF_M[2]
        centre = WhiteboardTask().box_centre_on_board(self.config, "robot")
        a = STROKE_FRACTION * BOX_HALF_M * float(self.rng.uniform(0.9, 1.05))

        def on_board(u: float, v: float, tip_height: float) -> np.ndarray:
            """The tool with the tip's end ``tip_height`` above the board (negative: pushed in)."""
            p = board @ np.array([centre[0] + u, centre[1] + v, 0.0, 1.0])
            return top_down_pose(np.array([p[0], p[1], surface_z + TIP_TRAVEL_M + tip_height + tool_to_tip]), 0.0)

        grasp = top_down_pose(np.array([pen[0, 3], pen[1, 3], grasp_z]), 0.0)
        above_pen = top_down_pose(grasp[:3, 3] + [0.0, 0.0, 0.08], 0.0)
        lifted = top_down_pose(grasp[:3, 3] + [0.0, 0.0, float(self.rng.uniform(0.09, 0.11))], 0.0)
        put_back = top_down_pose(np.array([holder[0, 3], holder[1, 3], holder[2, 3] + 0.006 + tool_to_tip]), 0.0)
        above_holder = top_down_pose(put_back[:3, 3] + [0.0, 0.0, HOLDER_HEIGHT_M + 0.03], 0.0)
        d = self.duration
        segments = [
            Segment(arm, d(2.2), above_pen, OPEN_M, label="reach above pen", skill="reach"),
            Segment(arm, d(1.2), grasp, label="descend to pen", skill="grasp-and-lift"),
            Segment(arm, d(0.8), None, CLOSED_M, wait_gripper=True, label="grasp", skill="grasp-and-lift"),
            Segment(arm, d(1.2), lifted, label="lift pen", skill="grasp-and-lift"),
        ]
        if self.config.params.get("goal") == "overhead":
            waypoint = top_down_pose(np.asarray(OVERHEAD_WAYPOINT_M), 0.0)
            c, sn = np.cos(OVERHEAD_PITCH_RAD), np.sin(OVERHEAD_PITCH_RAD)
            overhead = np.eye(4)
            overhead[:3, :3] = [[c, 0.0, -sn], [0.0, 1.0, 0.0], [sn, 0.0, c]]  # tool x forward and up
            overhead[:3, 3] = OVERHEAD_TOOL_M
            return segments + [
                Segment(arm, d(1.6), waypoint, label="lift towards the head", skill="lift overhead"),
                Segment(arm, d(2.6), overhead, label="lift above the head", skill="lift overhead"),
            ]
        for k, (start, end) in enumerate((((-a, -a), (a, a)), ((-a, a), (a, -a))), start=1):
            segments += [
                Segment(arm, d(1.6 if k == 1 else 0.8), on_board(*start, HOVER_M), label=f"above stroke {k}", skill="draw X"),
                Segment(arm, d(0.7), on_board(*start, -PRESS_M), label=f"pen down {k}", skill="draw X"),
                Segment(arm, d(1.2), on_board(*end, -PRESS_M), label=f"stroke {k}", skill="draw X"),
                Segment(arm, d(0.6), on_board(*end, HOVER_M), label=f"pen up {k}", skill="draw X"),
            ]
        segments += [
            Segment(arm, d(1.8), above_holder, label="move above holder", skill="put back"),
            Segment(arm, d(1.2), put_back, label="put pen back", skill="put back"),
            Segment(arm, d(0.6), None, OPEN_M, wait_gripper=True, label="release", skill="put back"),
            Segment(arm, d(1.0), above_holder, label="lift", skill="put back"),
            Segment(arm, d(2.0), home, label="return home", skill="return home"),
        ]
        return segments
