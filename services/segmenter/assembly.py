"""Assemble demonstrations from the bus: robot state, object poses and teleop events (pure).

A demonstration starts at a ``demo_start`` event (a correction when the event is flagged so)
and ends at ``demo_end``. Its samples are the robot states on a 10 Hz grid from the start
(the first state at or after each grid point), with the object poses perception had
published for that instant; ``arm_switch`` events change the demonstrated arm from their
stamp on.

Corrections follow the paper's rule (section 4.2.4, docs/algorithms.md section 1): the robot
records from the start of every replay, so a correction holds the replay up to the stop plus
the person's demonstration of the rest of the task.

- A ``replay_task`` event opens a *tentative* recording; while it is open, each skill request
  sets the active arm to the skill's arm from its stamp on (the robot's own demonstration).
- A ``stop`` notes where the person takes over and which node the planner was running
  (its last ``running`` status); a ``demo_start`` flagged ``is_correction`` then turns the open
  recording into the correction demonstration (``correction_start_ns``, ``correction_node``),
  which goes on until ``demo_end``. The same holds when a correction starts inside a
  demonstration (a person who stops a demonstration to correct it): what preceded is kept.
- A tentative recording nobody corrects is dropped: when the planner reports the replay done,
  or a new replay or demonstration starts (a failed replay can still be corrected).

Everything is decided by sim-time stamps, not by the order in which the three streams
(simulator, perception, teleop) happen to interleave on arrival, so replaying a recording
gives the same demonstrations even if the recorder saw a different interleaving:

- a ``demo_start`` that arrives after some of its states takes them from a short buffer;
- a finished demonstration waits until perception has published for its end time (or, if
  perception stays silent, until robot states show ``perception_wait_ns`` more of sim time),
  so object poses come from every perception message stamped within it. If no object poses
  were ever received, it is finished at once.
"""

from __future__ import annotations

import bisect
import collections
from dataclasses import dataclass, field

from schemas.messages import Arm, ArmState, Demonstration, ObjectPoses, PlannerStatus, RobotState, SkillRequest, TeleopEvent

SAMPLE_PERIOD_NS = 100_000_000  # 10 Hz


def arm_sample(state: ArmState) -> list[float]:
    """The 8-D sample ``[x, y, z, qx, qy, qz, qw, gripper_opening_m]`` of one arm."""
    return state.torso_from_tool.as_list() + [state.gripper_opening_m]


@dataclass
class _Demo:
    demo_id: str
    task: str | None
    is_correction: bool
    start_ns: int
    arm: Arm
    next_sample_ns: int
    end_ns: int | None = None
    end_event_stamp_ns: int = 0
    states: list[RobotState] = field(default_factory=list)
    switches: list[tuple[int, Arm | None]] = field(default_factory=list)
    #: a replay's recording that no correction has claimed yet (dropped unless one does)
    tentative: bool = False
    #: it began with a replay (the robot's own skills first)
    from_replay: bool = False
    #: the first stop while recording (sim time): where a correction takes over
    stop_ns: int | None = None
    correction_start_ns: int | None = None

    def take(self, state: RobotState, period_ns: int) -> None:
        if state.stamp_ns < self.next_sample_ns or (self.end_ns is not None and state.stamp_ns > self.end_ns):
            return
        self.states.append(state)
        periods = (state.stamp_ns - self.start_ns) // period_ns + 1
        self.next_sample_ns = self.start_ns + periods * period_ns


