"""The Foxglove channels of a recording, checked against foxglove-sdk's schemas.

``foxglove-sdk`` ships its well-known schemas as protobuf descriptors only (no JSON Schema
file in the wheel); :mod:`schemas.foxglove_jsonschema` renders them as JSON Schemas by
Foxglove's JSON conventions. Here:

- the rendering itself against what Foxglove publishes (bytes as base64, enums as integers,
  time as sec/nsec, every field required), and the strict schemas reject bad messages;
- a second check that does not go through that rendering: each message is rebuilt with the
  SDK's own classes (``foxglove.messages``: keyword arguments, nested types, enums), encoded by
  the SDK, decoded with the SDK's descriptor and compared with the JSON, field for field;
- every converter's output passes both;
- ``deploy/foxglove-layout.json`` is what :mod:`tools.foxglove_layout` makes, and names only
  channels a recording has;
- a real short session (router, simulator with its camera, perception, recorder: subprocesses)
  is recorded, and every message on every Foxglove channel of its MCAP file (read with the
  ``mcap`` library) passes both checks, the file declares exactly those
  schemas, and each source message has its Foxglove counterparts (none lost): an image and
  its calibration per camera frame, a ``Log`` per log line, a scene per object-pose and
  ground-truth message.
"""

from __future__ import annotations

import base64
import json
import subprocess
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path

import foxglove.messages as fm
import jsonschema
import pytest
from mcap.reader import make_reader

from schemas import foxglove as fg
from schemas import topics as T
from schemas.foxglove_jsonschema import FoxgloveSchemaError, json_schema
from schemas.geometry import Pose
from schemas.messages import (
    CameraImage,
    CameraIntrinsics,
    GroundTruthObject,
    GroundTruthPoses,
    LogLine,
    ObjectPose,
    ObjectPoses,
    SimControl,
)
from services.bus.config import BusConfig
from services.bus.node import Node, ValidationCounter, live_processes
from services.recorder.foxglove_scene import Shapes, ShapesError
from services.recorder.pipeline import RecordPipeline
from services.recording.layout import channel_specs
from tests.conftest import interrupt, wait_until_taking_everything
from tools.foxglove_layout import DEPLOYED_LAYOUT, layout_text
from tools.local_bus import REPO_ROOT

SHAPES_FILE = REPO_ROOT / "deploy" / "object-shapes.json"
MARKER_MAP_FILE = REPO_ROOT / "deploy" / "marker-map.json"


def validator(schema_name: str) -> jsonschema.Draft202012Validator:
    schema = json_schema(schema_name, strict=True)
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def errors_of(schema_name: str, message: dict) -> list[str]:
    return [f"{'/'.join(map(str, e.absolute_path)) or '(root)'}: {e.message}" for e in validator(schema_name).iter_errors(message)]


# --------------------------------------------------------------------------- the schemas


def test_the_sdk_schemas_follow_foxglove_json_conventions():
    image = json_schema("foxglove.CompressedImage")
    assert image["title"] == "foxglove.CompressedImage"
    assert image["properties"]["data"] == {"type": "string", "contentEncoding": "base64"}  # what Foxglove decodes images by
    assert image["required"] == ["timestamp", "frame_id", "data", "format"]
    assert image["properties"]["timestamp"]["title"] == "time"
    assert set(image["properties"]["timestamp"]["properties"]) == {"sec", "nsec"}
    log = json_schema("foxglove.Log")
    assert [(v["title"], v["const"]) for v in log["properties"]["level"]["oneOf"]] == [
        ("UNKNOWN", 0), ("DEBUG", 1), ("INFO", 2), ("WARNING", 3), ("ERROR", 4), ("FATAL", 5)
    ]
    assert log["properties"]["line"] == {"type": "integer", "minimum": 0}
    entity = json_schema("foxglove.SceneUpdate")["properties"]["entities"]["items"]
    assert entity["properties"]["lifetime"]["title"] == "duration"
    assert entity["properties"]["cubes"]["items"]["required"] == ["pose", "size", "color"]
    calibration = json_schema("foxglove.CameraCalibration")
    assert calibration["properties"]["K"] == {"type": "array", "items": {"type": "number"}}
    for name in set(fg.FOXGLOVE_CHANNELS.values()):
        jsonschema.Draft202012Validator.check_schema(json_schema(name, strict=True))


def test_unknown_schema_names_are_refused_clearly():
    with pytest.raises(FoxgloveSchemaError, match="not a well-known message of foxglove-sdk"):
        json_schema("foxglove.NoSuchThing")
    with pytest.raises(FoxgloveSchemaError):
        json_schema("lfd.v1.RobotState")


