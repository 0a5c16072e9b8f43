"""Pure replay logic: topic selection, ordering, pacing, output comparison."""

from __future__ import annotations

import threading

import pytest

from schemas import topics as T
from schemas.messages import Clock, ExecutorStatus
from schemas.topics import UnknownTopicError
from services.recording import RecordedMessage
from tools.replay import (
    Replayer,
    ReplayError,
    ReplayItem,
    build_items,
    compare_outputs,
    diff_values,
    select_topics,
    send_offsets_s,
)


def _msg(topic: T.Topic, stamp_ns: int, log_ns: int, data: bytes = b"{}") -> RecordedMessage:
    return RecordedMessage(topic.key, topic.schema_name, log_ns, stamp_ns, 0, data)


def test_unknown_topic_lists_the_known_ones():
    with pytest.raises(UnknownTopicError) as err:
        select_topics([], topics=["lfd/v1/robot/stat"])
    assert "lfd/v1/robot/state" in str(err.value) and "known topics" in str(err.value)


def test_unknown_service_lists_the_known_ones():
    with pytest.raises(UnknownTopicError) as err:
        select_topics([], into="segmentr")
    assert "segmenter" in str(err.value) and "known services" in str(err.value)


def test_topic_selection():
    recorded = [T.CLOCK.key, T.ROBOT_STATE.key, "foxglove/robot/left_tool"]
    assert select_topics(recorded) == [T.CLOCK, T.ROBOT_STATE]  # extra channels are not bus topics
    assert select_topics(recorded, topics=[T.ROBOT_STATE.key]) == [T.ROBOT_STATE]
    assert set(select_topics(recorded, into="executor")) == set(T.consumed_by("executor"))
    with pytest.raises(ReplayError, match="not both"):
        select_topics(recorded, topics=[T.CLOCK.key], into="executor")


def test_items_keep_log_order_and_start_skips_a_prefix():
    messages = [
        _msg(T.CLOCK, 0, 1, b"a"),
        _msg(T.ROBOT_STATE, 5_000_000_000, 2, b"b"),
        _msg(T.CLOCK, 5_000_000_000, 3, b"c"),  # equal stamp: stays after b
        _msg(T.CLOCK, 4_000_000_000, 4, b"d"),  # late stamp: keeps its place in log order
        _msg(T.LOG, 9_000_000_000, 5, b"e"),
    ]
    items = build_items(messages, [T.CLOCK, T.ROBOT_STATE])
    assert [i.data for i in items] == [b"a", b"b", b"c", b"d"]
    assert [i.data for i in build_items(messages, [T.CLOCK, T.ROBOT_STATE], start_s=4.5)] == [b"b", b"c", b"d"]
    assert build_items(messages, [T.CLOCK], start_s=100) == []
    with pytest.raises(ReplayError):
        build_items(messages, [T.CLOCK], start_s=-1)


def test_offsets_follow_sim_time_scaled_by_rate_and_never_go_back():
    stamps = [0, 1_000_000_000, 500_000_000, 3_000_000_000]
    assert send_offsets_s(stamps, 0) == [0.0] * 4
    assert send_offsets_s(stamps, 1.0) == [0.0, 1.0, 1.0, 3.0]
    assert send_offsets_s(stamps, 2.0) == [0.0, 0.5, 0.5, 1.5]
    with pytest.raises(ReplayError):
        send_offsets_s(stamps, -1)


