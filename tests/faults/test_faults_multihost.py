"""The stack over two hosts, each a network namespace on this machine joined by a veth pair, a
router per host (host B's connects to host A's), mutual TLS everywhere (deploy/make-certs.sh,
one folder per host) and access control on both routers. Host B's executor reaches host A's
recorder; host B's teleop may publish stop events but its joint commands are refused; the
link between the hosts is cut and restored: the routers find each other again, host A's
recording marks the other host's gap, and host B's messages arrive again.

Needs root and iproute2 (skipped otherwise). Addresses are 10.213.0.1/30 and .2, inside the
namespaces this test makes and removes."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
import uuid
from pathlib import Path

import pytest

from schemas import topics as T
from services.recording import read_recording
from tools.launcher import REPO_ROOT

pytestmark = pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None, reason="needs root and iproute2 (ip netns)")

ADDR = {"a": "10.213.0.1", "b": "10.213.0.2"}
PORT = 7447


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


@pytest.fixture()
def hosts():
    tag = uuid.uuid4().hex[:6]
    ns = {h: f"lfd-{h}-{tag}" for h in ADDR}
    veth = {h: f"lfd{h}{tag}" for h in ADDR}
    try:
        for h in ADDR:
            _ip("netns", "add", ns[h])
        _ip("link", "add", veth["a"], "type", "veth", "peer", "name", veth["b"])
        for h in ADDR:
            _ip("link", "set", veth[h], "netns", ns[h])
            _ip("-n", ns[h], "addr", "add", f"{ADDR[h]}/30", "dev", veth[h])
            _ip("-n", ns[h], "link", "set", veth[h], "up")
            _ip("-n", ns[h], "link", "set", "lo", "up")
        yield ns, veth
    finally:
        for h in ADDR:
            subprocess.run(["ip", "netns", "del", ns[h]], capture_output=True, timeout=30)


def _in(ns: str, argv: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    with open(log, "wb") as out:
        return subprocess.Popen(["ip", "netns", "exec", ns, *argv], cwd=REPO_ROOT, env=env, stdout=out, stderr=subprocess.STDOUT)


PUBLISHER = textwrap.dedent(
    """
    import sys, time
    from schemas import topics as T
    from schemas.messages import JointCommand, TeleopEvent
    from services.bus import BusConfig, Node
    first, n = int(sys.argv[1]), int(sys.argv[2])
    cfg = BusConfig(connect=["tls/localhost:7447"], connect_timeout_ms=20000)
    with Node("executor", cfg) as executor, Node("teleop", cfg) as teleop:
        ok = executor.publisher(T.JOINT_COMMAND)
        refused = teleop.publisher(T.JOINT_COMMAND)
        events = teleop.publisher(T.TELEOP_EVENT)
        for pub in (ok, refused, events):
            assert pub.wait_for_subscribers(60), "no subscriber across the hosts"
        for i in range(first, first + n):
            ok.publish(JointCommand(stamp_ns=i, joint_names=["j"], joint_positions_rad=[0.0]))
            refused.publish(JointCommand(stamp_ns=100_000 + i, joint_names=["j"], joint_positions_rad=[0.0]))
            events.publish(TeleopEvent(stamp_ns=i, kind="stop"))
        assert executor.flush(20) and teleop.flush(20)
    print("published", flush=True)
    """
)


def _publish(ns: str, env: dict[str, str], first: int, n: int, tmp: Path) -> None:
    out = subprocess.run(
        ["ip", "netns", "exec", ns, sys.executable, "-c", PUBLISHER, str(first), str(n)], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=180
    )
    assert out.returncode == 0 and "published" in out.stdout, out.stdout + out.stderr


def _wait_log(path: Path, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in path.read_text(errors="replace"):
        assert time.monotonic() < deadline, f"{text!r} not in {path.name} within {timeout_s:g} s:\n{path.read_text(errors='replace')[-2000:]}"
        time.sleep(0.2)


def test_two_hosts_with_a_router_each_tls_and_access_control(hosts, tmp_path):
    ns, veth = hosts
    certs = tmp_path / "certs"
    subprocess.run(
        ["bash", str(REPO_ROOT / "deploy" / "make-certs.sh"), str(certs), "--host", f"a=IP:{ADDR['a']}", "--host", f"b=IP:{ADDR['b']}"],
        check=True,
        capture_output=True,
        timeout=120,
    )
    env = {h: dict(os.environ, LFD_TLS_DIR=str(certs / h), LFD_ROUTER=f"tls/localhost:{PORT}", PYTHONUNBUFFERED="1") for h in ADDR}
    procs: list[subprocess.Popen] = []
    try:
        router_a = _in(ns["a"], [sys.executable, "-m", "services.router", "--listen", f"tls/0.0.0.0:{PORT}", "--acl", "topics"], env["a"], tmp_path / "router-a.log")
        router_b = _in(
            ns["b"],
            [sys.executable, "-m", "services.router", "--listen", f"tls/0.0.0.0:{PORT}", "--connect", f"tls/{ADDR['a']}:{PORT}", "--acl", "topics"],
            env["b"],
            tmp_path / "router-b.log",
        )
        procs += [router_a, router_b]
        _wait_log(tmp_path / "router-a.log", "router listening", 120)
        _wait_log(tmp_path / "router-b.log", "router listening", 120)
        recorder = _in(
            ns["a"], [sys.executable, "-m", "services.recorder", "--out", str(tmp_path), "--session", "hosts"], env["a"], tmp_path / "recorder.log"
        )
        procs.append(recorder)
        _wait_log(tmp_path / "recorder.log", "recorder ready", 120)
        _publish(ns["b"], env["b"], 0, 50, tmp_path)

        # cut the link between the hosts, then restore it: router B finds router A again
        _ip("-n", ns["b"], "link", "set", veth["b"], "down")
        _wait_log(tmp_path / "recorder.log", "recording gap: router_lost", 60)
        _ip("-n", ns["b"], "link", "set", veth["b"], "up")
        _wait_log(tmp_path / "recorder.log", "recording gap: router_back", 120)
        _publish(ns["b"], env["b"], 50, 50, tmp_path)
        recorder.send_signal(signal.SIGINT)
        assert recorder.wait(60) == 0, (tmp_path / "recorder.log").read_text()[-2000:]
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in procs:
            try:
                proc.wait(20)
            except subprocess.TimeoutExpired:
                proc.kill()
    rec = read_recording(tmp_path / "hosts.mcap")
    assert rec.reports[0].finished
    joints = [json.loads(m.data)["stamp_ns"] for m in rec.messages if m.topic == T.JOINT_COMMAND.key]
    events = [json.loads(m.data)["stamp_ns"] for m in rec.messages if m.topic == T.TELEOP_EVENT.key]
    gaps = [json.loads(m.data) for m in rec.messages if m.topic == T.RECORDING_GAP.key]
    assert joints == list(range(100)), "host B's executor's joint commands, and only them"
    assert events == list(range(100))
    assert [g["kind"] for g in gaps] == ["router_lost", "router_back"] and "another host" in gaps[0]["detail"], gaps
