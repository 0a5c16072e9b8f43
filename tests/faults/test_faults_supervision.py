"""`lfd up`'s supervisor: a service killed with SIGKILL mid-session is restarted with backoff,
the supervisor's log says why, `lfd status` counts the restart, and the recorder, killed
mid-stream, keeps every part: the killed one holds everything published more than the flush
bound before the kill, the new part starts with a gap mark and holds what came after."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

from schemas import topics as T
from services.recorder.config import FLUSH_PERIOD_MAX_S
from services.recording import read_recording
from tests.faults.helpers import Streamer, streaming_node, wait_for
from tools.launcher import REPO_ROOT
from tools.local_bus import free_loopback_port
from tools.supervisor import alive, read_manifest


def lfd(*args: str, env: dict | None = None, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout, env=env)


def test_a_killed_recorder_is_restarted_into_a_new_part_and_loses_no_other(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    env = dict(os.environ, LFD_SESSION="sup")
    up = lfd("up", "recorder", "--router", endpoint, "--logs", str(tmp_path), env=env)
    assert up.returncode == 0, up.stdout + up.stderr
    node = None
    streamer = None
    try:
        first_pid = read_manifest(tmp_path)["recorder"]["pid"]
        node, pub = streaming_node(endpoint)
        assert pub.wait_for_subscribers(30)
        streamer = Streamer(pub, rate_hz=200.0)
        streamer.start()
        wait_for(lambda: len(streamer.puts) >= 600, 30, "three seconds of stream")
        kill_ns = time.monotonic_ns()
        os.kill(first_pid, signal.SIGKILL)
        wait_for(lambda: not pub.matching, 15, "the router seeing the recorder go")
        wait_for(lambda: read_manifest(tmp_path).get("recorder", {}).get("restarts") == 1, 30, "the supervisor restarting the recorder")
        new_pid = read_manifest(tmp_path)["recorder"]["pid"]
        assert new_pid != first_pid and alive(new_pid)
        wait_for(lambda: pub.matching, 60, "the restarted recorder subscribing")
        back = len(streamer.puts)
        wait_for(lambda: len(streamer.puts) >= back + 400, 30, "two seconds of stream after the restart")
        streamer.stop.set()
        streamer.join(10)
        assert node.flush(10.0)
        status = lfd("status", "--logs", str(tmp_path), "--connect", endpoint, env=env, timeout=60)
        assert status.returncode == 0, status.stderr
        assert "recorder" in status.stdout and "1 restarts" in status.stdout and "killed by SIGKILL" in status.stdout, status.stdout
    finally:
        if streamer is not None:
            streamer.stop.set()
            streamer.join(10)
        if node is not None:
            node.close()
        down = lfd("down", "--logs", str(tmp_path), env=env)
    assert down.returncode == 0 and "did not stop" not in down.stderr, down.stderr
    assert read_manifest(tmp_path) == {}

    supervisor_log = (tmp_path / "supervisor.log").read_text()
    assert "recorder crashed (killed by SIGKILL)" in supervisor_log and "restarting in 1 s" in supervisor_log, supervisor_log
    assert "lfd supervisor: recorder crashed (killed by SIGKILL)" in (tmp_path / "recorder.log").read_text()

    killed, restarted = read_recording(tmp_path / "sup.mcap"), read_recording(tmp_path / "sup.001.mcap")
    assert not killed.reports[0].finished and restarted.reports[0].finished and restarted.reports[0].intact
    first = [json.loads(m.data)["stamp_ns"] for m in killed.messages if m.topic == T.TELEOP_EVENT.key]
    assert first == list(range(len(first))), "the killed part is not a prefix of the stream"
    due = [p.index for p in streamer.puts if p.at_ns < kill_ns - FLUSH_PERIOD_MAX_S * 1e9]
    assert len(first) >= len(due), f"{len(due) - len(first)} messages published more than {FLUSH_PERIOD_MAX_S:g} s before the kill were lost"
    gap = json.loads(restarted.messages[0].data)
    assert restarted.messages[0].topic == T.RECORDING_GAP.key and gap["kind"] == "recorder_restarted"
    assert "sup.mcap (unfinished" in gap["detail"], gap
    second = {json.loads(m.data)["stamp_ns"] for m in restarted.messages if m.topic == T.TELEOP_EVENT.key}
    matched_after = [p.index for p in streamer.puts[back:] if p.matched]
    assert matched_after and set(matched_after) <= second