class FakeTime:
    def __init__(self) -> None:
        self.now = 100.0
        self.slept: list[float] = []

    def clock(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.now += s


def _items(stamps: list[int]) -> list[ReplayItem]:
    return [ReplayItem(T.CLOCK, str(i).encode(), s) for i, s in enumerate(stamps)]


def test_replayer_paces_on_the_injected_clock_and_sends_everything():
    fake = FakeTime()
    sent: list[tuple[float, bytes]] = []
    replayer = Replayer(lambda item: sent.append((fake.now, item.data)), clock_s=fake.clock, sleep_s=fake.sleep)
    n = replayer.run(_items([0, 250_000_000, 250_000_000, 1_000_000_000]), rate=0.5)
    assert n == 4
    assert [d for _, d in sent] == [b"0", b"1", b"2", b"3"]
    assert [round(t - 100.0, 6) for t, _ in sent] == [0.0, 0.5, 0.5, 2.0]
    assert max(fake.slept) <= 0.1  # sleeps in small steps so a stop is seen quickly


def test_replayer_at_rate_zero_never_sleeps_and_loop_stops_on_request():
    fake = FakeTime()
    stop = threading.Event()
    sent: list[bytes] = []

    def send(item: ReplayItem) -> None:
        sent.append(item.data)
        if len(sent) == 7:
            stop.set()

    n = Replayer(send, clock_s=fake.clock, sleep_s=fake.sleep).run(_items([0, 10, 10]), rate=0, loop=True, stop=stop)
    assert n == 7 and sent[:6] == [b"0", b"1", b"2"] * 2 and not fake.slept


def _status(detail: str, **kw) -> bytes:
    return ExecutorStatus(stamp_ns=1, state="idle", detail=detail, **kw).model_dump_json().encode()


def test_compare_identical_outputs_and_ignore_wall_clock_fields():
    a = {T.EXECUTOR_STATUS.key: [_status("x"), _status("y")], T.CLOCK.key: [
        Clock(stamp_ns=1, control_period_ns=5, real_time_factor=0.9).model_dump_json().encode()
    ]}
    b = {T.EXECUTOR_STATUS.key: [_status("x"), _status("y")], T.CLOCK.key: [
        Clock(stamp_ns=1, control_period_ns=5, real_time_factor=1.7).model_dump_json().encode()
    ]}
    assert compare_outputs(a, b, [T.EXECUTOR_STATUS, T.CLOCK]) == []


def test_compare_reports_topic_index_field_and_both_values():
    rec = {T.EXECUTOR_STATUS.key: [_status("x"), _status("y"), _status("z")]}
    rep = {T.EXECUTOR_STATUS.key: [_status("x"), _status("Y", progress=0.5)]}
    diffs = compare_outputs(rec, rep, [T.EXECUTOR_STATUS])
    lines = [d.line() for d in diffs]
    assert "lfd/v1/executor/status[1].progress: recorded 0.0 != replayed 0.5" in lines
    assert 'lfd/v1/executor/status[1].detail: recorded "y" != replayed "Y"' in lines
    assert lines[-1].startswith("lfd/v1/executor/status[2]: recorded {") and lines[-1].endswith("!= replayed (no message)")
    assert {(d.index, d.path) for d in diffs} == {(1, "progress"), (1, "detail"), (2, "")}


def test_diff_values_walks_nested_lists_and_dicts():
    a = {"x": [1, {"y": 2}], "z": 1}
    b = {"x": [1, {"y": 3}], "z": 1.0, "w": None}
    assert list(diff_values(a, b)) == [("x[1].y", 2, 3), ("z", 1, 1.0), ("w", "(absent)", None)]


def test_fields_newer_than_the_recording_are_not_compared() -> None:
    """A session recorded at wire contract 1.0 has no Segmentation.object_poses_at_start (1.1):
    compare skips that field, and only it; a recording of 1.1 compares it."""
    import json as _json

    from schemas import messages as _m
    from schemas import topics as _T
    from tools.replay import compare_outputs, not_recorded_fields

    base = {"stamp_ns": 1, "seq": 0, "request_id": "r", "demos": [], "seed": 0, "chains": 1, "iterations": 1,
            "log_probability": -1.0, "chain_log_probabilities": [-1.0]}
    old = _json.dumps(base).encode()
    new = _m.Segmentation(**base, object_poses_at_start={"d": {}}).model_dump_json().encode()
    assert not_recorded_fields([_T.SEGMENTATION], "1.0") == {_T.SEGMENTATION.key: ("object_poses_at_start", "library_skills")}
    assert not_recorded_fields([_T.SEGMENTATION], "1.1") == {_T.SEGMENTATION.key: ("library_skills",)}
    assert not_recorded_fields([_T.SEGMENTATION], "1.2") == {}
    skip = not_recorded_fields([_T.SEGMENTATION], "1.0")
    assert compare_outputs({_T.SEGMENTATION.key: [old]}, {_T.SEGMENTATION.key: [new]}, [_T.SEGMENTATION], skip=skip) == []
    assert compare_outputs({_T.SEGMENTATION.key: [old]}, {_T.SEGMENTATION.key: [new]}, [_T.SEGMENTATION])
    changed = _json.dumps({**base, "seed": 5}).encode()
    assert compare_outputs({_T.SEGMENTATION.key: [changed]}, {_T.SEGMENTATION.key: [new]}, [_T.SEGMENTATION], skip=skip)
