"""The grasp split (FrameConfig.grasp_split_m, docs/algorithms.md 4): a segment in which the
gripper closes with the tool at rest and the tool then travels is cut where the closing ends,
so the approach and grasp are framed in the object grasped and the carry where it goes."""

from __future__ import annotations

import numpy as np
import pytest

from schemas import messages as m
from services.segmenter.config import FrameConfig, SegmenterConfig
from services.segmenter.errors import InputDataError
from services.segmenter.pipeline import (
    _arm_frames,
    gripper_closings,
    initial_object_frames,
    segment_and_build_library,
    segment_demonstrations,
    split_at_grasps,
)

OPEN_M, CLOSED_M = 0.08, 0.02
QUAT = [0.0, 0.7071, 0.0, 0.7071]


def _line(a, b, steps):
    s = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, steps))
    return np.asarray(a) + (np.asarray(b) - np.asarray(a)) * s[:, None]


def _demo(name: str, leg_xy, top_xy, *, regrasp: bool = False) -> m.Demonstration:
    """Descend onto the leg (12 samples, open), close on it at rest (5 samples at 0.12 m/s),
    carry it to the top (20 samples, closed). With ``regrasp``: then open and close again in
    place at the top (the screwing's regrasp: no travel after it)."""
    leg = np.array([*leg_xy, 0.0])
    top = np.array([*top_xy, 0.05])
    descent = _line(leg + [0, 0, 0.10], leg, 12)
    hold = np.repeat(leg[None], 5, axis=0)
    carry = _line(leg, top, 20)[1:]
    path = [descent, hold, carry]
    grip = [np.full(12, OPEN_M), np.linspace(OPEN_M, CLOSED_M, 6)[1:], np.full(19, CLOSED_M)]
    if regrasp:
        still = np.repeat(top[None], 10, axis=0)
        path.append(still)
        grip.append(np.concatenate([np.linspace(CLOSED_M, OPEN_M, 6)[1:], np.linspace(OPEN_M, CLOSED_M, 6)[1:]]))
    xyz = np.vstack(path)
    g = np.concatenate(grip)[:, None]
    n = xyz.shape[0]
    left = np.hstack([xyz, np.tile(QUAT, (n, 1)), g]).tolist()
    right = np.tile([0.3, -0.4, 0.1, 0, 0, 0, 1, 0.0], (n, 1)).tolist()
    return m.Demonstration(
        stamp_ns=0, demo_id=name, start_ns=0, end_ns=n * 100_000_000, times_ns=[i * 100_000_000 for i in range(n)],
        left=left, right=right, active_arm=["left"] * n,
        object_poses={"leg": [[*leg, 0, 0, 0, 1]] * n, "top": [[*top, 0, 0, 0, 1]] * n},
    )  # fmt: skip


def _one_segment_each(demos, label: int = 0):
    out = {}
    for d, demo in enumerate(demos):
        n = len(demo.times_ns)
        out[(d, "left")] = (np.full(n, label, np.int64), [(0, n, label)])
    return out


def test_a_grasp_is_the_closing_with_the_tool_at_rest() -> None:
    demo = _demo("d", (0.6, 0.1), (0.5, -0.1), regrasp=True)
    closings = gripper_closings(demo, "left")
    # the grasp at the leg (samples 11 .. 16) and the regrasp's closing at the top; the opening is no grasp
    assert closings[0] == (11, 16)
    assert closings[1] == (40, 45), closings
    assert gripper_closings(demo, "right") == [], "an arm that is not demonstrated grasps nothing"


