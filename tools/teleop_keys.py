"""`lfd teleop keys`: jog the robot from the keyboard, on a live screen.

Every key press is one jog target or one teleop event (services/teleop/jog.py's key list);
the screen (services/teleop/screen.py) redraws a few times a second with the measured tool of
the active arm, its gripper, the demonstration under way and each event's acknowledgements.
Successive jogs of one arm add up (three presses of ``w``: 3 steps forward) from its last
target, but a target never leads the measured tool by more than :data:`MAX_LEAD_M` (holding a
key waits for the arm); an event, an arm switch or a refused target starts again from the
measured pose.
"""

from __future__ import annotations

import argparse
import os
import select
import sys
import termios
import time
import tty

import numpy as np

from robot.model import GRIPPER_OPENING_MAX_M
from schemas.geometry import Pose
from services.teleop.client import TeleopClient
from services.teleop.jog import EVENT_KEYS, KEY_HELP, KEYMAP, JogError, jog_pose
from services.teleop.screen import CLEAR, View, render

#: a jog target is not sent when it would be further than this from the measured tool, m
MAX_LEAD_M = 0.05
#: how long to wait for the first robot state, s
STATE_WAIT_S = 30.0
#: seconds between redraws when nothing happens
REDRAW_S = 0.2
AXES = ("x", "y", "z")
ANGLES = ("roll", "pitch", "yaw")


def key_label(key: str, args: argparse.Namespace) -> str:
    """What a motion key does, e.g. ``+x 1.0 cm`` (torso axes) or ``+yaw 2.9 deg`` (tool axes)."""
    dxyz, drpy, grip = KEYMAP[key]
    parts = [f"{'+' if v > 0 else '-'}{a} {args.step * 100:.1f} cm" for a, v in zip(AXES, dxyz) if v]
    parts += [f"{'+' if v > 0 else '-'}{a} {np.degrees(args.step_rad):.1f} deg" for a, v in zip(ANGLES, drpy) if v]
    if grip:
        parts.append(f"gripper {'+' if grip > 0 else '-'}{args.gripper_step * 100:.1f} cm")
    return " ".join(parts)


class Keyboard:
    """The state of one `lfd teleop keys` session: the active arm and the jog targets sent."""

    def __init__(self, client: TeleopClient, args: argparse.Namespace) -> None:
        self.client, self.args = client, args
        self.arm = args.arm
        self.targets: dict[str, tuple[Pose, float]] = {}  #: arm -> (last target pose, gripper opening m)
        self.refusal_seq: int | None = None
        self.last = ""

    def press(self, key: str) -> bool:
        """Act on one key; False to quit."""
        if key == "q":
            return False
        if key in EVENT_KEYS:
            self.targets.clear()  # after an event the next jog starts from the measured pose
            kind = EVENT_KEYS[key]
            if kind == "arm_switch":
                self.arm = "right" if self.arm == "left" else "left"
            if kind == "stop+correction":
                self.client.event("stop", arm=self.arm, is_correction=True)
                self.client.event("demo_start", arm=self.arm, is_correction=True)
                self.last = "x: STOP, then a correction starts (you have the arm)"
            else:
                self.client.event(kind, arm=self.arm)  # type: ignore[arg-type]
                self.last = f"{'space' if key == ' ' else key}: {kind}" + (f" (now the {self.arm} arm)" if kind == "arm_switch" else "")
            return True
        if key in KEYMAP:
            self._jog(key)
        return True

    def _jog(self, key: str) -> None:
        state = self.client.latest_state
        if state is None:
            self.last = f"{key}: no robot state yet (is the simulator running?)"
            return
        status = self.client.executor_status
        if status is not None and status.state == "refused" and status.seq != self.refusal_seq:
            self.refusal_seq = status.seq
            self.targets.clear()  # the executor refused a target: start again from the measured pose
        measured = getattr(state, self.arm)
        base, base_gripper = self.targets.get(self.arm, (measured.torso_from_tool, measured.gripper_opening_m))
        dxyz, drpy, grip = KEYMAP[key]
        try:
            pose = jog_pose(base, dxyz_m=tuple(v * self.args.step for v in dxyz),  # type: ignore[arg-type]
                            drpy_rad=tuple(v * self.args.step_rad for v in drpy))  # type: ignore[arg-type]
        except JogError as exc:
            self.last = f"{key}: {exc}"
            return
        lead_m = float(np.linalg.norm(np.subtract(pose.position.as_list(), measured.torso_from_tool.position.as_list())))
        if lead_m > MAX_LEAD_M:
            self.last = f"{key}: waiting for the arm (the target would be {lead_m * 100:.1f} cm ahead of it)"
            return
        gripper = min(max(0.0, base_gripper + grip * self.args.gripper_step), GRIPPER_OPENING_MAX_M)
        self.client.target(self.arm, pose, gripper, stamp_ns=state.stamp_ns)
        self.targets[self.arm] = (pose, gripper)
        self.last = f"{key}: {key_label(key, self.args)}"

    def view(self) -> View:
        target = self.targets.get(self.arm)
        return View(arm=self.arm, state=self.client.latest_state, sent=self.client.acks.recent(), now_s=time.monotonic(),
                    ack_timeout_s=self.args.ack_timeout, executor=self.client.executor_status, objects=self.client.objects,
                    target=target[0] if target else None, last=self.last, help=KEY_HELP)


def run_keys(client: TeleopClient, args: argparse.Namespace) -> int:
    fd = sys.stdin.fileno()
    if not os.isatty(fd):
        print("lfd teleop keys: needs a terminal", file=sys.stderr)
        return 2
    # Zenoh drops puts sent before a subscriber matches: a key pressed at once must not be lost
    client.wait_for_consumers(3.0)
    client.wait_for_target_consumers(3.0)
    if client.latest_state is None:
        print("waiting for the simulator's robot state...", flush=True)
    client.robot_state(STATE_WAIT_S)  # nothing to jog without it: a clear error (is the simulator running?) rather than a dead screen
    board = Keyboard(client, args)
    saved = termios.tcgetattr(fd)
    try:
        tty.setcbreak(fd)
        while True:
            draw(board)
            ready, _, _ = select.select([fd], [], [], REDRAW_S)
            if not ready:
                continue
            keys = os.read(fd, 64).decode(errors="ignore")
            if not keys:
                return 0  # the terminal closed
            for key in keys:
                if not board.press(key):
                    draw(board)  # the last word stays on the terminal
                    return 0
                draw(board)
    finally:
        termios.tcsetattr(fd, termios.TCSADRAIN, saved)


def draw(board: Keyboard) -> None:
    sys.stdout.write(CLEAR + render(board.view()) + "\n")
    sys.stdout.flush()
