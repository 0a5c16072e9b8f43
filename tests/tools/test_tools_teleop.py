"""`lfd teleop` against a real router: each command's messages arrive on the bus with the
fields it was given, stamped with the sim time it saw; the jog arithmetic
(services/teleop/jog.py) on its own. The test plays the simulator (clock and robot state) and
the consumers (subscribers to events, targets, sim control and segment requests)."""

from __future__ import annotations

import os
import pty
import queue
import sys
import termios
import threading
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from schemas import messages as m
from schemas import topics as T
from schemas.geometry import Pose
from services.bus.config import BusConfig
from services.bus.node import Node
from services.teleop.jog import EVENT_KEYS, KEYMAP, MAX_STEP_M, MAX_STEP_RAD, JogError, jog_pose
from tools.cli import main

TOOL = Pose.from_list([0.5, 0.2, 0.1, 0.0, 0.0, 0.0, 1.0])
OTHER = Pose.from_list([0.5, -0.2, 0.1, 0.0, 0.0, 0.0, 1.0])
PERIOD_NS = 10_000_000


class _Bus:
    """The test's side of the bus: a fake simulator publishing clock and robot state until
    closed, one queue per topic the teleop commands publish, and the services that act on
    events: each of ``answering`` acknowledges the events it acts on (refusing the kinds in
    ``refusing``)."""

    def __init__(self, endpoint: str, answering: tuple[str, ...] = ("segmenter", "planner", "executor"),
                 refusing: frozenset[str] = frozenset()) -> None:
        self.node = Node("test-teleop-peer", BusConfig(connect=[endpoint]))
        self.received: dict[str, queue.Queue] = {}
        self.answering, self.refusing = answering, refusing
        self.acks = self.node.publisher(T.TELEOP_ACK)
        for topic in (T.TELEOP_EVENT, T.EE_TARGET, T.SIM_CONTROL, T.SEGMENT_REQUEST):
            q: queue.Queue = queue.Queue()
            self.received[topic.key] = q
            self.node.subscribe(topic, lambda _t, msg, q=q: q.put(msg))
        self.node.subscribe(T.TELEOP_EVENT, lambda _t, ev: self._answer(ev))
        self.clock = self.node.publisher(T.CLOCK)
        self.state = self.node.publisher(T.ROBOT_STATE)
        self.stamps: set[int] = set()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._simulate, daemon=True)
        self._thread.start()

    def _simulate(self) -> None:
        t = 0
        while not self._stop.is_set():
            t += PERIOD_NS
            self.stamps.add(t)
            self.clock.publish(m.Clock(stamp_ns=t, control_period_ns=PERIOD_NS))
            self.state.publish(m.RobotState(stamp_ns=t, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[],
                                            left=m.ArmState(torso_from_tool=TOOL, gripper_opening_m=0.04),
                                            right=m.ArmState(torso_from_tool=OTHER, gripper_opening_m=0.0)))
            self._stop.wait(0.02)

    def _answer(self, event: m.TeleopEvent) -> None:
        for service in T.TELEOP_ACTORS[event.kind]:
            if service in self.answering:
                refused = event.kind in self.refusing
                self.acks.publish(m.TeleopAck.answer(event, service, accepted=not refused,
                                                     detail=f"{service} says no" if refused else f"{service} did {event.kind}"))

    def next(self, topic: T.Topic, timeout_s: float = 20.0) -> m.Message:
        try:
            return self.received[topic.key].get(timeout=timeout_s)
        except queue.Empty:
            raise AssertionError(f"nothing on {topic.key} within {timeout_s:.0f} s") from None

    def nothing_more(self) -> None:
        for key, q in self.received.items():
            assert q.empty(), f"unexpected on {key}: {q.get()}"

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5)
        self.node.close()


@pytest.fixture
def bus(router_endpoint):
    peer = _Bus(router_endpoint)
    yield peer
    peer.close()


def _teleop(endpoint: str, *args: str) -> int:
    return main(["teleop", "--connect", endpoint, *args])


def test_event_arrives_with_its_fields_and_the_sim_time(bus, router_endpoint, capsys):
    assert _teleop(router_endpoint, "event", "demo_start", "--arm", "right", "--task", "pick-place",
                   "--demo-id", "d7", "--correction", "--note", "again") == 0
    ev = bus.next(T.TELEOP_EVENT)
    assert (ev.kind, ev.arm, ev.task, ev.demo_id, ev.is_correction, ev.note) == ("demo_start", "right", "pick-place", "d7", True, "again")
    assert ev.stamp_ns in bus.stamps, "stamped with a sim time the clock published"
    assert len(ev.event_id) == 12
    out = capsys.readouterr().out
    assert f"sent demo_start at {ev.stamp_ns / 1e9:.3f} s" in out
    assert "segmenter: ok, segmenter did demo_start" in out and "executor: ok, executor did demo_start" in out
    assert _teleop(router_endpoint, "event", "stop") == 0
    ev = bus.next(T.TELEOP_EVENT)
    assert (ev.kind, ev.arm, ev.is_correction, ev.note) == ("stop", None, False, "")
    bus.nothing_more()


