"""The executor's acknowledgements of teleop events (services/executor/acks.py) on its real
core and the PR2's kinematics: stop, resume and the demonstration's boundaries."""

from __future__ import annotations

import pytest

from robot.kinematics import Pr2Kinematics
from schemas import messages as m
from schemas import topics as T
from services.executor.acks import with_acks
from services.executor.config import ExecutorConfig
from services.executor.core import ExecutorCore


@pytest.fixture(scope="module")
def kin():
    return Pr2Kinematics()


def _ack(handle, kind: str, stamp_ns: int = 0) -> m.TeleopAck | None:
    out = handle(m.TeleopEvent(stamp_ns=stamp_ns, kind=kind, event_id=f"e-{kind}-{stamp_ns}"))  # type: ignore[arg-type]
    acks = [x for t, x in out if t is T.TELEOP_ACK]
    assert len(acks) <= 1 and all(t is not T.TELEOP_ACK for t, _ in out[:-1]), "at most one answer, after the outputs"
    return acks[0] if acks else None


def test_stop_resume_and_demonstrations_are_acknowledged(kin):
    cfg = ExecutorConfig()
    core = ExecutorCore(kin, cfg, cfg.skill)
    handle = with_acks(core)
    ack = _ack(handle, "resume", 1)
    assert (ack.service, ack.kind, ack.event_id, ack.accepted, ack.detail) == ("executor", "resume", "e-resume-1", True, "not stopped: nothing to resume")
    ack = _ack(handle, "stop", 2)
    assert ack.accepted and ack.detail.startswith("stopped: the arms hold") and ack.stamp_ns == 2 and core.tracker.stopped
    assert _ack(handle, "demo_start", 3).detail == "resumed: following the demonstrator's targets"
    assert not core.tracker.stopped
    assert _ack(handle, "demo_end", 4).detail == "demonstration over"
    assert _ack(handle, "demo_start", 5).detail == "following the demonstrator's targets"
    _ack(handle, "stop", 6)
    assert _ack(handle, "resume", 7).detail == "resumed: following targets"
    assert _ack(handle, "arm_switch", 8) is None and _ack(handle, "replay_task", 9) is None, "not the executor's to answer"
