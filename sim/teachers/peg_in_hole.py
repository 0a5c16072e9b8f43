"""Scripted teacher of ``peg-in-hole``, with 0 to 3 missed insertions before the success.

Script: reach above the peg, descend, grasp near its top, lift, move above the hole to where
the first insertion is aimed, then for each attempt: line up (hold still at the hover),
descend, hold still at the bottom, and after a planned miss back off and move above the next
aim point. A miss is aimed 1.2 to 2 cm off the hole (the peg lands on the table top); the last
attempt is aimed at the hole, pushes the peg in, and is followed by the release, a lift and
the return home. The hold at the bottom of every attempt is a person feeling whether the peg
went in before letting go or backing off (``FEEL_S``): where the observation says which, and so
where an automaton can decide it. The hold at the hover (``LINE_UP_S``) is the person lining
the peg up before pushing down: it ends the move over the hole, so the descent starts from
rest above its aim and a retry's re-aim is a motion of its own, finished before the descent.
The number of misses comes from the configuration's ``missed_insertions`` parameter if set,
else from the teacher's seed.

The configuration's ``retry_style`` parameter ``"fluid"`` gives the paper's teacher instead
(section 4.3.3: a person retrying in one flowing motion): no holds, and after a miss the peg
rises only 1 cm while it moves over the next aim point and comes straight down again.
"""

from __future__ import annotations

import numpy as np

from sim.errors import TeacherError
from sim.tasks.base import TaskConfig
from sim.tasks.peg_in_hole import HOLE_DEPTH_M, PEG_HALF_M
from sim.teachers.base import CLOSED_M, OPEN_M, ObservedRobot, Segment, Teacher, register_teacher
from sim.teachers.pick_place import top_down_pose

#: Tool frame below the peg's top face at the grasp (m): pads about 2 cm below the top.
GRASP_BELOW_TOP_M = 0.035
#: Peg bottom above the table surface when hovering over the hole (m).
HOVER_CLEARANCE_M = 0.03
#: How deep the teacher pushes the peg bottom below the surface before releasing (m).
INSERT_DEPTH_M = HOLE_DEPTH_M - 0.006
#: On a miss, the commanded peg bottom is this far below the surface (the table stops it).
MISS_PRESS_M = 0.008
MAX_MISSES = 3
#: ``retry_style`` values: holds at the hover and the bottom (the default), or the paper's flowing retries
RETRY_STYLES = ("feel", "fluid")
#: A fluid retry lifts the peg's bottom this far above the table top while it re-aims (m).
FLUID_LIFT_M = 0.01
#: The hold at the bottom of every attempt, before releasing or backing off (s at speed 1).
FEEL_S = 0.8
#: The hold at the hover before every descent, lining the peg up (s at speed 1).
LINE_UP_S = 0.8


