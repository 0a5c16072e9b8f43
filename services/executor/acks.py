"""The executor's answers to teleop events (``TeleopAck``), from what its core did with them.

Kept beside the core rather than in it: :func:`with_acks` wraps ``ExecutorCore.handle`` and
adds one acknowledgement after the outputs of every event the executor acts on
(``schemas.topics.TELEOP_ACTORS``). Pure: the answer depends only on the event, the core's
state after it, and its outputs.
"""

from __future__ import annotations

from collections.abc import Callable

from schemas import messages as m
from schemas import topics as T
from services.executor.core import ExecutorCore, Output

SERVICE = "executor"


def acknowledge(core: ExecutorCore, event: m.TeleopEvent, outputs: list[Output], *, was_stopped: bool) -> m.TeleopAck | None:
    """The executor's answer to ``event`` (None for a kind it does not act on)."""
    if SERVICE not in T.TELEOP_ACTORS[event.kind]:
        return None
    statuses = [x for t, x in outputs if t is T.EXECUTOR_STATUS and isinstance(x, m.ExecutorStatus)]
    skill = next((s for s in statuses if s.request_id is not None), None)
    if event.kind == "stop":
        detail = "stopped: the arms hold their measured position"
        if skill is not None:
            detail += f"; skill {skill.request_id} halted"
        return m.TeleopAck.answer(event, SERVICE, accepted=True, detail=detail + " (resume: g)")
    if event.kind == "resume":
        detail = "resumed: following targets" if was_stopped else "not stopped: nothing to resume"
        return m.TeleopAck.answer(event, SERVICE, accepted=True, detail=detail)
    running = f"; skill {core.runner.request_id} is running: targets are refused until it ends" if core.runner is not None else ""
    if event.kind == "demo_start":
        detail = "resumed: following the demonstrator's targets" if was_stopped else "following the demonstrator's targets"
        return m.TeleopAck.answer(event, SERVICE, accepted=True, detail=detail + running)
    return m.TeleopAck.answer(event, SERVICE, accepted=True, detail="demonstration over" + running)  # demo_end


def with_acks(core: ExecutorCore) -> Callable[[m.Message], list[Output]]:
    """``core.handle``, with the acknowledgement of each teleop event after its outputs."""

    def handle(msg: m.Message) -> list[Output]:
        if not isinstance(msg, m.TeleopEvent):
            return core.handle(msg)
        was_stopped = core.tracker.stopped
        out = core.handle(msg)
        ack = acknowledge(core, msg, out, was_stopped=was_stopped)
        return out if ack is None else [*out, (T.TELEOP_ACK, ack)]

    return handle
