"""Teleop events sent and the acknowledgements (``TeleopAck``) they got back.

Every event names, in ``schemas.topics.TELEOP_ACTORS``, the services that act on it; each
answers with a TeleopAck carrying the event's ``event_id``. :class:`AckBook` keeps the recent
events with their answers; acknowledgements arrive on Zenoh's thread, so it is thread-safe.
Times (``now_s``) are the caller's (a monotonic clock of the terminal the person sits at).
"""

from __future__ import annotations

import threading
from collections import deque
from dataclasses import dataclass, field

from schemas import messages as m
from schemas import topics as T


@dataclass
class Sent:
    """One event and the answers it has had so far."""

    event: m.TeleopEvent
    sent_s: float
    answers: dict[str, m.TeleopAck] = field(default_factory=dict)

    @property
    def expected(self) -> tuple[str, ...]:
        return T.TELEOP_ACTORS[self.event.kind]

    @property
    def missing(self) -> tuple[str, ...]:
        return tuple(s for s in self.expected if s not in self.answers)

    @property
    def refused(self) -> list[m.TeleopAck]:
        return [a for a in self.answers.values() if not a.accepted]

    def overdue(self, now_s: float, timeout_s: float) -> bool:
        return bool(self.missing) and now_s - self.sent_s >= timeout_s


def no_answer(sent: Sent, timeout_s: float) -> str:
    """The sentence for services that did not answer ``sent`` within ``timeout_s``."""
    kind = sent.event.kind
    if not sent.answers:
        return (f"nobody acknowledged {kind} within {timeout_s:g} s: {' and '.join(sent.expected)} act on it "
                "(is the stack up? `lfd up`, then `lfd status`)")
    return f"no answer to {kind} from {' and '.join(sent.missing)} within {timeout_s:g} s (not running, or busy: `lfd status`)"


class AckBook:
    """The last ``keep`` events sent and their acknowledgements."""

    def __init__(self, keep: int = 64) -> None:
        self._sent: deque[Sent] = deque(maxlen=keep)
        self._by_id: dict[str, Sent] = {}
        self._changed = threading.Condition()
        self.version = 0  #: bumped on every change (a screen redraws when it moves)

    def sent(self, event: m.TeleopEvent, now_s: float) -> Sent:
        entry = Sent(event, now_s)
        with self._changed:
            if len(self._sent) == self._sent.maxlen:
                self._by_id.pop(self._sent[0].event.event_id, None)
            self._sent.append(entry)
            self._by_id[event.event_id] = entry
            self.version += 1
            self._changed.notify_all()
        return entry

    def answer(self, ack: m.TeleopAck) -> bool:
        """Record ``ack``; False when it answers no event of this book (another terminal's)."""
        with self._changed:
            entry = self._by_id.get(ack.event_id) if ack.event_id else None
            if entry is None:
                return False
            entry.answers[ack.service] = ack
            self.version += 1
            self._changed.notify_all()
        return True

    def entry(self, event_id: str) -> Sent | None:
        """The kept event of ``event_id`` (answers keep arriving into it)."""
        with self._changed:
            return self._by_id.get(event_id)

    def wait(self, entry: Sent, timeout_s: float) -> Sent:
        """Block until every service that acts on ``entry``'s event answered, or ``timeout_s``;
        a copy of it then (safe to read)."""
        with self._changed:
            self._changed.wait_for(lambda: not entry.missing, timeout_s)
            return Sent(entry.event, entry.sent_s, dict(entry.answers))

    def wait_change(self, version: int, timeout_s: float) -> int:
        """Block until the book changes from ``version`` (or ``timeout_s``); the new version."""
        with self._changed:
            self._changed.wait_for(lambda: self.version != version, timeout_s)
            return self.version

    def recent(self) -> list[Sent]:
        """The events kept, oldest first (copies of their answers: safe to read)."""
        with self._changed:
            return [Sent(s.event, s.sent_s, dict(s.answers)) for s in self._sent]
