"""The planner's answers to teleop events (``TeleopAck``), read off what its core returned.

Kept beside :class:`services.planner.replay.PlannerCore` rather than in it: :func:`with_acks`
wraps ``handle`` and adds one acknowledgement after the outputs of every event the planner
acts on (``schemas.topics.TELEOP_ACTORS``: ``replay_task`` and ``stop``). Pure.
"""

from __future__ import annotations

from collections.abc import Callable

from schemas import messages as m
from schemas import topics as T
from services.planner.replay import Output, PlannerCore

SERVICE = "planner"


def acknowledge(event: m.TeleopEvent, outputs: list[Output]) -> m.TeleopAck | None:
    """The planner's answer to ``event`` (None for a kind it does not act on)."""
    if SERVICE not in T.TELEOP_ACTORS[event.kind]:
        return None
    status = next((x for t, x in outputs if t is T.PLANNER_STATUS and isinstance(x, m.PlannerStatus)), None)
    if event.kind == "stop":
        if status is None or status.state != "stopped":
            return m.TeleopAck.answer(event, SERVICE, accepted=True, detail="no replay running: nothing to stop")
        return m.TeleopAck.answer(event, SERVICE, accepted=True, detail=f"replay stopped ({status.detail})")
    # replay_task: a new replay starts with its automaton; anything else is a refusal
    started = any(t is T.TASK_FSA for t, _ in outputs)
    if started and status is not None and status.state == "running":
        return m.TeleopAck.answer(event, SERVICE, accepted=True, detail=f"replaying: {status.detail}")
    why = status.detail if status is not None else "no answer from the planner's core"
    return m.TeleopAck.answer(event, SERVICE, accepted=False, detail=f"replay refused: {why}")


def with_acks(core: PlannerCore) -> Callable[[m.Message], list[Output]]:
    """``core.handle``, with the acknowledgement of each teleop event after its outputs."""

    def handle(msg: m.Message) -> list[Output]:
        out = core.handle(msg)
        if isinstance(msg, m.TeleopEvent) and (ack := acknowledge(msg, out)) is not None:
            out = [*out, (T.TELEOP_ACK, ack)]
        return out

    return handle
