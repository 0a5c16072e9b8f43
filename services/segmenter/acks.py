"""The segmenter's answers to teleop events (``TeleopAck``): what the demonstration assembler
did with each (started, claimed as a correction, ended, switched arm, or ignored and why).

Kept beside :class:`services.segmenter.service.SegmenterCore` rather than in it: take a
:class:`Recording` snapshot before the core handles an event, then :func:`acknowledge`. Pure.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas import messages as m
from schemas import topics as T
from services.segmenter.assembly import DemoAssembler

SERVICE = "segmenter"


@dataclass(frozen=True)
class Recording:
    """What the assembler is recording at one moment (None fields: nothing)."""

    demo_id: str | None
    tentative: bool = False
    is_correction: bool = False
    arm: str | None = None
    rejected: int = 0  #: reasons the assembler gave so far

    @classmethod
    def of(cls, assembler: DemoAssembler) -> Recording:
        demo = assembler.open_demo
        if demo is None:
            return cls(None, rejected=len(assembler.rejected))
        return cls(demo.demo_id, demo.tentative, demo.is_correction, demo.arm, len(assembler.rejected))


def acknowledge(event: m.TeleopEvent, before: Recording, assembler: DemoAssembler) -> m.TeleopAck | None:
    """The segmenter's answer to ``event``, given what was recorded before it (None for a kind
    it does not act on)."""
    if SERVICE not in T.TELEOP_ACTORS[event.kind]:
        return None
    after = Recording.of(assembler)
    notes = "".join(f"; {r}" for r in assembler.rejected[before.rejected:])

    def answer(accepted: bool, detail: str, demo_id: str | None) -> m.TeleopAck:
        return m.TeleopAck.answer(event, SERVICE, accepted=accepted, detail=detail + notes, demo_id=demo_id)

    if event.kind == "demo_start":
        if event.is_correction and before.demo_id is not None:
            return answer(True, f"{after.demo_id}: a correction from here on", after.demo_id)
        what = "correction" if after.is_correction else "demonstration"
        return answer(True, f"recording {what} {after.demo_id} ({event.arm or after.arm} arm)", after.demo_id)
    if event.kind == "replay_task":
        return answer(True, f"recording the replay as {after.demo_id}: kept only if you correct it", after.demo_id)
    if before.demo_id is None:
        if event.kind == "stop":
            return answer(True, "nothing is being recorded", None)
        return answer(False, f"no demonstration is being recorded: {event.kind} ignored (b starts one)", None)
    if event.kind == "stop":
        return answer(True, f"{before.demo_id}: stopped here (a correction takes over from this point)", before.demo_id)
    if event.kind == "arm_switch":
        return answer(True, f"{before.demo_id}: the {event.arm} arm from here on", before.demo_id)
    if before.tentative:  # demo_end of a replay nobody corrected
        return answer(True, f"{before.demo_id}: the replay's recording is dropped (not corrected)", before.demo_id)
    discarded = [r for r in assembler.rejected[before.rejected:] if r.startswith(f"{before.demo_id}:")]
    if discarded:  # finished at once, and too short to keep
        return m.TeleopAck.answer(event, SERVICE, accepted=False, detail="; ".join(discarded), demo_id=before.demo_id)
    return answer(True, f"{before.demo_id} ended: published once perception has caught up", before.demo_id)
