"""Sequencing policies, registered by name (paper 4.3.2, docs/algorithms.md section 8.6).

Pure logic, no I/O. A policy is learned once from the planner's data (the latest
segmentation and the demonstrations) and then runs replays: :meth:`Policy.begin` starts one
(its automaton, as a ``TaskFSA``), :meth:`PolicyRun.decide` makes each decision from the
current node and the current observation: which node next and, unless that is the end, the
skill request of the chosen exemplar. The planner core (:mod:`services.planner.replay`)
sends the request, waits for the executor and asks again; it also enforces the step, repeat
and time limits, so every policy gets them. When the executor refuses a request, the core asks
again with that exemplar in ``refused``; the FSA policies (:attr:`PolicyRun.offers_alternatives`)
then choose the next exemplar of the same node that entered it along the same edge. The
associative skill memory, a flat memory whose next-nearest exemplar may be any motion, and
Algorithm 1 fail on a refusal as the paper's baselines would.

- ``sequence``: Algorithm 1 (paper 3.2.4): the nearest demonstration's skills in a fixed order.
- ``asm``: the associative skill memory baseline (Pastor et al. 2012, as the paper ran it):
  every motion category is available at every step; the nearest neighbour over the first
  observations of all categories' exemplars picks the category and the exemplar at once.
  The end is a category of its own, whose examples are each demonstration's final observation.
- ``fsa-basic``: the FSA before node splitting; ``fsa-split``: after it. Transitions by the
  node's nearest-neighbour classifier (a single successor needs none), exemplars by nearest
  first observation.
- ``fsa-ic``: the FSA after node splitting with the interactive corrections in it (paper
  4.2.4, docs/algorithms.md section 8.8): every correction demonstration, segmented with the
  rest, is a sequence of the automaton like any demonstration; its branch leaves the node
  where the person took over, whose classifier learns when to take it; the segment its
  takeover cut short is never run as a skill (a node of only such segments is passed
  through: the decision goes on from it; so is a node none of whose other exemplars can run,
  to the node of the person's next segment). The other methods leave corrections out.
"""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from schemas import messages as m
from schemas.geometry import Pose
from services.planner.algorithm1 import (
    PlannedSegment,
    ReplayPlan,
    plan_replay,
    seen_object_poses,
    sequence_fsa,
    skill_request,
    with_current_frame,
)
from services.planner.config import ReplayConfig
from services.planner.errors import FsaError, ReplayError
from services.planner.fsa.classifier import NearestNeighbour, choose_exemplar
from services.planner.fsa.construction import END, START, Exemplar
from services.planner.fsa.learned import LearnedFsa, learn_fsa
from services.planner.fsa.observation import Observation, live_observation

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Now:
    """What the planner knows at a decision: the latest robot state and object poses, sim time."""

    state: m.RobotState | None
    objects: m.ObjectPoses | None
    stamp_ns: int


@dataclass(frozen=True)
class Choice:
    """One decision: from ``node_id`` to ``chosen`` (``end``: done), and the request to send."""

    node_id: str
    rule: str
    candidates: tuple[tuple[str, float | None], ...]
    chosen: str
    request: m.SkillRequest | None = None
    exemplar_distance: float | None = None
    exemplar_candidates: int = 0
    features: tuple[float, ...] = ()
    skill: str | None = None  #: the chosen node's skill name, for status lines
    passed: tuple[str, ...] = ()  #: nodes passed through on the way to ``chosen`` (where a correction's person took over)

    def message(self, *, fsa_id: str, method: m.SequencingMethod, replay_id: str, step: int, stamp_ns: int, sent: bool = True) -> m.PlannerDecision:
        """The decision as published; ``sent=False`` (a limit ended the replay) names no request."""
        return m.PlannerDecision(
            stamp_ns=stamp_ns, fsa_id=fsa_id, method=method, replay_id=replay_id, step=step, node_id=self.node_id,
            rule=self.rule,  # type: ignore[arg-type]
            candidates=[m.DecisionCandidate(node_id=n, distance=d) for n, d in self.candidates], chosen=self.chosen, passed=list(self.passed),
            exemplar=self.request.exemplar if self.request is not None else None, exemplar_distance=self.exemplar_distance,
            exemplar_candidates=self.exemplar_candidates, request_id=self.request.request_id if sent and self.request is not None else None,
            features=list(self.features),
        )  # fmt: skip


