"""What the recorder writes for each sample it receives: pure logic, no I/O.

A sample on a topic-table key is validated against the key's model (``model_validate_json``);
a valid payload is written as it arrived (no re-serialisation), an invalid one is counted
(logged once per key) and dropped. With Foxglove output on, robot states, object poses, ground
truth, camera images and log lines also yield derived messages under Foxglove's well-known
schemas, on extra channels (:data:`schemas.foxglove.FOXGLOVE_CHANNELS`).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

from pydantic import BaseModel

from schemas import foxglove
from schemas.base import Message
from schemas.topics import GROUND_TRUTH, HEAD_IMAGE, LOG, OBJECT_POSES, ROBOT_STATE, Topic
from services.bus.node import ValidationCounter, decode
from services.recorder.foxglove_scene import SceneBuilder, Shapes
from services.recording.layout import channel_specs

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class OutRecord:
    """One message to append: channel topic, payload bytes, sim time and sequence."""

    channel: str
    data: bytes
    publish_time_ns: int
    sequence: int


Deriver = Callable[[Message], list[tuple[str, BaseModel]]]


def foxglove_derivers(shapes: Shapes) -> dict[str, Deriver]:
    """Topic key -> what it yields on the Foxglove channels (the scene remembers the task)."""
    scene = SceneBuilder(shapes)

    def objects(msg: Message) -> list[tuple[str, BaseModel]]:
        return [*foxglove.object_transforms(msg), *scene.objects(msg)]  # type: ignore[arg-type]

    return {
        ROBOT_STATE.key: foxglove.tool_poses,  # type: ignore[dict-item]
        OBJECT_POSES.key: objects,
        GROUND_TRUTH.key: scene.ground_truth,  # type: ignore[dict-item]
        HEAD_IMAGE.key: foxglove.camera_frames,  # type: ignore[dict-item]
        LOG.key: foxglove.log_record,  # type: ignore[dict-item]
    }


class RecordPipeline:
    """Turns ``(topic, payload)`` into the records to write."""

    def __init__(self, *, with_foxglove: bool, invalid: ValidationCounter, shapes: Shapes | None = None) -> None:
        self.with_foxglove = with_foxglove
        self.invalid = invalid
        self.channels = channel_specs(with_foxglove=with_foxglove)
        self._derivers = foxglove_derivers(shapes or Shapes()) if with_foxglove else {}
        #: topic key -> messages whose Foxglove counterparts could not be made (logged once per key)
        self.derive_failures: dict[str, int] = {}

    def handle(self, topic: Topic, payload: bytes) -> list[OutRecord]:
        """The records for one sample; empty when the payload is invalid (counted)."""
        msg = decode(topic, payload, self.invalid)
        if msg is None:
            return []
        out = [OutRecord(topic.key, payload, msg.stamp_ns, msg.seq)]
        derive = self._derivers.get(topic.key)
        if derive is not None:
            try:
                derived = [(channel, model.model_dump_json().encode()) for channel, model in derive(msg)]
            except Exception as exc:  # noqa: BLE001 - the source message is written all the same
                self.derive_failures[topic.key] = self.derive_failures.get(topic.key, 0) + 1
                if self.derive_failures[topic.key] == 1:
                    log.error("cannot derive the Foxglove messages of %s (the message itself is recorded): %r", topic.key, exc)
                derived = []
            out.extend(OutRecord(channel, data, msg.stamp_ns, msg.seq) for channel, data in derived)
        return out
