"""The planner core running learned automata through ``handle()``, with a fake executor: every
decision published and reproducible from its own features, a chain run to the end, a loop the
automaton allows run until the step limit, a policy repeating one node stopped, a stop
remembered where it came (the seam for corrections)."""

from __future__ import annotations

import numpy as np
import pytest

from schemas import messages as m
from services.planner.fsa.observation import FeatureSpace, live_observation
from services.planner.policies import POLICIES
from services.planner.replay import PlannerCore
from tests.planner.fsa_scenes import BLOCK, HOME, FakeExecutor, observe
from tests.planner.fsa_scenes import at as _at
from tests.planner.fsa_scenes import core as _core
from tests.planner.fsa_scenes import demo as _demo
from tests.planner.fsa_scenes import objects as _objects
from tests.planner.fsa_scenes import state as _state


def _of(outputs, model):
    return [msg for _t, msg in outputs if isinstance(msg, model)]


def _check_decisions_reproduce(decisions: list[m.PlannerDecision], fsa: m.TaskFSA, core: PlannerCore) -> None:
    """Every nearest-neighbour decision chose its nearest candidate."""
    for d in decisions:
        assert d.fsa_id == fsa.fsa_id and len(d.features) == FeatureSpace(tuple(fsa.objects)).dim
        if d.rule == "nearest-neighbour":
            best = min(d.candidates, key=lambda c: c.distance)
            assert d.chosen == best.node_id, d
        else:
            assert [c.node_id for c in d.candidates] == [d.chosen] and d.candidates[0].distance is None


def test_fsa_split_runs_a_chain_to_the_end_choosing_the_nearest_exemplar():
    rows = {}
    for demo_id, dx in (("d1", 0.0), ("d2", 0.04)):
        demo, bounds = _demo(demo_id, [_at(dx + 0.1), _at(dx + 0.2, 0.04), _at(dx)], block=[BLOCK[0] + dx, *BLOCK[1:]])
        rows[demo_id] = (demo, bounds, [0, 1, 2])
    core = _core(rows)
    # the block now sits where it was in d2
    outputs = FakeExecutor(block=[BLOCK[0] + 0.035, *BLOCK[1:]]).run(core, m.TeleopEvent(stamp_ns=10, kind="replay_task", method="fsa-split"), HOME)
    fsa = _of(outputs, m.TaskFSA)[0]
    assert fsa.variant == "fsa-split" and fsa.fsa_id == "fsa-split:seg1" and fsa.splits == []
    assert [n.node_id for n in fsa.nodes] == ["start", "left-0", "left-1", "left-2", "end"]
    assert [n.skill for n in fsa.nodes[1:-1]] == ["left/0", "left/1", "left/2"]
    decisions = _of(outputs, m.PlannerDecision)
    assert [(d.node_id, d.chosen) for d in decisions] == [("start", "left-0"), ("left-0", "left-1"), ("left-1", "left-2"), ("left-2", "end")]
    assert all(d.exemplar.demo_id == "d2" for d in decisions[:3]), "exemplars nearest the current observation"
    assert [d.request_id for d in decisions] == ["replay1-0", "replay1-1", "replay1-2", None]
    _check_decisions_reproduce(decisions, fsa, core)
    requests = _of(outputs, m.SkillRequest)
    assert [r.request_id for r in requests] == ["replay1-0", "replay1-1", "replay1-2"] and requests[1].skill == "left/1@torso"
    final = _of(outputs, m.PlannerStatus)[-1]
    assert final.state == "done" and "left-0 -> left-1 -> left-2" in final.detail
    # each decision is published before the request it leads to
    kinds = [type(msg).__name__ for _t, msg in outputs]
    assert kinds.index("PlannerDecision") < kinds.index("SkillRequest")


def test_a_node_with_several_successors_is_decided_by_its_classifier():
    """After node 0, demonstration d1 went on to node 1 with the gripper closed, d2 to node 2 with it open."""
    d1, b1 = _demo("d1", [_at(0.1, 0.04), _at(0.2)])
    d2, b2 = _demo("d2", [_at(0.1, 0.08), _at(-0.1)])
    for gripper, expected in ((0.045, "left-1"), (0.075, "left-2")):
        core = _core({"d1": (d1, b1, [0, 1]), "d2": (d2, b2, [0, 2])})
        out = core.handle(m.TeleopEvent(stamp_ns=10, kind="replay_task", method="fsa-basic"))
        assert _of(out, m.SkillRequest) == [], "the decision waits for an observation stamped at or after the event"
        request = _of(out + observe(core, 10, HOME), m.SkillRequest)[0]
        out = core.handle(_state(20, _at(0.1, gripper)))
        out += core.handle(m.ExecutorStatus(stamp_ns=20, state="done", request_id=request.request_id, arm="left"))
        assert _of(out, m.PlannerDecision) == []
        out += core.handle(_objects(20))
        decision = _of(out, m.PlannerDecision)[0]
        assert decision.node_id == "left-0" and decision.rule == "nearest-neighbour" and decision.chosen == expected
        assert {c.node_id for c in decision.candidates} == {"left-1", "left-2"}
        x = FeatureSpace(("block",)).features(live_observation(_state(20, _at(0.1, gripper)), _objects(20)))
        np.testing.assert_allclose(decision.features, x)