@pytest.mark.parametrize("answering", [(), ("executor",)])
def test_an_event_nobody_answers_fails_after_the_timeout_naming_who_should_have(router_endpoint, answering, capsys):
    peer = _Bus(router_endpoint, answering=answering)
    try:
        t0 = time.monotonic()
        code = _teleop(router_endpoint, "event", "stop", "--ack-timeout", "1.5")
        waited_s = time.monotonic() - t0
        assert peer.next(T.TELEOP_EVENT).kind == "stop"
    finally:
        peer.close()
    err = capsys.readouterr().err
    assert waited_s >= 1.5
    if not answering:
        assert code == 1
        assert "nobody acknowledged stop within 1.5 s: executor and planner and segmenter act on it" in err
    else:  # some answered: the others are named, and the event counts as sent
        assert code == 0
        assert "no answer to stop from planner and segmenter within 1.5 s" in err


def test_a_refused_event_fails_with_the_reason(router_endpoint, capsys):
    peer = _Bus(router_endpoint, refusing=frozenset({"demo_end"}))
    try:
        assert _teleop(router_endpoint, "event", "demo_end") == 1
    finally:
        peer.close()
    captured = capsys.readouterr()
    assert "segmenter: REFUSED, segmenter says no" in captured.out
    assert "demo_end refused by segmenter and executor" in captured.err


def test_jog_moves_the_measured_pose(bus, router_endpoint, capsys):
    assert _teleop(router_endpoint, "jog", "--arm", "left", "--dx", "0.02", "--dz", "-0.01", "--dyaw", "0.1", "--gripper", "0.07") == 0
    target = bus.next(T.EE_TARGET)
    assert target.arm == "left" and target.stamp_ns in bus.stamps
    want = jog_pose(TOOL, dxyz_m=(0.02, 0.0, -0.01), drpy_rad=(0.0, 0.0, 0.1))
    np.testing.assert_allclose(target.torso_from_tool.as_list(), want.as_list(), atol=1e-12)
    np.testing.assert_allclose(target.torso_from_tool.position.as_list(), [0.52, 0.2, 0.09], atol=1e-12)
    assert target.gripper_opening_m == 0.07
    assert "left target" in capsys.readouterr().out
    # without --gripper the opening is kept; a step above the limit is refused, nothing sent
    assert _teleop(router_endpoint, "jog", "--arm", "right", "--dy", "0.01") == 0
    target = bus.next(T.EE_TARGET)
    assert target.arm == "right" and target.gripper_opening_m == 0.0
    np.testing.assert_allclose(target.torso_from_tool.position.as_list(), [0.5, -0.19, 0.1], atol=1e-12)
    assert _teleop(router_endpoint, "jog", "--arm", "left", "--dx", "0.5") == 1
    assert "at most" in capsys.readouterr().err
    bus.nothing_more()


def test_sim_and_segment_requests(bus, router_endpoint, capsys):
    assert _teleop(router_endpoint, "sim", "reset", "--task", "pick-place", "--config", "demo-2") == 0
    ctl = bus.next(T.SIM_CONTROL)
    assert (ctl.command, ctl.task, ctl.config, ctl.seed) == ("reset", "pick-place", "demo-2", None)
    assert ctl.stamp_ns in bus.stamps | {0}  # `sim` does not wait for the clock: 0 before it saw one
    assert _teleop(router_endpoint, "sim", "mode", "--mode", "lockstep") == 0
    ctl = bus.next(T.SIM_CONTROL)
    assert (ctl.command, ctl.mode) == ("set_mode", "lockstep")
    assert _teleop(router_endpoint, "sim", "step", "--steps", "5") == 0
    ctl = bus.next(T.SIM_CONTROL)
    assert (ctl.command, ctl.steps) == ("step", 5)
    assert _teleop(router_endpoint, "sim", "reset") == 2
    assert "needs --task" in capsys.readouterr().err
    assert _teleop(router_endpoint, "segment", "--chains", "3", "--iters", "40", "--seed", "9") == 0
    req = bus.next(T.SEGMENT_REQUEST)
    assert (req.chains, req.iterations, req.seed, req.demo_ids) == (3, 40, 9, [])
    assert req.stamp_ns in bus.stamps and len(req.request_id) == 8
    assert f"segment request {req.request_id} sent" in capsys.readouterr().out
    bus.nothing_more()


