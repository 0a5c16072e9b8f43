"""Algorithm 1 (paper 3.2.4): nearest eligible demonstration, skill requests, goal shifts, refusals."""

from __future__ import annotations

import numpy as np
import pytest

from robot.transforms import xyz_quat_to_matrix
from schemas import messages as m
from schemas.conversions import matrix_from_pose
from services.executor.skill import skill_goal
from services.executor.skill_config import SkillSafetyConfig
from services.planner.algorithm1 import plan_replay, sequence_fsa, with_current_frame
from services.planner.config import ReplayConfig
from services.planner.errors import ReplayError
from services.segmenter.pipeline import initial_object_frames


@pytest.fixture()
def scene(synth):
    """Three demonstrations and a current configuration nearest to 'near-unframed', then 'middle'."""
    s = synth
    now_red, now_green = s.block(-0.06, -0.12, 0.25), s.block(-0.12, 0.04, -0.2)
    demos = [
        s.make_demo("far", s.block(0.0, 0.10), s.block(-0.15, -0.10)),
        s.make_demo("near-unframed", s.block(-0.06, -0.11), s.block(-0.12, 0.05)),
        s.make_demo("middle", s.block(-0.04, -0.08), s.block(-0.10, 0.08), red_first_seen=3),
    ]
    seg = s.segmentation(
        s.demo_segmentation("far"),
        s.demo_segmentation("near-unframed", frames=("red_block", None, "torso")),
        s.demo_segmentation("middle"),
        demos=demos,
    )
    objects = s.object_poses(5_000_000_000, red_block=now_red, green_block=now_green)
    return demos, seg, objects, now_red, now_green


def test_picks_the_nearest_demonstration_with_a_frame_for_every_segment(scene):
    demos, seg, objects, *_ = scene
    plan = plan_replay(demos, seg, objects, request_prefix="r", stamp_ns=7)
    assert plan.demo_id == "middle"
    assert plan.object_names == ("green_block", "red_block")
    by_id = {c.demo_id: c for c in plan.candidates}
    assert by_id["near-unframed"].distance_m is None and "no frame" in by_id["near-unframed"].reason
    assert by_id["middle"].distance_m < by_id["far"].distance_m
    assert plan.distance_m == pytest.approx(by_id["middle"].distance_m)


def test_requests_carry_each_segment_with_its_frame_poses(scene, synth):
    demos, seg, objects, now_red, now_green = scene
    plan = plan_replay(demos, seg, objects, request_prefix="r", stamp_ns=7)
    demo = next(d for d in demos if d.demo_id == "middle")
    assert [r.request_id for r in plan.requests] == ["r-0", "r-1", "r-2"]
    assert [r.frame for r in plan.requests] == ["red_block", "green_block", "torso"]
    assert [r.exemplar.segment_index for r in plan.requests] == [0, 1, 2]
    n = synth.segment_samples
    for k, req in enumerate(plan.requests):
        assert req.stamp_ns == 7 and req.arm == "left" and req.exemplar.demo_id == "middle"
        end = (k + 1) * n
        np.testing.assert_allclose(req.trajectory, demo.left[k * n : end])
        np.testing.assert_allclose(req.times_s, np.arange(end - k * n) * 0.1)
    starts = initial_object_frames(demo)  # the segmenter's definition of the frame's demo pose
    red_req, green_req, torso_req = plan.requests
    np.testing.assert_allclose(matrix_from_pose(red_req.frame_pose_at_demo_start), starts["red_block"], atol=1e-12)
    np.testing.assert_allclose(matrix_from_pose(green_req.frame_pose_at_demo_start), starts["green_block"], atol=1e-12)
    np.testing.assert_allclose(matrix_from_pose(red_req.frame_pose_now), now_red, atol=1e-12)
    assert torso_req.frame_pose_at_demo_start is None and torso_req.frame_pose_now is None


def test_goals_shift_with_the_frame_objects(scene, synth):
    demos, seg, objects, now_red, now_green = scene
    plan = plan_replay(demos, seg, objects)
    safety = SkillSafetyConfig()
    red_goal = skill_goal(plan.requests[0], np.asarray(plan.requests[0].trajectory[-1]), safety)
    np.testing.assert_allclose(xyz_quat_to_matrix(red_goal[:7]), synth.tool_goal(now_red, synth.above_red), atol=1e-9)
    green_goal = skill_goal(plan.requests[1], np.asarray(plan.requests[1].trajectory[-1]), safety)
    np.testing.assert_allclose(xyz_quat_to_matrix(green_goal[:7]), synth.tool_goal(now_green, synth.above_green), atol=1e-9)
    home_goal = skill_goal(plan.requests[2], np.asarray(plan.requests[2].trajectory[-1]), safety)
    np.testing.assert_allclose(home_goal, plan.requests[2].trajectory[-1])


