"""Bad input: corrupt images, wrong intrinsics, bad depth, unknown markers, bad camera poses.
Each is counted by kind and logged once; the pipeline keeps going and invents no pose."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from schemas.geometry import Pose, Quaternion
from schemas.messages import CameraImage, CameraIntrinsics
from services.perception import synthetic as syn
from services.perception.pipeline import PerceptionPipeline

PERIOD_NS = 200_000_000


def _cup_image(rng: np.random.Generator, stamp_ns: int, **settings) -> CameraImage:
    pose = syn.facing_pose(np.array([0.0, 0.02, 0.7]), tilt_deg=20.0, tilt_axis_rad=0.5, spin_rad=0.2)
    return syn.render([syn.Patch(camera_from_patch=pose, marker_id=7, side_m=0.04)],
                      settings=syn.RenderSettings(**settings), rng=rng, stamp_ns=stamp_ns)


@pytest.fixture(scope="module")
def good_image() -> CameraImage:
    return _cup_image(np.random.default_rng(0), 0)


def _corruptions(good: CameraImage) -> dict[str, CameraImage]:
    png = good.color
    jpeg = _cup_image(np.random.default_rng(1), 0, color_encoding="jpeg").color
    wrong_size = good.intrinsics.model_copy(update={"width": 320, "height": 240})
    off_centre = good.intrinsics.model_copy(update={"cx": 900.0})
    bad_distortion = good.intrinsics.model_copy(update={"distortion": [0.1, 0.2, 0.3]})
    infinite = good.intrinsics.model_copy(update={"fx": float("inf")})
    return {
        "empty_color": good.model_copy(update={"color": b""}),
        "undecodable_color": good.model_copy(update={"color": b"\x89PNG\r\n\x1a\n" + b"garbage" * 50}),
        "truncated_png": good.model_copy(update={"color": png[: len(png) // 2]}),
        "truncated_jpeg": good.model_copy(update={"color_encoding": "jpeg", "color": jpeg[: len(jpeg) // 2]}),
        "png_claimed_jpeg": good.model_copy(update={"color_encoding": "jpeg"}),
        "wrong_size": good.model_copy(update={"intrinsics": wrong_size}),
        "off_centre": good.model_copy(update={"intrinsics": off_centre}),
        "bad_distortion": good.model_copy(update={"intrinsics": bad_distortion}),
        "infinite_focal": good.model_copy(update={"intrinsics": infinite}),
        "zero_quaternion": good.model_copy(
            update={"torso_from_camera": Pose(orientation=Quaternion(x=0.0, y=0.0, z=0.0, w=0.0))}
        ),
    }


EXPECTED_KIND = {
    "empty_color": "empty_color",
    "undecodable_color": "undecodable_color",
    "truncated_png": "undecodable_color",
    "truncated_jpeg": "undecodable_color",
    "png_claimed_jpeg": "undecodable_color",
    "wrong_size": "bad_intrinsics",
    "off_centre": "bad_intrinsics",
    "bad_distortion": "bad_intrinsics",
    "infinite_focal": "bad_intrinsics",
    "zero_quaternion": "bad_camera_pose",
}


@pytest.mark.parametrize("case", sorted(EXPECTED_KIND))
def test_perception_unusable_frame_is_counted_and_invents_nothing(pipeline: PerceptionPipeline, good_image, case) -> None:
    bad = _corruptions(good_image)[case].model_copy(update={"stamp_ns": 5 * PERIOD_NS})
    result = pipeline.process(bad)  # before any good frame: every object stays never seen
    assert result.stamp_ns == 5 * PERIOD_NS
    assert all(o.torso_from_object is None and not o.visible for o in result.objects)
    assert pipeline.problems.counts == {EXPECTED_KIND[case]: 1}


def test_perception_bad_frames_keep_the_last_pose_not_visible(pipeline: PerceptionPipeline, good_image, caplog) -> None:
    for k in range(2):
        seen = pipeline.process(good_image.model_copy(update={"stamp_ns": k * PERIOD_NS}))
    cup = {o.name: o for o in seen.objects}["cup"]
    assert cup.visible
    caplog.set_level(logging.WARNING, logger="services.perception.pipeline")
    stamp = 2 * PERIOD_NS
    for _repeat in range(2):
        for bad in _corruptions(good_image).values():
            result = pipeline.process(bad.model_copy(update={"stamp_ns": stamp}))
            held = {o.name: o for o in result.objects}["cup"]
            assert not held.visible
            assert held.torso_from_object == cup.torso_from_object and held.last_seen_ns == cup.last_seen_ns
            stamp += PERIOD_NS
    kinds = set(EXPECTED_KIND.values())
    assert set(pipeline.problems.counts) == kinds
    assert sum(pipeline.problems.counts.values()) == 2 * len(EXPECTED_KIND)
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == len(kinds)  # once per kind
    # and it keeps working afterwards
    result = pipeline.process(good_image.model_copy(update={"stamp_ns": stamp}))
    assert {o.name: o for o in result.objects}["cup"].visible


def test_perception_bad_depth_falls_back_to_pnp(pipeline: PerceptionPipeline, good_image) -> None:
    small_depth = syn.render([], settings=syn.RenderSettings(intrinsics=CameraIntrinsics(
        width=320, height=240, fx=262.5, fy=262.5, cx=159.5, cy=119.5)), rng=np.random.default_rng(3)).depth
    cases = {
        "depth_size_mismatch": good_image.model_copy(update={"depth": small_depth}),
        "undecodable_depth": good_image.model_copy(update={"depth": b"not a png"}),
        "empty_depth": good_image.model_copy(update={"depth": b""}),
    }
    for k, (kind, image) in enumerate(cases.items()):
        for j in range(2):
            result = pipeline.process(image.model_copy(update={"stamp_ns": (2 * k + j) * PERIOD_NS}))
        assert pipeline.problems.counts[kind] == 2
        assert pipeline.last_marker_poses and not pipeline.last_marker_poses[0].depth_used
        assert {o.name: o for o in result.objects}["cup"].visible


def test_perception_unknown_marker_ids_are_counted_not_mapped(pipeline: PerceptionPipeline) -> None:
    rng = np.random.default_rng(4)
    pose = syn.facing_pose(np.array([0.0, 0.0, 0.7]), tilt_deg=15.0, tilt_axis_rad=0.0, spin_rad=0.0)
    for k in range(3):
        image = syn.render([syn.Patch(camera_from_patch=pose, marker_id=9, side_m=0.05)],
                           settings=syn.RenderSettings(), rng=rng, stamp_ns=k * PERIOD_NS)
        result = pipeline.process(image)
        assert all(o.torso_from_object is None for o in result.objects)
    assert pipeline.problems.counts == {"unknown_marker_id": 3}
    assert pipeline.unknown_ids == {9}


def test_perception_frame_without_markers_is_fine(pipeline: PerceptionPipeline) -> None:
    image = syn.render([], settings=syn.RenderSettings(), rng=np.random.default_rng(5), stamp_ns=7)
    result = pipeline.process(image)
    assert result.stamp_ns == 7 and [o.name for o in result.objects] == ["box", "cup"]
    assert not pipeline.problems.counts


def test_perception_wrong_marker_size_is_flagged_by_depth(caplog) -> None:
    """The map says 6 cm, the printed marker is 4 cm: PnP puts it 50 % too far, depth does not."""
    from services.perception.config import PerceptionConfig, parse_marker_map

    pipeline = PerceptionPipeline(PerceptionConfig(marker_map=parse_marker_map({"cup": [{"id": 7, "side_m": 0.06}]})))
    caplog.set_level(logging.WARNING, logger="services.perception.pipeline")
    rng = np.random.default_rng(6)
    for k in range(2):
        pipeline.process(_cup_image(rng, k * PERIOD_NS))
    assert pipeline.depth_fallbacks == {"position_mismatch": 2}
    assert sum("side_m" in r.getMessage() for r in caplog.records) == 1
