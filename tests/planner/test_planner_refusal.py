"""A skill the executor refuses is replaced by another exemplar of the same node (planner core
and the FSA policies, no simulator): the next decision leaves out what was refused, takes only
exemplars that entered the node along the same edge, and the replay fails only when none is
left; Algorithm 1 and the associative skill memory still fail at once."""

from __future__ import annotations

import pytest

from schemas import messages as m
from schemas import topics as T
from services.planner.policies import exemplar_key
from services.planner.replay import PlannerCore
from tests.planner.fsa_scenes import HOME, at, core, demo, objects, observe, state


def _rows(n_demos: int = 3):
    """``n_demos`` demonstrations of one two-skill task (out, back), each a little further out."""
    rows = {}
    for k in range(n_demos):
        d, bounds = demo(f"d{k}", [at(0.1 + 0.02 * k), at(0.0)])
        rows[d.demo_id] = (d, bounds, [0, 1])
    return rows


def _run(planner: PlannerCore, method: str, refuse) -> tuple[list, list[m.SkillRequest]]:
    """Replay with ``method``; ``refuse(request, n)`` (n: requests so far) says whether the
    executor refuses a request (nothing moves) or runs it (the tool ends at the exemplar's end)."""
    stamp_ns, left = 10, HOME
    pending = planner.handle(m.TeleopEvent(stamp_ns=stamp_ns, kind="replay_task", method=method)) + observe(planner, stamp_ns, left)
    seen, requests = [], []
    while pending:
        topic, msg = pending.pop(0)
        seen.append((topic, msg))
        if topic is not T.SKILL_REQUEST:
            continue
        requests.append(msg)
        stamp_ns += 1_000_000
        if refuse(msg, len(requests) - 1):
            pending += planner.handle(m.ExecutorStatus(stamp_ns=stamp_ns, state="refused", request_id=msg.request_id, arm="left",
                                                       detail="goal unreachable: the closest IK solution is 70.0 mm off"))
            continue
        stamp_ns += 1_000_000_000
        left = msg.trajectory[-1]
        pending += planner.handle(state(stamp_ns, left))
        pending += planner.handle(m.ExecutorStatus(stamp_ns=stamp_ns, state="done", request_id=msg.request_id, arm="left"))
        pending += planner.handle(objects(stamp_ns))
    return seen, requests


def _final(seen) -> m.PlannerStatus:
    return [msg for topic, msg in seen if topic is T.PLANNER_STATUS][-1]


@pytest.mark.parametrize("method", ["fsa-split", "fsa-basic"])
def test_a_refused_exemplar_is_replaced_by_another_of_the_same_node(method: str) -> None:
    seen, requests = _run(core(_rows()), method, refuse=lambda _r, n: n < 2)
    assert _final(seen).state == "done", _final(seen).detail
    first_skill = [r for r in requests if r.exemplar.segment_index == 0]
    assert len(first_skill) == 3, "two refusals, then a third exemplar of the same node"
    assert len({exemplar_key(r.exemplar) for r in first_skill}) == 3, "no refused exemplar is sent again"
    assert len({r.request_id for r in requests}) == len(requests), "every request has its own id"
    decisions = [msg for topic, msg in seen if topic is T.PLANNER_DECISION]
    assert [d.node_id for d in decisions[:3]] == ["start"] * 3 and len({d.chosen for d in decisions[:3]}) == 1
    retried = [msg.detail for topic, msg in seen if topic is T.PLANNER_STATUS and msg.state == "running" and "refused" in msg.detail]
    assert len(retried) == 2 and all("goal unreachable" in d for d in retried)


def test_when_every_exemplar_of_the_node_is_refused_the_replay_fails_with_the_reasons() -> None:
    seen, requests = _run(core(_rows()), "fsa-split", refuse=lambda r, _n: r.exemplar.segment_index == 0)
    final = _final(seen)
    assert final.state == "failed"
    assert "goal unreachable" in final.detail and "3 x refused by the executor" in final.detail, final.detail
    assert len(requests) == 3


def test_with_retry_off_or_under_algorithm_1_a_refusal_fails_the_replay() -> None:
    seen, requests = _run(core(_rows(), retry_refused=False), "fsa-split", refuse=lambda _r, n: n == 0)
    assert _final(seen).state == "failed" and "goal unreachable" in _final(seen).detail and len(requests) == 1
    for baseline in ("sequence", "asm"):
        seen, requests = _run(core(_rows()), baseline, refuse=lambda _r, n: n == 0)
        assert _final(seen).state == "failed" and "goal unreachable" in _final(seen).detail and len(requests) == 1, baseline


def test_a_refused_exemplar_is_replaced_only_by_one_that_entered_the_node_along_the_same_edge() -> None:
    # Without splitting, node 0 holds the first move out (after start) and the move out again
    # (after node 1). Refusing the first visit's exemplars must not send the second visit's:
    # the same motion category, another motion of the task.
    rows = {}
    for k in range(2):
        d, bounds = demo(f"d{k}", [at(0.1 + 0.02 * k), at(0.0), at(0.3), at(0.0)])
        rows[d.demo_id] = (d, bounds, [0, 1, 0, 1])
    seen, requests = _run(core(rows), "fsa-basic", refuse=lambda r, _n: r.exemplar.segment_index == 0)
    assert _final(seen).state == "failed", _final(seen).detail
    assert [r.exemplar.segment_index for r in requests] == [0, 0], "the second visit's exemplars (segment 2) are not tried"
    assert "2 x refused by the executor" in _final(seen).detail


def test_refused_requests_are_not_counted_as_skills_run() -> None:
    seen, requests = _run(core(_rows(), max_steps=2), "fsa-split", refuse=lambda _r, n: n < 2)
    assert _final(seen).state == "done", _final(seen).detail
    assert len(requests) == 4 and "after 2 skills" in _final(seen).detail
