"""Interactive corrections folded into the automaton (``fsa-ic``, paper 4.2.4, docs/algorithms.md
section 8.8), through ``PlannerCore.handle()`` with hand-built demonstrations and segmentations.

The scene: the left tool reaches the leg (label 0), closes on it (1), lifts it (2) and sets it
down (3). Two demonstrations do just that. One correction is a replay in which the grasp
missed (the gripper closed on nothing) and the robot lifted an empty gripper until the person
stopped it three samples into the lift, then re-grasped and went on as usual. A small world
model plays the executor: a grasp closing from open holds the leg unless it is told to miss.
"""

from __future__ import annotations

import numpy as np
import pytest

from schemas import messages as m
from schemas import topics as T
from services.planner.fsa.corrections import attachments, takeover_sample
from services.planner.fsa.export import to_dot
from services.planner.fsa.learned import learn_fsa
from services.planner.replay import PlannerCore
from tests.planner.fsa_scenes import BLOCK, HOME, FakeExecutor, objects, segmentation, state
from tests.planner.fsa_scenes import core as make_core
from tools.experiments.watched_replay import decision_path

Q = [0.0, 0.0, 0.0, 1.0]
OPEN, HELD, EMPTY = 0.08, 0.04, 0.0  #: gripper openings (m): open, closed on the leg, closed on nothing


def pose(x: float, z: float, gripper: float) -> list[float]:
    return [x, 0.2, z, *Q, gripper]


def reach(dx=0.0):
    return pose(0.6 + dx, 0.0, OPEN)


def grasped(dx=0.0):
    return pose(0.6 + dx, 0.0, HELD)


def lifted(dx=0.0):
    return pose(0.6 + dx, 0.15, HELD)


def placed(dx=0.0):
    return pose(0.7 + dx, 0.15, OPEN)


MISSED = pose(0.6, 0.0, EMPTY)
CUT = pose(0.6, 0.08, EMPTY)  #: where the person stopped the empty lift


def chain(demo_id: str, steps: list[tuple[list[float], int]], *, takeover: int | None = None, node: str | None = None):
    """A demonstration from HOME through each (waypoint, samples) in turn, each segment's first
    sample the previous waypoint and its last this one; with ``takeover`` a correction whose
    person took over at that sample. Returns (demo, bounds)."""
    rows, bounds, a = [], [], HOME
    for b, n in steps:
        bounds.append((len(rows), len(rows) + n))
        rows += [list(np.asarray(a) + j / (n - 1) * (np.asarray(b) - np.asarray(a))) for j in range(n)]
        a = b
    t = len(rows)
    times = [k * 100_000_000 for k in range(t)]
    demo = m.Demonstration(
        stamp_ns=0, demo_id=demo_id, start_ns=0, end_ns=times[-1], times_ns=times, left=rows, right=[HOME] * t,
        active_arm=["left"] * t, object_poses={"block": [BLOCK] * t}, is_correction=takeover is not None,
        correction_start_ns=times[takeover] if takeover is not None else None, correction_node=node,
    )  # fmt: skip
    return demo, bounds


def scene(with_correction: bool = True) -> dict:
    rows = {}
    for demo_id, dx in (("d1", 0.0), ("d2", 0.02)):
        demo, bounds = chain(demo_id, [(reach(dx), 5), (grasped(dx), 5), (lifted(dx), 5), (placed(dx), 5)])
        rows[demo_id] = (demo, bounds, [0, 1, 2, 3])
    if with_correction:
        # the replay: reach, a missed grasp, three samples of an empty lift; then the person
        steps = [(reach(), 5), (MISSED, 5), (CUT, 3), (reach(), 5), (grasped(), 5), (lifted(), 5), (placed(), 5)]
        demo, bounds = chain("c1", steps, takeover=13, node="left-2")
        rows["c1"] = (demo, bounds, [0, 1, 2, 0, 1, 2, 3])
    return rows


class GraspWorld(FakeExecutor):
    """The executor and the leg: every request is done a second later with the tool at the
    exemplar's last pose; a gripper closing from open grasps the leg (holds it at 4 cm) unless
    ``misses`` grasps are still to miss (it closes on nothing); opening lets go, and letting go
    of a held leg after a lift delivers it."""

    def __init__(self, misses: int = 0) -> None:
        super().__init__()
        self.misses, self.gripper, self.holding, self.lifted, self.delivered = misses, OPEN, False, False, False

    def _act(self, target: list[float]) -> list[float]:
        commanded = target[7]
        if commanded >= 0.06:
            self.delivered |= self.holding and self.lifted
            self.holding, self.gripper = False, commanded
        elif self.gripper >= 0.06:  # closing from open: a grasp
            self.holding = self.misses == 0
            self.misses = max(0, self.misses - 1)
            self.gripper = HELD if self.holding else EMPTY
        self.lifted = self.holding and target[2] > 0.1
        return [*target[:7], self.gripper]

    def tool_after(self, request: m.SkillRequest, left: list[float]) -> list[float]:
        return self._act(request.trajectory[-1])

    def run(self, planner: PlannerCore, method: str) -> list:  # type: ignore[override]
        return super().run(planner, m.TeleopEvent(stamp_ns=10, kind="replay_task", method=method), HOME)


