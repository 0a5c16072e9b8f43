"""The teleop role on the bus: what a person (or a scripted teacher) may publish.

A :class:`TeleopClient` stamps everything with the latest sim time it has seen on the clock
topic, so its messages line up with the simulator's state in a recording.
"""

from __future__ import annotations

import threading
import time
import uuid
from collections.abc import Callable

from schemas import topics as T
from schemas.geometry import Pose
from schemas.messages import (
    Arm,
    Clock,
    EndEffectorTarget,
    ExecutorStatus,
    ObjectPoses,
    PerceptionControl,
    RobotState,
    SegmentRequest,
    SequencingMethod,
    SimControl,
    TeleopEvent,
    TeleopEventKind,
)
from services.bus.config import BusConfig
from services.bus.node import Node
from services.teleop.acks import AckBook, Sent


class TeleopError(RuntimeError):
    pass


class TeleopClient:
    """Publishers for events, end-effector targets, sim control and segment requests."""

    def __init__(self, cfg: BusConfig | None = None, *, service: str = "teleop", clock_s: Callable[[], float] = time.monotonic) -> None:
        self.node = Node(service, cfg)
        #: events sent and their acknowledgements; ``clock_s`` times them (the terminal's clock, not sim time)
        self.acks = AckBook()
        self._clock_s = clock_s
        self._events = self.node.publisher(T.TELEOP_EVENT)
        self._targets = self.node.publisher(T.EE_TARGET)
        self._control = self.node.publisher(T.SIM_CONTROL)
        self._perception = self.node.publisher(T.PERCEPTION_CONTROL)
        self._segment = self.node.publisher(T.SEGMENT_REQUEST)
        self._lock = threading.Lock()
        self._clock: Clock | None = None
        self._state: RobotState | None = None
        self._clock_seen = threading.Event()
        self._state_seen = threading.Event()
        self.node.subscribe(T.CLOCK, self._on_clock)
        self.node.subscribe(T.ROBOT_STATE, self._on_state)
        self._executor: ExecutorStatus | None = None
        self.node.subscribe(T.TELEOP_ACK, lambda _t, ack: self.acks.answer(ack))  # type: ignore[arg-type]
        self.node.subscribe(T.EXECUTOR_STATUS, self._on_executor)
        self._objects: ObjectPoses | None = None
        self.node.subscribe(T.OBJECT_POSES, self._on_objects)

    # ---------------------------------------------------------------- inputs
    def _on_clock(self, _topic: T.Topic, msg: Clock) -> None:  # type: ignore[override]
        with self._lock:
            self._clock = msg
        self._clock_seen.set()

    def _on_state(self, _topic: T.Topic, msg: RobotState) -> None:  # type: ignore[override]
        with self._lock:
            self._state = msg
        self._state_seen.set()

    def _on_executor(self, _topic: T.Topic, msg: ExecutorStatus) -> None:  # type: ignore[override]
        with self._lock:
            self._executor = msg

    def _on_objects(self, _topic: T.Topic, msg: ObjectPoses) -> None:  # type: ignore[override]
        with self._lock:
            self._objects = msg

    @property
    def objects(self) -> ObjectPoses | None:
        """Perception's latest object poses, if any were seen."""
        with self._lock:
            return self._objects

    @property
    def executor_status(self) -> ExecutorStatus | None:
        """The executor's latest status (a refused target says why), if any was seen."""
        with self._lock:
            return self._executor

    @property
    def latest_state(self) -> RobotState | None:
        """The latest robot state seen, without waiting."""
        with self._lock:
            return self._state

    @property
    def now_ns(self) -> int:
        """Latest sim time seen (0 before the first clock message)."""
        with self._lock:
            return self._clock.stamp_ns if self._clock else 0

    def wait_for_clock(self, timeout_s: float = 5.0) -> int:
        if not self._clock_seen.wait(timeout_s):
            raise TeleopError(f"no simulator clock on the bus after {timeout_s:.0f} s (is the simulator running?)")
        return self.now_ns

    def robot_state(self, timeout_s: float = 5.0) -> RobotState:
        if not self._state_seen.wait(timeout_s):
            raise TeleopError(f"no robot state on the bus after {timeout_s:.0f} s (is the simulator running?)")
        with self._lock:
            assert self._state is not None
            return self._state

    def wait_for_consumers(self, timeout_s: float = 5.0) -> None:
        """Block until someone listens to events (Zenoh drops puts sent before a match)."""
        self._events.wait_for_subscribers(timeout_s)

    def wait_for_target_consumers(self, timeout_s: float = 5.0) -> bool:
        return self._targets.wait_for_subscribers(timeout_s)

    # ---------------------------------------------------------------- outputs
    def event(self, kind: TeleopEventKind, *, arm: Arm | None = None, task: str | None = None, demo_id: str | None = None, is_correction: bool = False, note: str = "", stamp_ns: int | None = None, method: SequencingMethod | None = None) -> TeleopEvent:
        msg = TeleopEvent(
            stamp_ns=self.now_ns if stamp_ns is None else stamp_ns,
            kind=kind,
            arm=arm,
            task=task,
            demo_id=demo_id,
            is_correction=is_correction,
            note=note,
            method=method,
            event_id=uuid.uuid4().hex[:12],
        )
        self.acks.sent(msg, self._clock_s())  # before the put: an answer may come back at once
        return self._events.publish(msg)  # type: ignore[return-value]

    def wait_for_acks(self, event: TeleopEvent, timeout_s: float = 5.0) -> Sent:
        """Block until every service that acts on ``event`` (``schemas.topics.TELEOP_ACTORS``)
        acknowledged it, or ``timeout_s``; the event with the answers it got."""
        entry = self.acks.entry(event.event_id)
        if entry is None:
            raise TeleopError(f"event {event.event_id!r} was not sent by this client")
        return self.acks.wait(entry, timeout_s)

    def target(self, arm: Arm, torso_from_tool: Pose, gripper_opening_m: float, *, stamp_ns: int | None = None) -> EndEffectorTarget:
        msg = EndEffectorTarget(
            stamp_ns=self.now_ns if stamp_ns is None else stamp_ns,
            arm=arm,
            torso_from_tool=torso_from_tool,
            gripper_opening_m=gripper_opening_m,
        )
        return self._targets.publish(msg)  # type: ignore[return-value]

    def _control_message(self, publisher, msg, wait_s: float, nobody: str):
        """Stamp ``msg`` now and publish it once a subscriber listens (TeleopError ``nobody`` if none does within ``wait_s``)."""
        if not publisher.wait_for_subscribers(wait_s):
            raise TeleopError(nobody)
        msg.stamp_ns = self.now_ns
        return publisher.publish(msg)

    def sim_control(self, msg: SimControl, *, wait_s: float = 5.0) -> SimControl:
        return self._control_message(self._control, msg, wait_s, "no simulator listens to sim control (is the simulator running?)")

    def perception_control(self, msg: PerceptionControl, *, wait_s: float = 5.0) -> PerceptionControl:
        return self._control_message(
            self._perception, msg, wait_s, "no perception service listens to perception control (is perception running?)"
        )

    def segment(self, *, chains: int | None = None, iterations: int | None = None, seed: int | None = None, wait_s: float = 5.0,
                demo_ids: list[str] | None = None, library_demo_ids: list[str] | None = None) -> SegmentRequest:
        """Ask the segmenter to segment ``demo_ids`` (None: every demonstration), against the skill
        library of ``library_demo_ids``' segmentation when given."""
        if not self._segment.wait_for_subscribers(wait_s):
            raise TeleopError("no segmenter listens to segment requests (is the segmenter running?)")
        msg = SegmentRequest(stamp_ns=self.now_ns, request_id=uuid.uuid4().hex[:8], chains=chains, iterations=iterations, seed=seed,
                             demo_ids=list(demo_ids or []), library_demo_ids=list(library_demo_ids or []))
        return self._segment.publish(msg)  # type: ignore[return-value]

    def close(self) -> None:
        self.node.close()

    def __enter__(self) -> "TeleopClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