def test_the_strict_schemas_reject_wrong_messages():
    good = fg.Log(timestamp=fg.Time(sec=1, nsec=2), level=3, message="m", name="n", file="", line=0).model_dump(mode="json")
    assert errors_of("foxglove.Log", good) == []
    assert errors_of("foxglove.Log", {**good, "level": 9})  # not one of the enum's values
    assert errors_of("foxglove.Log", {**good, "level": "WARNING"})  # enums are integers in JSON
    assert errors_of("foxglove.Log", {**good, "timestamp": {"sec": 1, "nsec": 1_000_000_000}})
    assert errors_of("foxglove.Log", {**good, "timestamp": {"sec": 1}})
    assert errors_of("foxglove.Log", {k: v for k, v in good.items() if k != "name"})
    assert errors_of("foxglove.Log", {**good, "severity": 3})  # a misspelt field
    image = fg.CompressedImage(timestamp=fg.Time(sec=0, nsec=0), frame_id="c", data=bytes(range(256)), format="png").model_dump(mode="json")
    assert errors_of("foxglove.CompressedImage", image) == []
    urlsafe = base64.urlsafe_b64encode(bytes(range(256))).decode()
    assert urlsafe != image["data"] and errors_of("foxglove.CompressedImage", {**image, "data": urlsafe})  # not RFC 4648's alphabet
    # the published (non-strict) schema also requires every field
    assert list(jsonschema.Draft202012Validator(json_schema("foxglove.Log")).iter_errors({"message": "m"}))


# --------------------------------------------------------------------------- the SDK's own types


def _sdk_enum(full_name: str, number: int):
    """``foxglove.Log.Level`` 3 -> ``foxglove.messages.LogLevel.Warning``."""
    cls = getattr(fm, "".join(full_name.split(".")[1:]))
    members = [getattr(cls, a) for a in dir(cls) if not a.startswith("_") and isinstance(getattr(cls, a), cls)]
    matching = [m for m in members if m.value == number]
    assert matching, f"{full_name} has no value {number} in foxglove-sdk"
    return matching[0]


def to_sdk(message_name: str, doc: dict, pool):
    """The JSON message built with the SDK's own classes (keyword arguments, nested types, enums):
    a field the SDK does not have, or a value of the wrong type, raises."""
    descriptor = pool.FindMessageTypeByName(message_name)
    kwargs = {}
    for field in descriptor.fields:
        value = doc[field.name]
        repeated = field.is_repeated if hasattr(field, "is_repeated") else field.label == field.LABEL_REPEATED

        def one(v, field=field):
            if field.message_type is not None:
                full = field.message_type.full_name
                if full in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
                    return getattr(fm, full.rsplit(".", 1)[1])(sec=v["sec"], nsec=v["nsec"])
                return to_sdk(full, v, pool)
            if field.enum_type is not None:
                return _sdk_enum(field.enum_type.full_name, v)
            if field.type == field.TYPE_BYTES:
                return base64.b64decode(v, validate=True)
            return v

        kwargs[field.name] = [one(v) for v in value] if repeated else one(value)
    unknown = set(doc) - {f.name for f in descriptor.fields}
    assert not unknown, f"{message_name} has no fields {sorted(unknown)} in foxglove-sdk"
    return getattr(fm, message_name.rsplit(".", 1)[1])(**kwargs)


def from_protobuf(msg) -> dict:
    """A decoded protobuf message in Foxglove's JSON form (time as sec/nsec, bytes as base64)."""
    out = {}
    for field in msg.DESCRIPTOR.fields:
        value = getattr(msg, field.name)
        repeated = field.is_repeated if hasattr(field, "is_repeated") else field.label == field.LABEL_REPEATED

        def one(v, field=field):
            if field.message_type is not None:
                if field.message_type.full_name in ("google.protobuf.Timestamp", "google.protobuf.Duration"):
                    return {"sec": v.seconds, "nsec": v.nanos}
                return from_protobuf(v)
            if field.type == field.TYPE_BYTES:
                return base64.b64encode(v).decode()
            return v

        out[field.name] = [one(v) for v in value] if repeated else one(value)
    return out