def _of(outputs, model):
    return [msg for _t, msg in outputs if isinstance(msg, model)]


def test_fsa_ic_is_registered_and_its_automaton_has_the_corrections_branch():
    core = make_core(scene())
    outputs = GraspWorld().run(core, "fsa-ic")
    fsa = _of(outputs, m.TaskFSA)[0]
    assert fsa.variant == "fsa-ic" and fsa.demonstrations == ["d1", "d2", "c1"]
    edges = {(e.source, e.target): (e.count, e.corrections) for e in fsa.edges}
    assert edges[("left-2", "left-0")] == (1, 1), "the branch from the node where the person took over"
    assert edges[("start", "left-0")] == (3, 1) and edges[("left-2", "left-3")] == (3, 1)
    assert fsa.corrections == [
        m.FsaCorrection(
            demo_id="c1", takeover_sample=13, attach_node="left-2", next_node="left-0", robot_nodes=["left-0", "left-1", "left-2"],
            cut_exemplar=m.ExemplarRef(demo_id="c1", arm="left", segment_index=2), replay_node="left-2",
        )
    ]  # fmt: skip
    assert fsa.details["left-2"].classifier_examples == 4, "the cut segment's final observation trains the branch"
    running = _of(outputs, m.PlannerStatus)[0]
    assert "1 corrections (left-2 -> left-0)" in running.detail
    dot = to_dot(fsa)
    assert '"left-2" -> "left-0" [label="1 (correction)", color="#d62728"' in dot
    assert '"start" -> "left-0" [label="3 (1 by corrections)"]' in dot and "corrected here: c1" in dot


def test_the_other_methods_leave_the_correction_out():
    core = make_core(scene())
    for method in ("fsa-basic", "fsa-split", "asm"):
        fsa = _of(GraspWorld().run(core, method), m.TaskFSA)[0]
        assert "c1" not in fsa.demonstrations and fsa.corrections == [], method
        assert all(e.corrections == 0 for e in fsa.edges)
        if method != "asm":
            assert ("left-2", "left-0") not in {(e.source, e.target) for e in fsa.edges}


def _path(outputs) -> list[str]:
    return [d.chosen for d in _of(outputs, m.PlannerDecision)]


def test_after_a_missed_grasp_fsa_ic_takes_the_corrections_branch_and_fsa_split_does_not():
    core = make_core(scene())
    world = GraspWorld(misses=1)
    outputs = world.run(core, "fsa-ic")
    assert _path(outputs) == ["left-0", "left-1", "left-2", "left-0", "left-1", "left-2", "left-3", "end"]
    assert world.delivered and _of(outputs, m.PlannerStatus)[-1].state == "done"
    decisions = _of(outputs, m.PlannerDecision)
    branch = decisions[3]
    assert (branch.node_id, branch.rule, branch.chosen) == ("left-2", "nearest-neighbour", "left-0")
    assert min(branch.candidates, key=lambda c: c.distance).node_id == "left-0"
    # the re-grasp runs the person's reach (it starts where the empty lift was stopped)
    assert (decisions[3].exemplar.demo_id, decisions[3].exemplar.segment_index) == ("c1", 3)
    # the segment the takeover cut short is never run, and not counted as a candidate
    assert all((r.exemplar.demo_id, r.exemplar.segment_index) != ("c1", 2) for r in world.requests)
    assert [d.exemplar_candidates for d in decisions if d.chosen == "left-2"] == [3, 3]

    world = GraspWorld(misses=1)
    outputs = world.run(make_core(scene()), "fsa-split")
    assert _path(outputs) == ["left-0", "left-1", "left-2", "left-3", "end"]
    assert not world.delivered, "without the correction the robot carries on with an empty gripper"


def test_the_correction_does_not_disturb_a_nominal_run():
    world = GraspWorld()
    outputs = world.run(make_core(scene()), "fsa-ic")
    assert _path(outputs) == ["left-0", "left-1", "left-2", "left-3", "end"] and world.delivered


