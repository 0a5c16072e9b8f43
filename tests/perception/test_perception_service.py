"""The perception service end to end over a real Zenoh router: a subprocess fed CameraImage
messages publishes one ObjectPoses per image, stamped like it, equal field for field to the
pure pipeline's output on the same stream (the replay contract), and exits cleanly on SIGINT."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from schemas import topics
from schemas.messages import ObjectPoses
from services.bus.config import BusConfig
from services.bus.node import Node
from services.perception import synthetic as syn
from services.perception.config import PerceptionConfig, parse_marker_map
from services.perception.pipeline import PerceptionPipeline
from tests.conftest import interrupt

REPO_ROOT = Path(__file__).resolve().parents[2]
PERIOD_NS = 200_000_000


def _images(scene) -> list:
    rng = np.random.default_rng(21)
    camera_from_box = syn.facing_pose(np.array([-0.16, 0.0, 0.8]), tilt_deg=20.0, tilt_axis_rad=0.3, spin_rad=0.0)
    camera_from_cup = syn.facing_pose(np.array([0.12, 0.05, 0.7]), tilt_deg=35.0, tilt_axis_rad=1.3, spin_rad=0.5)
    patches = [
        syn.Patch(camera_from_patch=camera_from_box, marker_id=3, side_m=0.05),
        syn.Patch(camera_from_patch=camera_from_box @ scene.box_from_marker4, marker_id=4, side_m=0.05),
        syn.Patch(camera_from_patch=camera_from_cup, marker_id=7, side_m=0.04),
    ]
    arm = syn.occluder_between(camera_from_cup, fraction=0.5, size_m=0.1)
    images = []
    for k in range(6):
        shown = patches + [arm] if k >= 4 else patches
        image = syn.render(shown, settings=syn.RenderSettings(), rng=rng, stamp_ns=(k + 1) * PERIOD_NS,
                           torso_from_camera=scene.torso_from_camera)
        if k == 3:
            image = image.model_copy(update={"color": image.color[:1000]})  # truncated in transit
        images.append(image)
    return images


def test_perception_service_end_to_end(router_endpoint: str, scene, tmp_path: Path) -> None:
    marker_map_file = tmp_path / "markers.json"
    marker_map_file.write_text(json.dumps(scene.marker_map))
    images = _images(scene)
    reference = PerceptionPipeline(PerceptionConfig(marker_map=parse_marker_map(scene.marker_map)))
    expected = [reference.process(image) for image in images]

    received: list[ObjectPoses] = []
    done = threading.Event()

    def on_poses(_topic, message) -> None:
        received.append(message)
        if len(received) >= len(images):
            done.set()

    stderr_path = tmp_path / "perception.stderr"
    with Node("test-perception", BusConfig(connect=[router_endpoint])) as node:
        node.subscribe(topics.OBJECT_POSES, on_poses)
        with stderr_path.open("wb") as stderr:
            proc = subprocess.Popen(
                [sys.executable, "-m", "services.perception", "--connect", router_endpoint,
                 "--marker-map", str(marker_map_file)],
                cwd=REPO_ROOT,
                stdout=subprocess.DEVNULL,
                stderr=stderr,
            )
            try:
                publisher = node.publisher(topics.HEAD_IMAGE)
                assert publisher.wait_for_subscribers(60.0), "the perception service never subscribed"
                for image in images:
                    publisher.publish(image)
                assert done.wait(90.0), f"got {len(received)} of {len(images)} ObjectPoses"
                time.sleep(0.2)  # nothing beyond one output per image may follow
                assert len(received) == len(images)
            finally:
                code = interrupt(proc)
    log = stderr_path.read_text()
    assert code == 0, log
    assert "Traceback" not in log
    assert "undecodable_color" in log  # the truncated frame was counted and logged

    assert [m.stamp_ns for m in received] == [image.stamp_ns for image in images]
    assert [m.seq for m in received] == list(range(len(images)))
    for got, want in zip(received, expected):
        assert got.model_dump(exclude={"seq"}) == want.model_dump(exclude={"seq"})
    last = {o.name: o for o in received[-1].objects}
    assert last["box"].visible and last["box"].marker_ids == [3, 4]
    assert not last["cup"].visible and last["cup"].torso_from_object is not None  # behind the arm
    assert last["cup"].last_seen_ns == 3 * PERIOD_NS  # frame 4 was the truncated one