class SdkRoundTrip:
    """JSON -> the SDK's message -> its protobuf encoding -> decoded with the SDK's descriptor -> JSON."""

    def __init__(self) -> None:
        self._pools: dict[str, object] = {}

    def __call__(self, schema_name: str, doc: dict) -> dict:
        from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

        if schema_name not in self._pools:
            pool = descriptor_pool.DescriptorPool()
            for f in descriptor_pb2.FileDescriptorSet.FromString(bytes(getattr(fm, schema_name.split(".")[1]).get_schema().data)).file:
                pool.Add(f)
            self._pools[schema_name] = pool
        pool = self._pools[schema_name]
        encoded = to_sdk(schema_name, doc, pool).encode()
        decoded = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema_name)).FromString(encoded)
        return from_protobuf(decoded)


def assert_same(got, want, path: str = "") -> None:
    """Exactly equal, saying where not (every Foxglove number here is a double or an integer)."""
    if isinstance(want, dict):
        assert isinstance(got, dict) and set(got) == set(want), f"{path}: fields {sorted(got)} != {sorted(want)}"
        for k in want:
            assert_same(got[k], want[k], f"{path}/{k}")
    elif isinstance(want, list):
        assert isinstance(got, list) and len(got) == len(want), f"{path}: {len(got)} items != {len(want)}"
        for i, (g, w) in enumerate(zip(got, want)):
            assert_same(g, w, f"{path}/{i}")
    else:
        assert got == want, f"{path}: {got!r} != {want!r}"


def test_the_sdk_round_trip_catches_what_it_should():
    trip = SdkRoundTrip()
    good = fg.Log(timestamp=fg.Time(sec=1, nsec=2), level=3, message="m", name="n", file="", line=7).model_dump(mode="json")
    assert trip("foxglove.Log", good) == good
    with pytest.raises(AssertionError, match="no fields"):
        trip("foxglove.Log", {**good, "severity": 1})
    with pytest.raises(AssertionError, match="no value 9"):
        trip("foxglove.Log", {**good, "level": 9})
    with pytest.raises(TypeError):
        trip("foxglove.Log", {**good, "line": "seven"})


# --------------------------------------------------------------------------- the converters


def _image(stamp_ns: int = 1_500_000_000) -> CameraImage:
    return CameraImage(
        stamp_ns=stamp_ns,
        intrinsics=CameraIntrinsics(width=64, height=48, fx=50.0, fy=51.0, cx=32.0, cy=24.0, distortion=[0.1, 0.0, 0.0, 0.0, 0.0]),
        torso_from_camera=Pose.from_list([0.1, 0.0, 0.4, 0.0, 0.0, 0.0, 1.0]),
        color_encoding="png",
        color=b"\x89PNG not really",
    )


def test_every_converter_output_validates_and_keeps_the_source():
    shapes = Shapes.load(SHAPES_FILE)
    pipe = RecordPipeline(with_foxglove=True, invalid=ValidationCounter(), shapes=shapes)
    truth = GroundTruthPoses(
        stamp_ns=3, task="pick-place", objects=[GroundTruthObject(name="red_block", torso_from_object=Pose.from_list([0.6, 0, -0.2, 0, 0, 0, 1]))]
    )
    poses = ObjectPoses(
        stamp_ns=4,
        objects=[
            ObjectPose(name="red_block", torso_from_object=Pose.from_list([0.6, 0, -0.2, 0, 0, 0, 1]), visible=True),
            ObjectPose(name="green_block"),
        ],
    )
    line = LogLine(stamp_ns=5, service="planner", level="WARNING", logger="planner.fsa", message="no edge")
    records = (
        pipe.handle(T.HEAD_IMAGE, _image().model_dump_json().encode())
        + pipe.handle(T.GROUND_TRUTH, truth.model_dump_json().encode())
        + pipe.handle(T.OBJECT_POSES, poses.model_dump_json().encode())
        + pipe.handle(T.LOG, line.model_dump_json().encode())
    )
    by_channel = defaultdict(list)
    for r in records:
        by_channel[r.channel].append(json.loads(r.data))
    for channel, messages in by_channel.items():
        if channel in fg.FOXGLOVE_CHANNELS:
            for message in messages:
                assert errors_of(fg.FOXGLOVE_CHANNELS[channel], message) == [], channel
                assert_same(SdkRoundTrip()(fg.FOXGLOVE_CHANNELS[channel], message), message)
    (image,) = by_channel[fg.CAMERA_IMAGE_CHANNEL]
    assert base64.b64decode(image["data"]) == b"\x89PNG not really" and image["format"] == "png"
    assert image["timestamp"] == {"sec": 1, "nsec": 500_000_000} and image["frame_id"] == "head_camera_optical"
    (calibration,) = by_channel[fg.CAMERA_CALIBRATION_CHANNEL]
    assert calibration["K"] == [50.0, 0.0, 32.0, 0.0, 51.0, 24.0, 0.0, 0.0, 1.0] and len(calibration["P"]) == 12
    assert calibration["distortion_model"] == "plumb_bob" and calibration["D"] == [0.1, 0.0, 0.0, 0.0, 0.0]
    (camera_tf,) = by_channel[fg.CAMERA_TF_CHANNEL]
    assert camera_tf["child_frame_id"] == "head_camera_optical" and camera_tf["translation"]["z"] == 0.4
    (table,) = by_channel[fg.TABLE_SCENE_CHANNEL]
    assert [e["id"] for e in table["entities"]] == ["table/table"]
    table_box = shapes.fixed("pick-place")["table"].boxes[0]
    assert table["entities"][0]["cubes"][0]["size"]["z"] == pytest.approx(2 * table_box.half_extents_m[2])
    (scene,) = by_channel[fg.OBJECTS_SCENE_CHANNEL]
    assert [e["id"] for e in scene["entities"]] == ["objects/red_block"] and [d["id"] for d in scene["deletions"]] == ["objects/green_block"]
    red = shapes.shape("red_block", "pick-place").boxes[0]
    assert scene["entities"][0]["cubes"][0]["size"]["x"] == pytest.approx(2 * red.half_extents_m[0])
    (log,) = by_channel[fg.LOG_CHANNEL]
    assert log["level"] == 3 and log["name"] == "planner/planner.fsa" and log["message"] == "no edge"