def test_keys_mode_sends_jogs_and_events_from_a_terminal(bus, router_endpoint, monkeypatch, capsys):
    master, slave = pty.openpty()
    stdin = os.fdopen(slave, "r")
    monkeypatch.setattr(sys, "stdin", stdin)
    keys = "wobtx q"  # +x, open, begin demo, switch arm, stop and correct, STOP, quit

    def type_keys() -> None:
        deadline = time.monotonic() + 60.0  # until the command has put the terminal in cbreak mode
        while time.monotonic() < deadline and termios.tcgetattr(slave)[3] & termios.ICANON:
            time.sleep(0.02)
        for key in keys:  # one at a time: each gets its screen
            os.write(master, key.encode())
            time.sleep(0.3)

    typist = threading.Thread(target=type_keys, daemon=True)
    typist.start()
    try:
        assert _teleop(router_endpoint, "keys", "--arm", "left", "--step", "0.01", "--gripper-step", "0.01") == 0
    finally:
        typist.join(5)
        stdin.close()
        os.close(master)
    jog = bus.next(T.EE_TARGET)
    assert jog.arm == "left" and jog.gripper_opening_m == pytest.approx(0.04)
    np.testing.assert_allclose(jog.torso_from_tool.position.as_list(), [0.51, 0.2, 0.1], atol=1e-12)
    grip = bus.next(T.EE_TARGET)
    assert grip.arm == "left" and grip.gripper_opening_m == pytest.approx(0.05)
    np.testing.assert_allclose(grip.torso_from_tool.as_list(), jog.torso_from_tool.as_list(), atol=1e-12), "jogs add up"
    events = [bus.next(T.TELEOP_EVENT) for _ in range(5)]
    assert [(e.kind, e.arm, e.is_correction) for e in events] == [
        ("demo_start", "left", False), ("arm_switch", "right", False),
        ("stop", "right", True), ("demo_start", "right", True), ("stop", "right", False)]
    assert all(e.stamp_ns in bus.stamps for e in events)
    bus.nothing_more()
    out = capsys.readouterr().out
    assert "x: STOP, then a correction starts" in out and "active arm: LEFT" in out and "active arm: RIGHT" in out
    assert "measured left tool (torso frame): x +0.500 m  y +0.200 m  z +0.100 m  roll +0.0 deg" in out
    assert "gripper (left): 0.040 m open" in out and "w: +x 1.0 cm" in out and "o: gripper +1.0 cm" in out
    assert "planner: ok, planner did stop" in out


def test_keys_mode_refuses_without_a_terminal(bus, router_endpoint, monkeypatch, capsys):
    monkeypatch.setattr(sys, "stdin", open(os.devnull))
    assert _teleop(router_endpoint, "keys") == 2
    assert "needs a terminal" in capsys.readouterr().err


# ------------------------------------------------------------------ jog arithmetic (pure)


def test_jog_translates_in_torso_axes_and_rotates_about_the_tool_axes():
    tilted = Pose.from_list([0.1, 0.2, 0.3, *Rotation.from_euler("y", 90, degrees=True).as_quat()])
    moved = jog_pose(tilted, dxyz_m=(0.01, -0.02, 0.03))
    np.testing.assert_allclose(moved.position.as_list(), [0.11, 0.18, 0.33], atol=1e-12)
    np.testing.assert_allclose(moved.orientation.as_list(), tilted.orientation.as_list(), atol=1e-12)
    # a roll about the tool's x axis, which points along torso -z here
    rolled = jog_pose(tilted, drpy_rad=(0.2, 0.0, 0.0))
    R0 = Rotation.from_quat(tilted.orientation.as_list())
    R1 = Rotation.from_quat(rolled.orientation.as_list())
    np.testing.assert_allclose(R1.apply([1, 0, 0]), R0.apply([1, 0, 0]), atol=1e-12)  # the roll axis stays
    np.testing.assert_allclose((R0.inv() * R1).as_rotvec(), [0.2, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(rolled.position.as_list(), [0.1, 0.2, 0.3])


def test_jog_refuses_large_and_non_finite_steps():
    jog_pose(TOOL, dxyz_m=(MAX_STEP_M, 0, 0), drpy_rad=(0, 0, MAX_STEP_RAD))  # the limits themselves are fine
    for kwargs in ({"dxyz_m": (MAX_STEP_M, 0.01, 0)}, {"drpy_rad": (0.4, 0.4, 0)},
                   {"dxyz_m": (float("nan"), 0, 0)}, {"drpy_rad": (0, float("inf"), 0)}):
        with pytest.raises(JogError):
            jog_pose(TOOL, **kwargs)


def test_keymap_covers_each_axis_both_ways_and_events_are_known_kinds():
    import typing

    units = {k: (np.array(d), np.array(r), g) for k, (d, r, g) in KEYMAP.items()}
    for axis in range(3):
        for vec in (0, 1):
            signs = sorted(int(u[vec][axis]) for u in units.values() if u[vec][axis])
            assert signs == [-1, 1], (axis, vec)
    assert sorted(g for *_, g in units.values() if g) == [-1, 1]
    assert not set(KEYMAP) & set(EVENT_KEYS) and "q" not in KEYMAP and "q" not in EVENT_KEYS
    kinds = set(typing.get_args(m.TeleopEventKind))
    assert {k for k in EVENT_KEYS.values() if k != "stop+correction"} <= kinds
