"""`docker compose up`, for real: the image is built from a local base (deploy/base-image.sh:
debootstrap, no registry), the eight services come up in containers, the host's `lfd` teaches
one pick-place demonstration through them and asks for a segmentation, and the recording and
the Rerun view land on the bind mount. What the machine lacks (the engine, Compose v2,
debootstrap) is installed or started first (tests/deploy/docker_engine.py); without root or
apt the test is skipped, saying why. It takes half an hour on a 2-core machine the first time
(the base image and the image are built), so `make test` leaves it out unless
``LFD_COMPOSE_TEST=1``; `make compose-test` sets that and runs it alone."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from schemas import messages as m
from schemas import topics as T
from services.bus.config import BusConfig
from services.teleop.client import TeleopClient
from tests.deploy.docker_engine import BASE_IMAGE, Unavailable, ensure_base_image, get_engine
from tests.viewer.rrd_readback import Rrd
from tools.experiments.harness import Harness
from tools.launcher import REPO_ROOT, load_services
from tools.local_bus import free_loopback_port

PROJECT = "lfd-compose-test"
#: the image today (3.0 GB before deploy/image-prune.sh and --runtime); a regression guard
MAX_IMAGE_BYTES = 2.0e9


def _lfd(*args: str, env: dict[str, str], timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=REPO_ROOT, env=env, capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_the_stack_runs_in_containers_and_records_a_demonstration(tmp_path, record_property):
    if os.environ.get("LFD_COMPOSE_TEST") != "1":
        pytest.skip("the containers' test builds two images (about 30 min on 2 cores): `make compose-test` runs it (LFD_COMPOSE_TEST=1)")
    try:
        engine = get_engine(tmp_path)
    except Unavailable as exc:
        pytest.skip(f"no Docker engine here: {exc}")
    timings: dict[str, float] = {}
    session = f"compose-{time.strftime('%Y%m%d-%H%M%S')}"
    logs = tmp_path / "logs"
    logs.mkdir()
    port = free_loopback_port()
    env = {**engine.env, "LFD_SESSION": session, "LFD_LOGS": str(logs), "LFD_ROUTER_PORT": str(port), "LFD_BASE_IMAGE": BASE_IMAGE}
    compose = ["compose", "-f", str(REPO_ROOT / "docker-compose.yml"), "-p", PROJECT]
    engine.env = env
    up = False
    try:
        timings["base_image_s"] = ensure_base_image(engine, REPO_ROOT)
        started = time.monotonic()
        engine.docker(*compose, "build", timeout=3600)
        timings["build_s"] = time.monotonic() - started
        size = int(engine.docker("image", "inspect", "-f", "{{.Size}}", "lfd:latest").stdout.strip())
        timings["image_bytes"] = size
        assert size < MAX_IMAGE_BYTES, f"the image grew to {size / 1e9:.2f} GB"

        started = time.monotonic()
        up = True
        engine.docker(*compose, "up", "-d", "--no-build", timeout=300)
        timings["up_s"] = time.monotonic() - started
        ps = [json.loads(line) for line in engine.docker(*compose, "ps", "--format", "json").stdout.splitlines() if line.strip()]
        if len(ps) == 1 and isinstance(ps[0], list):  # older Compose prints one JSON array
            ps = ps[0]
        router = next(c for c in ps if c["Service"] == "router")
        assert router.get("Health") == "healthy", router  # `up` waits for it (depends_on: service_healthy)
        assert sorted(c["Service"] for c in ps) == sorted(load_services()), ps

        host = {**os.environ, "LFD_ROUTER": f"tcp/127.0.0.1:{port}", "LFD_SESSION": session}
        deadline = time.monotonic() + 180
        wanted = set(load_services()) - {"router"}
        while True:  # every service announces itself on the bus once it is up
            status = _lfd("status", "--json", env=host, timeout=60)
            live = {p["service"] for p in json.loads(status.stdout or "[]")} if status.returncode == 0 else set()
            if wanted <= live or time.monotonic() > deadline:
                break
            time.sleep(2)
        assert wanted <= live, f"not live after 180 s: {sorted(wanted - live)}; `lfd status`: {status.stdout} {status.stderr}"
        timings["all_live_s"] = time.monotonic() - started

        started = time.monotonic()
        taught = _lfd("teach", "pick-place", "--config", "demo-1", "--connect", host["LFD_ROUTER"], env=host, timeout=900)
        timings["teach_s"] = time.monotonic() - started
        assert taught.returncode == 0, taught.stdout[-2000:] + taught.stderr[-3000:]
        started = time.monotonic()
        with TeleopClient(BusConfig(connect=[host["LFD_ROUTER"]], session_id=session)) as client:
            segmentation = Harness(client).segment(chains=2, iters=40, seed=0, timeout_s=600)
        timings["segment_s"] = time.monotonic() - started
        assert segmentation.demos and all(d.segments for d in segmentation.demos)
    finally:
        if up:
            started = time.monotonic()
            down = engine.docker(*compose, "down", "--timeout", "60", timeout=300, check=False)
            timings["down_s"] = time.monotonic() - started
        record_property("timings", timings)
        print(f"compose test timings: {json.dumps(timings)}", file=sys.stderr)
        engine.stop()
    assert down.returncode == 0, down.stderr

    from services.recording import read_recording

    mcap = logs / f"{session}.mcap"
    recording = read_recording(mcap)
    assert recording.reports[0].finished, "the recorder finished the file on `docker compose down`"
    counts = {t.key: sum(1 for x in recording.messages if x.topic == t.key) for t in T.TOPICS}
    for topic in (T.ROBOT_STATE, T.HEAD_IMAGE, T.OBJECT_POSES, T.TELEOP_EVENT, T.DEMONSTRATION, T.SEGMENTATION):
        assert counts[topic.key] > 0, f"nothing recorded on {topic.key}"
    demo = next(m.Demonstration.model_validate_json(x.data) for x in recording.messages if x.topic == T.DEMONSTRATION.key)

    rrd = Rrd.read(logs / f"{session}.rrd")  # the viewer container's live recording
    assert rrd.recording_id == session and rrd.application_id == "lfd" and rrd.blueprints >= 1
    entities = rrd.entities()
    assert any(e.startswith("/pr2/visual_geometries/") for e in entities), "the PR2 from its URDF"
    joints = rrd.times("/pr2/joint_transforms", "Transform3D:child_frame")
    assert joints and min(joints) <= demo.start_ns and max(joints) >= demo.end_ns, "the robot is posed through the demonstration"
    images = rrd.times("/world/camera/head/color", "EncodedImage:blob")
    assert len(images) >= 10, "head-camera frames"
    lanes = [e for e in entities if e.startswith("/segmentation/lanes/")]
    assert lanes, "the segmentation's lanes"
    assert set(rrd.times(lanes[0], "StateChange:state")) >= set(demo.times_ns), "on the demonstration's own sample times"
    assert rrd.times("/world/demonstration/left", "LineStrips3D:strips") == [demo.stamp_ns]