def test_a_failing_converter_keeps_the_source_message_and_says_so(caplog):
    pipe = RecordPipeline(with_foxglove=True, invalid=ValidationCounter())
    pipe._derivers[T.LOG.key] = lambda msg: 1 / 0  # a converter bug
    line = LogLine(stamp_ns=5, service="planner", level="INFO", logger="p", message="m")
    records = pipe.handle(T.LOG, line.model_dump_json().encode())
    assert [r.channel for r in records] == [T.LOG.key]
    assert pipe.derive_failures == {T.LOG.key: 1}
    assert "cannot derive the Foxglove messages of lfd/v1/log/lines" in caplog.text


def test_a_bad_shapes_file_says_which_and_why(tmp_path):
    with pytest.raises(ShapesError, match="cannot read the object shapes .*missing.json.*lfd markers --shapes"):
        Shapes.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text('{"pick-place": {"table": {"boxes": [{}]}}}')
    with pytest.raises(ShapesError, match="not an `lfd markers --shapes` document"):
        Shapes.load(bad)


# --------------------------------------------------------------------------- the layout


def test_the_deployed_layout_is_current_and_names_recorded_channels():
    assert (REPO_ROOT / DEPLOYED_LAYOUT).read_text() == layout_text(), "regenerate it: python -m tools.foxglove_layout"
    doc = json.loads(layout_text())
    panels = []

    def walk(node):
        if isinstance(node, dict):
            if node.get("type") == "panel":
                panels.append(node)
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    walk(doc)
    assert {p["panelType"] for p in panels} == {"ThreeDee", "Image", "Plot", "Log"}
    recorded = {s.topic for s in channel_specs(with_foxglove=True)}
    three_d = next(p for p in panels if p["panelType"] == "ThreeDee")
    assert set(three_d["config"]["topics"]) <= recorded
    assert {fg.TABLE_SCENE_CHANNEL, fg.OBJECTS_SCENE_CHANNEL, fg.LEFT_TOOL_CHANNEL, fg.RIGHT_TOOL_CHANNEL} <= set(three_d["config"]["topics"])
    image = next(p for p in panels if p["panelType"] == "Image")["config"]["imageMode"]
    assert (image["imageTopic"], image["calibrationTopic"]) == (fg.CAMERA_IMAGE_CHANNEL, fg.CAMERA_CALIBRATION_CHANNEL)
    assert next(p for p in panels if p["panelType"] == "Log")["config"]["topicToRender"] == fg.LOG_CHANNEL
    plots = [s["value"] for s in next(p for p in panels if p["panelType"] == "Plot")["config"]["paths"]]
    assert plots == [f"{T.ROBOT_STATE.key}.left.gripper_opening_m", f"{T.ROBOT_STATE.key}.right.gripper_opening_m"]


# --------------------------------------------------------------------------- a real session

