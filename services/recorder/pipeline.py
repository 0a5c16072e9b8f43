"""What the recorder writes for each sample it receives: pure logic, no I/O.

A sample on a topic-table key is validated against the key's model (``model_validate_json``);
a valid payload is written as it arrived (no re-serialisation), an invalid one is counted
(logged once per key) and dropped. With Foxglove output on, robot states and object poses also
yield derived messages under Foxglove's well-known schemas, on extra channels.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pydantic import BaseModel

from schemas import foxglove
from schemas.base import Message
from schemas.topics import OBJECT_POSES, ROBOT_STATE, Topic
from services.bus.node import ValidationCounter, decode
from services.recording.layout import channel_specs


@dataclass(frozen=True)
class OutRecord:
    """One message to append: channel topic, payload bytes, sim time and sequence."""

    channel: str
    data: bytes
    publish_time_ns: int
    sequence: int


Deriver = Callable[[Message], list[tuple[str, BaseModel]]]
_DERIVED: dict[str, Deriver] = {
    ROBOT_STATE.key: foxglove.tool_poses,  # type: ignore[dict-item]
    OBJECT_POSES.key: foxglove.object_transforms,  # type: ignore[dict-item]
}


class RecordPipeline:
    """Turns ``(topic, payload)`` into the records to write."""

    def __init__(self, *, with_foxglove: bool, invalid: ValidationCounter) -> None:
        self.with_foxglove = with_foxglove
        self.invalid = invalid
        self.channels = channel_specs(with_foxglove=with_foxglove)

    def handle(self, topic: Topic, payload: bytes) -> list[OutRecord]:
        """The records for one sample; empty when the payload is invalid (counted)."""
        msg = decode(topic, payload, self.invalid)
        if msg is None:
            return []
        out = [OutRecord(topic.key, payload, msg.stamp_ns, msg.seq)]
        if self.with_foxglove:
            derive = _DERIVED.get(topic.key)
            if derive is not None:
                out.extend(
                    OutRecord(channel, model.model_dump_json().encode(), msg.stamp_ns, msg.seq)
                    for channel, model in derive(msg)
                )
        return out