@dataclass(frozen=True)
class LearningData:
    """The planner's data for learning: the latest segmentation and the demonstrations by id (arrival order)."""

    segmentation: m.Segmentation | None
    demos: Mapping[str, m.Demonstration]


#: an exemplar as a skill request names it: (demo_id, arm, segment_index)
ExemplarKey = tuple[str, str, int]


def exemplar_key(exemplar: Exemplar | m.ExemplarRef) -> ExemplarKey:
    """An automaton's exemplar, or the one a skill request names (``request.exemplar``), as :data:`ExemplarKey`."""
    return (exemplar.demo_id, exemplar.arm, exemplar.segment_index)


class PolicyRun(ABC):
    """One replay of a policy."""

    fsa: m.TaskFSA
    #: whether :meth:`decide` honours ``refused``: a policy that chooses among exemplars can
    #: offer another one when the executor refuses the one it chose (the planner core's rule)
    offers_alternatives: ClassVar[bool] = False

    @abstractmethod
    def decide(self, node: str, now: Now, *, request_id: str, refused: frozenset[ExemplarKey] = frozenset()) -> Choice:
        """The decision at ``node`` (``start`` first) given ``now``, never choosing an exemplar in
        ``refused`` (those the executor refused at this decision); :class:`ReplayError` when
        none can be made."""


class Policy(ABC):
    """A sequencing method learned from the data (see the module docstring)."""

    method: ClassVar[m.SequencingMethod]
    #: whether correction demonstrations are part of what it learns from
    uses_corrections: ClassVar[bool] = False
    #: whether each decision waits for an observation made at or after its moment (the planner
    #: core's rule, so that the decision does not depend on how the streams interleaved)
    waits_for_observation: ClassVar[bool] = True

    @classmethod
    @abstractmethod
    def learn(cls, data: LearningData, config: ReplayConfig) -> Policy:
        """The policy learned from ``data``; :class:`ReplayError` when it cannot be."""

    @abstractmethod
    def begin(self, now: Now, *, replay_id: str) -> PolicyRun:
        """Start a replay (``replay_id`` prefixes its request ids); :class:`ReplayError` when it cannot start."""


POLICIES: dict[str, type[Policy]] = {}


def register(cls: type[Policy]) -> type[Policy]:
    """Class decorator: ``POLICIES[cls.method] = cls``."""
    POLICIES[cls.method] = cls
    return cls


# --------------------------------------------------------------------------- sequence


class _SequenceRun(PolicyRun):
    def __init__(self, plan: ReplayPlan, *, replay_id: str, stamp_ns: int) -> None:
        self.plan = plan
        self.fsa = sequence_fsa(plan, fsa_id=f"{replay_id}:{plan.demo_id}", stamp_ns=stamp_ns)
        self.order = [START, *(f"s{k}" for k in range(len(plan.requests))), END]

    def decide(self, node: str, now: Now, *, request_id: str, refused: frozenset[ExemplarKey] = frozenset()) -> Choice:
        k = self.order.index(node)
        chosen = self.order[k + 1]
        if chosen == END:
            return Choice(node_id=node, rule="fixed-order", candidates=((END, None),), chosen=END)
        request = with_current_frame(self.plan.requests[k], now.objects, stamp_ns=now.stamp_ns).model_copy(update={"request_id": request_id})
        return Choice(node_id=node, rule="fixed-order", candidates=((chosen, None),), chosen=chosen, request=request, exemplar_candidates=1, skill=request.skill)


@register
class SequencePolicy(Policy):
    """Algorithm 1: the demonstration nearest in object configuration, its skills in order."""

    method = "sequence"
    #: Algorithm 1 reads no robot state, and its object poses are the latest ones, as before schema 1.2
    waits_for_observation = False

    def __init__(self, data: LearningData, config: ReplayConfig) -> None:
        self.data, self.config = data, config

    @classmethod
    def learn(cls, data: LearningData, config: ReplayConfig) -> Policy:
        return cls(data, config)

    def begin(self, now: Now, *, replay_id: str) -> PolicyRun:
        plan = plan_replay(
            list(self.data.demos.values()), self.data.segmentation, now.objects, config=self.config, request_prefix=replay_id,
            stamp_ns=now.stamp_ns,
        )  # fmt: skip
        if not plan.requests:
            raise ReplayError(f"demonstration {plan.demo_id} has no skills")
        return _SequenceRun(plan, replay_id=replay_id, stamp_ns=now.stamp_ns)


