"""`lfd replay FILE --into perception --compare`: a fresh service fed the recorded images
reproduces the recorded object poses field for field (and a tampered recording is caught)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from schemas import topics
from services.perception import synthetic as syn
from services.perception.config import PerceptionConfig, parse_marker_map
from services.perception.pipeline import PerceptionPipeline
from services.recording import SessionWriter, channel_specs

REPO_ROOT = Path(__file__).resolve().parents[2]
PERIOD_NS = 200_000_000


def _record(directory: Path, session: str, scene, *, tamper: bool) -> Path:
    """An MCAP of images and the object poses the pipeline made of them, as the recorder writes."""
    rng = np.random.default_rng(31)
    camera_from_box = syn.facing_pose(np.array([-0.1, 0.0, 0.8]), tilt_deg=30.0, tilt_axis_rad=0.8, spin_rad=0.2)
    patches = [
        syn.Patch(camera_from_patch=camera_from_box, marker_id=3, side_m=0.05),
        syn.Patch(camera_from_patch=camera_from_box @ scene.box_from_marker4, marker_id=4, side_m=0.05),
    ]
    pipeline = PerceptionPipeline(PerceptionConfig(marker_map=parse_marker_map(scene.marker_map)))
    with SessionWriter(directory=directory, session_id=session, channels=channel_specs(with_foxglove=False),
                       rotate_size_bytes=1 << 30) as writer:
        for k in range(5):
            image = syn.render(patches, settings=syn.RenderSettings(), rng=rng, stamp_ns=(k + 1) * PERIOD_NS,
                               torso_from_camera=scene.torso_from_camera)
            image.seq = k
            poses = pipeline.process(image)
            poses.seq = k
            if tamper and k == 3:
                poses.objects[0].confidence = poses.objects[0].confidence / 2
            log_ns = 1_000_000 * (2 * k + 1)
            writer.write(topics.HEAD_IMAGE.key, image.model_dump_json().encode(), log_time_ns=log_ns,
                         publish_time_ns=log_ns, sequence=k)
            writer.write(topics.OBJECT_POSES.key, poses.model_dump_json().encode(), log_time_ns=log_ns + 1_000_000,
                         publish_time_ns=log_ns + 1_000_000, sequence=k)
    return directory / f"{session}.mcap"


def _compare(path: Path, marker_map_file: Path) -> subprocess.CompletedProcess:
    service = f"{sys.executable} -m services.perception --marker-map {marker_map_file}"
    return subprocess.run(
        [sys.executable, "-m", "tools.cli", "replay", str(path), "--into", "perception", "--compare",
         "--service-cmd", service],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=150,
    )


def test_perception_replay_compare(tmp_path: Path, scene) -> None:
    marker_map_file = tmp_path / "markers.json"
    marker_map_file.write_text(json.dumps(scene.marker_map))
    same = _compare(_record(tmp_path, "same", scene, tamper=False), marker_map_file)
    assert same.returncode == 0, same.stdout + same.stderr
    assert "identical" in same.stdout and f"{topics.OBJECT_POSES.key} 5/5" in same.stdout
    tampered = _compare(_record(tmp_path, "tampered", scene, tamper=True), marker_map_file)
    assert tampered.returncode == 1, tampered.stdout + tampered.stderr
    assert f"{topics.OBJECT_POSES.key}[3].objects[0].confidence" in tampered.stdout
