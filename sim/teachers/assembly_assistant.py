"""The person beside the robot who helps a little: the paper's assists (section 4.3.2: the
operator "may move an object or the end effector by at most 5 cm"), scripted for the assembly
task (docs/algorithms.md section 8.10).

:class:`AssemblyAssistant` watches the table through the replay and sees what a person there
sees: the robot's tools and grippers and where the leg and the top lie (the simulator's ground
truth stands in for the person's eyes; nothing of it reaches the robot). When a skill ends
short of where the task needs it and a small move by hand mends that, it moves an object:

- *the grasp*: the descent is over (the open left gripper has come to rest for ``STILL_S``, a
  finger on the leg perhaps, or it starts to close) with the fingers over the leg (the tool at most ``ABOVE_LEG_M`` above its centre, within its length)
  but off its axis by more than ``GRASP_SLACK_M`` (they would close beside it or on its edge)
  and by at most :data:`~schemas.messages.MAX_ASSIST_M`: the leg is slid across, under the
  fingers;
- *the insertion*: the left gripper holds the leg upright (partly closed, at the leg, the leg
  within 30 degrees of vertical) and the screw tip has come to rest on the top (at most
  ``ON_TOP_M`` above its surface, for ``STILL_S``: not in the hole) off the hole's axis by more
  than ``INSERT_SLACK_M`` and by at most the assist limit: the top is slid under the tip. The
  round screw enters the square hole off its axis by up to 4 mm (more from the rim's chamfer);
  with the square screw it had, tips resting 2.4-4.9 mm off the axis were measured in replays
  (the leg tilted 1-1.5 degrees in the fingers), and the next skill let go of the leg there.

The moves are horizontal, of an object nobody holds (the leg before the fingers close on it,
the top before the right arm presses on it), each at most ``MAX_ASSIST_M``, and at most one per
situation (``MAX_ASSISTS_EACH``). The experiment counts them per trial; a trial that needed one
fails the strict count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from schemas.messages import MAX_ASSIST_M
from sim.tasks.assembly import HOLE_HALF_M, LEG_HALF_M, SCREW_RADIUS_M, leg_from_tip, top_from_hole
from sim.teachers.base import ObservedRobot

#: the fingers are over the leg when the tool is at most this far above its centre (m)
ABOVE_LEG_M = 0.06
#: the fingers close on the leg when the tool is at most this far off its axis (m); the open
#: fingers leave about 1.5 cm either side of the 5 cm leg
GRASP_SLACK_M = 0.01
#: the screw tip rests on the top when at most this far above its surface (m) ...
ON_TOP_M = 0.01
#: ... and off the hole's axis by more than this: the round screw's room in the square hole
#: (half width HOLE_HALF_M) along its sides (m)
INSERT_SLACK_M = HOLE_HALF_M - SCREW_RADIUS_M
#: ... moving slower than STILL_SPEED_M_S for STILL_S (s)
STILL_SPEED_M_S = 0.01
STILL_S = 0.5
#: a gripper reads above this when open (m), between HOLDING_MIN_M and it when holding the 5 cm leg
OPEN_GRIPPER_M = 0.06
HOLDING_MIN_M = 0.03
#: the tool holds the leg when at most this far from the leg's centre (m; the leg is 24 cm long) ...
HOLDING_REACH_M = 0.15
#: ... and the leg is upright when its axis is within this of vertical (rad)
UPRIGHT_RAD = np.radians(30.0)
#: a gripper starts to close when it has narrowed by this much from its widest (m)
CLOSING_M = 0.003
#: assists of each kind in one trial at most (a person helps, but does not do the task)
MAX_ASSISTS_EACH = 1


@dataclass(frozen=True)
class Assist:
    """Move ``object`` by ``offset_m`` (torso frame, m) at ``stamp_ns``; ``why`` says what ended short."""

    object: str
    offset_m: tuple[float, float, float]
    stamp_ns: int
    why: str


class AssemblyAssistant:
    """See the module docstring. Feed it every robot state of the replay with :meth:`observe`."""

    def __init__(self) -> None:
        self.assists: list[Assist] = []
        self._widest_open = 0.0
        self._closing = False
        self._narrowest = 0.0
        self._tips: list[tuple[int, np.ndarray]] = []
        self._tools: list[tuple[int, np.ndarray]] = []

    def observe(self, stamp_ns: int, robot: ObservedRobot, objects: dict[str, np.ndarray]) -> Assist | None:
        """The assist the table needs now (also kept in ``assists``), or None.

        ``objects``: name -> (4, 4) torso_from_object, what the person sees now."""
        if "leg" not in objects or "top" not in objects:
            return None
        tool = np.asarray(robot.torso_from_tool["left"], dtype=float)
        opening = float(robot.gripper_opening_m["left"])
        assist = None
        self._tools = [(t, p) for t, p in self._tools if stamp_ns - t <= int(STILL_S * 1e9)] + [(stamp_ns, tool[:3, 3])]
        if not self._closing:
            self._widest_open = max(self._widest_open, opening)
            closing = self._widest_open > OPEN_GRIPPER_M and opening < self._widest_open - CLOSING_M
            if closing:
                self._closing, self._narrowest = True, opening
            if (closing or (opening > OPEN_GRIPPER_M and _still(self._tools))) and self._count("leg") < MAX_ASSISTS_EACH:
                assist = self._grasp(stamp_ns, tool[:3, 3], objects["leg"])  # the descent is over, or blocked
        else:
            self._narrowest = min(self._narrowest, opening)
            if opening > self._narrowest + CLOSING_M:  # opening again
                self._closing, self._widest_open = False, opening
        if self._holds_upright(tool, opening, objects["leg"]) and self._count("top") < MAX_ASSISTS_EACH:
            assist = assist or self._insertion(stamp_ns, objects["leg"], objects["top"])
        if assist is not None:  # each offset is the miss itself, which both checks bound by MAX_ASSIST_M
            self.assists.append(assist)
        return assist

    @staticmethod
    def _holds_upright(tool: np.ndarray, opening: float, leg: np.ndarray) -> bool:
        """The left gripper holds the leg upright, screw down: partly closed, at the leg, its axis
        within UPRIGHT_RAD of vertical (a lying leg's screw is at the top's height too)."""
        if not HOLDING_MIN_M < opening <= OPEN_GRIPPER_M:
            return False
        if float(np.linalg.norm(tool[:3, 3] - leg[:3, 3])) > HOLDING_REACH_M:
            return False
        return float(leg[2, 2]) >= np.cos(UPRIGHT_RAD)  # leg z runs from the screw end up

    def _count(self, name: str) -> int:
        return sum(a.object == name for a in self.assists)

    @staticmethod
    def _grasp(stamp_ns: int, tool_xyz: np.ndarray, leg: np.ndarray) -> Assist | None:
        centre = leg[:3, 3]
        axis = leg[:3, 2].copy()
        axis[2] = 0.0
        if np.linalg.norm(axis) < 0.5:  # the leg stands: no lying leg to grasp
            return None
        axis /= np.linalg.norm(axis)
        rel = tool_xyz - centre
        if not -0.02 <= rel[2] <= ABOVE_LEG_M:
            return None
        along = float(rel[:2] @ axis[:2])
        if abs(along) > LEG_HALF_M[2]:
            return None  # beyond the leg's end: more than sliding it across would mend
        across = rel[:2] - along * axis[:2]
        off = float(np.linalg.norm(across))
        if not GRASP_SLACK_M < off <= MAX_ASSIST_M:
            return None
        return Assist("leg", (float(across[0]), float(across[1]), 0.0), stamp_ns,
                      f"the fingers closed {off * 100:.1f} cm off the leg's axis: the leg slid under them")  # fmt: skip

    def _insertion(self, stamp_ns: int, leg: np.ndarray, top: np.ndarray) -> Assist | None:
        tip = (leg @ leg_from_tip())[:3, 3]
        self._tips = [(t, p) for t, p in self._tips if stamp_ns - t <= int(STILL_S * 1e9)] + [(stamp_ns, tip)]
        if not _still(self._tips):
            return None
        hole = top @ top_from_hole()
        height = float(tip[2] - hole[2, 3])
        if not -0.002 <= height <= ON_TOP_M:
            return None
        off_xy = tip[:2] - hole[:2, 3]
        off = float(np.linalg.norm(off_xy))
        if not INSERT_SLACK_M < off <= MAX_ASSIST_M:
            return None
        return Assist("top", (float(off_xy[0]), float(off_xy[1]), 0.0), stamp_ns,
                      f"the screw tip rests {off * 100:.1f} cm off the hole: the top slid under it")  # fmt: skip


def _still(track: list[tuple[int, np.ndarray]]) -> bool:
    """The points (stamp_ns, xyz) cover STILL_S and all lie within STILL_SPEED_M_S x their span of the first."""
    t0, p0 = track[0]
    span_s = (track[-1][0] - t0) * 1e-9
    if span_s < STILL_S * 0.9:
        return False
    return all(float(np.linalg.norm(p - p0)) <= STILL_SPEED_M_S * span_s for _t, p in track)


__all__ = ["Assist", "AssemblyAssistant", "MAX_ASSIST_M"]