@dataclass
class DemoAssembler:
    """Feed it messages in bus order; each ``on_*`` returns the demonstrations it finished."""

    sample_period_ns: int = SAMPLE_PERIOD_NS
    min_samples: int = 3
    default_arm: Arm = "left"
    #: robot states kept for a demo_start that arrives late (sim time)
    state_buffer_ns: int = 2_000_000_000
    #: how much sim time past a demonstration's end to wait for perception to catch up
    perception_wait_ns: int = 5_000_000_000
    count: int = 0
    rejected: list[str] = field(default_factory=list)
    _recent: collections.deque = field(default_factory=collections.deque)
    _open: _Demo | None = None
    _closing: list[_Demo] = field(default_factory=list)
    _object_stamps: list[int] = field(default_factory=list)
    _object_msgs: list[ObjectPoses] = field(default_factory=list)
    _latest_state_ns: int = -1
    #: (stamp, node) of every ``running`` planner status with a node: a correction's node is the
    #: last one stamped at or before its stop, whatever order the streams arrived in
    _running_nodes: list[tuple[int, str]] = field(default_factory=list)

    @property
    def recording(self) -> bool:
        return self._open is not None

    @property
    def open_demo(self) -> _Demo | None:
        """The recording under way (a demonstration, or a replay's, tentative), read-only."""
        return self._open

    @property
    def pending(self) -> bool:
        """A finished demonstration is waiting for perception to catch up."""
        return bool(self._closing)

    # ------------------------------------------------------------------ inputs
    def on_objects(self, msg: ObjectPoses) -> list[Demonstration]:
        if not self._object_stamps or msg.stamp_ns >= self._object_stamps[-1]:
            self._object_stamps.append(msg.stamp_ns)
            self._object_msgs.append(msg)
        self._trim_objects()
        return self._finish_ready()

    def on_state(self, msg: RobotState) -> list[Demonstration]:
        self._latest_state_ns = max(self._latest_state_ns, msg.stamp_ns)
        self._recent.append(msg)
        while self._recent and self._recent[0].stamp_ns < msg.stamp_ns - self.state_buffer_ns:
            self._recent.popleft()
        for demo in ([self._open] if self._open else []) + self._closing:
            demo.take(msg, self.sample_period_ns)
        return self._finish_ready()

    def on_skill_request(self, request: SkillRequest) -> list[Demonstration]:
        """During a replay's recording the robot demonstrates: the active arm follows its skills."""
        if self._open is not None and (self._open.tentative or self._open.correction_start_ns is not None):
            self._open.switches.append((request.stamp_ns, request.arm))
        return self._finish_ready()

    def on_planner_status(self, status: PlannerStatus) -> list[Demonstration]:
        """Track the running node; a replay done without a stop drops its recording (a failed one
        keeps it: the person may correct it from where it stopped)."""
        if status.state == "running" and status.node_id is not None:
            bisect.insort(self._running_nodes, (status.stamp_ns, status.node_id))
        elif status.state == "done" and self._open is not None and self._open.tentative and self._open.stop_ns is None:
            self._open = None
        return self._finish_ready()

    def on_event(self, event: TeleopEvent) -> list[Demonstration]:
        if event.kind == "replay_task":
            if self._open is not None and not self._open.tentative:
                self.rejected.append(f"{self._open.demo_id}: a replay started before demo_end; discarded")
            self._start(event, tentative=True)
        elif event.kind == "stop" and self._open is not None:
            if self._open.stop_ns is None:
                self._open.stop_ns = event.stamp_ns
        elif event.kind == "demo_start" and event.is_correction and self._open is not None:
            self._claim_as_correction(self._open, event)
        elif event.kind == "demo_start":
            if self._open is not None and not self._open.tentative:
                self.rejected.append(f"{self._open.demo_id}: a new demo_start arrived before demo_end; discarded")
            self._start(event, tentative=False)
        elif event.kind == "arm_switch" and self._open is not None:
            self._open.switches.append((event.stamp_ns, event.arm))
        elif event.kind == "demo_end" and self._open is not None:
            demo, self._open = self._open, None
            if demo.tentative:
                return self._finish_ready()  # a replay nobody corrected is not a demonstration
            demo.end_ns = event.stamp_ns
            demo.end_event_stamp_ns = event.stamp_ns
            demo.states = [s for s in demo.states if s.stamp_ns <= event.stamp_ns]
            self._closing.append(demo)
        return self._finish_ready()

    def _start(self, event: TeleopEvent, *, tentative: bool) -> None:
        self.count += 1
        demo = _Demo(
            demo_id=event.demo_id or (f"replay-{self.count:03d}" if tentative else f"demo-{self.count:03d}"),
            task=event.task,
            is_correction=event.is_correction and not tentative,
            start_ns=event.stamp_ns,
            arm=event.arm or self.default_arm,
            next_sample_ns=event.stamp_ns,
            tentative=tentative,
            from_replay=tentative,
        )
        for state in self._recent:  # states that arrived before the event
            demo.take(state, self.sample_period_ns)
        self._open = demo

    @staticmethod
    def _claim_as_correction(demo: _Demo, event: TeleopEvent) -> None:
        """The open recording becomes a correction: what was recorded so far (the replay, or the
        demonstration the person stopped) plus what the person demonstrates from here on."""
        if demo.correction_start_ns is None:
            demo.correction_start_ns = demo.stop_ns if demo.stop_ns is not None else event.stamp_ns
        demo.is_correction, demo.tentative = True, False
        if event.demo_id:
            demo.demo_id = event.demo_id
        demo.task = event.task or demo.task
        if event.arm is not None:
            demo.switches.append((event.stamp_ns, event.arm))

    def flush(self) -> list[Demonstration]:
        """Finish every ended demonstration now (the input is over: nothing more will come)."""
        done = [d for d in (self._finish(c) for c in self._closing) if d is not None]
        self._closing.clear()
        return done

    # ------------------------------------------------------------------ finishing
    def _perception_ready(self, demo: _Demo) -> bool:
        if not self._object_stamps:
            return True
        assert demo.end_ns is not None
        if self._object_stamps[-1] >= demo.end_ns:
            return True
        return self._latest_state_ns >= demo.end_ns + self.perception_wait_ns

    def _finish_ready(self) -> list[Demonstration]:
        done: list[Demonstration] = []
        while self._closing and self._perception_ready(self._closing[0]):
            demo = self._finish(self._closing.pop(0))
            if demo is not None:
                done.append(demo)
        return done

    def _objects_at(self, stamp_ns: int) -> ObjectPoses | None:
        i = bisect.bisect_right(self._object_stamps, stamp_ns) - 1
        return self._object_msgs[i] if i >= 0 else None

    def _trim_objects(self) -> None:
        """Forget object poses no open or closing demonstration can need any more."""
        starts = [d.start_ns for d in ([self._open] if self._open else []) + self._closing]
        horizon = min(starts) if starts else (self._object_stamps[-1] if self._object_stamps else 0)
        keep_from = max(0, bisect.bisect_right(self._object_stamps, horizon) - 1)
        if keep_from > 0:
            del self._object_stamps[:keep_from]
            del self._object_msgs[:keep_from]

    def _finish(self, demo: _Demo) -> Demonstration | None:
        if len(demo.states) < self.min_samples:
            self.rejected.append(f"{demo.demo_id}: only {len(demo.states)} samples; discarded")
            return None
        switches = sorted(demo.switches, key=lambda s: s[0])
        active: list[Arm] = []
        arm, k = demo.arm, 0
        for state in demo.states:
            while k < len(switches) and switches[k][0] <= state.stamp_ns:
                arm = switches[k][1] or ("right" if arm == "left" else "left")
                k += 1
            active.append(arm)
        names: set[str] = set()
        per_sample: list[dict[str, list[float] | None]] = []
        for state in demo.states:
            poses = self._objects_at(state.stamp_ns)
            sample = {}
            if poses is not None:
                for obj in poses.objects:
                    sample[obj.name] = obj.torso_from_object.as_list() if obj.torso_from_object is not None else None
            names |= sample.keys()
            per_sample.append(sample)
        objects = {name: [s.get(name) for s in per_sample] for name in sorted(names)}
        assert demo.end_ns is not None
        return Demonstration(
            stamp_ns=demo.end_event_stamp_ns,
            demo_id=demo.demo_id,
            task=demo.task,
            is_correction=demo.is_correction,
            start_ns=demo.start_ns,
            end_ns=demo.end_ns,
            times_ns=[s.stamp_ns for s in demo.states],
            left=[arm_sample(s.left) for s in demo.states],
            right=[arm_sample(s.right) for s in demo.states],
            active_arm=active,
            object_poses=objects,
            correction_start_ns=demo.correction_start_ns if demo.is_correction else None,
            correction_node=self._node_at(demo) if demo.is_correction else None,
        )

    def _node_at(self, demo: _Demo) -> str | None:
        """The node the planner last reported running in ``demo``'s replay at or before its stop."""
        if not demo.from_replay or demo.correction_start_ns is None:
            return None
        i = bisect.bisect_right(self._running_nodes, (demo.correction_start_ns, "\uffff")) - 1
        if i < 0 or self._running_nodes[i][0] < demo.start_ns:
            return None
        return self._running_nodes[i][1]