# --------------------------------------------------------------------------- learned FSA


def _learn(data: LearningData, config: ReplayConfig, *, split: bool, uses_corrections: bool) -> LearnedFsa:
    if data.segmentation is None:
        raise ReplayError("no segmentation yet: segment the demonstrations first")
    corrections = [] if uses_corrections else [d.demo_id for d in data.demos.values() if d.is_correction]
    try:
        return learn_fsa(
            data.segmentation, data.demos, split=split, alpha=config.fsa.alpha, features=config.fsa.features,
            min_segment_samples=config.min_segment_samples, exclude=corrections, require_framed=config.fsa.require_framed,
            max_partitions=config.fsa.max_partitions,
        )  # fmt: skip
    except FsaError as exc:
        raise ReplayError(str(exc)) from None


class _Executable:
    """Which exemplars can run now, and their skill requests (shared by the FSA and ASM runs)."""

    def __init__(self, learned: LearnedFsa, data: LearningData, now: Now, *, refused: frozenset[ExemplarKey] = frozenset()) -> None:
        assert data.segmentation is not None
        self.learned, self.data, self.refused = learned, data, refused
        self.seen_now: dict[str, Pose] = seen_object_poses(now.objects)
        self.starts = data.segmentation.object_poses_at_start
        self.cut = learned.cut_exemplars

    def _starts(self, demo: m.Demonstration) -> dict[str, Pose]:
        # schema 1.0 segmentations did not carry them: they are the demonstration's first-seen poses
        return self.starts.get(demo.demo_id) or demo.first_seen_object_poses()

    def reason(self, k: int) -> str:
        """'' when exemplar ``k`` can run now, else why not."""
        e = self.learned.graph.exemplars[k]
        if exemplar_key(e) in self.refused:
            return "refused by the executor"
        if k in self.cut:
            return "cut short by a correction's takeover"
        demo = self.data.demos.get(e.demo_id)
        if demo is None:
            return "demonstration not received"
        if e.end > len(demo.times_ns):
            return "segment beyond its demonstration"
        if e.frame is None:
            return "no frame"
        if e.frame == m.TORSO_FRAME:
            return ""
        if e.frame not in self._starts(demo):
            return f"frame object {e.frame!r} never seen in its demonstration"
        if e.frame not in self.seen_now:
            return f"frame object {e.frame!r} never seen by perception"
        return ""

    def request(self, k: int, *, request_id: str, stamp_ns: int) -> m.SkillRequest:
        e: Exemplar = self.learned.graph.exemplars[k]
        demo = self.data.demos[e.demo_id]
        segment = m.Segment(start=e.start, end=e.end, label=e.label, skill=e.skill, frame=e.frame)
        return skill_request(
            demo, PlannedSegment(arm=e.arm, index=e.segment_index, segment=segment), starts=self._starts(demo),
            seen_now=self.seen_now, request_id=request_id, stamp_ns=stamp_ns,
        )  # fmt: skip


def _observation(now: Now) -> Observation:
    if now.state is None:
        raise ReplayError("no robot state yet: the observation needs both tool poses")
    return live_observation(now.state, now.objects)


def _features(learned: LearnedFsa, observation: Observation, *, frame: tuple[str, str] | None = None) -> np.ndarray:
    """The observation's features, in the torso frame or the classifier's (arm, frame object)."""
    assert learned.space is not None
    try:
        return learned.space.features(observation) if frame is None else learned.space.features(observation, frame=frame[1], arm=frame[0])
    except FsaError as exc:
        raise ReplayError(str(exc)) from None


