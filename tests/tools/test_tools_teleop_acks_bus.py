"""`lfd teleop event` against the real planner and executor services (subprocesses on a real
router): their acknowledgements come back through the bus, a refusal fails the command with
the planner's reason, and a service that acts on the event but is not running is named."""

from __future__ import annotations

import subprocess
import sys

import pytest

from schemas import topics as T
from services.bus.config import BusConfig
from services.bus.node import Node
from tests.conftest import interrupt
from tools.cli import main
from tools.launcher import REPO_ROOT


@pytest.fixture
def planner_and_executor(router_endpoint, tmp_path):
    procs = [subprocess.Popen([sys.executable, "-m", f"services.{s}", "--connect", router_endpoint, "-v"], cwd=REPO_ROOT,
                              stdout=subprocess.DEVNULL, stderr=(tmp_path / f"{s}.log").open("wb")) for s in ("planner", "executor")]
    try:
        with Node("test-teleop-acks", BusConfig(connect=[router_endpoint])) as node:
            # both services subscribe to teleop events once they are ready (matching status, not a sleep)
            for service, topic in (("planner", T.PLANNER_STATUS), ("executor", T.EE_TARGET)):
                pub = node.publisher(T.TELEOP_EVENT if service == "planner" else topic)
                assert pub.wait_for_subscribers(90.0), f"the {service} never subscribed"
        yield
    finally:
        for proc in procs:
            interrupt(proc)


def test_the_real_services_answer_and_a_refusal_fails_the_command(planner_and_executor, router_endpoint, capsys):
    code = main(["teleop", "--connect", router_endpoint, "event", "replay_task", "--ack-timeout", "5"])
    captured = capsys.readouterr()
    assert code == 1, captured
    assert "planner: REFUSED, replay refused: " in captured.out and "segmentation" in captured.out, captured.out
    assert "no answer to replay_task from segmenter within 5 s" in captured.err
    assert "replay_task refused by planner" in captured.err
    assert main(["teleop", "--connect", router_endpoint, "event", "stop", "--ack-timeout", "5"]) == 0
    out = capsys.readouterr().out
    assert "executor: ok, stopped: the arms hold their measured position (resume: g)" in out
    assert "planner: ok, no replay running: nothing to stop" in out
