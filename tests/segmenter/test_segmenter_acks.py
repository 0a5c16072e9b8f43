"""The segmenter's acknowledgements of teleop events (services/segmenter/acks.py) on its real
demonstration assembler: what each event did to the recording, or why it did nothing."""

from __future__ import annotations

from schemas import messages as m
from schemas.geometry import Pose
from services.segmenter.acks import Recording, acknowledge
from services.segmenter.assembly import DemoAssembler


def _state(stamp_ns: int) -> m.RobotState:
    arm = m.ArmState(torso_from_tool=Pose.from_list([0.5, 0.2, 0.1, 0, 0, 0, 1]), gripper_opening_m=0.05)
    return m.RobotState(stamp_ns=stamp_ns, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=arm, right=arm)


def _send(assembler: DemoAssembler, kind: str, **fields) -> m.TeleopAck | None:
    event = m.TeleopEvent(stamp_ns=fields.pop("stamp_ns", 0), kind=kind, event_id=f"id-{kind}", **fields)  # type: ignore[arg-type]
    before = Recording.of(assembler)
    assembler.on_event(event)
    return acknowledge(event, before, assembler)


def _said(ack: m.TeleopAck | None) -> tuple:
    assert ack is not None and ack.service == "segmenter"
    return ack.accepted, ack.demo_id, ack.detail


def test_a_demonstration_is_acknowledged_from_start_to_end():
    a = DemoAssembler()
    assert _said(_send(a, "stop")) == (True, None, "nothing is being recorded")
    assert _said(_send(a, "demo_end")) == (False, None, "no demonstration is being recorded: demo_end ignored (b starts one)")
    assert _said(_send(a, "arm_switch", arm="right"))[0] is False
    assert _said(_send(a, "demo_start", arm="left")) == (True, "demo-001", "recording demonstration demo-001 (left arm)")
    assert _said(_send(a, "arm_switch", arm="right")) == (True, "demo-001", "demo-001: the right arm from here on")
    ok, demo, detail = _said(_send(a, "demo_start", arm="left"))
    assert (ok, demo) == (True, "demo-002") and "demo-001: a new demo_start arrived before demo_end; discarded" in detail
    for stamp_ns in range(0, 1_000_000_000, 100_000_000):
        a.on_state(_state(stamp_ns))
    assert _said(_send(a, "demo_end", stamp_ns=1_000_000_000)) == (True, "demo-002", "demo-002 ended: published once perception has caught up")
    assert _send(a, "resume") is None, "the segmenter does not act on resume"


def test_a_demonstration_too_short_to_keep_is_refused_at_its_end():
    a = DemoAssembler()
    _send(a, "demo_start", arm="left")
    assert _said(_send(a, "demo_end")) == (False, "demo-001", "demo-001: only 0 samples; discarded")


def test_a_stopped_replay_claimed_as_a_correction_is_acknowledged_as_such():
    a = DemoAssembler()
    assert _said(_send(a, "replay_task")) == (True, "replay-001", "recording the replay as replay-001: kept only if you correct it")
    assert _said(_send(a, "stop", stamp_ns=5, is_correction=True))[1:] == ("replay-001", "replay-001: stopped here (a correction takes over from this point)")
    assert _said(_send(a, "demo_start", stamp_ns=6, is_correction=True, arm="left")) == (True, "replay-001", "replay-001: a correction from here on")
    assert a.open_demo is not None and a.open_demo.is_correction and not a.open_demo.tentative
    # a replay nobody corrected is dropped at its end, and the answer says so
    b = DemoAssembler()
    _send(b, "replay_task")
    assert _said(_send(b, "demo_end")) == (True, "replay-001", "replay-001: the replay's recording is dropped (not corrected)")
