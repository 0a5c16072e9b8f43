"""kill -9 of each service of a running stack, one at a time, under `lfd up`'s supervisor: the
router reports each loss to the rest of the stack (a Presence message, recorded), the
supervisor restarts the service with the reason in its log, it comes back on the bus, and
nothing it started is left behind. Last the router is killed: restarted, every service
reconnects to it by itself. (The recorder's, the segmenter's, the planner's and the
executor's own pick-up after a kill are in test_faults_supervision.py,
test_faults_segmenter_restart.py and tests/planner/test_planner_restart.py.)"""

from __future__ import annotations

import json
import os
import queue
import signal
import subprocess
import sys
import time

from schemas import messages as m
from schemas import topics as T
from services.bus import BusConfig, Node, live_processes
from services.recording import read_recording
from tests.faults.helpers import wait_for
from tests.process_tree import alive
from tools.launcher import REPO_ROOT
from tools.local_bus import free_loopback_port
from tools.supervisor import read_manifest

KILLED = ["simulator", "perception", "executor", "viewer"]


def _lfd(*args: str, env=None, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO_ROOT, capture_output=True, text=True, timeout=timeout, env=env)


def _group(pgid: int) -> list[int]:
    out = []
    for entry in os.scandir("/proc"):
        if entry.name.isdigit():
            try:
                with open(f"/proc/{entry.name}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[2]) == pgid and fields[0] != "Z":
                out.append(int(entry.name))
    return out


def test_kill_9_each_service_one_at_a_time(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    env = dict(os.environ, LFD_SESSION="kills", LFD_SIM_MODE="fast")
    up = _lfd("up", "recorder", *KILLED, "--router", endpoint, "--logs", str(tmp_path), env=env)
    assert up.returncode == 0, up.stdout + up.stderr
    presence: queue.Queue = queue.Queue()
    try:
        with Node("lfd", BusConfig(connect=[endpoint])) as node:
            node.subscribe(T.PRESENCE, lambda _t, msg: presence.put(msg))
            time.sleep(1.0)  # the subscription reaches the router
            for name in KILLED:
                before = read_manifest(tmp_path)[name]
                pid = before["pid"]
                os.kill(pid, signal.SIGKILL)
                t0 = time.monotonic()
                seen: list[m.Presence] = []

                def heard(alive_now: bool) -> bool:
                    while True:
                        try:
                            seen.append(presence.get_nowait())
                        except queue.Empty:
                            break
                    return any(p.service == name and p.alive is alive_now for p in seen)

                wait_for(lambda: heard(False), 30, f"the router reporting the {name}'s loss")
                lost_after = time.monotonic() - t0
                wait_for(lambda: read_manifest(tmp_path).get(name, {}).get("restarts", 0) == before.get("restarts", 0) + 1, 60, f"the {name} restarted")
                wait_for(lambda: heard(True), 240, f"the restarted {name} back on the bus")
                assert not _group(pid), f"the killed {name} left processes behind"
                print(f"{name}: loss reported {lost_after:.2f} s after kill -9, back after {time.monotonic() - t0:.1f} s")

            # last, the router: restarted by the supervisor, every service finds it again by itself
            os.kill(read_manifest(tmp_path)["router"]["pid"], signal.SIGKILL)
            t0 = time.monotonic()
            wait_for(lambda: read_manifest(tmp_path).get("router", {}).get("restarts", 0) == 1, 60, "the router restarted")

            def everyone_back() -> bool:
                try:
                    return set(KILLED) | {"recorder"} <= {s for s, _ in live_processes(node.session, timeout_s=1.0)}
                except Exception:  # noqa: BLE001 - our own link is coming back too
                    return False

            wait_for(everyone_back, 60, "every service back on the restarted router")
            print(f"router: every service reconnected {time.monotonic() - t0:.1f} s after kill -9")
    finally:
        down = _lfd("down", "--logs", str(tmp_path), env=env)
    assert down.returncode == 0 and "did not stop" not in down.stderr, down.stderr
    log = (tmp_path / "supervisor.log").read_text()
    for name in [*KILLED, "router"]:
        assert f"{name} crashed (killed by SIGKILL)" in log and f"{name}: restarted" in log
    rec = read_recording(sorted(tmp_path.glob("kills*.mcap")))
    recorded = [json.loads(msg.data) for msg in rec.messages if msg.topic == T.PRESENCE.key]
    for name in KILLED:
        assert any(p["service"] == name and not p["alive"] for p in recorded), f"the {name}'s loss is not in the recording"
    assert all(not alive(e["pid"]) for e in read_manifest(tmp_path).values())
