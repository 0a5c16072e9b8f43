"""`lfd teleop keys` through a pseudo-terminal against the real stack (router, simulator,
executor, segmenter under `lfd up`): keys in, the measured tool moves, and the screen says so:
the pose, the demonstration the segmenter records, and each event's acknowledgements."""

from __future__ import annotations

import os
import pty
import re
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from schemas import topics as T
from services.bus.config import BusConfig
from services.bus.node import Node
from services.teleop.screen import CLEAR
from tools.launcher import REPO_ROOT

STEP_M = 0.01
POSE = re.compile(r"measured left tool \(torso frame\): x ([+-]\d+\.\d+) m  y ([+-]\d+\.\d+) m  z ([+-]\d+\.\d+) m")


def _lfd(*args: str, timeout_s: float) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout_s)


class Terminal:
    """`lfd teleop keys` on the slave side of a pseudo-terminal; the screens it draws, read from the master."""

    def __init__(self, endpoint: str) -> None:
        self.master, slave = pty.openpty()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "tools.cli", "teleop", "--connect", endpoint, "keys", "--arm", "left", "--step", f"{STEP_M}"],
            cwd=REPO_ROOT, stdin=slave, stdout=slave, stderr=slave, close_fds=True,
        )
        os.close(slave)
        self.text = ""
        self._lock = threading.Lock()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        while True:
            try:
                chunk = os.read(self.master, 65536)
            except OSError:  # the command exited and closed its side
                return
            if not chunk:
                return
            with self._lock:
                self.text += chunk.decode(errors="replace")

    def screen(self) -> str:
        """The last screen drawn completely (it ends with the key help)."""
        with self._lock:
            frames = self.text.split(CLEAR)
        done = [f for f in frames if f.rstrip().endswith("q quit")]
        return done[-1].replace("\r\n", "\n") if done else ""

    def press(self, keys: str) -> None:
        os.write(self.master, keys.encode())

    def wait_for(self, what: str, timeout_s: float = 30.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            screen = self.screen()
            if re.search(what, screen):
                return screen
            time.sleep(0.05)
        with self._lock:
            tail = self.text[-3000:]
        raise AssertionError(f"the screen never showed {what!r} within {timeout_s:g} s; the terminal's last output:\n{tail}")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(10)
        os.close(self.master)


def _measured(screen: str) -> np.ndarray:
    found = POSE.search(screen)
    assert found, screen
    return np.array([float(v) for v in found.groups()])


@pytest.mark.slow
def test_keys_move_the_tool_and_the_screen_shows_the_pose_the_demonstration_and_the_answers(router_endpoint, tmp_path):
    up = _lfd("up", "simulator", "executor", "segmenter", "--router", router_endpoint, "--logs", str(tmp_path), timeout_s=240)
    assert up.returncode == 0, up.stderr
    node = Node("test-keys-observer", BusConfig(connect=[router_endpoint]))
    states: list = []
    node.subscribe(T.ROBOT_STATE, lambda _t, msg: states.append(msg))
    deadline = time.monotonic() + 60.0
    while not states and time.monotonic() < deadline:  # the simulator is up: it publishes its state
        time.sleep(0.1)
    term = Terminal(router_endpoint)
    try:
        screen = term.wait_for(r"measured left tool", 60.0)
        assert "active arm: LEFT" in screen and "gripper (left): " in screen and "demonstration: none (b starts one)" in screen
        term.press("b")
        screen = term.wait_for(r"executor: ok, following the demonstrator's targets")
        screen = term.wait_for(r"segmenter: ok, recording demonstration demo-\d+ \(left arm\)")
        assert re.search(r"demonstration: demo-\d+: recording \(e ends it\)", screen), screen
        time.sleep(0.5)  # let the arm settle: the start of the jog is its measured pose
        start_screen = _measured(term.screen())
        start_bus = np.array(states[-1].left.torso_from_tool.position.as_list())
        np.testing.assert_allclose(start_screen, start_bus, atol=2e-3), "the screen shows the measured tool"
        for key in "wwwrr":  # three steps forward (+x), two up (+z), torso axes
            term.press(key)
            time.sleep(0.25)
        term.wait_for(r"last key: r: \+z 1\.0 cm")
        want = start_bus + np.array([3 * STEP_M, 0.0, 2 * STEP_M])
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and np.abs(np.array(states[-1].left.torso_from_tool.position.as_list()) - want).max() > 3e-3:
            time.sleep(0.1)
        moved_bus = np.array(states[-1].left.torso_from_tool.position.as_list())
        np.testing.assert_allclose(moved_bus, want, atol=3e-3, err_msg="the tool moved 3 cm forward and 2 cm up")
        # and the screen says so: it redraws a few times a second with the latest state, while the
        # arm may still be settling the last millimetres (under load the two are a redraw apart)
        deadline = time.monotonic() + 10.0
        while True:
            time.sleep(0.3)
            moved_screen, latest_bus = _measured(term.screen()), np.array(states[-1].left.torso_from_tool.position.as_list())
            if np.abs(moved_screen - latest_bus).max() <= 2e-3 or time.monotonic() > deadline:
                break
        np.testing.assert_allclose(moved_screen, latest_bus, atol=2e-3, err_msg="and the screen says so")
        print(f"measured tool moved from {np.round(start_bus, 3)} m by {np.round((moved_bus - start_bus) * 100, 2)} cm (x, y, z)")
        term.press("e")
        screen = term.wait_for(r"segmenter: ok, demo-\d+ ended: published once perception has caught up")
        assert "executor: ok, demonstration over" in screen
        assert re.search(r"demonstration: demo-\d+: ended", screen), screen
        print(screen)
        term.press("q")
        assert term.proc.wait(20) == 0
    finally:
        term.close()
        node.close()
        down = _lfd("down", "--logs", str(tmp_path), timeout_s=120)
    assert down.returncode == 0, down.stderr
