"""Aiming the held object (docs/algorithms.md section 8.12): pure logic, no I/O.

A segment replayed in an object's frame reproduces the *tool's* motion relative to that
object. When the tool carries something (a leg into the table top's hole, a peg into its
hole), what has to land is the carried object, and it sits in the fingers where this grasp
put it, not where the demonstration's grasp did: a leg grasped a few millimetres off along the
fingers, or turned a degree, brings its screw down that far beside the hole. The fix is the
one a person makes without thinking: look at the object in the hand and move the hand so the
object, not the hand, follows the demonstration.

- **In the demonstration** (:func:`demo_grip`): the object the segment's arm carries is one
  whose fresh perception samples (those whose pose changed since the sample before: while an
  object is out of view its last pose is held, unchanged) sit at a pose in the tool frame
  while the tool travels at least ``min_travel_m``; its grip ``tool_from_object`` is the
  average of those samples, taken where the tool stood still (a carried object's image and
  the tool's sample are up to a frame apart). An object that moved in the fingers since the
  grasp (the peg-in-hole teacher's misses press the peg onto the table, and it slides) has
  the grip it had at the segment's end: the samples fall into runs wherever the grip changed
  by more than ``max_spread_m``, and the last run before the segment's end is taken.
- **Now** (:class:`GripTracker`): every perception frame in which an object is visible is
  paired with the robot state nearest its stamp (within ``max_state_gap_ns``), giving each
  arm's ``tool_from_object`` at that instant, a *sighting*. The current grip is the median of
  the latest ``grip_window`` sightings since the arm's gripper opening last changed (by more
  than ``GRIPPER_CHANGE_M``: a grasp or a release starts anew); a mis-decoded frame is outvoted.
- **The aim** (:func:`aim_request`): with the demonstration's grip ``D`` and the current one
  ``N``, the goal the executor would reach, ``G`` (the demonstrated goal moved with the
  frame), becomes ``G D N^-1``: the object ends where the demonstration's did relative to the
  frame. It is sent as a corrected ``frame_pose_now`` (``G D N^-1 G^-1`` applied to the frame's
  current pose), so the executor and the wire contract are unchanged. A correction larger than
  ``max_offset_m`` or ``max_angle_deg`` is not made (the object is not in the hand as the
  demonstration's was: another grasp, or perception is wrong), nor one for the frame object
  itself.
- **The approach** (:func:`approach_split`): an object can turn in the fingers as it is lifted
  (seed 0's difficult-angle grasps: 1.5 degrees within half a second of the lift, after the
  carry was decided), so a carry is sent in two parts: up to where its final approach begins
  (the tool within ``approach_m`` of the goal from there on), then the approach, aimed again
  with the grip perception sees when it begins (or, when the object has not been seen in the
  hand since, with the grip the first part was aimed with).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from robot.transforms import average_transforms, invert_transform, rotation_angle_rad, xyz_quat_to_matrix
from schemas import messages as m
from schemas.conversions import matrix_from_pose, pose_from_matrix

#: a gripper opening change (m) beyond which a grip seen before it is no longer current
GRIPPER_CHANGE_M = 0.003


class HeldAimConfig(BaseModel):
    """Aiming the held object (see the module docstring); off by default."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = Field(default=False, description="move the tool so the object it holds follows the demonstration")
    max_offset_m: float = Field(default=0.02, gt=0, description="largest correction of the goal's position (m)")
    max_angle_deg: float = Field(default=10.0, gt=0, description="largest correction of the goal's orientation (degrees)")
    min_travel_m: float = Field(default=0.02, gt=0, description="how far the tool, and the object with it, must travel for the object to count as carried (m)")
    max_spread_m: float = Field(default=0.005, gt=0, description="how far a carried object's still samples may lie from their median in the tool frame (m)")
    min_fresh_samples: int = Field(default=1, ge=1, description="fresh perception samples of the carried object, taken with the tool still, a grip needs")
    max_still_step_m: float = Field(default=0.002, gt=0, description="the tool counts as still at a sample when it moves at most this far (m) from the sample before to the one after")
    max_state_gap_ns: int = Field(default=30_000_000, gt=0, description="a perception frame is matched to a robot state at most this far apart (ns)")
    grip_window: int = Field(default=5, ge=1, description="the current grip is the median of this many latest sightings (a mis-decoded frame is outvoted)")
    approach_m: float = Field(
        default=0.05, ge=0,
        description=(
            "a carry's last part, from where the tool stays within this distance (m) of its goal, is sent as a second skill "
            "aimed again with the grip seen when it begins (an object turns in the fingers as it is lifted); 0: one skill"
        ),
    )  # fmt: skip
    min_part_samples: int = Field(default=5, ge=3, description="fewest samples either part of a split carry may have")