def test_refuses_when_a_frame_object_was_never_seen_by_perception(scene, synth):
    demos, seg, _objects, now_red, _green = scene
    unseen = synth.object_poses(0, red_block=now_red, green_block=None)
    with pytest.raises(ReplayError, match="'green_block' never seen by perception"):
        plan_replay(demos, seg, unseen)
    missing = synth.object_poses(0, red_block=now_red)
    with pytest.raises(ReplayError, match="never seen by perception"):
        plan_replay(demos, seg, missing)


def test_frame_pose_now_comes_from_the_latest_object_poses(scene, synth):
    demos, seg, objects, now_red, now_green = scene
    plan = plan_replay(demos, seg, objects)
    moved = synth.block(0.0, 0.0, 0.4)
    req = with_current_frame(plan.requests[1], synth.object_poses(9, red_block=now_red, green_block=moved), stamp_ns=9)
    assert req.stamp_ns == 9
    np.testing.assert_allclose(matrix_from_pose(req.frame_pose_now), moved, atol=1e-12)
    with pytest.raises(ReplayError, match="never seen"):
        with_current_frame(plan.requests[1], synth.object_poses(9, red_block=now_red), stamp_ns=9)
    torso = with_current_frame(plan.requests[2], None, stamp_ns=9)
    assert torso.frame_pose_now is None


def test_clear_errors_without_segmentation_objects_or_eligible_demos(scene, synth):
    demos, seg, objects, *_ = scene
    with pytest.raises(ReplayError, match="no segmentation"):
        plan_replay(demos, None, objects)
    with pytest.raises(ReplayError, match="no object poses"):
        plan_replay(demos, seg, None)
    only_unframed = synth.segmentation(synth.demo_segmentation("near-unframed", frames=("red_block", None, "torso")), demos=demos)
    with pytest.raises(ReplayError, match="near-unframed: segment left/1 .* has no frame"):
        plan_replay(demos, only_unframed, objects)
    with pytest.raises(ReplayError, match="not received"):
        plan_replay([], seg, objects)


def test_corrections_are_not_candidates_and_short_segments_are_dropped(synth):
    s = synth
    red, green = s.block(-0.05, -0.1), s.block(-0.1, 0.05)
    demos = [s.make_demo("fix", red, green, is_correction=True), s.make_demo("full", s.block(0.0, 0.1), green)]
    full = s.demo_segmentation("full")
    tiny = m.Segment(start=full.segments[2].end - 2, end=full.segments[2].end, label=7, skill="left/7", frame=None)
    full.segments[2] = full.segments[2].model_copy(update={"end": full.segments[2].end - 2})
    full.segments.append(tiny)
    seg = s.segmentation(s.demo_segmentation("fix"), full, demos=demos)
    plan = plan_replay(demos, seg, s.object_poses(0, red_block=red, green_block=green))
    assert plan.demo_id == "full" and plan.dropped_segments == 1 and len(plan.requests) == 3
    with pytest.raises(ReplayError, match="has no frame"):
        plan_replay(demos, seg, s.object_poses(0, red_block=red, green_block=green), config=ReplayConfig(min_segment_samples=0))


def test_sequence_fsa_chains_the_chosen_skills(scene):
    demos, seg, objects, *_ = scene
    plan = plan_replay(demos, seg, objects)
    fsa = sequence_fsa(plan, fsa_id="f", stamp_ns=3)
    assert fsa.variant == "sequence" and fsa.start == "start" and fsa.end == "end"
    assert [n.node_id for n in fsa.nodes] == ["start", "s0", "s1", "s2", "end"]
    assert [(e.source, e.target) for e in fsa.edges] == [("start", "s0"), ("s0", "s1"), ("s1", "s2"), ("s2", "end")]
    assert [n.frame for n in fsa.nodes[1:-1]] == ["red_block", "green_block", "torso"]


def test_a_segmentation_without_start_poses_is_refused_with_the_reason(scene, synth):
    demos, seg, objects, *_ = scene
    old = seg.model_copy(update={"object_poses_at_start": {}})  # made before schema 1.1
    with pytest.raises(ReplayError, match="segment the demonstrations again"):
        plan_replay(demos, old, objects)