@register_teacher("peg-in-hole")
class PegInHoleTeacher(Teacher):
    """See the module docstring."""

    def __init__(self, config: TaskConfig, *, seed: int = 0, speed: float = 1.0) -> None:
        super().__init__(config, seed=seed, speed=speed)
        if "missed_insertions" in config.params:
            misses = int(config.params["missed_insertions"])
            if not 0 <= misses <= MAX_MISSES:
                raise TeacherError(f"missed_insertions must be 0..{MAX_MISSES}, got {misses}")
        else:  # its own stream, so the count does not shift the motion's random draws
            misses = int(np.random.default_rng([self.seed, 77]).integers(0, MAX_MISSES + 1))
        self._missed_insertions = misses
        self._retry_style = str(config.params.get("retry_style", RETRY_STYLES[0]))
        if self._retry_style not in RETRY_STYLES:
            raise TeacherError(f"retry_style must be one of {RETRY_STYLES}, got {self._retry_style!r}")

    @property
    def missed_insertions(self) -> int:
        """How many insertions this demonstration misses before the successful one."""
        return self._missed_insertions

    def plan(self, robot: ObservedRobot) -> list[Segment]:
        arm = self.config.arm
        home = np.asarray(robot.torso_from_tool[arm], dtype=float).copy()
        peg = self.config.pose("peg")
        hole = self.config.pose("hole")
        peg_top_z = peg[2, 3] + PEG_HALF_M[2]
        grasp_z = peg_top_z - GRASP_BELOW_TOP_M
        tool_above_bottom = grasp_z - (peg[2, 3] - PEG_HALF_M[2])  # tool height over the peg's bottom
        surface_z = hole[2, 3]
        lift_m = float(self.rng.uniform(0.10, 0.13))
        grasp = top_down_pose(np.array([peg[0, 3], peg[1, 3], grasp_z]), 0.0)
        above_peg = top_down_pose(grasp[:3, 3] + [0.0, 0.0, 0.08], 0.0)
        lifted = top_down_pose(grasp[:3, 3] + [0.0, 0.0, lift_m], 0.0)

        def over_hole(dx: float, dy: float, bottom_z: float) -> np.ndarray:
            return top_down_pose(np.array([hole[0, 3] + dx, hole[1, 3] + dy, bottom_z + tool_above_bottom]), 0.0)

        hover_z = surface_z + HOVER_CLEARANCE_M
        aims = []  # where each attempt is aimed, relative to the hole's centre (m): the misses, then the hole
        for _ in range(self.missed_insertions):
            angle = float(self.rng.uniform(0.0, 2.0 * np.pi))
            miss_m = float(self.rng.uniform(0.012, 0.02))
            aims.append((miss_m * np.cos(angle), miss_m * np.sin(angle)))
        aims.append((0.0, 0.0))
        d = self.duration
        segments = [
            Segment(arm, d(2.2), above_peg, OPEN_M, label="reach above peg", skill="reach"),
            Segment(arm, d(1.2), grasp, label="descend to peg", skill="grasp-and-lift"),
            Segment(arm, d(0.8), None, CLOSED_M, wait_gripper=True, label="grasp", skill="grasp-and-lift"),
            Segment(arm, d(1.2), lifted, label="lift", skill="grasp-and-lift"),
            Segment(arm, d(2.2), over_hole(*aims[0], hover_z), label="move above hole", skill="move to hole"),
        ]
        fluid = self._retry_style == "fluid"
        for k, (dx, dy) in enumerate(aims[:-1]):
            press = Segment(arm, d(1.0), over_hole(dx, dy, surface_z - MISS_PRESS_M), label=f"insert {k + 1} (misses)", skill="missed insertion")
            if fluid:
                segments += [press, Segment(arm, d(0.7), over_hole(*aims[k + 1], surface_z + FLUID_LIFT_M), label=f"re-aim {k + 1}",
                                            skill="missed insertion")]  # fmt: skip
                continue
            segments += [
                Segment(arm, d(LINE_UP_S), None, label=f"line up {k + 1} (off)", skill="missed insertion"),
                press,
                Segment(arm, d(FEEL_S), None, label=f"feel {k + 1} (out)", skill="missed insertion"),
                Segment(arm, d(1.2), over_hole(*aims[k + 1], hover_z), label=f"back off {k + 1} and re-aim", skill="missed insertion"),
            ]
        hover = over_hole(0.0, 0.0, hover_z)
        insert = Segment(arm, d(1.4), over_hole(0.0, 0.0, surface_z - INSERT_DEPTH_M), label="insert", skill="insert")
        segments += [insert] if fluid else [
            Segment(arm, d(LINE_UP_S), None, label="line up", skill="insert"),
            insert,
            Segment(arm, d(FEEL_S), None, label="feel (in)", skill="insert"),
        ]  # fmt: skip
        segments += [
            Segment(arm, d(0.6), None, OPEN_M, wait_gripper=True, label="release", skill="insert"),
            Segment(arm, d(1.0), top_down_pose(hover[:3, 3] + [0.0, 0.0, 0.06], 0.0), label="lift", skill="insert"),
            Segment(arm, d(2.0), home, label="return home", skill="return home"),
        ]
        return segments
