"""Mutual TLS and access control on a real router: certificates from deploy/make-certs.sh, a
router with ``--acl topics`` on a tls/ endpoint, and clients with and without certificates."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

from schemas import topics as T
from schemas.messages import JointCommand, SkillRequest, TeleopEvent
from services.bus import BusConfig, Node, RouterUnreachableError
from services.bus.errors import BusError
from services.bus.security import PROTECTED_TOPICS, ROUTER_IDENTITY, identities, topic_acl
from tools.launcher import REPO_ROOT
from tools.local_bus import free_loopback_port

MAKE_CERTS = REPO_ROOT / "deploy" / "make-certs.sh"


def _make_certs(out: Path, *extra: str) -> None:
    subprocess.run(["bash", str(MAKE_CERTS), str(out), *extra], check=True, capture_output=True, timeout=120)


@pytest.fixture(scope="module")
def certs(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("certs")
    _make_certs(out)
    return out / "local"


@pytest.fixture(scope="module")
def secure_router(certs):
    """A router on tls/localhost:<free port>, mutual TLS, access control from the topic table."""
    endpoint = f"tls/localhost:{free_loopback_port()}"
    env = dict(os.environ, LFD_TLS_DIR=str(certs))
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.router", "--listen", endpoint, "--acl", "topics"],
        cwd=REPO_ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while True:
        try:
            with Node("lfd", BusConfig(connect=[endpoint], tls_dir=certs, connect_timeout_ms=500)):
                break
        except BusError:
            if proc.poll() is not None or time.monotonic() > deadline:
                proc.kill()
                pytest.fail(f"the TLS router did not come up: {proc.stderr.read() if proc.stderr else ''}")
            time.sleep(0.3)
    yield endpoint
    proc.terminate()
    proc.wait(20)


def _sample(topic: T.Topic, stamp_ns: int):
    if topic is T.JOINT_COMMAND:
        return JointCommand(stamp_ns=stamp_ns, joint_names=["j"], joint_positions_rad=[0.0])
    if topic is T.TELEOP_EVENT:
        return TeleopEvent(stamp_ns=stamp_ns, kind="stop")
    assert topic is T.SKILL_REQUEST
    return SkillRequest.model_validate(
        {
            "stamp_ns": stamp_ns,
            "request_id": "r",
            "arm": "right",
            "skill": "s",
            "exemplar": {"demo_id": "d", "arm": "right", "segment_index": 0},
            "times_s": [0.0],
            "trajectory": [[0.0] * 8],
        }
    )


def test_a_client_without_a_certificate_cannot_connect(secure_router):
    with pytest.raises(RouterUnreachableError, match="cannot reach the Zenoh router"):
        Node("teleop", BusConfig(connect=[secure_router], tls_dir=None, connect_timeout_ms=1500))


def test_a_certificate_of_another_ca_cannot_connect(secure_router, tmp_path):
    _make_certs(tmp_path / "other")
    with pytest.raises(RouterUnreachableError):
        Node("executor", BusConfig(connect=[secure_router], tls_dir=tmp_path / "other" / "local", connect_timeout_ms=1500))


def test_only_the_topic_tables_producers_publish_the_protected_topics(secure_router, certs):
    cfg = BusConfig(connect=[secure_router], tls_dir=certs)
    publishers = ("executor", "teleop", "planner", "simulator")
    with Node("recorder", cfg) as recorder:
        got: list[tuple[str, int]] = []
        protected = {t.key for t in PROTECTED_TOPICS}
        recorder.subscribe_raw(T.ALL_TOPICS, lambda key, payload: key in protected and got.append((key, json.loads(payload)["stamp_ns"])))
        nodes = {name: Node(name, cfg) for name in publishers}
        try:
            sent: dict[tuple[str, str], int] = {}
            for p, name in enumerate(publishers):
                for q, topic in enumerate(PROTECTED_TOPICS):
                    pub = nodes[name].publisher(topic)
                    assert pub.wait_for_subscribers(5.0)  # a refused publisher still matches: Zenoh drops its puts
                    stamp = 1000 * p + q
                    for _ in range(3):
                        pub.publish(_sample(topic, stamp))
                    sent[(name, topic.key)] = stamp
            for node in nodes.values():
                node.flush()
            expected = {(t.key, sent[(n, t.key)]) for n in publishers for t in PROTECTED_TOPICS if n in t.producers}
            deadline = time.monotonic() + 10
            while set(got) < expected and time.monotonic() < deadline:
                time.sleep(0.05)
            time.sleep(0.5)  # let anything that should have been refused arrive, if it does
        finally:
            for node in nodes.values():
                node.close()
    assert set(got) == expected, f"delivered {sorted(set(got))}, expected only the producers' {sorted(expected)}"
    assert len(got) == 3 * len(expected)
    assert (T.JOINT_COMMAND.key, sent[("executor", T.JOINT_COMMAND.key)]) in got
    assert (T.JOINT_COMMAND.key, sent[("teleop", T.JOINT_COMMAND.key)]) not in got


def test_the_default_bus_is_loopback_tcp_without_certificates(monkeypatch):
    for var in ("LFD_TLS_DIR", "LFD_ACL", "LFD_ROUTER", "LFD_IDENTITY"):
        monkeypatch.delenv(var, raising=False)
    cfg = BusConfig()
    assert cfg.connect == ["tcp/127.0.0.1:7447"] and cfg.tls_dir is None and cfg.acl is None


def test_the_acl_follows_the_topic_table():
    acl = topic_acl()
    assert acl["default_permission"] == "deny"
    by_subject = {p["subjects"][0]: set(p["rules"]) for p in acl["policies"]}
    assert set(by_subject) == set(identities())
    for topic in PROTECTED_TOPICS:
        rule = f"publish {topic.key}"
        for name, rules in by_subject.items():
            allowed = name in topic.producers or name == ROUTER_IDENTITY
            assert (rule not in rules) == allowed, (name, topic.key)


def test_make_certs_issues_every_identity():
    text = MAKE_CERTS.read_text()
    listed = re.search(r"^IDENTITIES=\((.*)\)$", text, re.M)
    assert listed is not None
    assert set(listed.group(1).split()) | {ROUTER_IDENTITY} == set(identities())


def test_the_multihost_compose_override_is_valid_for_compose_v2():
    from tests.foundation.test_foundation_deploy import compose_binary

    override = REPO_ROOT / "deploy" / "multihost" / "compose.host.yml"
    out = subprocess.run(
        [compose_binary(), "-f", str(REPO_ROOT / "docker-compose.yml"), "-f", str(override), "config", "--format", "json"],
        capture_output=True,
        text=True,
        env=dict(os.environ, LFD_ROUTER_PEERS="tls/host-a:7447"),
        timeout=60,
    )
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    router = doc["services"]["router"]
    assert router["network_mode"] == "host" and "--acl" in router["command"]
    assert router["environment"]["LFD_ROUTER_PEERS"] == "tls/host-a:7447"
    assert all(s["environment"]["LFD_TLS_DIR"] == "/etc/lfd/tls" for s in doc["services"].values())
