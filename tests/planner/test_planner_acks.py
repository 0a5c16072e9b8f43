"""The planner's acknowledgements of teleop events (services/planner/acks.py) on its real core."""

from __future__ import annotations

from schemas import messages as m
from schemas import topics as T
from services.planner.acks import with_acks
from services.planner.replay import PlannerCore


def _acks(out):
    return [msg for t, msg in out if t is T.TELEOP_ACK]


def _event(stamp_ns: int, kind: str) -> m.TeleopEvent:
    return m.TeleopEvent(stamp_ns=stamp_ns, kind=kind, event_id=f"e{stamp_ns}")  # type: ignore[arg-type]


def test_replay_and_stop_are_acknowledged_with_what_the_planner_did(synth):
    demos = [synth.make_demo("d1", synth.block(-0.04, -0.08), synth.block(-0.10, 0.08)),
             synth.make_demo("d2", synth.block(0.0, 0.10), synth.block(-0.15, -0.10))]
    seg = synth.segmentation(synth.demo_segmentation("d1"), synth.demo_segmentation("d2"), demos=demos)
    core = PlannerCore()
    handle = with_acks(core)
    refused = _acks(handle(_event(1, "replay_task")))
    assert [(a.service, a.kind, a.event_id, a.accepted, a.stamp_ns) for a in refused] == [("planner", "replay_task", "e1", False, 1)]
    assert "no segmentation" in refused[0].detail
    for msg in (*demos, seg, synth.object_poses(2, red_block=synth.block(-0.06, -0.12, 0.25), green_block=synth.block(-0.12, 0.04, -0.2))):
        assert handle(msg) == [], "only teleop events are acknowledged"
    out = handle(_event(10, "replay_task"))
    assert [type(x).__name__ for _t, x in out][-1] == "TeleopAck", "the answer comes after what the event did"
    (ack,) = _acks(out)
    assert ack.accepted and ack.detail.startswith("replaying: demonstration d1")
    (busy,) = _acks(handle(_event(11, "replay_task")))
    assert not busy.accepted and "already running" in busy.detail
    (stopped,) = _acks(handle(_event(12, "stop")))
    assert stopped.accepted and "replay stopped" in stopped.detail and "node s0" in stopped.detail
    (idle,) = _acks(handle(_event(13, "stop")))
    assert idle.accepted and idle.detail == "no replay running: nothing to stop"
    for kind in ("demo_start", "demo_end", "arm_switch", "resume"):
        assert _acks(handle(_event(14, kind))) == [], f"the planner does not act on {kind}"