@dataclass(frozen=True)
class DemoGrip:
    """An object carried through a demonstrated segment, and where it sat in the tool frame."""

    name: str
    tool_from_object: np.ndarray  #: (4, 4)
    samples: int  #: fresh perception samples it was averaged from


@dataclass(frozen=True)
class Grip:
    """An arm's grip on an object as perception saw it last, since the gripper last changed."""

    tool_from_object: np.ndarray  #: (4, 4)
    stamp_ns: int


@dataclass(frozen=True)
class Aim:
    """A correction made to a request: which object, by how much, from which observations."""

    name: str
    offset_m: float
    angle_deg: float
    grip_age_ns: int
    grip: Grip  #: the current grip it was made with

    def describe(self) -> str:
        return f"aimed {self.name}: goal moved {self.offset_m * 1000:.1f} mm, {self.angle_deg:.1f} deg (grip seen {self.grip_age_ns * 1e-9:.1f} s before)"


def _grip_run(openings: np.ndarray, start: int, end: int) -> tuple[int, int]:
    """The run of samples around ``start``, up to ``end``, in which the gripper stays within
    :data:`GRIPPER_CHANGE_M` of its opening at ``start``: [first, last + 1)."""
    ref = openings[start]
    first = start
    while first > 0 and abs(openings[first - 1] - ref) <= GRIPPER_CHANGE_M:
        first -= 1
    until = start + 1
    while until < end and abs(openings[until] - ref) <= GRIPPER_CHANGE_M:
        until += 1
    return first, until


def _grip_at_end(samples: list[int], grips: list[np.ndarray], end: int, max_spread_m: float) -> list[np.ndarray]:
    """The grips (in time order, of ``samples``) of the object as it sat at the segment's end:
    the grips fall into runs wherever the object moved in the fingers (a grip more than
    ``max_spread_m`` from its run's median starts a new run); the last run that starts before
    ``end``, else the first one (an object seen still only after the segment)."""
    runs: list[list[np.ndarray]] = []
    starts: list[int] = []
    for k, grip in zip(samples, grips):
        if runs and np.linalg.norm(grip[:3, 3] - np.median([g[:3, 3] for g in runs[-1]], axis=0)) <= max_spread_m:
            runs[-1].append(grip)
        else:
            runs.append([grip])
            starts.append(k)
    before = [run for run, first in zip(runs, starts) if first < end]
    return before[-1] if before else (runs[0] if runs else [])


def demo_grip(demo: m.Demonstration, arm: m.Arm, start: int, end: int, *, exclude: Iterable[str] = (), config: HeldAimConfig) -> DemoGrip | None:
    """The object ``arm`` carries through samples [start, end) of ``demo`` (see the module
    docstring), or None; objects in ``exclude`` (the segment's frame) are not considered."""
    rows = np.asarray(getattr(demo, arm), dtype=float)
    end = min(end, len(rows))
    if end - start < 2:
        return None
    if float(np.linalg.norm(rows[start:end, :3].max(axis=0) - rows[start:end, :3].min(axis=0))) < config.min_travel_m:
        return None  # the tool does not travel: nothing is carried anywhere
    since, until = _grip_run(rows[:, 7], start, end)  # the grip is the same while the gripper does not move
    if until < end:
        return None  # the gripper opens or closes within the segment: nothing is carried to its goal
    skip = set(exclude)
    best: DemoGrip | None = None
    for name, series in sorted(demo.object_poses.items()):
        if name in skip:
            continue
        fresh = [
            k for k in range(since, min(until, len(series)))
            if series[k] is not None and (k == 0 or series[k - 1] is None or not np.allclose(series[k][:7], series[k - 1][:7], atol=1e-9))
        ]  # fmt: skip
        if len(fresh) < 2:
            continue
        positions = np.array([series[k][:3] for k in fresh])  # type: ignore[index]
        if float(np.linalg.norm(positions.max(axis=0) - positions.min(axis=0))) < config.min_travel_m:
            continue  # seen, but not carried
        # where the tool stood still: the object's image and the tool's sample agree there
        # (a moving tool's sample can be a perception frame ahead of the pose it is paired with)
        still = [k for k in fresh if np.linalg.norm(rows[min(k + 1, len(rows) - 1), :3] - rows[max(k - 1, 0), :3]) <= config.max_still_step_m]
        if len(still) < config.min_fresh_samples:
            continue
        grips = [invert_transform(xyz_quat_to_matrix(rows[k, :7])) @ xyz_quat_to_matrix(series[k][:7]) for k in still]  # type: ignore[index]
        grips = _grip_at_end(still, grips, end, config.max_spread_m)
        if len(grips) < config.min_fresh_samples:
            continue
        grip = DemoGrip(name=name, tool_from_object=average_transforms(grips), samples=len(grips))
        if best is None or np.linalg.norm(grip.tool_from_object[:3, 3]) < np.linalg.norm(best.tool_from_object[:3, 3]):
            best = grip  # two objects carried together: the one nearer the fingers
    return best


