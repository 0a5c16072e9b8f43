"""The planner's state machine (pure logic, no I/O): task replay by a registered sequencing policy.

Fed the planner's ordered input stream, :meth:`PlannerCore.handle` returns the messages to
publish. It keeps the demonstrations (a re-sent id replaces the earlier one), the latest
segmentation, object poses and robot state. A ``replay_task`` event picks the policy named
by its ``method`` (or ``ReplayConfig.default_method``) from
:data:`services.planner.policies.POLICIES`, learns it from the data (once per method until the
data change), publishes its automaton as a ``TaskFSA`` and runs Algorithm 2, step 5
(docs/algorithms.md section 8.6): decide at the current node (``start`` first) from the
current observation, publish the ``PlannerDecision``, send the chosen exemplar's skill
request, and once the executor reports it done, decide again from the node just run, until
the policy chooses ``end``. Skill requests go one at a time, each with ``frame_pose_now``
from the decision's object poses.

The observation of a decision (policies that read one: every one but ``sequence``) is the
first robot state and the first object poses stamped at or after the decision's moment (the
``replay_task`` event, or the executor's 'done'), so it is the same however the simulator's,
perception's and the executor's streams interleaved on the way to the planner (or to the
recorder): each stream arrives in stamp order, so "the first at or after t" is fixed by the
stamps alone, and ``lfd replay --into planner --compare`` reproduces every decision. The
decision is stamped with the later of the two; it fails after ``observation_timeout_s``
without one.

A skill the executor *refuses* (nothing was commanded: its goal is out of reach, its plan
strays) is, for the FSA policies (``fsa-*``), replaced by the decision made again from the same
node and observation with that exemplar (and any refused before it at this decision) left out:
the next-nearest runnable exemplar of the node the classifier chose, among those that entered
it along the same edge (``ReplayConfig.retry_refused``; docs/algorithms.md section 8.5). A
refused request is not counted as a skill run.

The replay ends 'done' at the end node; 'failed' when a skill fails, is refused with no other
exemplar left (or by a policy without that rule: ``sequence``, ``asm``), no decision can be made, a
limit is reached (``max_steps`` skills, ``max_node_repeats`` runs of one node in a row: a
policy repeating a node without progress, ``max_replay_s`` of sim time),
the executor does not answer within ``skill_timeout_s``, or the executor or the simulator leaves
the bus (the router's Presence); 'stopped' on a stop event or when
the executor reports the skill stopped. Loops the automaton allows are run (up to those
limits). Every transition is reported as a PlannerStatus. A stop is remembered as
:attr:`PlannerCore.interrupted` (the node that was running, its request, the nodes run
before): where an interactive correction takes over.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

from schemas import messages as m
from schemas import topics as T
from services.planner.algorithm1 import with_current_frame
from services.planner.config import ReplayConfig
from services.planner.errors import PlannerError
from services.planner.fsa.construction import END, START
from services.planner.grip import Aim, DemoGrip, Grip, GripTracker, aim_held, approach_split, demo_grip
from services.planner.policies import POLICIES, Choice, LearningData, Now, Policy, PolicyRun, exemplar_key

log = logging.getLogger(__name__)

Output = tuple[T.Topic, m.Message]

#: services whose loss (a Presence with alive False, from the router) fails a running replay
LOST_FAILS_REPLAY = frozenset({"executor", "simulator"})


@dataclass
class _Run:
    """One replay in progress."""

    replay_id: str
    method: m.SequencingMethod
    policy_run: PolicyRun
    started_ns: int
    waits_for_observation: bool  #: the policy's (see the module docstring)
    node_id: str = START  #: the node whose skill runs (or last ran)
    steps: int = 0  #: decisions made
    repeats: int = 0  #: runs of ``node_id`` in a row
    history: list[str] = field(default_factory=list)  #: nodes run, in order
    current: m.SkillRequest | None = None
    sent_ns: int = 0
    waiting_since_ns: int | None = None  #: a decision waits for an observation stamped at or after this
    #: the decision that sent ``current``: the node it left, that node's repeat count, and its observation
    decided_from: str = START
    decided_repeats: int = 0
    decided_now: Now | None = None
    #: exemplars the executor refused at this decision (retried with another, see the module docstring)
    refused: frozenset = frozenset()
    refusals: int = 0  #: refused requests in this replay (not counted as skills run)
    #: a carry's final approach, sent (aimed anew) once its first part is done (``ReplayConfig.held_aim``)
    continuation: m.SkillRequest | None = None
    #: the grips the carry's first part was aimed with: the approach's, when none has been seen since
    continuation_grips: dict = field(default_factory=dict)

    @property
    def fsa_id(self) -> str:
        return self.policy_run.fsa.fsa_id


@dataclass(frozen=True)
class Interruption:
    """Where a replay was stopped (the seam for interactive corrections, paper 4.2.4)."""

    replay_id: str
    fsa_id: str
    method: m.SequencingMethod
    node_id: str  #: the node whose skill was running ('start' if none had started)
    request_id: str | None  #: its skill request
    history: tuple[str, ...]  #: nodes run before it, in order
    stamp_ns: int


@dataclass
class PlannerCore:
    """See the module docstring."""

    config: ReplayConfig = field(default_factory=ReplayConfig)
    demos: dict[str, m.Demonstration] = field(default_factory=dict)
    segmentation: m.Segmentation | None = None
    objects: m.ObjectPoses | None = None
    state: m.RobotState | None = None
    replays: int = 0
    run: _Run | None = None
    #: latest sim time seen (what a loss reported by the router, stamped 0, is stamped with)
    now_ns: int = 0
    interrupted: Interruption | None = None
    #: method -> the policy learned from the current data (dropped when the data change)
    learned: dict[str, Policy] = field(default_factory=dict)
    #: the latest robot states and object poses, in arrival (= stamp) order: a waiting decision's observation is among them
    recent_states: deque = field(default_factory=lambda: deque(maxlen=400))
    recent_objects: deque = field(default_factory=lambda: deque(maxlen=50))
    #: what each gripper holds, as perception sees it (aiming a carried object: only with ``ReplayConfig.held_aim`` on)
    grips: GripTracker | None = None

    def __post_init__(self) -> None:
        if self.grips is None and self.config.held_aim.enabled:
            self.grips = GripTracker(self.config.held_aim)

    def handle(self, msg: m.Message) -> list[Output]:
        self.now_ns = max(self.now_ns, msg.stamp_ns)
        if isinstance(msg, m.Presence):
            return self._on_presence(msg)
        if isinstance(msg, m.Demonstration):
            self.demos.pop(msg.demo_id, None)
            self.demos[msg.demo_id] = msg
            self.learned.clear()
        elif isinstance(msg, m.Segmentation):
            self.segmentation = msg
            self.learned.clear()
        elif isinstance(msg, m.ObjectPoses):
            self.objects = msg
            self.recent_objects.append(msg)
            if self.grips is not None:
                self.grips.on_objects(msg)
            return self._observe()
        elif isinstance(msg, m.TeleopEvent):
            return self._on_event(msg)
        elif isinstance(msg, m.ExecutorStatus):
            return self._on_executor(msg)
        elif isinstance(msg, m.RobotState):
            self.state = msg
            self.recent_states.append(msg)
            if self.grips is not None:
                self.grips.on_state(msg)
            return self._observe() or self._check_timeout(msg.stamp_ns)
        elif isinstance(msg, m.Clock):
            return self._check_timeout(msg.stamp_ns)
        return []

    # ------------------------------------------------------------------ events

    def _status(self, state: str, detail: str, *, stamp_ns: int, node_id: str | None = None) -> Output:
        fsa_id = self.run.fsa_id if self.run is not None else None
        return (T.PLANNER_STATUS, m.PlannerStatus(stamp_ns=stamp_ns, state=state, fsa_id=fsa_id, node_id=node_id, detail=detail))  # type: ignore[arg-type]

    def _end(self, state: str, detail: str, stamp_ns: int, *, node_id: str | None = None) -> list[Output]:
        out = [self._status(state, detail, stamp_ns=stamp_ns, node_id=node_id)]
        (log.info if state == "done" else log.warning)("replay %s: %s", state, detail)
        self.run = None
        return out

    def _now(self, stamp_ns: int) -> Now:
        return Now(state=self.state, objects=self.objects, stamp_ns=stamp_ns)

    def _policy(self, method: m.SequencingMethod) -> Policy:
        if method not in self.learned:
            cls = POLICIES.get(method)
            if cls is None:
                raise PlannerError(f"sequencing method {method!r} is not available (registered: {', '.join(POLICIES)})")
            self.learned[method] = cls.learn(LearningData(segmentation=self.segmentation, demos=dict(self.demos)), self.config)
        return self.learned[method]

    def _on_event(self, event: m.TeleopEvent) -> list[Output]:
        if event.kind == "stop":
            run = self.run
            if run is None:
                return []
            self.interrupted = Interruption(
                replay_id=run.replay_id, fsa_id=run.fsa_id, method=run.method, node_id=run.node_id,
                request_id=run.current.request_id if run.current is not None else None,
                history=tuple(run.history[:-1] if run.current is not None else run.history), stamp_ns=event.stamp_ns,
            )  # fmt: skip
            return self._end("stopped", f"stop event at node {run.node_id}", event.stamp_ns, node_id=run.node_id)
        if event.kind != "replay_task":
            return []
        if self.run is not None:
            return [self._status("running", "a replay is already running; request ignored", stamp_ns=event.stamp_ns)]
        self.replays += 1
        replay_id = f"replay{self.replays}"
        method = event.method or self.config.default_method
        now = self._now(event.stamp_ns)
        try:
            policy = self._policy(method)
            policy_run = policy.begin(now, replay_id=replay_id)
        except PlannerError as exc:
            log.warning("replay refused: %s", exc)
            return [self._status("failed", str(exc), stamp_ns=event.stamp_ns)]
        self.run = _Run(
            replay_id=replay_id, method=method, policy_run=policy_run, started_ns=event.stamp_ns,
            waits_for_observation=policy.waits_for_observation,
        )  # fmt: skip
        fsa = policy_run.fsa
        return [(T.TASK_FSA, fsa), self._status("running", self._start_detail(policy_run), stamp_ns=event.stamp_ns), *self._decide_at(event.stamp_ns)]

    def _decide_at(self, stamp_ns: int) -> list[Output]:
        """Decide now (a policy that reads no observation) or once the observation of ``stamp_ns`` is in."""
        run = self.run
        assert run is not None
        if not run.waits_for_observation:
            return self._step(self._now(stamp_ns))
        run.waiting_since_ns = stamp_ns
        return self._observe()

    def _observe(self) -> list[Output]:
        """The waiting decision, if its observation (see the module docstring) is complete."""
        run = self.run
        if run is None or run.waiting_since_ns is None:
            return []
        t = run.waiting_since_ns
        state = next((s for s in self.recent_states if s.stamp_ns >= t), None)
        objects = next((o for o in self.recent_objects if o.stamp_ns >= t), None)
        if state is None or objects is None:
            return []
        run.waiting_since_ns = None
        return self._step(Now(state=state, objects=objects, stamp_ns=max(state.stamp_ns, objects.stamp_ns)))

    @staticmethod
    def _start_detail(policy_run: PolicyRun) -> str:
        plan = getattr(policy_run, "plan", None)
        if plan is not None:  # Algorithm 1: which demonstration, as before schema 1.2
            return (
                f"demonstration {plan.demo_id} (configuration distance {plan.distance_m:.3f} m over {', '.join(plan.object_names)}), "
                f"{len(plan.requests)} skills"
            )
        fsa = policy_run.fsa
        detail = f"{fsa.variant} automaton {fsa.fsa_id}: {len(fsa.nodes) - 2} nodes, {sum(e.count > 0 for e in fsa.edges)} transitions"
        if fsa.corrections:
            detail += f", {len(fsa.corrections)} corrections ({', '.join(f'{c.attach_node} -> {c.next_node}' for c in fsa.corrections)})"
        return detail

    def _step(self, now: Now, *, refusal: str = "") -> list[Output]:
        """Decide at the current node and send the chosen skill (or end the replay); ``refusal``
        (the executor's refusal of the last choice, which this decision replaces) prefixes the
        failure when no other exemplar can run."""
        run = self.run
        assert run is not None
        cfg = self.config
        if (now.stamp_ns - run.started_ns) * 1e-9 > cfg.max_replay_s:
            return self._end("failed", f"time limit: {cfg.max_replay_s:.0f} s of sim time without reaching the end", now.stamp_ns, node_id=run.node_id)
        if run.continuation is not None:
            return self._continue(now)
        request_id = f"{run.replay_id}-{run.steps}"
        try:
            choice = run.policy_run.decide(run.node_id, now, request_id=request_id, refused=run.refused)
        except PlannerError as exc:
            return self._end("failed", f"{refusal}no decision at node {run.node_id}: {exc}", now.stamp_ns, node_id=run.node_id)

        def decision(sent: bool) -> Output:
            msg = choice.message(fsa_id=run.fsa_id, method=run.method, replay_id=run.replay_id, step=run.steps, stamp_ns=now.stamp_ns, sent=sent)
            return (T.PLANNER_DECISION, msg)

        if choice.chosen == END:
            return [decision(False), *self._end("done", self._done_detail(run), now.stamp_ns)]
        if run.steps - run.refusals >= cfg.max_steps:  # the end may still be chosen at the limit; another skill may not
            why = f"step limit: {cfg.max_steps} skills run without reaching the end"
            return [decision(False), *self._end("failed", why, now.stamp_ns, node_id=run.node_id)]
        repeats = run.repeats + 1 if choice.chosen == run.node_id else 1
        if repeats > cfg.max_node_repeats:
            why = f"no progress: node {choice.chosen} chosen {repeats} times in a row (limit {cfg.max_node_repeats})"
            return [decision(False), *self._end("failed", why, now.stamp_ns, node_id=run.node_id)]
        assert choice.request is not None
        aimed = ""
        if cfg.held_aim.enabled:
            choice, aimed, run.continuation = self._aim(choice, now)
        out: list[Output] = [decision(True)]
        run.decided_from, run.decided_repeats, run.decided_now = run.node_id, run.repeats, now
        run.node_id, run.repeats, run.steps = choice.chosen, repeats, run.steps + 1
        run.history.append(choice.chosen)
        run.current, run.sent_ns = choice.request, now.stamp_ns
        detail = f"{refusal}{self._skill_detail(run, choice)}{aimed}"
        return out + [self._status("running", detail, stamp_ns=now.stamp_ns, node_id=choice.chosen), (T.SKILL_REQUEST, choice.request)]

    def _carry(self, request: m.SkillRequest) -> DemoGrip | None:
        """What the request's arm carries through its exemplar in the demonstration, and how it held it."""
        ex = request.exemplar
        if ex is None:
            return None
        demo = self.demos.get(ex.demo_id)
        segments = next(
            (d.segments for d in (self.segmentation.demos if self.segmentation else []) if d.demo_id == ex.demo_id and d.arm == ex.arm), None
        )  # fmt: skip
        if demo is None or segments is None or not 0 <= ex.segment_index < len(segments):
            return None
        segment = segments[ex.segment_index]
        exclude = () if request.frame is None else (request.frame,)
        return demo_grip(demo, request.arm, segment.start, segment.end, exclude=exclude, config=self.config.held_aim)

    def _aimed(
        self, request: m.SkillRequest, carry: DemoGrip, now: Now, *, earlier: Mapping[tuple[str, str], Grip] | None = None
    ) -> tuple[m.SkillRequest, str, Aim | None]:
        """The request aimed for the object its arm carries (docs/algorithms.md section 8.12) with
        the grips seen up to ``now``'s observation (``earlier`` ones where none was), a note for the
        status line, and the aim made."""
        assert self.grips is not None
        stamps = [s.stamp_ns for s in (now.state, now.objects) if s is not None]
        until_ns = min(stamps) if stamps else now.stamp_ns
        grips = {**(earlier or {}), **self.grips.grips(until_ns)}
        aimed, aim, why = aim_held(request, carry, grips, stamp_ns=until_ns, config=self.config.held_aim)
        if aim is None:
            log.info("request %s: no aim: %s", request.request_id, why)
            return request, f"; not aimed: {why}", None
        log.info("request %s: %s", request.request_id, aim.describe())
        return aimed, f"; {aim.describe()}", aim

    def _aim(self, choice: Choice, now: Now) -> tuple[Choice, str, m.SkillRequest | None]:
        """For a carry: the choice with its request (its first part, when it has a final approach)
        aimed, a note for the status line, and the approach to send once that part is done."""
        request = choice.request
        assert request is not None and self.run is not None
        self.run.continuation_grips = {}
        carry = self._carry(request)
        if carry is None:
            return choice, "", None
        parts = approach_split(request, config=self.config.held_aim)
        first, approach = parts if parts is not None else (request, None)
        aimed, note, aim = self._aimed(first, carry, now)
        if approach is not None:
            note += f"; its final approach follows as {approach.request_id}"
            if aim is not None:
                self.run.continuation_grips = {(request.arm, aim.name): aim.grip}
        return replace(choice, request=aimed), note, approach

    def _continue(self, now: Now) -> list[Output]:
        """Send a carry's final approach (its first part is done), aimed with the grip seen now."""
        run = self.run
        assert run is not None and run.continuation is not None
        request, run.continuation = run.continuation, None
        try:
            request = with_current_frame(request, now.objects, stamp_ns=now.stamp_ns)
        except PlannerError as exc:
            return self._end("failed", f"the final approach {request.request_id}: {exc}", now.stamp_ns, node_id=run.node_id)
        carry = self._carry(request)
        note = ""
        if carry is not None:
            request, note, _aim = self._aimed(request, carry, now, earlier=run.continuation_grips)
        run.current, run.sent_ns = request, now.stamp_ns
        detail = f"step {run.steps}: node {run.node_id}, the final approach ({request.request_id}){note}"
        return [self._status("running", detail, stamp_ns=now.stamp_ns, node_id=run.node_id), (T.SKILL_REQUEST, request)]

    @staticmethod
    def _skill_detail(run: _Run, choice: Choice) -> str:
        request = choice.request
        assert request is not None
        plan = getattr(run.policy_run, "plan", None)
        if plan is not None:  # Algorithm 1's wording, as before schema 1.2
            return f"skill {run.steps}/{len(plan.requests)}: {request.skill} (frame {request.frame}, request {request.request_id})"
        ex = request.exemplar
        return (
            f"step {run.steps}: node {choice.chosen} ({choice.skill}, exemplar {ex.demo_id} {ex.arm} segment {ex.segment_index}, "
            f"frame {request.frame}, request {request.request_id})"
        )

    @staticmethod
    def _done_detail(run: _Run) -> str:
        plan = getattr(run.policy_run, "plan", None)
        if plan is not None:
            return f"all {len(plan.requests)} skills of {plan.demo_id} done"
        refused = f"; {run.refusals} refused and replaced" if run.refusals else ""
        return f"end node reached after {run.steps - run.refusals} skills ({' -> '.join(run.history)}){refused}"

    def _on_executor(self, status: m.ExecutorStatus) -> list[Output]:
        run = self.run
        if run is None or run.current is None or status.request_id != run.current.request_id:
            return []
        skill = f"skill {run.current.skill} ({status.request_id})"
        if status.state == "done":
            run.current, run.refused = None, frozenset()
            return self._decide_at(status.stamp_ns)
        if status.state == "refused" and self.config.retry_refused and run.policy_run.offers_alternatives:
            return self._retry(status, f"{skill} refused: {status.detail}; ")
        if status.state in ("refused", "failed"):
            return self._end("failed", f"{skill} {status.state}: {status.detail}", status.stamp_ns)
        if status.state == "stopped":
            return self._end("stopped", f"{skill} stopped: {status.detail}", status.stamp_ns)
        return []

    def _retry(self, status: m.ExecutorStatus, refusal: str) -> list[Output]:
        """The executor refused the chosen exemplar (nothing was commanded): decide again from the
        same node with the same observation, restamped, that exemplar excluded."""
        run = self.run
        assert run is not None and run.current is not None and run.decided_now is not None
        run.refused = run.refused | {exemplar_key(run.current.exemplar)}
        run.refusals += 1
        run.node_id, run.repeats = run.decided_from, run.decided_repeats
        run.history.pop()
        run.current, run.continuation = None, None
        log.info("replay %s: %s", run.replay_id, refusal.rstrip("; "))
        then = run.decided_now
        return self._step(Now(state=then.state, objects=then.objects, stamp_ns=max(then.stamp_ns, status.stamp_ns)), refusal=refusal)

    def _on_presence(self, presence: m.Presence) -> list[Output]:
        """A replay cannot go on without the executor or the simulator: their loss fails it
        at once (rather than after ``skill_timeout_s``, or never: sim time stops with the simulator)."""
        if self.run is None or presence.alive or presence.service not in LOST_FAILS_REPLAY:
            return []
        return self._end("failed", f"the {presence.service} left the bus mid-replay ({presence.service}/{presence.instance} lost)", self.now_ns)

    def _check_timeout(self, stamp_ns: int) -> list[Output]:
        run = self.run
        if run is None:
            return []
        if run.waiting_since_ns is not None and (stamp_ns - run.waiting_since_ns) * 1e-9 > self.config.observation_timeout_s:
            why = f"no object poses stamped after {run.waiting_since_ns * 1e-9:.3f} s within {self.config.observation_timeout_s:.0f} s: is perception running?"
            return self._end("failed", why, stamp_ns, node_id=run.node_id)
        if run.current is None:
            return []
        if (stamp_ns - run.sent_ns) * 1e-9 > self.config.skill_timeout_s:
            return self._end("failed", f"no answer from the executor for {run.current.request_id} within {self.config.skill_timeout_s:.0f} s", stamp_ns)
        if (stamp_ns - run.started_ns) * 1e-9 > self.config.max_replay_s:
            return self._end("failed", f"time limit: {self.config.max_replay_s:.0f} s of sim time without reaching the end", stamp_ns, node_id=run.node_id)
        return []
