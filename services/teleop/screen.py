"""What `lfd teleop keys` shows: the measured tool of the active arm, its gripper, the
demonstration under way, the executor's word and each event's acknowledgements (pure text)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from schemas import messages as m
from schemas.geometry import Pose
from services.teleop.acks import Sent

#: events listed on the screen (newest first)
SHOWN_EVENTS = 5
#: ANSI: cursor home, clear to the end of the screen
CLEAR = "\x1b[H\x1b[J"


def pose_text(pose: Pose) -> str:
    """``x +0.512 m  y ... m  z ... m  roll ... deg  pitch ... deg  yaw ... deg`` (torso frame; angles: xyz Euler)."""
    x, y, z = pose.position.as_list()
    roll, pitch, yaw = Rotation.from_quat(pose.orientation.as_list()).as_euler("xyz", degrees=True)
    return f"x {x:+.3f} m  y {y:+.3f} m  z {z:+.3f} m  roll {roll:+.1f} deg  pitch {pitch:+.1f} deg  yaw {yaw:+.1f} deg"


def demo_state(sent: list[Sent]) -> str:
    """The demonstration under way, from the segmenter's answers to the events sent (oldest first)."""
    state = "none (b starts one)"
    for entry in sent:
        ack = entry.answers.get("segmenter")
        if ack is None or ack.demo_id is None:
            continue
        ev = entry.event
        if not ack.accepted:
            if ev.kind == "demo_end":  # it ended, and was too short to keep
                state = f"{ack.demo_id}: discarded ({ack.detail})"
            continue
        state = {
            "demo_start": f"{ack.demo_id}: recording{' a correction' if ev.is_correction else ''} (e ends it)",
            "replay_task": f"{ack.demo_id}: recording the replay (x corrects it)",
            "stop": f"{ack.demo_id}: stopped (x: correct from here, e: end)",
            "arm_switch": f"{ack.demo_id}: recording, {ev.arm} arm from here",
            "demo_end": f"{ack.demo_id}: ended (published once perception has caught up)",
        }.get(ev.kind, state)
    return state


def answer_lines(entry: Sent, now_s: float, timeout_s: float) -> list[str]:
    """One line per service that acts on the event: its answer, waiting, or no answer."""
    out = []
    for service in entry.expected:
        ack = entry.answers.get(service)
        if ack is not None:
            out.append(f"{service}: {'ok' if ack.accepted else 'REFUSED'}, {ack.detail}")
        elif now_s - entry.sent_s >= timeout_s:
            out.append(f"{service}: NO ANSWER within {timeout_s:g} s (not running, or busy: lfd status)")
        else:
            out.append(f"{service}: waiting...")
    return out


@dataclass
class View:
    """Everything on the screen at one moment."""

    arm: m.Arm
    state: m.RobotState | None
    sent: list[Sent]  #: oldest first
    now_s: float
    ack_timeout_s: float
    executor: m.ExecutorStatus | None = None
    objects: m.ObjectPoses | None = None  #: perception's latest
    target: Pose | None = None  #: the last jog target of the active arm
    last: str = ""  #: what the last key did
    help: str = ""


def render(view: View) -> str:
    """The screen, as lines joined by newlines (no escape codes)."""
    arm = view.arm
    lines = [f"lfd teleop keys    active arm: {arm.upper()}    "
             + (f"sim time {view.state.stamp_ns * 1e-9:.3f} s" if view.state else "no robot state yet (is the simulator running?)")]
    if view.state is not None:
        arm_state = getattr(view.state, arm)
        pointing = Rotation.from_quat(arm_state.torso_from_tool.orientation.as_list()).apply([1.0, 0.0, 0.0])
        lines.append(f"measured {arm} tool (torso frame): {pose_text(arm_state.torso_from_tool)}  "
                     f"points along ({pointing[0]:+.2f}, {pointing[1]:+.2f}, {pointing[2]:+.2f})")
        lines.append(f"gripper ({arm}): {arm_state.gripper_opening_m:.3f} m open")
        if view.target is not None:
            lead_m = float(np.linalg.norm(np.subtract(view.target.position.as_list(), arm_state.torso_from_tool.position.as_list())))
            lines.append(f"target   {arm} tool (torso frame): {pose_text(view.target)}  ({lead_m * 100:.1f} cm ahead)")
    if view.objects is not None:
        tool = np.array(getattr(view.state, arm).torso_from_tool.position.as_list()) if view.state is not None else None
        for obj in view.objects.objects:
            if obj.torso_from_object is None:
                lines.append(f"object {obj.name}: never seen by perception")
                continue
            p = np.array(obj.torso_from_object.position.as_list())
            seen = "" if obj.visible or obj.last_seen_ns is None else f" (not seen since {obj.last_seen_ns * 1e-9:.1f} s)"
            offset = "" if tool is None else "   tool - object: " + "  ".join(f"d{a} {v * 100:+.1f} cm" for a, v in zip("xyz", tool - p))
            lines.append(f"object {obj.name}: x {p[0]:+.3f} m  y {p[1]:+.3f} m  z {p[2]:+.3f} m{offset}{seen}")
    lines.append(f"demonstration: {demo_state(view.sent)}")
    if view.executor is not None:
        ex = view.executor
        lines.append(f"executor: {ex.state}{f' ({ex.arm})' if ex.arm else ''}{f', {ex.detail}' if ex.detail else ''}")
    lines.append(f"last key: {view.last or '-'}")
    lines.append("events (newest first):")
    for entry in reversed(view.sent[-SHOWN_EVENTS:]):
        ev = entry.event
        head = f"  {ev.stamp_ns * 1e-9:8.3f} s  {ev.kind}{' (correction)' if ev.is_correction else ''}{f' [{ev.arm}]' if ev.arm else ''}"
        lines.append(head)
        lines += [f"      {line}" for line in answer_lines(entry, view.now_s, view.ack_timeout_s)]
    if not view.sent:
        lines.append("  none yet")
    if view.help:
        lines += ["", view.help]
    return "\n".join(lines)
