"""Hostile input for every decoder, property-based (hypothesis), with a fixed seed and budget in
CI (``derandomize``; ``LFD_FUZZ_EXAMPLES`` raises the budget): bus payloads of every topic
(random bytes, random JSON, mutated real messages, oversized), MCAP files (truncated,
corrupted, another schema version), the matrices of `lfd segment` and `lfd dmp`, and
experiment results given to `--phases`. Each input gives a message or a clear error (and a
counted drop), never another exception, never a hang."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from schemas import topics as T
from services.bus.node import ValidationCounter, decode, encode
from services.recorder.pipeline import RecordPipeline
from services.recording import McapReadError, read_file
from services.recording.layout import channel_specs
from services.recording.writer import SessionWriter
from services.segmenter.errors import InputDataError
from services.segmenter.matrix_io import parse_matrix
from tools.bench_load import sample_messages
from tools.dmp_cmd import parse_trajectory

EXAMPLES = int(os.environ.get("LFD_FUZZ_EXAMPLES", "60"))
FUZZ = settings(derandomize=True, database=None, max_examples=EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
#: no single input may take longer than this to be decoded or refused, s
PER_INPUT_S = 5.0

SAMPLES = sample_messages()
TOPICS = list(T.TOPICS)

json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=20),
    lambda children: st.lists(children, max_size=5) | st.dictionaries(st.text(max_size=10), children, max_size=5),
    max_leaves=30,
)


def _bounded(fn, *args):
    t0 = time.monotonic()
    out = fn(*args)
    assert time.monotonic() - t0 < PER_INPUT_S, f"{fn.__name__} took {time.monotonic() - t0:.1f} s"
    return out


def _check_decoded(topic: T.Topic, payload: bytes) -> None:
    counter = ValidationCounter()
    msg = _bounded(decode, topic, payload, counter)
    if msg is None:
        assert counter.total() == 1  # refused and counted once
    else:
        assert isinstance(msg, topic.model) and counter.total() == 0
        assert isinstance(encode(msg), bytes)  # a decoded message always encodes again


# --------------------------------------------------------------------------- bus payloads


@FUZZ
@given(topic=st.sampled_from(TOPICS), payload=st.binary(max_size=2000))
def test_random_bytes_on_every_topic(topic, payload):
    _check_decoded(topic, payload)


@FUZZ
@given(topic=st.sampled_from(TOPICS), value=json_values)
def test_random_json_on_every_topic(topic, value):
    _check_decoded(topic, json.dumps(value, allow_nan=True).encode())


def _mutations(draw, doc: dict) -> dict:
    doc = json.loads(json.dumps(doc))
    for _ in range(draw(st.integers(1, 4))):
        keys = list(doc)
        action = draw(st.sampled_from(["drop", "replace", "add", "nest"]))
        if action == "drop" and keys:
            doc.pop(draw(st.sampled_from(keys)))
        elif action == "replace" and keys:
            doc[draw(st.sampled_from(keys))] = draw(json_values)
        elif action == "add":
            doc[draw(st.text(max_size=8))] = draw(json_values)
        elif action == "nest" and keys:
            key = draw(st.sampled_from(keys))
            doc[key] = [doc[key]] * draw(st.integers(0, 3))
    return doc


@FUZZ
@given(topic=st.sampled_from(TOPICS), data=st.data())
def test_mutated_real_messages_on_every_topic(topic, data):
    real = json.loads(encode(SAMPLES[topic.key](1000)))
    _check_decoded(topic, json.dumps(_mutations(data.draw, real), allow_nan=True).encode())


@FUZZ
@given(topic=st.sampled_from(TOPICS), cut=st.integers(min_value=0, max_value=10_000), flip=st.integers(min_value=0, max_value=255))
def test_truncated_and_bit_flipped_real_messages(topic, cut, flip):
    payload = bytearray(encode(SAMPLES[topic.key](1000)))
    if payload:
        payload[cut % len(payload)] ^= flip
    _check_decoded(topic, bytes(payload[: max(0, len(payload) - cut % 50)]))


def test_deep_nesting_is_refused_quickly():
    for topic in (T.TELEOP_EVENT, T.DEMONSTRATION, T.TASK_FSA):
        _check_decoded(topic, b"[" * 200_000 + b"]" * 200_000)
        _check_decoded(topic, b'{"stamp_ns": 1, "note": ' + b"[" * 100_000 + b"]" * 100_000 + b"}")


def test_oversized_payloads_are_refused_unread_and_counted():
    for topic in TOPICS:
        counter = ValidationCounter()
        payload = encode(SAMPLES[topic.key](0)) + b" " * (topic.max_payload_bytes + 1)  # valid JSON, too large
        t0 = time.monotonic()
        assert decode(topic, payload, counter) is None
        assert time.monotonic() - t0 < 0.5
        assert counter.oversized[topic.key] == 1 and counter.counts[topic.key] == 0


@FUZZ
@given(topic=st.sampled_from(TOPICS), payload=st.binary(max_size=500))
def test_the_recorders_pipeline_writes_or_counts(topic, payload):
    counter = ValidationCounter()
    pipeline = RecordPipeline(with_foxglove=True, invalid=counter)
    records = _bounded(pipeline.handle, topic, payload)
    assert (records == []) == (counter.total() == 1)


# --------------------------------------------------------------------------- MCAP files


@pytest.fixture(scope="module")
def good_mcap(tmp_path_factory) -> bytes:
    directory = tmp_path_factory.mktemp("mcap")
    counter = ValidationCounter()
    pipeline = RecordPipeline(with_foxglove=True, invalid=counter)
    with SessionWriter(directory=directory, session_id="fuzz", channels=channel_specs(with_foxglove=True), rotate_size_bytes=10**9, chunk_size_bytes=4096) as writer:
        log_ns = 1
        for i in range(60):
            for key in (T.CLOCK.key, T.ROBOT_STATE.key, T.TELEOP_EVENT.key, T.OBJECT_POSES.key):
                for rec in pipeline.handle(T.BY_KEY[key], encode(SAMPLES[key](i * 10_000_000))):
                    writer.write(rec.channel, rec.data, log_time_ns=log_ns, publish_time_ns=rec.publish_time_ns, sequence=rec.sequence)
                    log_ns += 1
            if i % 10 == 0:
                writer.flush()
    return (directory / "fuzz.mcap").read_bytes()


def _read(tmp_path: Path, name: str, data: bytes):
    path = tmp_path / name
    path.write_bytes(data)
    try:
        messages, _channels, report = _bounded(read_file, path)
    except McapReadError as exc:
        assert "\n" not in str(exc) and str(exc)
        return None
    assert report.messages_read == len(messages)
    return messages, report


@FUZZ
@given(cut=st.integers(min_value=0))
def test_truncated_mcap_keeps_a_prefix(good_mcap, tmp_path_factory, cut):
    whole = _read(tmp_path_factory.mktemp("t"), "whole.mcap", good_mcap)
    assert whole is not None
    out = _read(tmp_path_factory.mktemp("t"), "cut.mcap", good_mcap[: cut % (len(good_mcap) + 1)])
    if out is not None:
        messages, report = out
        assert [m.data for m in messages] == [m.data for m in whole[0][: len(messages)]]


@FUZZ
@given(flips=st.lists(st.tuples(st.integers(min_value=0), st.integers(min_value=1, max_value=255)), min_size=1, max_size=8))
def test_corrupted_mcap_is_salvaged_or_refused(good_mcap, tmp_path_factory, flips):
    data = bytearray(good_mcap)
    for pos, x in flips:
        data[pos % len(data)] ^= x
    out = _read(tmp_path_factory.mktemp("c"), "bad.mcap", bytes(data))
    if out is not None:
        messages, report = out
        assert len(messages) <= 60 * 4 * 3  # never invents messages (sources and their Foxglove extras)


@FUZZ
@given(garbage=st.binary(max_size=3000))
def test_garbage_after_the_magic(tmp_path_factory, garbage):
    from services.recording.layout import MAGIC

    _read(tmp_path_factory.mktemp("g"), "g.mcap", MAGIC + garbage)


def test_another_major_schema_version_is_a_clear_refusal(good_mcap, tmp_path):
    from schemas.base import SCHEMA_MAJOR, SCHEMA_VERSION
    from services.recording import SchemaVersionError

    other = good_mcap.replace(SCHEMA_VERSION.encode(), f"{SCHEMA_MAJOR + 1}.0".encode()[: len(SCHEMA_VERSION)])
    path = tmp_path / "other.mcap"
    path.write_bytes(other)
    with pytest.raises(SchemaVersionError, match="major"):
        read_file(path)


# --------------------------------------------------------------------------- matrices and results

numeric_tokens = st.sampled_from(["0", "1.5", "-2e3", "nan", "inf", "-inf", "1e999", "0x10", "1_0", "", "abc", "1,5", "١٢", "+.5", "--1", "1e", "∞"])
matrix_text = st.one_of(
    st.text(max_size=400),
    st.lists(st.lists(numeric_tokens | st.floats(allow_nan=True).map(repr), min_size=0, max_size=6).map(" ".join), max_size=12).map("\n".join),
)


@FUZZ
@given(text=matrix_text)
def test_lfd_segment_matrix_input(text):
    try:
        out = _bounded(parse_matrix, text)
    except InputDataError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert out.ndim == 2 and out.shape[0] >= 1


@FUZZ
@given(text=matrix_text)
def test_lfd_dmp_trajectory_input(text):
    from tools.dmp_cmd import DmpFileError as Error

    try:
        times, values = _bounded(parse_trajectory, text)
    except Error as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert times.ndim == 1 and values.shape[0] == times.shape[0]


phase_docs = st.one_of(
    json_values,
    st.fixed_dictionaries(
        {"task": st.sampled_from(["pick-place", "nope", None]) | json_values},
        optional={
            "phases": json_values
            | st.dictionaries(
                st.text(max_size=5),
                st.lists(st.fixed_dictionaries({"skill": json_values, "start_ns": json_values, "end_ns": json_values}), max_size=3)
                | json_values,
                max_size=3,
            )
        },
    ),
)


@FUZZ
@given(doc=phase_docs)
@example(doc={"task": "pick-place", "phases": {"d": [{"skill": "s", "start_ns": float("inf"), "end_ns": 2}]}})  # found: OverflowError
def test_experiment_results_given_to_phases(doc, tmp_path_factory):
    from tools.segment_cmd import _load_phases

    path = tmp_path_factory.mktemp("p") / "result.json"
    path.write_text(json.dumps(doc, allow_nan=True))
    try:
        phases, frames = _bounded(_load_phases, str(path))
    except InputDataError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    assert isinstance(phases, dict) and frames


@FUZZ
@given(raw=st.binary(max_size=300))
@example(raw=b"\x80")  # found: UnicodeDecodeError
def test_phases_file_that_is_not_json(raw, tmp_path_factory):
    from tools.segment_cmd import _load_phases

    path = tmp_path_factory.mktemp("p") / "result.json"
    path.write_bytes(raw)
    with pytest.raises(InputDataError):
        _load_phases(str(path))
