"""A retry loop in the automaton (issue 16's hand-built case): demonstrations of peg-in-hole
whose insertion attempts that miss are followed by a lift and another attempt. With attempt and
lift as separate labels the FSA holds the cycle attempt -> lift -> attempt, node splitting
leaves it (same frames, successors and lengths from either parent), and the attempt node's
classifier leaves the cycle when the final observation has the peg in the hole (the tool 4 cm
lower than on a miss) and stays in it when it does not. Driven through the planner core, a
first attempt that misses is retried and the second, in the hole, ends the task."""

from __future__ import annotations

from schemas import messages as m
from services.planner.fsa.observation import FeatureSpace, live_observation
from tests.planner.fsa_scenes import HOME, FakeExecutor, state
from tests.planner.fsa_scenes import core as _core
from tests.planner.fsa_scenes import demo as _demo
from tests.planner.fsa_scenes import objects as _objects

HOLE_X, PEG_X = 0.70, 0.60
IN_HOLE_Z, ON_TABLE_Z, HOVER_Z = -0.05, -0.01, 0.05
REACH, GRASP_LIFT, OVER_HOLE, ATTEMPT, LIFT, RELEASE_HOME = range(6)


def _p(x: float, z: float, gripper: float = 0.04) -> list[float]:
    return [x, HOME[1], z, *HOME[3:7], gripper]


def _peg_demo(demo_id: str, misses: int):
    """Reach, grasp and lift, over the hole, ``misses`` x (attempt on the table top, lift), the
    attempt into the hole, release and home: the waypoints and their labels."""
    waypoints = [_p(PEG_X, 0.0, 0.08), _p(PEG_X, HOVER_Z), _p(HOLE_X, HOVER_Z)]
    labels = [REACH, GRASP_LIFT, OVER_HOLE]
    for k in range(misses):
        waypoints += [_p(HOLE_X + 0.012 * (-1) ** k, ON_TABLE_Z), _p(HOLE_X, HOVER_Z)]
        labels += [ATTEMPT, LIFT]
    waypoints += [_p(HOLE_X, IN_HOLE_Z), HOME]
    labels += [ATTEMPT, RELEASE_HOME]
    demo, bounds = _demo(demo_id, waypoints)
    return demo, bounds, labels


def _rows():
    rows = {}
    for k, misses in enumerate([0, 0, 0, 1, 2, 3, 1, 2, 3, 1, 2]):  # the paper's 3 clean and 8 retrying demonstrations
        demo, bounds, labels = _peg_demo(f"d{k}", misses)
        rows[demo.demo_id] = (demo, bounds, labels)
    return rows


def _of(outputs, model):
    return [msg for _t, msg in outputs if isinstance(msg, model)]


def _fsa(core, method: str = "fsa-split") -> m.TaskFSA:
    out = core.handle(m.TeleopEvent(stamp_ns=10, kind="replay_task", method=method))
    return _of(out, m.TaskFSA)[0]


def test_the_split_automaton_keeps_the_attempt_lift_cycle():
    fsa = _fsa(_core(_rows()))
    edges = {(e.source, e.target): e.count for e in fsa.edges}
    attempt, lift = f"left-{ATTEMPT}", f"left-{LIFT}"
    assert fsa.splits == [], "the attempt node's parents (over the hole, the lift) share frames, successors and lengths"
    assert edges[(attempt, lift)] == 1 + 2 + 3 + 1 + 2 + 3 + 1 + 2 == edges[(lift, attempt)], "every miss is a lap of the cycle"
    assert edges[(attempt, f"left-{RELEASE_HOME}")] == 11 and edges[(f"left-{OVER_HOLE}", attempt)] == 11


def _decide_after_attempt(tool_z: float) -> m.PlannerDecision:
    """The decision at the attempt node once an attempt has ended with the tool at ``tool_z``."""
    core = _core(_rows())
    executor = _Insertions([tool_z])
    outputs = executor.run(core, m.TeleopEvent(stamp_ns=10, kind="replay_task", method="fsa-split"), HOME)
    return next(d for d in _of(outputs, m.PlannerDecision) if d.node_id == f"left-{ATTEMPT}")


class _Insertions(FakeExecutor):
    """The fake executor, except that each attempt ends where the physics would put it: the
    tool at the next of ``attempt_z`` (on the table top: a miss; in the hole: inserted)."""

    def __init__(self, attempt_z: list[float]) -> None:
        super().__init__()
        self.attempt_z = list(attempt_z)

    def tool_after(self, request, left):
        if not request.skill.startswith(f"left/{ATTEMPT}@"):
            return super().tool_after(request, left)
        if not self.attempt_z:
            return None
        z = self.attempt_z.pop(0)
        return _p(HOLE_X if z == IN_HOLE_Z else HOLE_X + 0.012, z)


def test_the_attempt_nodes_classifier_leaves_the_cycle_only_with_the_peg_in_the_hole():
    stay = _decide_after_attempt(ON_TABLE_Z)
    assert stay.rule == "nearest-neighbour" and stay.chosen == f"left-{LIFT}", "out of the hole: lift and try again"
    leave = _decide_after_attempt(IN_HOLE_Z)
    assert leave.chosen == f"left-{RELEASE_HOME}", "in the hole: let go and go home"
    # each is the nearest of the two successors in the documented feature space
    for decision in (stay, leave):
        distances = {c.node_id: c.distance for c in decision.candidates}
        assert set(distances) == {f"left-{LIFT}", f"left-{RELEASE_HOME}"}
        assert distances[decision.chosen] == min(distances.values())


def test_a_missed_first_attempt_is_retried_and_the_second_ends_the_task():
    core = _core(_rows())
    outputs = _Insertions([ON_TABLE_Z, ON_TABLE_Z, IN_HOLE_Z]).run(core, m.TeleopEvent(stamp_ns=10, kind="replay_task", method="fsa-split"), HOME)
    path = [d.chosen for d in _of(outputs, m.PlannerDecision)]
    a, lift = f"left-{ATTEMPT}", f"left-{LIFT}"
    assert path == [f"left-{REACH}", f"left-{GRASP_LIFT}", f"left-{OVER_HOLE}", a, lift, a, lift, a, f"left-{RELEASE_HOME}", "end"]
    assert _of(outputs, m.PlannerStatus)[-1].state == "done"
    x = FeatureSpace(("block",)).features(live_observation(state(0, _p(HOLE_X, IN_HOLE_Z)), _objects(0)))
    assert x.shape[0] == FeatureSpace(("block",)).dim