class GripTracker:
    """Each arm's grips (see the module docstring), fed the robot states and the object poses in
    arrival order. What :meth:`grips` returns for a moment is fixed by the stamps alone, however
    the two streams interleaved: a perception frame is paired with the robot state nearest its
    stamp once a state stamped at or after it is in, and only sightings and gripper changes
    stamped up to that moment count."""

    def __init__(self, config: HeldAimConfig, *, states: int = 400) -> None:
        self.config = config
        self.states: deque[m.RobotState] = deque(maxlen=states)
        self.pending: deque[m.ObjectPoses] = deque(maxlen=100)  #: frames waiting for a state stamped at or after them
        self.sightings: dict[tuple[str, str], deque[tuple[int, np.ndarray]]] = {}
        self.opening: dict[str, float] = {}  #: arm -> the opening its last change settled at
        self.changes: dict[str, deque[int]] = {"left": deque(maxlen=64), "right": deque(maxlen=64)}  #: stamps of gripper changes

    def on_state(self, state: m.RobotState) -> None:
        before = self.states[-1] if self.states else None
        self.states.append(state)
        for arm in ("left", "right"):
            opening = getattr(state, arm).gripper_opening_m
            if arm not in self.opening or abs(opening - self.opening[arm]) > GRIPPER_CHANGE_M:
                self.opening[arm] = opening
                self.changes[arm].append(state.stamp_ns)
        while self.pending and self.pending[0].stamp_ns <= state.stamp_ns:
            objects = self.pending.popleft()
            nearer = before is not None and abs(before.stamp_ns - objects.stamp_ns) < abs(state.stamp_ns - objects.stamp_ns)
            self._sight(objects, before if nearer else state)  # type: ignore[arg-type]

    def on_objects(self, objects: m.ObjectPoses) -> None:
        if not self.states or self.states[-1].stamp_ns < objects.stamp_ns:
            self.pending.append(objects)
            return
        after = next(k for k, s in enumerate(self.states) if s.stamp_ns >= objects.stamp_ns)
        around = [self.states[k] for k in (after - 1, after) if k >= 0]
        self._sight(objects, min(around, key=lambda s: abs(s.stamp_ns - objects.stamp_ns)))

    def _sight(self, objects: m.ObjectPoses, state: m.RobotState) -> None:
        if abs(state.stamp_ns - objects.stamp_ns) > self.config.max_state_gap_ns:
            return
        for obj in objects.objects:
            if not obj.visible or obj.torso_from_object is None:
                continue
            torso_from_object = matrix_from_pose(obj.torso_from_object)
            for arm in ("left", "right"):
                tool = matrix_from_pose(getattr(state, arm).torso_from_tool)
                seen = self.sightings.setdefault((arm, obj.name), deque(maxlen=4 * self.config.grip_window))
                seen.append((objects.stamp_ns, invert_transform(tool) @ torso_from_object))

    def grips(self, until_ns: int) -> dict[tuple[str, str], Grip]:
        """(arm, object) -> the grip at ``until_ns``: over the latest ``grip_window`` sightings
        stamped since the arm's gripper last changed (and not after ``until_ns``), the median
        offset, with the orientation of the sighting nearest it."""
        out = {}
        for (arm, name), seen in self.sightings.items():
            changed = max((c for c in self.changes[arm] if c <= until_ns), default=0)
            valid = [(s, g) for s, g in seen if changed <= s <= until_ns][-self.config.grip_window :]
            if not valid:
                continue
            offsets = np.array([g[:3, 3] for _s, g in valid])
            median = np.median(offsets, axis=0)
            grip = valid[int(np.argmin(np.linalg.norm(offsets - median, axis=1)))][1].copy()
            grip[:3, 3] = median
            out[(arm, name)] = Grip(tool_from_object=grip, stamp_ns=valid[-1][0])
        return out