def test_without_corrections_fsa_ic_is_fsa_split():
    core = make_core(scene(with_correction=False))
    ic, split = (_of(GraspWorld().run(core, method), m.TaskFSA)[0] for method in ("fsa-ic", "fsa-split"))
    assert ic.corrections == [] and ic.variant == "fsa-ic"
    assert [(e.source, e.target, e.count) for e in ic.edges] == [(e.source, e.target, e.count) for e in split.edges]
    assert [n.node_id for n in ic.nodes] == [n.node_id for n in split.nodes]


@pytest.mark.parametrize(
    ("labels", "bounds", "takeover", "expected"),
    [
        # the segmenter merged the stopped lift with the person's reach: that segment is cut, the branch leaves it
        ([0, 1, 2, 1, 2, 3], [(0, 5), (5, 10), (10, 18), (18, 23), (23, 28), (28, 33)], 13, ("left-2", "left-1", 2, ["left-0", "left-1", "left-2"])),
        # a segment ends exactly at the takeover: the movement the stop cut short
        ([0, 1, 2, 0, 1, 2, 3], [(0, 5), (5, 10), (10, 13), (13, 18), (18, 23), (23, 28), (28, 33)], 13, ("left-2", "left-0", 2, ["left-0", "left-1", "left-2"])),
        # short segments were dropped around the takeover: nothing reaches it, nothing is cut
        ([0, 1, 0, 1, 2, 3], [(0, 5), (5, 10), (14, 18), (18, 23), (23, 28), (28, 33)], 13, ("left-1", "left-0", None, ["left-0", "left-1"])),
        # the person took over before the robot's first segment began: the branch leaves start
        ([0, 1, 2, 3], [(0, 5), (5, 10), (10, 15), (15, 20)], 0, ("start", "left-0", None, [])),
    ],
)
def test_where_a_correction_attaches_follows_its_segments(labels, bounds, takeover, expected):
    d1, b1 = chain("d1", [(reach(), 5), (grasped(), 5), (lifted(), 5), (placed(), 5)])
    rows = {"d1": (d1, b1, [0, 1, 2, 3])}
    steps = [(reach(), 5), (MISSED, 5), (CUT, 3), (reach(), 5), (grasped(), 5), (lifted(), 5), (placed(), 5)]
    c1, _ = chain("c1", steps, takeover=takeover)
    rows["c1"] = (c1, bounds, labels)
    seg = segmentation(rows)
    learned = learn_fsa(seg, {"d1": d1, "c1": c1}, split=True)
    (a,) = learned.corrections
    assert takeover_sample(c1) == takeover and a.takeover_sample == takeover
    attach, nxt, cut, robot = expected
    assert (a.attach_node, a.next_node, list(a.robot_nodes)) == (attach, nxt, robot)
    cut_index = None if a.cut_exemplar is None else learned.graph.exemplars[a.cut_exemplar].segment_index
    assert cut_index == cut
    assert learned.cut_exemplars == (frozenset() if cut is None else frozenset({a.cut_exemplar}))


def test_a_correction_without_a_takeover_stamp_is_the_persons_from_its_start():
    d1, b1 = chain("d1", [(reach(), 5), (grasped(), 5)])
    c1, b2 = chain("c1", [(reach(), 5), (grasped(), 5)], takeover=0)
    c1 = c1.model_copy(update={"correction_start_ns": None})
    attached = attachments(learn_fsa(segmentation({"d1": (d1, b1, [0, 1]), "c1": (c1, b2, [0, 1])}), {"d1": d1, "c1": c1}, split=True).graph,
                           {"d1": d1, "c1": c1})  # fmt: skip
    assert [(a.takeover_sample, a.attach_node, a.cut_exemplar, a.replay_node) for a in attached] == [(0, "start", None, None)]


FAR_BLOCK = [0.7, 0.0, -0.2, 0.0, 0.0, 0.0, 1.0]  #: a block 10 cm beyond the demonstrations' (the correction's and the trial's)


def far_scene() -> dict:
    """The demonstrations of :func:`scene`, and a correction whose robot reached as they did,
    then stood (the grasp it could not run); the person took over two samples later and reached
    10 cm further on, all in one segment the segmenter gave a label of its own (4), then grasped,
    lifted and placed there. The node of label 4 holds only the segment the takeover cut."""
    rows = scene(with_correction=False)
    steps = [(reach(), 5), (reach(0.1), 5), (grasped(0.1), 5), (lifted(0.1), 5), (placed(0.1), 5)]
    demo, bounds = chain("c1", steps, takeover=7, node="left-1")
    demo = demo.model_copy(update={"object_poses": {"block": [FAR_BLOCK] * len(demo.times_ns)}})
    rows["c1"] = (demo, bounds, [0, 4, 1, 2, 3])
    return rows


