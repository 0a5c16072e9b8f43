"""Assemble demonstrations from the bus: robot state, object poses and teleop events (pure).

A demonstration starts at a ``demo_start`` event (a correction when the event is flagged so)
and ends at ``demo_end``. While one is open, the latest robot state is sampled every
``sample_period_ns`` of sim time (10 Hz, as in the paper) together with the latest object
poses; ``arm_switch`` events change the demonstrated arm from the next sample on. A ``stop``
event flagged as a correction closes nothing: the correction is the demonstration that follows.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from schemas.messages import Arm, ArmState, Demonstration, ObjectPoses, RobotState, TeleopEvent

SAMPLE_PERIOD_NS = 100_000_000  # 10 Hz


def arm_sample(state: ArmState) -> list[float]:
    """The 8-D sample ``[x, y, z, qx, qy, qz, qw, gripper_opening_m]`` of one arm."""
    return state.torso_from_tool.as_list() + [state.gripper_opening_m]


@dataclass
class _Open:
    demo_id: str
    task: str | None
    is_correction: bool
    start_ns: int
    arm: Arm
    next_sample_ns: int
    times_ns: list[int] = field(default_factory=list)
    left: list[list[float]] = field(default_factory=list)
    right: list[list[float]] = field(default_factory=list)
    active_arm: list[Arm] = field(default_factory=list)
    objects: dict[str, list[list[float] | None]] = field(default_factory=dict)


@dataclass
class DemoAssembler:
    """Feed it messages in bus order; :meth:`on_event` returns a finished demonstration."""

    sample_period_ns: int = SAMPLE_PERIOD_NS
    min_samples: int = 3
    default_arm: Arm = "left"
    count: int = 0
    _open: _Open | None = None
    _objects: dict[str, list[float] | None] = field(default_factory=dict)
    rejected: list[str] = field(default_factory=list)

    @property
    def recording(self) -> bool:
        return self._open is not None

    def on_objects(self, msg: ObjectPoses) -> None:
        for obj in msg.objects:
            self._objects[obj.name] = obj.torso_from_object.as_list() if obj.torso_from_object is not None else None

    def on_state(self, msg: RobotState) -> None:
        demo = self._open
        if demo is None or msg.stamp_ns < demo.next_sample_ns:
            return
        n = len(demo.times_ns)
        demo.times_ns.append(msg.stamp_ns)
        demo.left.append(arm_sample(msg.left))
        demo.right.append(arm_sample(msg.right))
        demo.active_arm.append(demo.arm)
        for name in self._objects.keys() - demo.objects.keys():
            demo.objects[name] = [None] * n
        for name, series in demo.objects.items():
            series.append(self._objects.get(name))
        # Next sample on the 10 Hz grid that starts at the demonstration's start.
        periods = (msg.stamp_ns - demo.start_ns) // self.sample_period_ns + 1
        demo.next_sample_ns = demo.start_ns + periods * self.sample_period_ns

    def on_event(self, event: TeleopEvent) -> Demonstration | None:
        if event.kind == "demo_start":
            if self._open is not None:
                self.rejected.append(f"{self._open.demo_id}: a new demo_start arrived before demo_end; discarded")
            self.count += 1
            self._open = _Open(
                demo_id=event.demo_id or f"demo-{self.count:03d}",
                task=event.task,
                is_correction=event.is_correction,
                start_ns=event.stamp_ns,
                arm=event.arm or self.default_arm,
                next_sample_ns=event.stamp_ns,
            )
            return None
        if event.kind == "arm_switch" and self._open is not None:
            self._open.arm = event.arm or ("right" if self._open.arm == "left" else "left")
            return None
        if event.kind == "demo_end" and self._open is not None:
            demo, self._open = self._open, None
            if len(demo.times_ns) < self.min_samples:
                self.rejected.append(f"{demo.demo_id}: only {len(demo.times_ns)} samples; discarded")
                return None
            return Demonstration(
                stamp_ns=event.stamp_ns,
                demo_id=demo.demo_id,
                task=demo.task,
                is_correction=demo.is_correction,
                start_ns=demo.start_ns,
                end_ns=event.stamp_ns,
                times_ns=demo.times_ns,
                left=demo.left,
                right=demo.right,
                active_arm=demo.active_arm,
                object_poses=demo.objects,
            )
        return None