def aim_request(
    request: m.SkillRequest, demo: m.Demonstration, segment: m.Segment, grips: Mapping[tuple[str, str], Grip], *, stamp_ns: int,
    config: HeldAimConfig,
) -> tuple[m.SkillRequest, Aim | None, str]:
    """The request with its goal aimed for the object the arm carries (see the module
    docstring), the aim made (None when none), and why none was made ('' when one was)."""
    if not _in_object_frame(request):
        return request, None, "not in an object's frame"
    held = demo_grip(demo, request.arm, segment.start, segment.end, exclude=(request.frame,), config=config)  # type: ignore[arg-type]
    if held is None:
        return request, None, "carries nothing"
    return aim_held(request, held, grips, stamp_ns=stamp_ns, config=config)


def _in_object_frame(request: m.SkillRequest) -> bool:
    return not (request.frame is None or request.frame == m.TORSO_FRAME or request.frame_pose_now is None or request.frame_pose_at_demo_start is None)


def aim_held(
    request: m.SkillRequest, held: DemoGrip, grips: Mapping[tuple[str, str], Grip], *, stamp_ns: int, config: HeldAimConfig
) -> tuple[m.SkillRequest, Aim | None, str]:
    """:func:`aim_request` for a carry whose demonstrated grip ``held`` is already known."""
    if not _in_object_frame(request):
        return request, None, "not in an object's frame"
    assert request.frame_pose_now is not None and request.frame_pose_at_demo_start is not None
    grip = grips.get((request.arm, held.name))
    if grip is None:
        return request, None, f"{held.name} not seen in the {request.arm} hand since its gripper last moved"
    frame_now = matrix_from_pose(request.frame_pose_now)
    goal = frame_now @ invert_transform(matrix_from_pose(request.frame_pose_at_demo_start)) @ xyz_quat_to_matrix(request.trajectory[-1][:7])
    aimed = goal @ held.tool_from_object @ invert_transform(grip.tool_from_object)
    offset = float(np.linalg.norm(aimed[:3, 3] - goal[:3, 3]))
    angle = float(np.degrees(rotation_angle_rad(aimed[:3, :3], goal[:3, :3])))
    if offset > config.max_offset_m or angle > config.max_angle_deg:
        return request, None, f"{held.name} sits {offset * 1000:.0f} mm, {angle:.0f} deg from the demonstration's grip: beyond the aim's limits"
    correction = aimed @ invert_transform(goal)
    update = {"frame_pose_now": pose_from_matrix(correction @ frame_now)}
    return request.model_copy(update=update), Aim(held.name, offset, angle, stamp_ns - grip.stamp_ns, grip), ""


def approach_split(request: m.SkillRequest, *, config: HeldAimConfig) -> tuple[m.SkillRequest, m.SkillRequest] | None:
    """A carry's request cut where its final approach begins (``approach_m``): the first part
    (same request id) ends at the approach's first sample, the second (id ``<id>.approach``)
    starts there; None when the cut would leave a part shorter than ``min_part_samples``."""
    if config.approach_m <= 0:
        return None
    positions = np.asarray(request.trajectory, dtype=float)[:, :3]
    far = np.flatnonzero(np.linalg.norm(positions - positions[-1], axis=1) > config.approach_m)
    if far.size == 0:
        return None
    cut = int(far[-1]) + 1  # from here on the tool stays within approach_m of the goal
    n = len(request.trajectory)
    if cut + 1 < config.min_part_samples or n - cut < config.min_part_samples:
        return None
    times = request.times_s
    first = request.model_copy(update={"times_s": times[: cut + 1], "trajectory": request.trajectory[: cut + 1]})
    second = request.model_copy(
        update={"request_id": f"{request.request_id}.approach", "times_s": [t - times[cut] for t in times[cut:]], "trajectory": request.trajectory[cut:]}
    )  # fmt: skip
    return first, second
