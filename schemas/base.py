"""Base classes shared by every message on the bus."""

from __future__ import annotations

from typing import ClassVar

from pydantic import BaseModel, ConfigDict, Field

#: Version of the wire contract. The major number is part of every topic key (``lfd/v1/...``);
#: a minor bump adds optional fields, each marked ``json_schema_extra={"since": "1.<n>"}``
#: (1.1: ``Segmentation.object_poses_at_start``; 1.2: the topics ``bus/presence``,
#: ``recorder/gap`` and ``planner/decision``, ``TeleopEvent.method``, the learned FSA's
#: ``TaskFSA`` fields, ``SegmentRequest.library_demo_ids`` and ``Segmentation.library_skills``,
#: ``Demonstration.correction_start_ns`` and ``correction_node``, the topic ``teleop/ack``
#: (``TeleopAck``), ``TeleopEvent.event_id``, ``TaskFSA.corrections`` and ``FsaEdge.corrections``; 1.3: the
#: ``assist`` sim control with ``SimControl.object`` and ``offset_m``; 1.4: the ``camera_error`` sim control;
#: 1.5: ``RobotState.joint_efforts_nm``; 1.6: ``PlannerDecision.passed``; 1.7: the topic
#: ``perception/control`` (``PerceptionControl``, the ``object_error``)).
SCHEMA_VERSION = "1.7"
SCHEMA_MAJOR = int(SCHEMA_VERSION.split(".")[0])


def version_tuple(version: str) -> tuple[int, int]:
    """``"1.1"`` -> ``(1, 1)``; ValueError on anything else."""
    major, minor = version.split(".")[:2]
    return int(major), int(minor)


def fields_since(model: type["Message"], version: str) -> tuple[str, ...]:
    """Top-level fields of ``model`` added to the wire contract after ``version`` (their
    ``since`` mark is newer): a message recorded at ``version`` cannot have them."""
    recorded = version_tuple(version)
    out = []
    for name, info in model.model_fields.items():
        extra = info.json_schema_extra if isinstance(info.json_schema_extra, dict) else {}
        since = extra.get("since")
        if isinstance(since, str) and version_tuple(since) > recorded:
            out.append(name)
    return tuple(out)


class Message(BaseModel):
    """A message on the bus.

    ``stamp_ns`` is sim time in nanoseconds (never wall time); ``seq`` counts the messages
    of one publisher on one key, from 0. Bytes fields travel base64-encoded in JSON.
    """

    model_config = ConfigDict(
        extra="forbid",
        frozen=False,
        ser_json_bytes="base64",
        val_json_bytes="base64",
        ser_json_inf_nan="strings",
    )

    #: Fields that carry wall-clock or host-specific values; replay comparison skips them.
    WALL_CLOCK_FIELDS: ClassVar[frozenset[str]] = frozenset()

    stamp_ns: int = Field(ge=0, description="sim time of the data in this message, ns")
    seq: int = Field(default=0, ge=0, description="per-publisher sequence number on this key")
