"""Replay on a private router: completeness and order at rate 0, CLI errors, --compare."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from mcap.reader import make_reader

from schemas import topics as T
from schemas.messages import Clock, ExecutorStatus, TeleopEvent
from services.bus import BusConfig, Node, query_stats
from services.recording import LogTimeAssigner, SessionWriter, channel_specs, read_recording
from tools.cli import main as lfd
from tools.local_bus import REPO_ROOT, PrivateRouter
from tools.replay import build_items, select_topics
from tools.replay_cmd import replay

FAKE_EXECUTOR = Path(__file__).with_name("replay_fake_executor.py")


@pytest.fixture(scope="module")
def endpoint() -> Iterator[str]:
    with PrivateRouter() as router:
        yield router.endpoint


@pytest.fixture()
def restore_signals() -> Iterator[None]:
    """replay() installs SIGINT/SIGTERM handlers; give pytest its own back."""
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    yield
    for s, handler in saved.items():
        signal.signal(s, handler)


def write_session(path_dir: Path, n: int) -> Path:
    """``n`` messages alternating Clock / TeleopEvent; stamps repeat in runs of 10 (equal stamps)."""
    times = LogTimeAssigner(lambda: 1)
    with SessionWriter(
        directory=path_dir, session_id="replay", channels=channel_specs(with_foxglove=False), rotate_size_bytes=10**9
    ) as w:
        for i in range(n):
            if i % 2:
                topic, msg = T.CLOCK, Clock(stamp_ns=i // 10, seq=i, control_period_ns=1)
            else:
                topic, msg = T.TELEOP_EVENT, TeleopEvent(stamp_ns=i // 10, seq=i, kind="stop")
            w.write(topic.key, msg.model_dump_json().encode(), log_time_ns=times.assign(), publish_time_ns=i // 10, sequence=i)
    return path_dir / "replay.mcap"


def test_replay_of_100k_messages_at_rate_0_arrives_complete_and_in_order(endpoint, tmp_path, restore_signals):
    n = 100_000
    rec = read_recording(write_session(tmp_path, n))
    items = build_items(rec.messages, select_topics(rec.channels))
    got: list[int] = []
    all_in = threading.Event()

    def on_sample(_key: str, payload: bytes) -> None:
        got.append(json.loads(payload)["seq"])
        if len(got) == n:
            all_in.set()

    with Node("consumer", BusConfig(connect=[endpoint])) as consumer:
        consumer.subscribe_raw(T.ALL_TOPICS, on_sample)
        assert replay(items, BusConfig(connect=[endpoint]), rate=0, loop=False, wait_s=10) == 0
        all_in.wait(60)
    assert len(got) == n
    assert got == list(range(n))  # log order, equal stamps included


def test_cli_unknown_topic_and_service_list_the_known_ones(tmp_path, capsys):
    path = write_session(tmp_path, 10)
    assert lfd(["replay", str(path), "--topics", "lfd/v1/sim/clok"]) == 2
    err = capsys.readouterr().err
    assert "unknown topic 'lfd/v1/sim/clok'" in err and T.CLOCK.key in err and "Traceback" not in err
    assert lfd(["replay", str(path), "--into", "simulatorr"]) == 2
    err = capsys.readouterr().err
    assert "unknown service 'simulatorr'" in err and "segmenter" in err
    assert lfd(["replay", str(tmp_path / "missing.mcap")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_refuses_to_publish_into_nobody(endpoint, tmp_path, capsys, restore_signals):
    path = write_session(tmp_path, 10)
    assert lfd(["replay", str(path), "--connect", endpoint, "--rate", "0", "--wait-s", "0.5"]) == 2
    assert "no subscriber for" in capsys.readouterr().err


def test_cli_replays_what_a_damaged_file_still_holds(endpoint, tmp_path, capsys, restore_signals):
    path = write_session(tmp_path, 20_000)
    with open(path, "rb") as fh:
        chunk = make_reader(fh).get_summary().chunk_indexes[2]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: chunk.chunk_start_offset + chunk.chunk_length // 2])  # mid-chunk
    salvaged = len(read_recording(cut).messages)
    assert 0 < salvaged < 20_000
    got: list[int] = []
    done = threading.Event()

    def on_sample(_key: str, payload: bytes) -> None:
        got.append(json.loads(payload)["seq"])
        if len(got) == salvaged:
            done.set()

    with Node("consumer", BusConfig(connect=[endpoint])) as consumer:
        consumer.subscribe_raw(T.ALL_TOPICS, on_sample)
        assert lfd(["replay", str(cut), "--connect", endpoint, "--rate", "0"]) == 0
        done.wait(30)
    assert got == list(range(salvaged))
    assert "warning" in capsys.readouterr().err


# --------------------------------------------------------------------------- --compare


def _wait(predicate, what: str, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.fixture(scope="module")
def executor_session(endpoint, tmp_path_factory) -> Path:
    """A live session recorded from the fake executor: its inputs and its outputs."""
    out = tmp_path_factory.mktemp("compare")
    recorder = subprocess.Popen(
        [sys.executable, "-m", "services.recorder", "--connect", endpoint, "--out", str(out), "--session", "cmp"],
        cwd=REPO_ROOT,
    )
    executor = None
    try:
        with Node("teleop", BusConfig(connect=[endpoint])) as node:
            clock, events = node.publisher(T.CLOCK), node.publisher(T.TELEOP_EVENT)
            assert clock.wait_for_subscribers(30) and events.wait_for_subscribers(30)  # the recorder
            statuses: list[bytes] = []
            node.subscribe_raw(T.EXECUTOR_STATUS.key, lambda _k, p: statuses.append(p))
            executor = subprocess.Popen([sys.executable, str(FAKE_EXECUTOR), "--connect", endpoint], cwd=REPO_ROOT)
            _wait(lambda: statuses, "the executor's ready status")
            for i in range(40):
                clock.publish(Clock(stamp_ns=i * 10, control_period_ns=10))
                if i % 4 == 0:
                    events.publish(TeleopEvent(stamp_ns=i * 10, kind="stop", note=f"event {i}"))
            inputs = 50

            last_recorded: list[int] = []

            def settled() -> bool:
                # the recorder also gets the router's presence reports (how many depends on when
                # each process joined): at least the inputs, the executor's outputs and its ready
                # status, and no more coming
                ex = query_stats(node.session, "executor")
                rec = query_stats(node.session, "recorder")
                if not (ex and rec and ex[0]["processed"] == inputs and rec[0]["processed"] >= inputs + 2 * inputs + 1):
                    return False
                last_recorded.append(rec[0]["processed"])
                time.sleep(0.5)
                return len(last_recorded) >= 2 and last_recorded[-1] == last_recorded[-2]

            _wait(settled, "executor and recorder to process everything")
            assert ExecutorStatus.model_validate_json(statuses[-1]).detail == f"{T.CLOCK.key}#39"
    finally:
        for proc in (executor, recorder):
            if proc is not None:
                proc.send_signal(signal.SIGINT)
                assert proc.wait(30) == 0
    return out / "cmp.mcap"


def _compare(path: Path, *service_args: str) -> subprocess.CompletedProcess:
    cmd = f"{sys.executable} {FAKE_EXECUTOR} {' '.join(service_args)}".strip()
    return subprocess.run(
        [sys.executable, "-m", "tools.cli", "replay", str(path), "--into", "executor", "--compare", "--service-cmd", cmd],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_compare_identical_outputs_exit_0(executor_session):
    result = _compare(executor_session)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "identical" in result.stdout and f"{T.EXECUTOR_STATUS.key} 51/51" in result.stdout
    several = f"not compared (several producers): {T.TELEOP_ACK.key}, {T.LOG.key}"
    assert several in result.stderr


def test_compare_different_output_exit_1_with_a_diff(executor_session):
    result = _compare(executor_session, "--perturb-at", "3")
    assert result.returncode == 1, result.stdout + result.stderr
    assert "DIFFERENT: 1 differences" in result.stdout
    assert f"{T.EXECUTOR_STATUS.key}[4].detail: recorded " in result.stdout and "perturbed" in result.stdout


def test_compare_needs_into(executor_session, capsys):
    assert lfd(["replay", str(executor_session), "--compare"]) == 2
    assert "--compare needs --into" in capsys.readouterr().err
