"""A person watching the robot replay the assembly task, who takes over when it goes wrong
(paper 4.2.4 and 4.3.1: the missed grasp at a difficult angle, the reach that stops short of a
far leg; docs/algorithms.md section 8.9).

:class:`AssemblyWatcher` sees what a person at the table sees of the robot (its tool poses and
gripper openings, :class:`~sim.teachers.base.ObservedRobot`) and knows where the leg lies (the
configuration, as the teachers do; it never reads object poses during the run). Until the left
gripper holds the leg, it calls the replay wrong when

- *missed grasp*: the left gripper, having been open, settles closed on nothing (below
  ``EMPTY_GRIPPER_M``; holding the 5 cm leg leaves the pads 4.9 cm apart). A teacher closes an
  empty gripper to 0; a replay commands the demonstration's opening less the executor's squeeze
  (``gripper_squeeze_m``, 1 cm), so a replayed grasp that closes beside or above the leg
  settles near 3.9 cm, which the first threshold (1 cm) took for the leg held;
- *stopped short*: the left tool, having moved ``MOVED_M`` from where the replay began, stays
  still for ``STILL_S`` with the gripper open, farther than ``SHORT_OF_LEG_M`` (horizontally)
  from the leg's middle, where the grasp goes: more than an assist may move (5 cm).

Once the left gripper settles on the leg it stands down: the rest of the task is not its
business (the paper's corrections are at the grasp). A replay the planner gives up on before the
leg is held (*gave up*: a skill it could not run, say a reach the arm's IK cannot follow to a
far leg) is wrong too: :meth:`AssemblyWatcher.planner_gave_up` says so.

:class:`AssemblyCorrectionTeacher` is the person's correction: it opens with ``stop`` and
``demo_start``, both flagged ``is_correction`` (as ``lfd teleop keys`` sends them), then
demonstrates the rest of the task from where the robot is: a far leg (the configuration's
family) is grasped near its screw end, pulled closer, released and re-grasped at its middle;
any other leg is re-grasped with the wrist turned to it. From there on it is the assembly
teacher's script (insert, hold the top, screw, let go, both arms home, to the homes the
watcher saw at the replay's start).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from robot.model import ARMS, Arm
from sim.tasks.base import TaskConfig
from sim.teachers.assembly import AssemblyTeacher
from sim.teachers.base import ObservedRobot, Segment

#: a gripper closed on nothing reads below this (m): 0 when a teacher closed it, about 0.039 when a
#: replay did (the held leg's 0.049 less the executor's 0.01 squeeze); on the 5 cm leg it reads 0.049
EMPTY_GRIPPER_M = 0.044
#: a gripper reads above this when open (m)
OPEN_GRIPPER_M = 0.06
#: a gripper has settled when it changed less than GRIPPER_SETTLED_M over GRIPPER_SETTLE_S
GRIPPER_SETTLED_M = 5e-4
GRIPPER_SETTLE_S = 0.2
#: the tool counts as still below this speed (m/s), for STILL_S (s)
STILL_SPEED_M_S = 0.01
STILL_S = 1.0
#: a reach has begun once the tool is this far from where the replay began (m)
MOVED_M = 0.10
#: a tool at rest farther than this (horizontally) from the leg's middle stopped short (m): more than an assist may move
SHORT_OF_LEG_M = 0.05

Contingency = Literal["missed grasp", "stopped short", "gave up"]


@dataclass(frozen=True)
class Verdict:
    """The replay has gone wrong: what the person saw, when (sim time) and the detail."""

    contingency: Contingency
    stamp_ns: int
    detail: str


@dataclass
class AssemblyWatcher:
    """See the module docstring. Feed it every robot state of the replay with :meth:`observe`."""

    config: TaskConfig
    homes: dict[Arm, np.ndarray] = field(default_factory=dict)  #: tool poses (4, 4) when the replay began
    verdict: Verdict | None = None
    held: bool = False  #: the left gripper has settled on the leg: nothing more to watch
    _openings: list[tuple[int, float]] = field(default_factory=list)
    _was_open: bool = False
    _positions: list[tuple[int, np.ndarray]] = field(default_factory=list)

    @property
    def leg_middle_xy(self) -> np.ndarray:
        leg = self.config.pose("leg")
        return leg[:2, 3]

    def observe(self, stamp_ns: int, robot: ObservedRobot) -> Verdict | None:
        """The verdict, once the replay has gone wrong (it stays); None while it has not."""
        if not self.homes:
            self.homes = {a: np.asarray(robot.torso_from_tool[a], dtype=float).copy() for a in ARMS}
        if self.verdict is not None or self.held:
            return self.verdict
        opening = float(robot.gripper_opening_m["left"])
        tool = np.asarray(robot.torso_from_tool["left"], dtype=float)[:3, 3]
        self._openings = [(t, o) for t, o in self._openings if stamp_ns - t <= int(GRIPPER_SETTLE_S * 1e9)] + [(stamp_ns, opening)]
        self._positions = [(t, p) for t, p in self._positions if stamp_ns - t <= int(STILL_S * 1e9)] + [(stamp_ns, tool)]
        settled = stamp_ns - self._openings[0][0] >= int(GRIPPER_SETTLE_S * 1e9) * 0.9 and (
            max(o for _t, o in self._openings) - min(o for _t, o in self._openings) < GRIPPER_SETTLED_M
        )
        if opening > OPEN_GRIPPER_M:
            self._was_open = True
        if self._was_open and settled and opening < EMPTY_GRIPPER_M:
            self.verdict = Verdict("missed grasp", stamp_ns, f"the left gripper closed on nothing ({opening * 1000:.1f} mm)")
        elif self._was_open and settled and opening < OPEN_GRIPPER_M:
            self.held = True
        elif opening > OPEN_GRIPPER_M and self._still(stamp_ns):
            moved = float(np.linalg.norm(tool - self.homes["left"][:3, 3]))
            short = float(np.linalg.norm(tool[:2] - self.leg_middle_xy))
            if moved >= MOVED_M and short > SHORT_OF_LEG_M:
                self.verdict = Verdict("stopped short", stamp_ns, f"the left tool came to rest {short * 100:.1f} cm from the leg's middle")
        return self.verdict

    def planner_gave_up(self, stamp_ns: int, detail: str) -> Verdict | None:
        """The planner failed or stopped with ``detail``: the verdict (kept) unless the leg is
        held already or the replay was called wrong before."""
        if self.verdict is None and not self.held:
            self.verdict = Verdict("gave up", stamp_ns, f"the robot gave up before grasping the leg ({detail})")
        return self.verdict

    def _still(self, stamp_ns: int) -> bool:
        t0, p0 = self._positions[0]
        if stamp_ns - t0 < int(STILL_S * 1e9) * 0.9:
            return False
        span_s = (stamp_ns - t0) * 1e-9
        return all(float(np.linalg.norm(p - p0)) / span_s < STILL_SPEED_M_S for _t, p in self._positions)


class AssemblyCorrectionTeacher(AssemblyTeacher):
    """See the module docstring."""

    opens_with = (("stop", True), ("demo_start", True))

    def __init__(self, config: TaskConfig, *, homes: dict[Arm, np.ndarray], seed: int = 0, speed: float = 1.0) -> None:
        super().__init__(config, seed=seed, speed=speed)
        self.homes = {a: np.asarray(p, dtype=float).copy() for a, p in homes.items()}
        self.demo_id = f"{config.task}/{config.name}/correction-seed-{self.seed}"

    def plan(self, robot: ObservedRobot) -> list[Segment]:
        left: Arm = "left"
        leg = self.config.pose("leg")
        leg_yaw = float(np.arctan2(leg[1, 2], leg[0, 2]))
        segments: list[Segment] = []
        if self.family == "far":
            leg, pull = self._plan_pull(left, leg, yaw_rad=leg_yaw)
            segments += [replace(pull[0], events=()), *pull[1:]]  # the opening events are the correction's start
        pick, grasp = self._plan_pick(left, leg, yaw_rad=leg_yaw, reach_label="re-grasp: reach above leg")
        return segments + pick + self._plan_after_pick(grasp, leg, self.homes)


__all__ = ["AssemblyCorrectionTeacher", "AssemblyWatcher", "Verdict"]
