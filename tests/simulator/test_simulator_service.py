"""The simulator as a subprocess on a real router: clock, state, images and ground truth;
sim control; lockstep with the executor; clean exit on SIGINT."""

import signal
import subprocess
import sys
import time

import pytest

from schemas import messages as m
from schemas import topics as T
from services.bus import BusConfig, Node
from tools.launcher import REPO_ROOT


def _start(module, endpoint, *args):
    return subprocess.Popen([sys.executable, "-m", module, "--connect", endpoint, *args], cwd=REPO_ROOT, stderr=subprocess.PIPE, text=True)


def _wait_for(inbox, predicate, timeout_s=60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        item = inbox.get(1.0)
        if item is not None and predicate(item[1]):
            return item[1]
    raise AssertionError("timed out")


def _stop(proc):
    proc.send_signal(signal.SIGINT)
    _out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err[-2000:]
    assert "Traceback" not in err


@pytest.fixture()
def node(router_endpoint):
    with Node("teleop", BusConfig(connect=[router_endpoint])) as n:
        yield n


def test_fast_mode_streams_and_obeys_sim_control(router_endpoint, node):
    inbox = node.inbox([T.CLOCK, T.ROBOT_STATE, T.HEAD_IMAGE, T.GROUND_TRUTH])
    control = node.publisher(T.SIM_CONTROL)
    sim = _start("services.simulator", router_endpoint, "--mode", "fast", "--task", "pick-place", "--config", "demo-2")
    try:
        image = _wait_for(inbox, lambda msg: isinstance(msg, m.CameraImage), timeout_s=120)
        assert image.intrinsics.width == 640 and image.depth_encoding == "png16"
        gt = _wait_for(inbox, lambda msg: isinstance(msg, m.GroundTruthPoses))
        assert gt.task == "pick-place" and gt.config == "demo-2" and gt.success is False
        stamps = [msg.stamp_ns for _ in range(200) if (item := inbox.get(5.0)) and isinstance(msg := item[1], m.RobotState)]
        assert len(stamps) > 50 and stamps == sorted(stamps)
        assert control.wait_for_subscribers(10)
        control.publish(m.SimControl(stamp_ns=0, command="reset", task="peg-in-hole", seed=3))
        gt = _wait_for(inbox, lambda msg: isinstance(msg, m.GroundTruthPoses) and msg.task == "peg-in-hole")
        assert gt.config == "seed-3" and gt.stamp_ns > stamps[-1], "sim time stays monotonic across resets"
        control.publish(m.SimControl(stamp_ns=0, command="pause"))
        paused = _wait_for(inbox, lambda msg: isinstance(msg, m.Clock) and msg.paused)
        time.sleep(1.0)
        while (item := inbox.get(0.5)) is not None:
            last = item[1]
        assert last.stamp_ns <= paused.stamp_ns + 10_000_000 * 2
        control.publish(m.SimControl(stamp_ns=0, command="step", steps=3))
        stepped = [_wait_for(inbox, lambda msg: isinstance(msg, m.RobotState)).stamp_ns for _ in range(3)]
        assert stepped[-1] - stepped[0] == 2 * 10_000_000
    finally:
        _stop(sim)


def test_lockstep_advances_one_tick_per_executor_command(router_endpoint, node):
    inbox = node.inbox([T.ROBOT_STATE, T.JOINT_COMMAND])
    sim = _start("services.simulator", router_endpoint, "--mode", "lockstep", "--camera-rate", "0")
    try:
        first = _wait_for(inbox, lambda msg: isinstance(msg, m.RobotState), timeout_s=120)
        time.sleep(1.0)
        while inbox.get(0.2) is not None:
            pass
        assert inbox.get(1.0) is None, "without an executor, lockstep does not advance"
        executor = _start("services.executor", router_endpoint)
        try:
            states, commands = [], []
            deadline = time.monotonic() + 60
            while len(states) < 50 and time.monotonic() < deadline:
                item = inbox.get(1.0)
                if item is None:
                    continue
                (states if isinstance(item[1], m.RobotState) else commands).append(item[1])
            assert len(states) >= 50
            steps = {b.stamp_ns - a.stamp_ns for a, b in zip(states, states[1:])}
            assert steps == {10_000_000}
            assert {c.stamp_ns for c in commands} >= {s.stamp_ns for s in states[1:]}
            assert states[0].stamp_ns > first.stamp_ns
        finally:
            _stop(executor)
    finally:
        _stop(sim)
