"""The `lfd teleop keys` screen (services/teleop/screen.py) from given inputs: pure text."""

from __future__ import annotations

from schemas import messages as m
from schemas.geometry import Pose
from services.teleop.acks import Sent
from services.teleop.screen import View, demo_state, render

TOOL = Pose.from_list([0.5, 0.2, 0.1, 0.0, 0.0, 0.0, 1.0])


def _state() -> m.RobotState:
    return m.RobotState(stamp_ns=2_500_000_000, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[],
                        left=m.ArmState(torso_from_tool=TOOL, gripper_opening_m=0.04),
                        right=m.ArmState(torso_from_tool=TOOL, gripper_opening_m=0.0))


def _sent(kind: str, sent_s: float, *answers: tuple[str, bool, str, str | None], **fields) -> Sent:
    event = m.TeleopEvent(stamp_ns=int(sent_s * 1e9), kind=kind, event_id=f"{kind}{sent_s}", **fields)  # type: ignore[arg-type]
    return Sent(event, sent_s, {s: m.TeleopAck.answer(event, s, accepted=ok, detail=d, demo_id=i) for s, ok, d, i in answers})


def test_the_screen_shows_pose_gripper_objects_demonstration_and_answers():
    sent = [
        _sent("demo_start", 1.0, ("segmenter", True, "recording demonstration demo-001 (left arm)", "demo-001"),
              ("executor", True, "following the demonstrator's targets", None), arm="left"),
        _sent("stop", 2.0, ("executor", True, "stopped", None)),
    ]
    red = m.ObjectPose(name="red_block", torso_from_object=Pose.from_list([0.55, 0.18, -0.02, 0, 0, 0, 1]), visible=True)
    view = View(arm="left", state=_state(), sent=sent, now_s=6.0, ack_timeout_s=3.0,
                objects=m.ObjectPoses(stamp_ns=0, objects=[red, m.ObjectPose(name="green_block")]), last="w: +x 1.0 cm")
    text = render(view)
    assert "active arm: LEFT    sim time 2.500 s" in text
    assert "measured left tool (torso frame): x +0.500 m  y +0.200 m  z +0.100 m  roll +0.0 deg  pitch +0.0 deg  yaw +0.0 deg  points along (+1.00, +0.00, +0.00)" in text
    assert "gripper (left): 0.040 m open" in text
    assert "object red_block: x +0.550 m  y +0.180 m  z -0.020 m   tool - object: dx -5.0 cm  dy +2.0 cm  dz +12.0 cm" in text
    assert "object green_block: never seen by perception" in text
    assert "demonstration: demo-001: stopped" not in text, "the segmenter did not answer the stop"
    assert "demonstration: demo-001: recording (e ends it)" in text
    lines = text.splitlines()
    stop = lines.index(next(x for x in lines if x.strip().startswith("2.000 s  stop")))
    start = lines.index(next(x for x in lines if x.strip().startswith("1.000 s  demo_start")))
    assert stop < start, "newest first"
    assert lines[stop + 1:stop + 4] == ["      executor: ok, stopped",
                                        "      planner: NO ANSWER within 3 s (not running, or busy: lfd status)",
                                        "      segmenter: NO ANSWER within 3 s (not running, or busy: lfd status)"]
    assert lines[start + 1] == "      segmenter: ok, recording demonstration demo-001 (left arm)"
    assert "last key: w: +x 1.0 cm" in text
    view.now_s = 2.5  # before the timeout the answers are awaited
    assert "      planner: waiting..." in render(view)


def test_the_demonstration_state_follows_the_segmenters_answers():
    assert demo_state([]) == "none (b starts one)"
    start = _sent("demo_start", 1.0, ("segmenter", True, "", "demo-004"))
    refused_end = _sent("demo_end", 2.0, ("segmenter", False, "demo-004: only 2 samples; discarded", "demo-004"))
    assert demo_state([start, refused_end]) == "demo-004: discarded (demo-004: only 2 samples; discarded)"
    refused_switch = _sent("arm_switch", 2.0, ("segmenter", False, "ignored", None))
    assert demo_state([start, refused_switch]) == "demo-004: recording (e ends it)", "an ignored event changes nothing"
    end = _sent("demo_end", 3.0, ("segmenter", True, "", "demo-004"))
    assert demo_state([start, end]) == "demo-004: ended (published once perception has caught up)"
    replay = _sent("replay_task", 4.0, ("segmenter", True, "", "replay-005"))
    assert demo_state([start, end, replay]) == "replay-005: recording the replay (x corrects it)"