class _FsaRun(PolicyRun):
    offers_alternatives = True

    def __init__(self, learned: LearnedFsa, data: LearningData, fsa: m.TaskFSA, *, tie: float) -> None:
        self.learned, self.data, self.fsa, self.tie = learned, data, fsa, tie
        #: exemplar -> the exemplar after it in its demonstration
        self._after = {seq[j]: seq[j + 1] for seq in learned.graph.sequences for j in range(len(seq) - 1)}

    def _successor(self, node: str, observation: Observation, x: np.ndarray) -> tuple[str, str, tuple[tuple[str, float | None], ...]]:
        """(the successor of ``node`` to take, the rule, the candidates with their distances)."""
        graph, learned = self.learned.graph, self.learned
        children = graph.children(node)
        if not children:
            raise ReplayError(f"node {node} has no successor")
        if len(children) == 1:
            return children[0], "single-successor", ((children[0], None),)
        assert learned.classifiers is not None and learned.observations is not None
        frame = learned.observations.frames.get(node)  # (arm, object) of the classifier's frame (none: the torso)
        chosen, per = learned.classifiers[node].classify(x if frame is None else _features(learned, observation, frame=frame))
        return chosen, "nearest-neighbour", tuple((c.label, c.distance) for c in per)

    def _persons_next(self, cut_node: str, node: str) -> int | None:
        """The exemplar after a cut-short segment of ``cut_node`` in its correction, when it is one of ``node``'s."""
        graph, cut, after = self.learned.graph, self.learned.cut_exemplars, self._after
        for c in graph.members.get(cut_node, ()):
            if c in cut and c in after and graph.node_of[after[c]] == node:
                return after[c]
        return None

    def _only_cut(self, node: str) -> bool:
        """Whether every exemplar of ``node`` is a segment a correction's takeover cut short."""
        members = self.learned.graph.members.get(node, ())
        return bool(members) and all(k in self.learned.cut_exemplars for k in members)

    def decide(self, node: str, now: Now, *, request_id: str, refused: frozenset[ExemplarKey] = frozenset()) -> Choice:
        graph, learned = self.learned.graph, self.learned
        observation = _observation(now)
        x = _features(learned, observation)
        chosen, rule, candidates = self._successor(node, observation, x)
        # A node made only of segments a takeover cut short is where a correction's person took
        # over; the replay goes on from it as the person did (docs/algorithms.md section 8.8)
        passed: list[str] = []
        while chosen != END and self._only_cut(chosen):
            if chosen in passed:
                raise ReplayError(f"no decision at node {node}: the cut-short nodes {' -> '.join(passed)} lead back to {chosen}")
            passed.append(chosen)
            chosen, rule, candidates = self._successor(chosen, observation, x)
        features = tuple(float(v) for v in x)
        if chosen == END:
            return Choice(node_id=node, rule=rule, candidates=candidates, chosen=END, features=features, passed=tuple(passed))
        executable = _Executable(learned, self.data, now, refused=refused)
        assert learned.observations is not None
        while True:
            # past a node where a correction's person took over, their own next segment comes first
            person = self._persons_next(passed[-1], chosen) if passed else None
            runnable = executable.reason
            if person is not None and not executable.reason(person):
                runnable = lambda k, p=person: "" if k == p else "not the person's next segment"  # noqa: E731
            try:
                k, dist, n_runnable = choose_exemplar(
                    graph, chosen, x, learned.observations.first, runnable=runnable, entered_from=passed[-1] if passed else node,
                    edge_only=bool(refused), tie=self.tie,
                )  # fmt: skip
                break
            except FsaError as exc:
                # none of the node's exemplars can run, and a correction's person took over in it:
                # go on as that person did, from the node of their next segment (docs/algorithms.md 8.8)
                onward = [graph.next(c) for c in graph.members[chosen] if c in learned.cut_exemplars]
                onward = [n for n in onward if n != END and n != chosen and n not in passed]
                if not onward:
                    raise ReplayError(str(exc)) from None
                passed.append(chosen)
                chosen = onward[0]
        request = executable.request(k, request_id=request_id, stamp_ns=now.stamp_ns)
        return Choice(
            node_id=node, rule=rule, candidates=candidates, chosen=chosen, request=request, exemplar_distance=dist,
            exemplar_candidates=n_runnable, features=features, skill=f"{graph.exemplars[k].category}", passed=tuple(passed),
        )  # fmt: skip


