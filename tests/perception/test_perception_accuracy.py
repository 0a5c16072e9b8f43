"""Pose accuracy on synthetic RGB-D scenes against their exact ground truth."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from robot.transforms import invert_transform, rotation_angle_rad
from schemas.conversions import matrix_from_pose
from services.perception import synthetic as syn
from services.perception.config import DepthConfig, PerceptionConfig, parse_marker_map
from services.perception.pipeline import PerceptionPipeline

SIDES_M = {3: 0.05, 4: 0.05, 7: 0.04}


def _marker_errors(pipeline: PerceptionPipeline, *, seed: int, frames: int, settings: syn.RenderSettings):
    """Position (m) and angle (deg) errors of every detected marker, the markers placed per
    frame ``{frame: {ids}}``, and per detection ``(frame, marker_id, depth_status)``. A marker
    reported twice in one frame, or one that was not placed, fails here."""
    rng = np.random.default_rng(seed)
    errors, placed, detections = [], {}, []
    for k in range(frames):
        truth = {mid: syn.random_marker_pose(rng, distance_m=(0.6, 1.2), max_tilt_deg=50.0) for mid in SIDES_M}
        patches = [syn.Patch(camera_from_patch=pose, marker_id=mid, side_m=SIDES_M[mid]) for mid, pose in truth.items()]
        image = syn.render(patches, settings=settings, rng=rng, stamp_ns=k)
        placed[k] = set(truth)
        poses = pipeline.marker_poses(image)
        ids = [pose.marker_id for pose in poses]
        assert len(ids) == len(set(ids)) and set(ids) <= placed[k], f"frame {k}: detected {ids} of {sorted(placed[k])}"
        for pose in poses:
            gt = truth[pose.marker_id]
            detections.append((k, pose.marker_id, pose.depth_status))
            errors.append(
                (
                    float(np.linalg.norm(pose.camera_from_marker[:3, 3] - gt[:3, 3])),
                    float(np.degrees(rotation_angle_rad(pose.camera_from_marker, gt))),
                )
            )
    return np.array(errors), placed, detections


def _missed(placed: dict[int, set[int]], detections) -> list[tuple[int, int]]:
    found = {(k, mid) for k, mid, _ in detections}
    return sorted((k, mid) for k, ids in placed.items() for mid in ids if (k, mid) not in found)


def test_perception_marker_poses_with_depth_meet_the_targets(pipeline: PerceptionPipeline) -> None:
    # near (0.6-1.2 m), tilted at most 50 degrees, no occluder: every marker of every frame is found
    errors, placed, detections = _marker_errors(pipeline, seed=11, frames=6, settings=syn.RenderSettings())
    assert not _missed(placed, detections), f"missed (frame, marker): {_missed(placed, detections)}"
    position_mm, angle_deg = errors[:, 0] * 1000, errors[:, 1]
    assert np.median(position_mm) < 2.0 and position_mm.max() < 15.0
    assert np.median(angle_deg) < 1.0 and angle_deg.max() < 5.0
    not_refined = [d for d in detections if d[2] != "used"]
    assert not not_refined, f"depth refinement not used for (frame, marker, status): {not_refined}"


def test_perception_marker_poses_without_depth_use_pnp_only(perception_config: PerceptionConfig) -> None:
    pipeline = PerceptionPipeline(perception_config)
    errors, placed, detections = _marker_errors(pipeline, seed=12, frames=5, settings=syn.RenderSettings(with_depth=False))
    assert not _missed(placed, detections), f"missed (frame, marker): {_missed(placed, detections)}"
    assert {status for *_, status in detections} == {"no_depth"}
    assert np.median(errors[:, 0]) < 0.005
    assert np.median(errors[:, 1]) < 2.0


def test_perception_depth_refinement_beats_pnp_on_small_oblique_markers(perception_config: PerceptionConfig) -> None:
    """Far (1.1-1.3 m), small (4-5 cm) markers: PnP's distance and tilt are weak; depth fixes them."""
    rng = np.random.default_rng(5)
    with_depth = PerceptionPipeline(perception_config)
    pnp_cfg = perception_config.model_copy(update={"depth": DepthConfig(enabled=False)})
    pnp_only = PerceptionPipeline(pnp_cfg)
    depth_err, pnp_err = [], []
    for k in range(5):
        truth = {mid: syn.random_marker_pose(rng, distance_m=(1.1, 1.3), max_tilt_deg=30.0) for mid in SIDES_M}
        patches = [syn.Patch(camera_from_patch=p, marker_id=mid, side_m=SIDES_M[mid]) for mid, p in truth.items()]
        image = syn.render(patches, settings=syn.RenderSettings(noise_sigma_gray=4.0, blur_sigma_px=0.9), rng=rng, stamp_ns=k)
        for store, pipe in ((depth_err, with_depth), (pnp_err, pnp_only)):
            for pose in pipe.marker_poses(image):
                store.append(np.linalg.norm(pose.camera_from_marker[:3, 3] - truth[pose.marker_id][:3, 3]))
    # both find the same markers (the detector is shared), at least 12 of the 15 placed at this range
    assert len(depth_err) == len(pnp_err) >= 12, (len(depth_err), len(pnp_err))
    assert np.median(depth_err) < np.median(pnp_err)
    assert np.percentile(depth_err, 95) < 0.005