#: sim time to record, s (the camera and ground truth at 5 Hz: about 10 frames)
SESSION_SIM_S = 2.0
CAMERA_HZ = 5


def _spawn(args: list[str], log_path: Path) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", *args], cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=log_path.open("wb"))


def _tails(paths: list[Path]) -> str:
    return "\n".join(f"--- {p.name}:\n{p.read_text(errors='replace')[-3000:]}" for p in paths if p.exists())


def _record_session(endpoint: str, out: Path) -> Path:
    logs = [out / f"{name}.stderr" for name in ("recorder", "simulator", "perception")]
    bus = ["--connect", endpoint, "--session", "fox"]
    procs: list[subprocess.Popen] = []
    counts: Counter[str] = Counter()
    with Node("test-foxglove", BusConfig(connect=[endpoint])) as node:
        for topic in (T.HEAD_IMAGE, T.OBJECT_POSES, T.GROUND_TRUTH):
            node.subscribe_raw(topic.key, lambda key, payload: counts.update([key]))
        # all three start at once (SAPIEN and perception take a while); the simulator waits paused
        # until the recorder takes everything and perception is up
        recorder = _spawn(["services.recorder", *bus, "--out", str(out), "--object-shapes", str(SHAPES_FILE)], logs[0])
        procs.append(recorder)
        try:
            procs.append(_spawn(["services.perception", *bus, "--marker-map", str(MARKER_MAP_FILE)], logs[2]))
            procs.append(
                _spawn(
                    ["services.simulator", *bus, "--task", "pick-place", "--config", "seed-0", "--camera-rate", str(CAMERA_HZ), "--paused"],
                    logs[1],
                )
            )
            wait_until_taking_everything(node, ["recorder"])
            deadline = time.monotonic() + 120
            while not {"simulator", "perception"} <= {service for service, _ in live_processes(node.session)}:
                assert time.monotonic() < deadline, f"the simulator or perception never came up\n{_tails(logs)}"
                assert all(p.poll() is None for p in procs), f"a service exited\n{_tails(logs)}"
                time.sleep(0.2)
            control = node.publisher(T.SIM_CONTROL)
            assert control.wait_for_subscribers(60.0), "the simulator never subscribed to sim control"
            control.publish(SimControl(stamp_ns=0, command="resume"))
            wanted = int(SESSION_SIM_S * CAMERA_HZ)
            deadline = time.monotonic() + 60
            while counts[T.OBJECT_POSES.key] < wanted or counts[T.GROUND_TRUTH.key] < wanted:
                assert time.monotonic() < deadline, f"the session never got going: {dict(counts)}\n{_tails(logs)}"
                assert all(p.poll() is None for p in procs), f"a service exited\n{_tails(logs)}"
                time.sleep(0.1)
            node.publisher(T.LOG).publish(LogLine(stamp_ns=1, service="test", level="WARNING", logger="foxglove", message="a warning"))
            for proc in reversed(procs[1:]):  # the producers first, then the recorder finishes its file
                assert interrupt(proc) == 0, _tails(logs)
            time.sleep(0.5)
            assert interrupt(recorder) == 0, _tails(logs)
        finally:
            for proc in procs:
                if proc.poll() is None:
                    proc.kill()
    return out / "fox.mcap"