def test_a_loop_the_fsa_allows_runs_until_the_step_limit():
    """d1 goes 0 -> 1 -> 0 -> 1 -> 2; node 1's exemplar that was followed by 0 ended at home, so
    a robot that never moves (the fake executor) is always classified back into the loop."""
    d1, b1 = _demo("d1", [_at(0.1), HOME, _at(0.1), _at(0.3), _at(0.4)])
    core = _core({"d1": (d1, b1, [0, 1, 0, 1, 2])}, max_steps=6, max_node_repeats=3)
    executor = FakeExecutor(moves=False)
    outputs = executor.run(core, m.TeleopEvent(stamp_ns=10, kind="replay_task", method="fsa-basic"), HOME)
    assert [r.request_id for r in executor.requests] == [f"replay1-{k}" for k in range(6)]
    assert [d.chosen for d in _of(outputs, m.PlannerDecision)] == ["left-0", "left-1", "left-0", "left-1", "left-0", "left-1", "left-0"]
    assert _of(outputs, m.PlannerDecision)[-1].request_id is None, "the decision the limit stopped sent nothing"
    final = _of(outputs, m.PlannerStatus)[-1]
    assert final.state == "failed" and final.detail.startswith("step limit: 6 skills")


def test_a_policy_that_repeats_one_node_without_progress_is_stopped():
    """Node 0 was followed by itself where it ended at home: a robot that stays home repeats it."""
    d1, b1 = _demo("d1", [HOME, _at(0.15), _at(0.3)])
    core = _core({"d1": (d1, b1, [0, 0, 1])}, max_node_repeats=3)
    executor = FakeExecutor(moves=False)
    outputs = executor.run(core, m.TeleopEvent(stamp_ns=10, kind="replay_task", method="fsa-basic"), HOME)
    assert len(executor.requests) == 3
    final = _of(outputs, m.PlannerStatus)[-1]
    assert final.state == "failed" and "no progress: node left-0 chosen 4 times in a row (limit 3)" in final.detail
    assert core.run is None


def test_stop_is_remembered_where_it_came_and_refusals_have_reasons():
    d1, b1 = _demo("d1", [_at(0.1), _at(0.2), _at(0.3)])
    core = _core({"d1": (d1, b1, [0, 1, 2])})
    out = core.handle(m.TeleopEvent(stamp_ns=10, kind="replay_task", method="fsa-split")) + observe(core, 10, HOME)
    first = _of(out, m.SkillRequest)[0]
    core.handle(m.ExecutorStatus(stamp_ns=20, state="done", request_id=first.request_id, arm="left"))
    observe(core, 20, HOME)
    out = core.handle(m.TeleopEvent(stamp_ns=30, kind="stop"))
    status = _of(out, m.PlannerStatus)[0]
    assert (status.state, status.node_id) == ("stopped", "left-1")
    stop = core.interrupted
    assert (stop.node_id, stop.request_id, stop.history, stop.method, stop.stamp_ns) == ("left-1", "replay1-1", ("left-0",), "fsa-split", 30)

    assert set(POLICIES) == {"sequence", "asm", "fsa-basic", "fsa-split", "fsa-ic"}

    blind = _core({"d1": (d1, b1, [0, 1, 2])}, observation_timeout_s=10.0)
    out = blind.handle(m.TeleopEvent(stamp_ns=5, kind="replay_task", method="fsa-split"))
    assert _of(out, m.PlannerStatus)[-1].state == "running"
    assert blind.handle(_state(10_000_000_000, HOME)) == [], "perception has not spoken yet"
    out = blind.handle(_state(10_100_000_000, HOME))
    assert _of(out, m.PlannerStatus)[-1].state == "failed" and "is perception running?" in _of(out, m.PlannerStatus)[-1].detail


@pytest.mark.parametrize("method", ["asm", "fsa-basic", "fsa-split", "fsa-ic", "sequence"])
def test_every_method_performs_a_consistent_chain(method):
    rows = {}
    for demo_id, dx in (("d1", 0.0), ("d2", 0.04)):
        demo, bounds = _demo(demo_id, [_at(dx + 0.1), _at(dx + 0.2, 0.04), _at(dx + 0.3)], block=[BLOCK[0] + dx, *BLOCK[1:]])
        rows[demo_id] = (demo, bounds, [0, 1, 2])
    core = _core(rows)
    outputs = FakeExecutor().run(core, m.TeleopEvent(stamp_ns=10, kind="replay_task", method=method), HOME)
    assert _of(outputs, m.TaskFSA)[0].variant == method
    assert [r.skill for r in _of(outputs, m.SkillRequest)] == ["left/0@torso", "left/1@torso", "left/2@torso"]
    assert _of(outputs, m.PlannerStatus)[-1].state == "done"
