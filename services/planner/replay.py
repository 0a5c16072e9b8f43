"""The planner's state machine (pure logic, no I/O): task replay with Algorithm 1.

Fed the planner's ordered input stream, :meth:`PlannerCore.handle` returns the messages to
publish. It keeps the demonstrations (a re-sent id replaces the earlier one), the latest
segmentation and the latest object poses. A ``replay_task`` event runs Algorithm 1
(:func:`services.planner.algorithm1.plan_replay`), publishes the chosen chain as a TaskFSA
of variant 'sequence' and sends the skill requests one at a time: each one only after the
executor reported 'done' for the previous, with ``frame_pose_now`` taken from the latest
object poses at that moment. A refusal or failure of a skill fails the replay; a stop event
(or the executor reporting 'stopped') stops it; no answer within ``skill_timeout_s`` of sim
time fails it, and so does the loss of the executor or the simulator (the router's Presence).
Every transition is reported as a PlannerStatus.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

from schemas import messages as m
from schemas import topics as T
from services.planner.algorithm1 import ReplayPlan, plan_replay, sequence_fsa, with_current_frame
from services.planner.config import ReplayConfig
from services.planner.errors import ReplayError

log = logging.getLogger(__name__)

Output = tuple[T.Topic, m.Message]

#: services whose loss (a Presence with alive False, from the router) fails a running replay
LOST_FAILS_REPLAY = frozenset({"executor", "simulator"})


@dataclass
class _Run:
    """One replay in progress."""

    plan: ReplayPlan
    fsa_id: str
    next_index: int = 0
    current: m.SkillRequest | None = None
    sent_ns: int = 0


@dataclass
class PlannerCore:
    """See the module docstring."""

    config: ReplayConfig = field(default_factory=ReplayConfig)
    demos: dict[str, m.Demonstration] = field(default_factory=dict)
    segmentation: m.Segmentation | None = None
    objects: m.ObjectPoses | None = None
    replays: int = 0
    run: _Run | None = None
    #: latest sim time seen (what a loss reported by the router, stamped 0, is stamped with)
    now_ns: int = 0

    def handle(self, msg: m.Message) -> list[Output]:
        self.now_ns = max(self.now_ns, msg.stamp_ns)
        if isinstance(msg, m.Presence):
            return self._on_presence(msg)
        if isinstance(msg, m.Demonstration):
            self.demos.pop(msg.demo_id, None)
            self.demos[msg.demo_id] = msg
        elif isinstance(msg, m.Segmentation):
            self.segmentation = msg
        elif isinstance(msg, m.ObjectPoses):
            self.objects = msg
        elif isinstance(msg, m.TeleopEvent):
            return self._on_event(msg)
        elif isinstance(msg, m.ExecutorStatus):
            return self._on_executor(msg)
        elif isinstance(msg, (m.RobotState, m.Clock)):
            return self._check_timeout(msg.stamp_ns)
        return []

    # ------------------------------------------------------------------ events

    def _status(self, state: str, detail: str, *, stamp_ns: int, node_id: str | None = None) -> Output:
        fsa_id = self.run.fsa_id if self.run is not None else None
        return (T.PLANNER_STATUS, m.PlannerStatus(stamp_ns=stamp_ns, state=state, fsa_id=fsa_id, node_id=node_id, detail=detail))  # type: ignore[arg-type]

    def _end(self, state: str, detail: str, stamp_ns: int) -> list[Output]:
        out = [self._status(state, detail, stamp_ns=stamp_ns)]
        (log.info if state == "done" else log.warning)("replay %s: %s", state, detail)
        self.run = None
        return out

    def _on_event(self, event: m.TeleopEvent) -> list[Output]:
        if event.kind == "stop":
            if self.run is None:
                return []
            return self._end("stopped", "stop event", event.stamp_ns)
        if event.kind != "replay_task":
            return []
        if self.run is not None:
            return [self._status("running", "a replay is already running; request ignored", stamp_ns=event.stamp_ns)]
        self.replays += 1
        prefix = f"replay{self.replays}"
        try:
            plan = plan_replay(
                list(self.demos.values()), self.segmentation, self.objects, config=self.config, request_prefix=prefix, stamp_ns=event.stamp_ns
            )
        except ReplayError as exc:
            log.warning("replay refused: %s", exc)
            return [self._status("failed", str(exc), stamp_ns=event.stamp_ns)]
        if not plan.requests:
            return [self._status("failed", f"demonstration {plan.demo_id} has no skills", stamp_ns=event.stamp_ns)]
        self.run = _Run(plan=plan, fsa_id=f"{prefix}:{plan.demo_id}")
        fsa = sequence_fsa(plan, fsa_id=self.run.fsa_id, stamp_ns=event.stamp_ns)
        detail = (
            f"demonstration {plan.demo_id} (configuration distance {plan.distance_m:.3f} m over {', '.join(plan.object_names)}), "
            f"{len(plan.requests)} skills"
        )
        return [(T.TASK_FSA, fsa), self._status("running", detail, stamp_ns=event.stamp_ns), *self._send_next(event.stamp_ns)]

    def _send_next(self, stamp_ns: int) -> list[Output]:
        run = self.run
        assert run is not None
        if run.next_index >= len(run.plan.requests):
            return self._end("done", f"all {len(run.plan.requests)} skills of {run.plan.demo_id} done", stamp_ns)
        k = run.next_index
        try:
            request = with_current_frame(run.plan.requests[k], self.objects, stamp_ns=stamp_ns)
        except ReplayError as exc:
            return self._end("failed", str(exc), stamp_ns)
        run.current, run.next_index, run.sent_ns = request, k + 1, stamp_ns
        detail = f"skill {k + 1}/{len(run.plan.requests)}: {request.skill} (frame {request.frame}, request {request.request_id})"
        return [self._status("running", detail, stamp_ns=stamp_ns, node_id=f"s{k}"), (T.SKILL_REQUEST, request)]

    def _on_executor(self, status: m.ExecutorStatus) -> list[Output]:
        run = self.run
        if run is None or run.current is None or status.request_id != run.current.request_id:
            return []
        skill = f"skill {run.current.skill} ({status.request_id})"
        if status.state == "done":
            run.current = None
            return self._send_next(status.stamp_ns)
        if status.state in ("refused", "failed"):
            return self._end("failed", f"{skill} {status.state}: {status.detail}", status.stamp_ns)
        if status.state == "stopped":
            return self._end("stopped", f"{skill} stopped: {status.detail}", status.stamp_ns)
        return []

    def _on_presence(self, presence: m.Presence) -> list[Output]:
        """A replay cannot go on without the executor or the simulator: their loss fails it
        at once (rather than after ``skill_timeout_s``, or never: sim time stops with the simulator)."""
        if self.run is None or presence.alive or presence.service not in LOST_FAILS_REPLAY:
            return []
        return self._end("failed", f"the {presence.service} left the bus mid-replay ({presence.service}/{presence.instance} lost)", self.now_ns)

    def _check_timeout(self, stamp_ns: int) -> list[Output]:
        run = self.run
        if run is None or run.current is None:
            return []
        if (stamp_ns - run.sent_ns) * 1e-9 > self.config.skill_timeout_s:
            return self._end("failed", f"no answer from the executor for {run.current.request_id} within {self.config.skill_timeout_s:.0f} s", stamp_ns)
        return []
