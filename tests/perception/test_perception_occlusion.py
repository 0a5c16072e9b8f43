"""Occlusion by the arm, rendered: the object keeps its last pose, flagged not visible."""

from __future__ import annotations

import numpy as np

from schemas.conversions import matrix_from_pose
from services.perception import synthetic as syn
from services.perception.pipeline import PerceptionPipeline


def test_perception_occluded_object_keeps_last_pose_until_seen_again(pipeline: PerceptionPipeline, scene) -> None:
    rng = np.random.default_rng(8)
    camera_from_cup = syn.facing_pose(np.array([0.04, -0.03, 0.75]), tilt_deg=30.0, tilt_axis_rad=2.0, spin_rad=1.0)
    cup = syn.Patch(camera_from_patch=camera_from_cup, marker_id=7, side_m=0.04)
    arm = syn.occluder_between(camera_from_cup, fraction=0.6, size_m=0.12)
    period = scene.frame_period_ns

    def frame(k: int, patches):
        image = syn.render(patches, settings=syn.RenderSettings(), rng=rng, stamp_ns=k * period,
                           torso_from_camera=scene.torso_from_camera)
        return {o.name: o for o in pipeline.process(image).objects}["cup"]

    seen = [frame(k, [cup]) for k in range(3)]
    assert seen[-1].visible and seen[-1].last_seen_ns == 2 * period
    hidden = [frame(k, [cup, arm]) for k in range(3, 6)]
    for state in hidden:
        assert not state.visible
        assert state.torso_from_object == seen[-1].torso_from_object
        assert state.last_seen_ns == 2 * period
    assert hidden[0].confidence > hidden[1].confidence > hidden[2].confidence > 0.0
    back = frame(6, [cup])
    assert back.visible and back.last_seen_ns == 6 * period
    truth = scene.torso_from_camera @ camera_from_cup
    assert np.linalg.norm(matrix_from_pose(back.torso_from_object)[:3, 3] - truth[:3, 3]) < 0.003
    assert not pipeline.problems.counts
