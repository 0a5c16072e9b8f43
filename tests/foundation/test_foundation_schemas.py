import json

import pytest
from pydantic import ValidationError

from schemas import messages as m
from schemas.geometry import Pose
from schemas.topics import (
    BY_MODEL,
    SERVICES,
    TOPICS,
    UnknownTopicError,
    consumed_by,
    produced_by,
    topic,
)


def test_every_key_is_versioned_and_unique():
    keys = [t.key for t in TOPICS]
    assert len(keys) == len(set(keys))
    assert all(k.startswith("lfd/v1/") for k in keys)
    assert len(BY_MODEL) == len(TOPICS), "one model per topic family"


def test_every_model_has_stamp_and_seq_and_a_json_schema():
    for t in TOPICS:
        fields = t.model.model_fields
        assert "stamp_ns" in fields and "seq" in fields, t.model
        schema = t.model.model_json_schema()
        assert schema["type"] == "object"
        json.dumps(schema)


def test_producers_and_consumers_are_known_services():
    for t in TOPICS:
        for s in t.producers + t.consumers:
            assert s in SERVICES, (t.key, s)


def test_routing_is_derived_from_the_table():
    assert topic("lfd/v1/camera/head") in consumed_by("perception")
    assert set(consumed_by("recorder")) == set(TOPICS)
    assert topic("lfd/v1/robot/joint_command") in produced_by("executor")
    with pytest.raises(UnknownTopicError, match="known topics"):
        topic("lfd/v1/nope")
    with pytest.raises(UnknownTopicError, match="known services"):
        consumed_by("nobody")


def test_bytes_round_trip_as_base64_json():
    img = m.CameraImage(
        stamp_ns=5,
        intrinsics=m.CameraIntrinsics(width=640, height=480, fx=525, fy=525, cx=319.5, cy=239.5),
        torso_from_camera=Pose(),
        color_encoding="png",
        color=b"\x89PNG\x00\xff",
    )
    text = img.model_dump_json()
    assert "iVBORwD_" in text  # URL-safe base64 of the bytes (pydantic's base64 mode)
    assert m.CameraImage.model_validate_json(text) == img


def test_invalid_payloads_are_rejected():
    with pytest.raises(ValidationError):
        m.TeleopEvent.model_validate_json(b'{"stamp_ns": 1, "kind": "explode"}')
    with pytest.raises(ValidationError):
        m.TeleopEvent.model_validate_json(b'{"stamp_ns": -1, "kind": "stop"}')
    with pytest.raises(ValidationError):
        m.TeleopEvent.model_validate_json(b'{"stamp_ns": 1, "kind": "stop", "extra": 1}')


def test_pose_list_round_trip():
    values = [0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0]
    assert Pose.from_list(values).as_list() == values
    with pytest.raises(ValueError, match="7 numbers"):
        Pose.from_list([1, 2, 3])


def test_schemas_dump_cli(tmp_path):
    from tools.cli import main

    assert main(["schemas", "dump", str(tmp_path)]) == 0
    table = json.loads((tmp_path / "topics.json").read_text())
    assert len(table["topics"]) == len(TOPICS)
    for row in table["topics"]:
        assert (tmp_path / row["schema"]).exists()


def test_every_teleop_event_kind_has_its_acknowledging_services():
    import typing

    from schemas.topics import TELEOP_ACK, TELEOP_ACTORS, TELEOP_EVENT

    assert set(TELEOP_ACTORS) == set(typing.get_args(m.TeleopEventKind))
    for kind, services in TELEOP_ACTORS.items():
        assert services and set(services) <= set(TELEOP_EVENT.consumers), kind
    assert {s for services in TELEOP_ACTORS.values() for s in services} == set(TELEOP_ACK.producers)
    assert TELEOP_ACK.since == "1.2" and m.TeleopEvent.model_fields["event_id"].json_schema_extra == {"since": "1.2"}