def test_a_segment_is_cut_after_a_grasp_followed_by_a_carry_and_the_carries_share_a_label() -> None:
    demos = [_demo("a", (0.6, 0.1), (0.5, -0.1)), _demo("b", (0.65, 0.05), (0.45, -0.12), regrasp=True)]
    per = _one_segment_each(demos, label=2)
    split = split_at_grasps(demos, per, "left", travel_m=0.05, min_segment_samples=3)
    (labels_a, runs_a), (_labels_b, runs_b) = split[(0, "left")], split[(1, "left")]
    # cut where the closing ends; the carry is label 2's twin, 3 (one past the largest label) + 2
    assert runs_a == [(0, 17, 2), (17, 36, 5)]
    assert labels_a[:17].tolist() == [2] * 17 and labels_a[17:].tolist() == [5] * 19
    assert runs_b == [(0, 17, 2), (17, len(demos[1].times_ns), 5)], "the regrasp at the top, with no travel after it, cuts nothing"
    assert split_at_grasps(demos, per, "left", travel_m=0.0, min_segment_samples=3) is per, "0: off"
    assert split_at_grasps(demos, per, "left", travel_m=0.5, min_segment_samples=3) == per, "the carry is shorter than 50 cm"


def test_the_grasp_is_framed_in_the_leg_and_the_carry_in_the_top() -> None:
    # the leg and the top lie differently in each layout: a carry's end repeats in the top's frame only
    demos = [_demo(f"d{k}", leg, top) for k, (leg, top) in enumerate(
        [((0.6, 0.1), (0.5, -0.1)), ((0.68, 0.16), (0.46, -0.14)), ((0.58, 0.22), (0.52, -0.06))])]  # fmt: skip
    frames = [initial_object_frames(d) for d in demos]
    cfg = FrameConfig(threshold_m=0.03)
    whole, _k, _e = _arm_frames(demos, "left", _one_segment_each(demos), frames, ["leg", "top"], cfg, None)
    assert set(whole.values()) == {"top"}, "uncut, the whole grasp-and-carry goes to the top"
    split = split_at_grasps(demos, _one_segment_each(demos), "left", 0.05, 3)
    framed, _k, _e = _arm_frames(demos, "left", split, frames, ["leg", "top"], cfg, None)
    assert {(k[2], f) for k, f in framed.items()} == {(0, "leg"), (17, "top")}


def test_the_split_needs_the_sampler_s_own_skills_for_a_library() -> None:
    demos = [_demo("a", (0.6, 0.1), (0.5, -0.1))]
    sampler = SegmenterConfig().sampler.model_copy(update={"chains": 1, "iterations": 2, "workers": 1})
    with pytest.raises(InputDataError, match="grasp split"):
        segment_and_build_library(demos, sampler=sampler, frames=FrameConfig(grasp_split_m=0.05))
    seg, libraries = segment_and_build_library(demos, sampler=sampler)
    with pytest.raises(InputDataError, match="grasp split"):
        segment_demonstrations(demos, sampler=sampler, frames=FrameConfig(grasp_split_m=0.05), libraries=libraries)


def test_the_segmenter_service_segments_with_the_split_and_refuses_a_library_request_with_a_reason() -> None:
    from services.segmenter.service import SegmenterCore

    cfg = SegmenterConfig()
    cfg.sampler = cfg.sampler.model_copy(update={"chains": 1, "iterations": 5, "workers": 1})
    cfg.frames = cfg.frames.model_copy(update={"grasp_split_m": 0.05})
    out: list = []
    core = SegmenterCore(cfg, emit=lambda _topic, msg: out.append(msg))
    core.demos = [_demo("a", (0.6, 0.1), (0.5, -0.1)), _demo("b", (0.65, 0.05), (0.45, -0.12))]
    core.segment(m.SegmentRequest(stamp_ns=0, request_id="r1", seed=5))
    assert out[-1].phase == "done", out[-1]
    assert any(isinstance(msg, m.Segmentation) and msg.request_id == "r1" for msg in out)
    assert core.libraries == {}, "the split's labels are not the sampler's skills: no library is kept"
    out.clear()
    core.segment(m.SegmentRequest(stamp_ns=1, request_id="r2", seed=5, library_demo_ids=["a"], demo_ids=["b"]))
    assert out[-1].phase == "failed" and "grasp split" in out[-1].detail, out[-1]