def test_a_recorded_session_validates_against_the_sdk_schemas(router_endpoint, tmp_path):
    started = time.monotonic()
    path = _record_session(router_endpoint, tmp_path)
    record_s = time.monotonic() - started
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, "the recorder did not finish the file"
        foxglove_channels = {c.topic: c for c in summary.channels.values() if c.topic in fg.FOXGLOVE_CHANNELS}
        assert set(foxglove_channels) == set(fg.FOXGLOVE_CHANNELS)
        for channel in foxglove_channels.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.name == fg.FOXGLOVE_CHANNELS[channel.topic] and schema.encoding == "jsonschema"
            assert channel.message_encoding == "json"
            assert json.loads(schema.data) == json_schema(schema.name), f"{channel.topic} declares another schema than foxglove-sdk's"
        counts: Counter[str] = Counter()
        sources: dict[str, list[dict]] = defaultdict(list)
        derived: dict[str, list[dict]] = defaultdict(list)
        failures: list[str] = []
        validators = {name: validator(name) for name in set(fg.FOXGLOVE_CHANNELS.values())}
        trip = SdkRoundTrip()
        for schema, channel, message in reader.iter_messages():
            counts[channel.topic] += 1
            doc = json.loads(message.data)
            if channel.topic in fg.FOXGLOVE_CHANNELS:
                for error in validators[schema.name].iter_errors(doc):
                    failures.append(f"{channel.topic} #{counts[channel.topic]} ({schema.name}) at {'/'.join(map(str, error.absolute_path)) or '(root)'}: {error.message}")
                try:
                    assert_same(trip(schema.name, doc), doc)
                except (AssertionError, TypeError, ValueError) as exc:
                    failures.append(f"{channel.topic} #{counts[channel.topic]} ({schema.name}) does not survive foxglove-sdk's encoder: {exc}")
                derived[channel.topic].append(doc)
            elif channel.topic in (T.HEAD_IMAGE.key, T.LOG.key, T.OBJECT_POSES.key, T.GROUND_TRUTH.key):
                sources[channel.topic].append(doc)
    assert failures == [], f"{len(failures)} Foxglove messages do not match foxglove-sdk's schemas, first ones:\n" + "\n".join(failures[:20])
    n_images = len(sources[T.HEAD_IMAGE.key])
    assert n_images >= int(SESSION_SIM_S * CAMERA_HZ)
    assert len(derived[fg.CAMERA_IMAGE_CHANNEL]) == len(derived[fg.CAMERA_CALIBRATION_CHANNEL]) == len(derived[fg.CAMERA_TF_CHANNEL]) == n_images
    for source, image, calibration in zip(sources[T.HEAD_IMAGE.key], derived[fg.CAMERA_IMAGE_CHANNEL], derived[fg.CAMERA_CALIBRATION_CHANNEL]):
        data = base64.b64decode(image["data"], validate=True)  # standard base64 (the bus's is URL-safe)
        assert data == base64.urlsafe_b64decode(source["color"]) and image["format"] == source["color_encoding"]
        assert data[:4] in (b"\x89PNG", b"\xff\xd8\xff\xe0", b"\xff\xd8\xff\xdb")
        k = source["intrinsics"]
        assert calibration["K"] == [k["fx"], 0.0, k["cx"], 0.0, k["fy"], k["cy"], 0.0, 0.0, 1.0]
        assert (calibration["width"], calibration["height"]) == (k["width"], k["height"])
    assert len(derived[fg.LOG_CHANNEL]) == len(sources[T.LOG.key]) >= 2  # the probes and the warning
    assert any(d["level"] == 3 and d["message"] == "a warning" for d in derived[fg.LOG_CHANNEL])
    assert len(derived[fg.OBJECTS_SCENE_CHANNEL]) == len(sources[T.OBJECT_POSES.key]) >= int(SESSION_SIM_S * CAMERA_HZ)
    assert len(derived[fg.GROUND_TRUTH_SCENE_CHANNEL]) == len(derived[fg.TABLE_SCENE_CHANNEL]) == len(sources[T.GROUND_TRUTH.key])
    assert {e["id"] for d in derived[fg.TABLE_SCENE_CHANNEL] for e in d["entities"]} == {"table/table"}
    assert {e["id"] for d in derived[fg.GROUND_TRUTH_SCENE_CHANNEL] for e in d["entities"]} == {"ground_truth/red_block", "ground_truth/green_block"}
    seen = {e["id"] for d in derived[fg.OBJECTS_SCENE_CHANNEL] for e in d["entities"]}
    assert seen <= {"objects/red_block", "objects/green_block"} and seen, "perception saw no object"
    assert counts[fg.LEFT_TOOL_CHANNEL] == counts[fg.RIGHT_TOOL_CHANNEL] == counts[T.ROBOT_STATE.key] > 0
    print(
        f"\nrecorded and validated in {time.monotonic() - started:.1f} s (recording {record_s:.1f} s); file {path.stat().st_size / 1e6:.2f} MB; "
        f"{sum(counts[c] for c in fg.FOXGLOVE_CHANNELS)} Foxglove messages: " + ", ".join(f"{c} {counts[c]}" for c in sorted(fg.FOXGLOVE_CHANNELS))
    )


def test_the_recorder_refuses_a_named_shapes_file_it_cannot_read(tmp_path):
    # the shapes load before the bus is joined: no router needed, and nothing is written
    proc = subprocess.run(
        [sys.executable, "-m", "services.recorder", "--out", str(tmp_path), "--object-shapes", str(tmp_path / "nope.json")],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 1
    assert "cannot read the object shapes" in proc.stderr and "nope.json" in proc.stderr and "lfd markers --shapes" in proc.stderr
    assert list(tmp_path.iterdir()) == []