class FsaPolicy(Policy):
    """The learned FSA (paper 4.2); ``split`` chooses before or after node splitting."""

    split: ClassVar[bool]

    def __init__(self, learned: LearnedFsa, data: LearningData, *, exemplar_tie: float = 0.0) -> None:
        self.learned, self.data, self.exemplar_tie = learned, data, exemplar_tie
        self.fsa_id = f"{self.method}:{learned.segmentation_id}"

    @classmethod
    def learn(cls, data: LearningData, config: ReplayConfig) -> Policy:
        learned = _learn(data, config, split=cls.split, uses_corrections=cls.uses_corrections)
        for demo_id, why in learned.left_out.items():
            log.info("%s: demonstration %s left out: %s", cls.method, demo_id, why)
        for s in learned.splits:
            log.info("%s split: %s", cls.method, s.describe())
        for a in learned.corrections:
            log.info("%s correction: %s", cls.method, a.describe(learned.graph))
        return cls(learned, data, exemplar_tie=config.fsa.exemplar_tie)

    def begin(self, now: Now, *, replay_id: str) -> PolicyRun:
        fsa = self.learned.to_message(variant=self.method, fsa_id=self.fsa_id, stamp_ns=now.stamp_ns)
        return _FsaRun(self.learned, self.data, fsa, tie=self.exemplar_tie)


@register
class FsaBasicPolicy(FsaPolicy):
    method = "fsa-basic"
    split = False


@register
class FsaSplitPolicy(FsaPolicy):
    method = "fsa-split"
    split = True


@register
class FsaIcPolicy(FsaPolicy):
    """The FSA after node splitting, learned from the demonstrations and the corrections."""

    method = "fsa-ic"
    split = True
    uses_corrections = True


# --------------------------------------------------------------------------- associative skill memory


class _AsmRun(PolicyRun):
    def __init__(self, policy: AsmPolicy, fsa: m.TaskFSA) -> None:
        self.policy, self.fsa = policy, fsa

    def decide(self, node: str, now: Now, *, request_id: str, refused: frozenset[ExemplarKey] = frozenset()) -> Choice:
        p = self.policy
        x = _features(p.learned, _observation(now))
        executable = _Executable(p.learned, p.data, now, refused=refused)
        per: dict[str, float] = {}
        chosen: tuple[str, int | None, float] | None = None
        for dist, i in p.memory.ranked(x):
            label, k = p.memory.labels[i], p.exemplar_of[i]
            per.setdefault(label, dist)
            if chosen is None and (k is None or not executable.reason(k)):
                chosen = (label, k, dist)
        if chosen is None:
            raise ReplayError("no exemplar of any category can run now")
        label, k, dist = chosen
        order = dict.fromkeys(p.memory.labels)
        candidates = tuple((n, per[n]) for n in order)
        features = tuple(float(v) for v in x)
        if k is None:
            return Choice(node_id=node, rule="nearest-neighbour", candidates=candidates, chosen=END, features=features)
        request = executable.request(k, request_id=request_id, stamp_ns=now.stamp_ns)
        return Choice(
            node_id=node, rule="nearest-neighbour", candidates=candidates, chosen=label, request=request, exemplar_distance=dist,
            exemplar_candidates=sum(not executable.reason(j) for j in p.learned.graph.members[label]), features=features,
            skill=p.learned.graph.exemplars[k].category,
        )  # fmt: skip


@register
class AsmPolicy(Policy):
    """The associative skill memory (see the module docstring)."""

    method = "asm"

    def __init__(self, learned: LearnedFsa, data: LearningData) -> None:
        self.learned, self.data = learned, data
        self.fsa_id = f"asm:{learned.segmentation_id}"
        graph, obs = learned.graph, learned.observations
        assert obs is not None
        points = [obs.first[k] for k in range(len(graph.exemplars))] + [obs.final[seq[-1]] for seq in graph.sequences]
        labels = list(graph.node_of) + [END] * len(graph.sequences)
        #: training row -> exemplar index (None: a demonstration's end)
        self.exemplar_of: list[int | None] = list(range(len(graph.exemplars))) + [None] * len(graph.sequences)
        self.memory = NearestNeighbour(np.stack(points), labels)

    @classmethod
    def learn(cls, data: LearningData, config: ReplayConfig) -> Policy:
        return cls(_learn(data, config, split=False, uses_corrections=cls.uses_corrections), data)

    def begin(self, now: Now, *, replay_id: str) -> PolicyRun:
        fsa = self.learned.to_message(variant="asm", fsa_id=self.fsa_id, stamp_ns=now.stamp_ns, all_transitions=True)
        return _AsmRun(self, fsa)