def test_perception_object_pose_from_two_offset_markers_in_torso_frame(pipeline: PerceptionPipeline, scene) -> None:
    rng = np.random.default_rng(3)
    camera_from_box = syn.facing_pose(np.array([-0.05, 0.02, 0.8]), tilt_deg=25.0, tilt_axis_rad=0.4, spin_rad=0.3)
    patches = [
        syn.Patch(camera_from_patch=camera_from_box, marker_id=3, side_m=0.05),
        syn.Patch(camera_from_patch=camera_from_box @ scene.box_from_marker4, marker_id=4, side_m=0.05),
    ]
    result = None
    for k in range(3):
        image = syn.render(patches, settings=syn.RenderSettings(), rng=rng, stamp_ns=k * scene.frame_period_ns,
                           torso_from_camera=scene.torso_from_camera)
        result = pipeline.process(image)
        assert result.stamp_ns == image.stamp_ns
    by_name = {o.name: o for o in result.objects}
    box = by_name["box"]
    assert box.visible and box.marker_ids == [3, 4] and box.last_seen_ns == 2 * scene.frame_period_ns
    assert 0.0 < box.confidence <= 1.0
    truth = scene.torso_from_camera @ camera_from_box
    estimate = matrix_from_pose(box.torso_from_object)
    assert np.linalg.norm(estimate[:3, 3] - truth[:3, 3]) < 0.003
    assert np.degrees(rotation_angle_rad(estimate, truth)) < 1.5
    # the cup was never in view: never seen, nothing invented
    cup = by_name["cup"]
    assert cup.torso_from_object is None and not cup.visible and cup.last_seen_ns is None and cup.confidence == 0.0


def test_perception_jpeg_frames_are_accurate_too(pipeline: PerceptionPipeline) -> None:
    errors, placed, detections = _marker_errors(pipeline, seed=13, frames=3, settings=syn.RenderSettings(color_encoding="jpeg"))
    missed = _missed(placed, detections)
    assert len(missed) <= 0.2 * sum(len(ids) for ids in placed.values()), f"missed (frame, marker): {missed}"
    assert all(any(k == frame for k, *_ in detections) for frame in placed), "a frame without any detection"
    assert np.median(errors[:, 0]) < 0.003 and np.median(errors[:, 1]) < 1.5


def test_perception_marker_map_offsets_are_inverted_correctly(scene) -> None:
    """A marker mounted rotated on its object: the object pose, not the marker's, is published."""
    mounted = [0.0, 0.0, 0.03, *Rotation.from_euler("x", 90, degrees=True).as_quat()]
    cfg = PerceptionConfig(marker_map=parse_marker_map({"bolt": [{"id": 5, "side_m": 0.05, "object_from_marker": mounted}]}))
    pipeline = PerceptionPipeline(cfg)
    object_from_marker = matrix_from_pose(cfg.marker_map["bolt"][0].object_from_marker)
    camera_from_marker = syn.facing_pose(np.array([0.05, 0.0, 0.7]), tilt_deg=20.0, tilt_axis_rad=1.0, spin_rad=0.0)
    rng = np.random.default_rng(2)
    for k in range(2):
        image = syn.render([syn.Patch(camera_from_patch=camera_from_marker, marker_id=5, side_m=0.05)],
                           settings=syn.RenderSettings(), rng=rng, stamp_ns=k, torso_from_camera=scene.torso_from_camera)
        result = pipeline.process(image)
    truth = scene.torso_from_camera @ camera_from_marker @ invert_transform(object_from_marker)
    estimate = matrix_from_pose(result.objects[0].torso_from_object)
    assert np.linalg.norm(estimate[:3, 3] - truth[:3, 3]) < 0.003
    assert np.degrees(rotation_angle_rad(estimate, truth)) < 1.5
