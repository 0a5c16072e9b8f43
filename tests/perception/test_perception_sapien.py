"""Accuracy on a scene rendered by the simulator's head camera (SAPIEN, CPU): the pick-place
task's markers against the simulator's ground truth, through the service's pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from robot.transforms import invert_transform, rotation_angle_rad
from schemas.conversions import matrix_from_pose, pose_from_matrix
from schemas.messages import CameraImage, CameraIntrinsics
from services.perception.config import PerceptionConfig, parse_marker_map
from services.perception.pipeline import PerceptionPipeline
from sim.marker_map import marker_map_document

world_module = pytest.importorskip("sim.world", reason="the simulator is not importable")
camera_module = pytest.importorskip("sim.camera", reason="the simulator has no camera module")


def test_perception_sapien_pick_place_markers_and_objects() -> None:
    world = world_module.World()
    try:
        world.reset("pick-place", config="demo-2")
        world.step(ticks=20)
        pipeline = PerceptionPipeline(PerceptionConfig(marker_map=parse_marker_map(marker_map_document("pick-place"))))
        torso_from_camera = world.torso_from_camera()
        cam = world.camera_config
        result = None
        for k in range(2):
            frame = world.render()
            image = CameraImage(
                stamp_ns=world.time_ns + k,
                intrinsics=CameraIntrinsics(width=cam.width, height=cam.height, fx=cam.fx, fy=cam.fy, cx=cam.cx, cy=cam.cy),
                torso_from_camera=pose_from_matrix(torso_from_camera),
                color_encoding="png",
                color=camera_module.encode_color(frame.color),
                depth_encoding="png16",
                depth=camera_module.encode_depth_png16(frame.depth_m),
            )
            result = pipeline.process(image)
        found = {p.marker_id: p for p in pipeline.last_marker_poses}
        assert sorted(found) == [0, 1, 10, 11]
        for name, fiducials in world.fiducials().items():
            for fid in fiducials:
                truth = invert_transform(torso_from_camera) @ world.object_pose(name) @ fid.object_from_marker
                estimate = found[fid.marker_id].camera_from_marker
                assert np.linalg.norm(estimate[:3, 3] - truth[:3, 3]) < 0.005
                assert np.degrees(rotation_angle_rad(estimate, truth)) < 2.0
        for state in result.objects:
            assert state.visible
            truth = world.object_pose(state.name)
            estimate = matrix_from_pose(state.torso_from_object)
            assert np.linalg.norm(estimate[:3, 3] - truth[:3, 3]) < 0.005
            assert np.degrees(rotation_angle_rad(estimate, truth)) < 2.0
    finally:
        world.close()
