"""`lfd up router recorder viewer` as local processes, messages through the stack, `lfd down`:
every service exits cleanly, the recording is a finished MCAP holding what was sent and the
viewer's .rrd draws every one of those messages."""

import json
import subprocess
import sys

from schemas import foxglove
from schemas import topics as T
from schemas.messages import TeleopEvent
from services.bus import BusConfig, Node, live_processes
from services.recording import read_recording
from services.recording.layout import SESSION_METADATA
from tests.conftest import wait_processed, wait_until_taking_everything
from tests.rrd import read_rrd
from tools.launcher import REPO_ROOT
from tools.local_bus import free_loopback_port


def _lfd(*args, env=None):
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=180, env=env)


def test_up_record_down(tmp_path):
    import os

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    env = dict(os.environ, LFD_SESSION="e2e")
    up = _lfd("up", "recorder", "viewer", "--router", endpoint, "--logs", str(tmp_path), env=env)
    try:
        assert up.returncode == 0, up.stdout + up.stderr
        manifest = json.loads((tmp_path / "run" / "stack.json").read_text())
        assert set(manifest) == {"router", "recorder", "viewer"}
        with Node("teleop", BusConfig(connect=[endpoint])) as node:
            assert {"recorder", "viewer"} <= {s for s, _ in live_processes(node.session)}
            probes = wait_until_taking_everything(node, ["recorder", "viewer"])
            pub = node.publisher(T.TELEOP_EVENT)
            assert pub.wait_for_subscribers(10)
            for i in range(300):
                pub.publish(TeleopEvent(stamp_ns=i * 1000, kind="stop", note=f"n{i}"))
            for service in ("recorder", "viewer"):  # everything arrived before `lfd down`
                wait_processed(node, service, probes + 300)
    finally:
        down = _lfd("down", "--logs", str(tmp_path), env=env)
    assert down.returncode == 0, down.stderr
    assert "did not stop" not in down.stderr
    rec = read_recording(tmp_path / "e2e.mcap")
    assert all(r.finished and r.intact for r in rec.reports)
    notes = [json.loads(msg.data)["note"] for msg in rec.messages if msg.topic == T.TELEOP_EVENT.key]
    assert notes == [f"n{i}" for i in range(300)]
    # besides the events: log lines (also as foxglove.Log), and the router's presence reports of the processes joining
    assert {msg.topic for msg in rec.messages} - {T.LOG.key, foxglove.LOG_CHANNEL, T.PRESENCE.key} == {T.TELEOP_EVENT.key}
    assert sum(msg.topic == T.LOG.key and json.loads(msg.data)["logger"] == "probe" for msg in rec.messages) == probes
    assert [r.metadata[SESSION_METADATA]["session_id"] for r in rec.reports] == ["e2e"]
    # the viewer drew every event, in order, on the sim-time timeline
    view = read_rrd(tmp_path / "e2e.rrd")
    assert view.recording_id == "e2e"
    events = view.entities["events/teleop"]
    assert [t[0] for t in events.values("TextLog:text")] == [f"stop arm=None correction=False n{i}" for i in range(300)]
    assert events.sim_time_ns == [i * 1000 for i in range(300)]
    assert len(view.entities["logs/test"].values("TextLog:text")) == probes
    assert json.loads((tmp_path / "run" / "stack.json").read_text()) == {}


def test_up_unknown_service_is_a_clear_error(tmp_path):
    out = _lfd("up", "nope", "--logs", str(tmp_path))
    assert out.returncode == 1
    assert "unknown service" in out.stderr and "Traceback" not in out.stderr
