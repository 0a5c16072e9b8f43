"""services.recording (the MCAP writer: rotation, flush, log times; the salvaging reader; version
checks) and the recorder's pipeline, without a bus."""

from __future__ import annotations

import json
import logging
import shutil
from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from schemas import foxglove
from schemas import topics as T
from schemas.base import SCHEMA_MAJOR, SCHEMA_VERSION
from schemas.geometry import Pose
from schemas.messages import ArmState, Clock, ObjectPose, ObjectPoses, RobotState, TeleopEvent
from services.bus.node import ValidationCounter
from services.recorder.pipeline import RecordPipeline
from services.recording import (
    CHANNELS_METADATA,
    SESSION_METADATA,
    LogTimeAssigner,
    McapReadError,
    McapWriteError,
    SchemaVersionError,
    SessionWriter,
    channel_specs,
    read_file,
    read_recording,
)


def _clock(i: int) -> bytes:
    return Clock(stamp_ns=1000 * (i // 3), seq=i, control_period_ns=1000).model_dump_json().encode()


def _writer(tmp_path: Path, **kw) -> SessionWriter:
    opts = dict(
        directory=tmp_path,
        session_id="s",
        channels=channel_specs(with_foxglove=True),
        rotate_size_bytes=10**9,
        chunk_size_bytes=8192,
    )
    opts.update(kw)
    return SessionWriter(**opts)


def _write_clocks(w: SessionWriter, n: int, *, start: int = 0, times: LogTimeAssigner | None = None) -> None:
    times = times or LogTimeAssigner(lambda: 5)
    for i in range(start, start + n):
        w.write(T.CLOCK.key, _clock(i), log_time_ns=times.assign(), publish_time_ns=1000 * (i // 3), sequence=i)


def test_log_times_strictly_increase_when_the_clock_stalls_or_steps_back():
    readings = iter([100, 100, 100, 90, 250, 250])
    times = LogTimeAssigner(lambda: next(readings))
    assert [times.assign() for _ in range(6)] == [100, 101, 102, 103, 250, 251]
    assert times.assign(received_ns=10) == 252


def test_round_trip_keeps_bytes_order_times_and_schemas(tmp_path):
    with _writer(tmp_path) as w:
        _write_clocks(w, 1000)
        event = TeleopEvent(stamp_ns=0, seq=7, kind="stop").model_dump_json().encode()
        w.write(T.TELEOP_EVENT.key, event, log_time_ns=10**6, publish_time_ns=0, sequence=7)
    rec = read_recording(tmp_path / "s.mcap")
    assert rec.intact and rec.reports[0].finished
    assert rec.reports[0].messages_expected == 1001
    clocks = [m for m in rec.messages if m.topic == T.CLOCK.key]
    assert [m.data for m in clocks] == [_clock(i) for i in range(1000)]  # equal stamps keep their order
    assert [m.sequence for m in clocks] == list(range(1000))
    assert clocks[3].publish_time_ns == 1000
    assert rec.messages[-1].data == event
    assert rec.channels[T.CLOCK.key].schema_name == "lfd.v1.Clock"
    assert rec.reports[0].metadata[SESSION_METADATA]["session_id"] == "s"
    # the official reader agrees: jsonschema + json, zstd chunks, a summary
    with open(tmp_path / "s.mcap", "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics.message_count == 1001
        assert {s.encoding for s in summary.schemas.values()} == {"jsonschema"}
        assert {c.message_encoding for c in summary.channels.values()} == {"json"}
        assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}
        schema = next(s for s in summary.schemas.values() if s.name == "lfd.v1.Clock")
        assert json.loads(schema.data) == Clock.model_json_schema()
        assert "foxglove.PoseInFrame" in {s.name for s in summary.schemas.values()}


def test_rotation_by_size_names_files_with_an_index(tmp_path):
    with _writer(tmp_path, rotate_size_bytes=30_000, chunk_size_bytes=4096) as w:
        _write_clocks(w, 6000)
        paths = list(w.paths)
    assert paths[0].name == "s.mcap" and paths[1].name == "s.001.mcap" and len(paths) >= 3
    assert sorted(tmp_path.iterdir()) == sorted(paths)
    rec = read_recording(paths)
    assert rec.intact and all(r.finished for r in rec.reports)
    assert [m.sequence for m in rec.messages] == list(range(6000))


def test_existing_session_file_is_never_overwritten(tmp_path):
    (tmp_path / "s.mcap").write_bytes(b"precious")
    with _writer(tmp_path) as w:
        _write_clocks(w, 3)
    assert (tmp_path / "s.mcap").read_bytes() == b"precious"
    assert len(read_file(tmp_path / "s.001.mcap")[0]) == 3


def test_unknown_channel_and_bad_options_are_errors(tmp_path):
    with pytest.raises(McapWriteError, match="unknown compression"):
        _writer(tmp_path, compression="bz2")
    with _writer(tmp_path) as w, pytest.raises(McapWriteError, match="no channel"):
        w.write("lfd/v1/nope", b"{}", log_time_ns=0, publish_time_ns=0, sequence=0)


def _killed_copy(tmp_path: Path, n_flushed: int, n_unflushed: int) -> Path:
    """A file as a SIGKILL leaves it: flushed chunks on disk, no summary, no footer."""
    w = _writer(tmp_path / "live")
    w.open()
    times = LogTimeAssigner(lambda: 5)
    _write_clocks(w, n_flushed, times=times)
    w.flush()
    _write_clocks(w, n_unflushed, start=n_flushed, times=times)  # still in the open chunk
    killed = tmp_path / "killed.mcap"
    shutil.copyfile(w.paths[0], killed)
    w.close()
    return killed


def test_unfinished_file_from_a_killed_writer_is_read_completely(tmp_path):
    killed = _killed_copy(tmp_path, 2000, 10)
    msgs, _, report = read_file(killed)
    assert not report.finished and report.intact
    assert [m.sequence for m in msgs] == list(range(len(msgs)))
    assert len(msgs) == 2000  # everything flushed; the open chunk was never written


def test_truncated_file_salvages_every_complete_chunk(tmp_path):
    with _writer(tmp_path) as w:
        _write_clocks(w, 3000)
    full = (tmp_path / "s.mcap").read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full[: len(full) // 2])
    msgs, _, report = read_file(cut)
    assert not report.finished
    assert 0 < len(msgs) < 3000
    assert [m.sequence for m in msgs] == list(range(len(msgs)))  # a clean prefix
    assert any("partial record" in d for d in report.damage) or report.notes


def _chunk_offsets(path: Path) -> list[tuple[int, int]]:
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    return [(ci.chunk_start_offset, ci.chunk_length) for ci in summary.chunk_indexes]


def test_corrupt_chunk_loses_only_its_messages_and_counts_them(tmp_path):
    with _writer(tmp_path) as w:
        _write_clocks(w, 3000)
    path = tmp_path / "s.mcap"
    chunks = _chunk_offsets(path)
    assert len(chunks) >= 4
    start, length = chunks[2]
    data = bytearray(path.read_bytes())
    for i in range(start + length - 200, start + length - 100):  # inside the compressed data
        data[i] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    msgs, _, report = read_file(bad)
    assert report.finished and not report.intact
    assert report.chunks_lost == 1
    assert report.messages_lost == 3000 - len(msgs) > 0
    seqs = [m.sequence for m in msgs]
    assert seqs == sorted(seqs) and seqs[0] == 0 and seqs[-1] == 2999
    assert "damaged" in report.status_line()


def test_garbage_over_a_record_header_resynchronises_on_the_next_chunk(tmp_path):
    with _writer(tmp_path) as w:
        _write_clocks(w, 3000)
    path = tmp_path / "s.mcap"
    chunks = _chunk_offsets(path)
    start, _ = chunks[1]
    data = bytearray(path.read_bytes())
    data[start : start + 40] = b"\xee" * 40  # opcode, length and chunk header destroyed
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    msgs, _, report = read_file(bad)
    assert not report.intact and any("resynchronised" in d for d in report.damage)
    seqs = [m.sequence for m in msgs]
    assert seqs[0] == 0 and seqs[-1] == 2999 and len(seqs) < 3000


def test_channels_survive_losing_the_chunk_that_declared_them(tmp_path):
    with _writer(tmp_path) as w:
        _write_clocks(w, 3000)
    path = tmp_path / "s.mcap"
    start, length = _chunk_offsets(path)[0]  # carries the schema and channel records
    data = bytearray(path.read_bytes())
    data[start + length - 50] ^= 0xFF
    data = data[: _chunk_offsets(path)[-1][0]]  # and no summary to fall back on
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    msgs, channels, report = read_file(bad)
    assert msgs and all(m.topic == T.CLOCK.key for m in msgs)
    assert channels[T.CLOCK.key].schema_name == "lfd.v1.Clock"
    assert report.metadata[CHANNELS_METADATA]


def test_unreadable_files_raise_a_clear_error(tmp_path):
    with pytest.raises(McapReadError, match="no such file"):
        read_file(tmp_path / "missing.mcap")
    (tmp_path / "text.mcap").write_text("hello")
    with pytest.raises(McapReadError, match="not an MCAP file"):
        read_file(tmp_path / "text.mcap")


def test_major_version_mismatch_is_refused(tmp_path):
    path = tmp_path / "old.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        w.add_metadata(SESSION_METADATA, {"schema_version": "0.9", "session_id": "x", "file_index": "0"})
        w.finish()
    with pytest.raises(SchemaVersionError, match="major"):
        read_file(path)


def test_minor_version_mismatch_is_read_with_a_warning(tmp_path, caplog):
    path = tmp_path / "newer.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        w.add_metadata(SESSION_METADATA, {"schema_version": f"{SCHEMA_MAJOR}.99", "session_id": "x", "file_index": "0"})
        w.finish()
    with caplog.at_level(logging.WARNING, logger="services.recording"):
        msgs, _, report = read_file(path)
    assert msgs == [] and report.finished
    assert [r.levelno for r in caplog.records] == [logging.WARNING]
    assert f"v{SCHEMA_MAJOR}.99" in caplog.text and f"v{SCHEMA_VERSION}" in caplog.text
    caplog.clear()
    with _writer(tmp_path / "own") as own:  # this build's own files: no warning
        _write_clocks(own, 3)
    with caplog.at_level(logging.WARNING, logger="services.recording"):
        read_file(own.paths[0])
    assert caplog.records == []


# --------------------------------------------------------------------------- pipeline


def _robot_state() -> RobotState:
    arm = ArmState(torso_from_tool=Pose.from_list([0.1, 0.2, 0.3, 0, 0, 0, 1]), gripper_opening_m=0.02)
    return RobotState(
        stamp_ns=2_500_000_000, seq=4, joint_names=["a"], joint_positions_rad=[0.0], joint_velocities_rad_s=[0.0],
        left=arm, right=arm,
    )


def test_pipeline_writes_valid_payloads_verbatim_and_drops_invalid_ones():
    invalid = ValidationCounter()
    pipe = RecordPipeline(with_foxglove=False, invalid=invalid)
    payload = b'{"stamp_ns": 5, "seq": 2, "control_period_ns": 10}'  # not pydantic's own formatting
    (rec,) = pipe.handle(T.CLOCK, payload)
    assert rec.data == payload and rec.publish_time_ns == 5 and rec.sequence == 2
    assert pipe.handle(T.CLOCK, b'{"stamp_ns": -1, "control_period_ns": 10}') == []
    assert pipe.handle(T.CLOCK, b"\xff not json") == []
    assert invalid.counts[T.CLOCK.key] == 2


def test_pipeline_derives_foxglove_poses_and_transforms():
    pipe = RecordPipeline(with_foxglove=True, invalid=ValidationCounter())
    records = pipe.handle(T.ROBOT_STATE, _robot_state().model_dump_json().encode())
    assert [r.channel for r in records] == [T.ROBOT_STATE.key, foxglove.LEFT_TOOL_CHANNEL, foxglove.RIGHT_TOOL_CHANNEL]
    pose = foxglove.PoseInFrame.model_validate_json(records[1].data)
    assert pose.timestamp.sec == 2 and pose.timestamp.nsec == 500_000_000
    assert pose.frame_id == foxglove.TORSO_FRAME and pose.pose.position.z == 0.3
    poses = ObjectPoses(
        stamp_ns=1,
        objects=[ObjectPose(name="red_block", torso_from_object=Pose.from_list([1, 2, 3, 0, 0, 0, 1])), ObjectPose(name="unseen")],
    )
    records = pipe.handle(T.OBJECT_POSES, poses.model_dump_json().encode())
    assert [r.channel for r in records] == [T.OBJECT_POSES.key, foxglove.OBJECTS_TF_CHANNEL, foxglove.OBJECTS_SCENE_CHANNEL]
    tf = foxglove.FrameTransform.model_validate_json(records[1].data)
    assert tf.child_frame_id == "red_block" and tf.translation.y == 2.0
    scene = foxglove.SceneUpdate.model_validate_json(records[2].data)
    assert [e.id for e in scene.entities] == ["objects/red_block"] and [d.id for d in scene.deletions] == ["objects/unseen"]