def test_a_node_of_only_cut_segments_is_passed_through_to_the_persons_next_segment():
    world = GraspWorld()
    world.block = FAR_BLOCK
    outputs = world.run(make_core(far_scene()), "fsa-ic")
    fsa = _of(outputs, m.TaskFSA)[0]
    (correction,) = fsa.corrections
    assert correction.attach_node == "left-4" and correction.cut_exemplar == m.ExemplarRef(demo_id="c1", arm="left", segment_index=1)
    assert [n.node_id for n in fsa.nodes if n.exemplars == [correction.cut_exemplar]] == ["left-4"]
    decisions = _of(outputs, m.PlannerDecision)
    branch = decisions[1]
    assert (branch.node_id, branch.passed, branch.rule) == ("left-0", ["left-4"], "single-successor")
    assert branch.chosen == correction.next_node
    # the person's grasp, lift and place run; the cut segment never does
    assert [(r.exemplar.demo_id, r.exemplar.segment_index) for r in world.requests] == [("c1", 0), ("c1", 2), ("c1", 3), ("c1", 4)]
    assert world.delivered and _of(outputs, m.PlannerStatus)[-1].state == "done"
    assert decision_path(decisions)[:3] == ["left-0", "left-4", correction.next_node]


def test_the_same_world_without_the_correction_runs_the_demonstrations_nodes():
    world = GraspWorld()
    world.block = FAR_BLOCK
    outputs = world.run(make_core(far_scene()), "fsa-split")
    assert all(not d.passed for d in _of(outputs, m.PlannerDecision))
    assert "left-4" not in _path(outputs)


class FarWorld(GraspWorld):
    """The far block: the executor refuses the demonstrations' reaches (their goal is out of the
    arm's reach), as it refused the correction's robot, and runs everything else."""

    def run(self, planner: PlannerCore, method: str) -> list:  # type: ignore[override]
        stamp_ns, left = 10, HOME
        pending = planner.handle(m.TeleopEvent(stamp_ns=stamp_ns, kind="replay_task", method=method))
        pending += planner.handle(state(stamp_ns, left)) + planner.handle(objects(stamp_ns, self.block))
        seen = []
        while pending:
            topic, msg = pending.pop(0)
            seen.append((topic, msg))
            if topic is not T.SKILL_REQUEST:
                continue
            self.requests.append(msg)
            stamp_ns += 1_000_000_000
            if msg.exemplar.demo_id in ("d1", "d2") and msg.exemplar.segment_index == 0:
                pending += planner.handle(m.ExecutorStatus(stamp_ns=stamp_ns, state="refused", request_id=msg.request_id, arm="left",
                                                           detail="goal unreachable"))  # fmt: skip
                continue
            left = self.tool_after(msg, left)
            pending += planner.handle(state(stamp_ns, left))
            pending += planner.handle(m.ExecutorStatus(stamp_ns=stamp_ns, state="done", request_id=msg.request_id, arm="left"))
            pending += planner.handle(objects(stamp_ns, self.block))
        return seen


def test_a_node_whose_other_exemplars_cannot_run_goes_on_where_the_corrections_person_did():
    """The correction's person took over two samples into the robot's first reach (one segment,
    label 0, with the demonstrations' reaches): the node holds the demonstrations' reaches, which
    the executor refuses for the far block, and the cut segment, which never runs. The replay
    goes on from the node of the person's next segment instead of giving up."""
    rows = scene(with_correction=False)
    steps = [(reach(0.1), 5), (grasped(0.1), 5), (lifted(0.1), 5), (placed(0.1), 5)]
    demo, bounds = chain("c1", steps, takeover=2, node="left-0")
    demo = demo.model_copy(update={"object_poses": {"block": [FAR_BLOCK] * len(demo.times_ns)}})
    rows["c1"] = (demo, bounds, [0, 1, 2, 3])
    world = FarWorld()
    world.block = FAR_BLOCK
    outputs = world.run(make_core(rows), "fsa-ic")
    (correction,) = _of(outputs, m.TaskFSA)[0].corrections
    assert correction.cut_exemplar == m.ExemplarRef(demo_id="c1", arm="left", segment_index=0)
    refused = [r for r in world.requests if r.exemplar.demo_id in ("d1", "d2")]
    assert sorted((r.exemplar.demo_id, r.exemplar.segment_index) for r in refused) == [("d1", 0), ("d2", 0)]
    ran = [(r.exemplar.demo_id, r.exemplar.segment_index) for r in world.requests if r not in refused]
    assert ran == [("c1", 1), ("c1", 2), ("c1", 3)], "the person's grasp, lift and place; never the cut reach"
    last = [d for d in _of(outputs, m.PlannerDecision) if d.node_id == "start"][-1]
    assert last.passed == [correction.attach_node] and last.chosen == correction.next_node
    assert world.delivered and _of(outputs, m.PlannerStatus)[-1].state == "done"
