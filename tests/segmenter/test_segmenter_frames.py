"""Coordinate frame detection on constructed segment endpoints."""

import numpy as np
import pytest

from services.segmenter.config import FrameConfig
from services.segmenter.errors import InputDataError
from services.segmenter.frames import assign_frames, points_in_frames


def _pose(t, yaw=0.0):
    T = np.eye(4)
    c, s = np.cos(yaw), np.sin(yaw)
    T[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    T[:3, 3] = t
    return T


def test_points_in_frames():
    p = np.array([1.0, 1.0, 0.0])
    out = points_in_frames(p, np.stack([np.eye(4), _pose([1, 0, 0], np.pi / 2)]))
    np.testing.assert_allclose(out[0], p)
    np.testing.assert_allclose(out[1], [1.0, 0.0, 0.0], atol=1e-12)


def test_assign_frames_constructed():
    rng = np.random.default_rng(0)
    names = ["torso", "cup", "box"]
    S = 9
    ep = rng.uniform(-1, 1, size=(S, 3, 3))  # scattered everywhere by default
    labels = np.array([0, 0, 0, 1, 1, 1, 2, 2, 2])
    # label 0 always ends at the same place relative to the cup
    ep[0:3, 1] = [0.1, 0.0, 0.05]
    # label 1: two segments end near the box, one near the torso point -> that one alone is 'none'
    ep[3:5, 2] = [0.0, 0.2, 0.0]
    # label 2: consistent in both torso (3 segs) and cup (2 segs) -> the larger cluster wins
    ep[6:9, 0] = [0.5, 0.5, 0.5]
    ep[6:8, 1] = [0.3, 0.3, 0.3]
    ep += rng.normal(0, 0.005, size=ep.shape) * (np.abs(ep) < 0.6)
    a = assign_frames(labels, ep, names, FrameConfig(threshold_m=0.05))
    assert a.frames[:3] == ("cup",) * 3
    assert a.frames[3:5] == ("box", "box") and a.frames[5] == "none"
    assert a.frames[6:9] == ("torso",) * 3
    # label 1 used two frames -> two distinct skills
    assert a.skills[3] == a.skills[4] != a.skills[5]
    assert a.combos[a.skills[5]] == (1, "none")


def test_assign_frames_bad_shapes():
    with pytest.raises(InputDataError):
        assign_frames(np.array([0, 1]), np.zeros((2, 2, 3)), ["torso"])
    bad = np.zeros((1, 1, 3))
    bad[0, 0, 0] = np.nan
    with pytest.raises(InputDataError):
        assign_frames(np.array([0]), bad, ["torso"])


def test_equally_large_clusters_the_tightest_frame_wins():
    """Layouts that vary little: one label's 8 end points chain into one cluster in the torso
    frame (spread over 4 cm) as in the leg's frame (spread over 2 mm); the leg's frame wins,
    whatever the order of the frames. With the torso the tighter one, the torso wins."""
    rng = np.random.default_rng(3)
    labels = np.zeros(8, int)
    torso = np.array([0.55, 0.26, 0.10]) + rng.uniform(-0.02, 0.02, size=(8, 3))  # the leg lies 2 cm this way or that
    leg = np.array([0.0, 0.0, 0.08]) + rng.normal(0, 0.001, size=(8, 3))  # the grasp, right above the leg every time
    far = rng.uniform(-1, 1, size=(8, 3))
    for names, cols in ((["torso", "leg", "top"], (torso, leg, far)), (["leg", "torso", "top"], (leg, torso, far))):
        a = assign_frames(labels, np.stack(cols, axis=1), names, FrameConfig(threshold_m=0.05))
        assert a.frames == ("leg",) * 8, names
    home = np.array([0.3, 0.4, 0.2]) + rng.normal(0, 0.001, size=(8, 3))
    a = assign_frames(labels, np.stack([home, torso], axis=1), ["torso", "leg"], FrameConfig(threshold_m=0.05))
    assert a.frames == ("torso",) * 8


def test_a_tie_in_spread_stays_with_the_earlier_frame():
    """Two returns home of one demonstration: their end points are as far apart in the torso
    frame as in the block's (one start pose), so the spreads tie and the torso keeps them."""
    labels = np.zeros(2, int)
    home = np.array([[0.404, 0.431, -0.003], [0.401, 0.449, 0.0]])
    block = np.eye(4)
    block[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    block[:3, 3] = [0.5, 0.1, -0.2]
    in_block = np.stack([points_in_frames(p, block[None])[0] for p in home])
    a = assign_frames(labels, np.stack([home, in_block], axis=1), ["torso", "block"], FrameConfig(threshold_m=0.05))
    assert a.frames == ("torso", "torso")
    # the margin is what decides: with none, rounding may go either way, never more than that
    b = assign_frames(labels, np.stack([in_block, home], axis=1), ["block", "torso"], FrameConfig(threshold_m=0.05))
    assert b.frames == ("block", "block"), "the earlier frame keeps a tie whichever it is"


def test_a_segment_shown_once_is_framed_in_the_nearest_object_or_the_torso():
    from services.segmenter.frames import nearest_object_frame

    names = ["torso", "leg", "top"]
    ends = np.array([[0.5, 0.1, 0.0], [0.02, 0.03, 0.0], [0.3, 0.0, 0.1]])  # 3.6 cm from the leg, 32 cm from the top
    assert nearest_object_frame(ends, names, 0.15) == "leg"
    assert nearest_object_frame(ends, names, 0.03) == "torso", "nothing near enough"
    assert nearest_object_frame(ends[:1], names[:1], 0.15) == "torso", "no objects"


def test_a_corrections_unclustered_segment_gets_the_nearest_objects_frame_and_a_demonstrations_does_not():
    """The pipeline's frame pass: label 0 ends at the block in every demonstration (clustered:
    the block's frame); label 1 is shown once, ending 2 cm beside the cup: unframed in a
    demonstration, framed in the cup when its demonstration is a correction."""
    from types import SimpleNamespace

    from services.segmenter.pipeline import _arm_frames

    rng = np.random.default_rng(2)
    blocks = [np.array([0.6, 0.0, -0.1]) + rng.uniform(-0.1, 0.1, 3) * [1, 1, 0] for _ in range(3)]
    cup = np.array([0.5, -0.3, -0.1])

    def arm_path(block, last):
        return [[*block, 0, 0, 0, 1, 0.08]] * 5 + [[*last, 0, 0, 0, 1, 0.08]] * 5

    def run(is_correction):
        demos = [SimpleNamespace(left=arm_path(b, b + [0.0, 0.2, 0.1]), is_correction=False) for b in blocks[:2]]
        demos.append(SimpleNamespace(left=arm_path(blocks[2], cup + [0.02, 0.0, 0.0]), is_correction=is_correction))
        per_demo_arm = {(d, "left"): (None, [(0, 5, 0), (5, 10, 1 if d == 2 else 2)]) for d in range(3)}
        object_frames = [{"block": _pose(b), "cup": _pose(cup)} for b in blocks]
        assignments, _keys, _ends = _arm_frames(demos, "left", per_demo_arm, object_frames, ["block", "cup"], FrameConfig(), None)
        return assignments

    for is_correction, expected in ((False, "none"), (True, "cup")):
        assignments = run(is_correction)
        assert [assignments[(d, "left", 0)] for d in range(3)] == ["block"] * 3
        assert assignments[(2, "left", 5)] == expected, (is_correction, assignments)


def test_a_skill_born_in_a_demonstration_segmented_against_a_library_gets_the_nearest_objects_frame():
    """The library experiment: one new demonstration, its label 0 the library's skill (the
    exemplars end at their blocks: framed in the block), its label 1 born in it (shown once,
    ending 2 cm beside the cup). Born, it is framed in the cup; had the library a skill 1 with
    no exemplar there, it stays unframed as any demonstration's segment would."""
    from types import SimpleNamespace

    from services.segmenter.pipeline import _arm_frames

    rng = np.random.default_rng(3)
    blocks = [np.array([0.6, 0.0, -0.1]) + rng.uniform(-0.1, 0.1, 3) * [1, 1, 0] for _ in range(3)]
    cup = np.array([0.5, -0.3, -0.1])
    # the library's exemplars of skill 0, one per library demonstration: end points in (torso, block, cup)
    ends = [[b + [0, 0, 0.05], [0.0, 0.0, 0.05], b + [0, 0, 0.05] - cup] for b in blocks[:2]]
    exemplars = {"frame_names": ["torso", "block", "cup"], "labels": [0, 0], "endpoints": np.asarray(ends).ravel().tolist()}
    new_block = blocks[2]
    demos = [SimpleNamespace(left=[[*(new_block + [0, 0, 0.05]), 0, 0, 0, 1, 0.08]] * 5 + [[*(cup + [0.02, 0, 0]), 0, 0, 0, 1, 0.08]] * 5,
                             is_correction=False)]
    per_demo_arm = {(0, "left"): (None, [(0, 5, 0), (5, 10, 1)])}
    object_frames = [{"block": _pose(new_block), "cup": _pose(cup)}]
    for library_skills, expected in ((1, "cup"), (2, "none")):
        library = SimpleNamespace(skills=(None,) * library_skills, meta={"exemplars": exemplars})
        assignments, _k, _e = _arm_frames(demos, "left", per_demo_arm, object_frames, ["block", "cup"], FrameConfig(), library)
        assert assignments[(0, "left", 0)] == "block", "the library skill, framed with the library's exemplars"
        assert assignments[(0, "left", 5)] == expected, (library_skills, assignments)


def test_a_corrections_end_point_does_not_reframe_the_demonstrations():
    """The assembly integration: eight grasps end within millimetres in the leg's frame and
    chain over 4 cm in the torso's (equally large clusters: the leg is tighter and wins). A
    correction's grasp after it pulled the leg ends where the others do in the torso frame but
    10 cm off in the frame of the leg's start pose. Voting, it makes the torso's cluster the
    larger one, and every grasp goes to the torso; not voting, the eight stay in the leg and the
    correction's is framed by the cluster it joins, the torso's."""
    rng = np.random.default_rng(5)
    torso = np.array([0.55, 0.26, 0.10]) + rng.uniform(-0.02, 0.02, size=(9, 3))
    leg = np.array([0.0, 0.0, 0.08]) + rng.normal(0, 0.001, size=(9, 3))
    leg[8] += [0.10, 0.0, 0.0]  # the correction's: the leg had been pulled 10 cm
    ep = np.stack([torso, leg], axis=1)
    labels = np.zeros(9, int)
    names = ["torso", "leg"]
    everyone = assign_frames(labels, ep, names, FrameConfig())
    assert everyone.frames == ("torso",) * 9, "the paper's rule with the correction voting"
    votes = np.array([True] * 8 + [False])
    a = assign_frames(labels, ep, names, FrameConfig(), votes=votes)
    assert a.frames == ("leg",) * 8 + ("torso",)
    assert assign_frames(labels[:8], ep[:8], names, FrameConfig()).frames == a.frames[:8], "as without the correction"
    # a correction that repeats the demonstrations in their frame joins them there
    ep_same = ep.copy()
    ep_same[8, 1] = leg[0]
    assert assign_frames(labels, ep_same, names, FrameConfig(), votes=votes).frames == ("leg",) * 9
    # a label only corrections show is clustered among them; a non-voting singleton is unframed
    two = assign_frames(np.array([1, 1, 2]), ep[[0, 1, 5]], names, FrameConfig(), votes=np.array([False, False, False]))
    assert two.frames[:2] != ("none", "none") and two.frames[2] == "none"
    with pytest.raises(InputDataError):
        assign_frames(labels, ep, names, FrameConfig(), votes=np.ones(3, bool))


def test_the_pipelines_frame_pass_does_not_let_a_correction_reframe_the_demonstrations():
    """Three demonstrations grasp a block that lies within 2 cm of one place (their grasps
    chain in the torso frame, and are tight in the block's); the correction's block had been
    pushed 10 cm before its grasp, which ends among the others in the torso frame. The three stay
    in the block's frame, the correction's grasp goes to the torso."""
    from types import SimpleNamespace

    from services.segmenter.pipeline import _arm_frames

    rng = np.random.default_rng(4)
    blocks = [np.array([0.6, 0.0, -0.1]) + rng.uniform(-0.01, 0.01, 3) * [1, 1, 0] for _ in range(4)]
    start = [*blocks[:3], blocks[3] + [0.0, 0.1, 0.0]]  # the correction's block at its start, before the push

    def arm_path(end):
        return [[0.3, 0.3, 0.1, 0, 0, 0, 1, 0.08]] * 5 + [[*end, 0, 0, 0, 1, 0.08]] * 5

    demos = [SimpleNamespace(left=arm_path(b + [0.0, 0.0, 0.05]), is_correction=d == 3) for d, b in enumerate(blocks)]
    per_demo_arm = {(d, "left"): (None, [(0, 5, 1), (5, 10, 0)]) for d in range(4)}
    object_frames = [{"block": _pose(b)} for b in start]
    assignments, _keys, _ends = _arm_frames(demos, "left", per_demo_arm, object_frames, ["block"], FrameConfig(), None)
    assert [assignments[(d, "left", 5)] for d in range(4)] == ["block"] * 3 + ["torso"], assignments
