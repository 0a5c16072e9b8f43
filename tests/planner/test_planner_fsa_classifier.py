"""The observation feature space, nearest-neighbour transition classifiers and exemplar choice
(paper 4.2.2-4.2.3) on constructed observations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from schemas import messages as m
from services.planner.errors import FsaError
from services.planner.fsa.classifier import NearestNeighbour, choose_exemplar, exemplar_observations, transition_classifiers
from services.planner.fsa.construction import END, START, fsa_from_segmentation
from services.planner.fsa.observation import FeatureConfig, FeatureSpace, Observation, common_objects, rotation_matrices

HOME = np.array([0.5, 0.2, 0.0, 0.0, 0.0, 0.0, 1.0, 0.08])
BLOCK = np.array([0.6, 0.0, -0.2, 0.0, 0.0, 0.0, 1.0])


def obs(left=HOME, right=HOME, block=BLOCK) -> Observation:
    return Observation(left=np.asarray(left, float), right=np.asarray(right, float), objects={"block": np.asarray(block, float)})


def moved(sample: np.ndarray, *, dxyz=(0, 0, 0), rotvec=(0, 0, 0), gripper=None) -> np.ndarray:
    out = np.array(sample, float)
    out[:3] += dxyz
    out[3:7] = (Rotation.from_rotvec(rotvec) * Rotation.from_quat(out[3:7])).as_quat()
    if gripper is not None:
        out[7] = gripper
    return out


def test_feature_space_units_and_quaternion_sign():
    space = FeatureSpace(("block",), FeatureConfig(position_scale_m=0.05, rotation_scale_rad=0.5, gripper_scale_m=0.01))
    base = space.features(obs())
    assert base.shape == (2 * 13 + 12,) == (space.dim,)
    dist = lambda o: float(np.linalg.norm(space.features(o) - base))  # noqa: E731
    assert dist(obs(left=moved(HOME, dxyz=(0.05, 0, 0)))) == pytest.approx(1.0), "5 cm of tool is one unit"
    assert dist(obs(block=np.r_[BLOCK[:3] + [0, 0.05, 0], BLOCK[3:]])) == pytest.approx(1.0), "and 5 cm of an object"
    assert dist(obs(right=moved(HOME, gripper=0.07))) == pytest.approx(1.0), "1 cm of gripper is one unit"
    assert dist(obs(left=moved(HOME, rotvec=(0, 0, 0.5)))) == pytest.approx(2 * np.sin(0.25) / 0.5), "0.5 rad: about one unit (chordal)"
    flipped = np.array(HOME)
    flipped[3:7] *= -1
    assert dist(obs(left=flipped)) == pytest.approx(0.0, abs=1e-12), "q and -q are the same orientation"
    with pytest.raises(FsaError, match="block"):
        space.features(Observation(left=HOME, right=HOME, objects={}))
    for q in Rotation.random(20, random_state=3).as_quat():
        np.testing.assert_allclose(rotation_matrices(3.0 * q), Rotation.from_quat(q).as_matrix(), atol=1e-12)


def test_nearest_neighbour_labels_distances_and_ties():
    nn = NearestNeighbour(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 3.0], [1.0, 0.0]]), ["a", "b", "c", "a"])
    label, per = nn.classify(np.array([0.9, 0.1]))
    assert label == "b"
    assert [(p.label, round(p.distance, 6)) for p in per] == [("a", round(np.hypot(0.1, 0.1), 6)), ("b", round(np.hypot(0.1, 0.1), 6)), ("c", round(np.hypot(0.9, 2.9), 6))]
    assert per[0].index == 3, "the nearest 'a' is the second one"
    # b (index 1) and the second a (index 3) are equally near: training order decides
    assert nn.ranked(np.array([1.0, 0.0]))[:2] == [(0.0, 1), (0.0, 3)]
    with pytest.raises(FsaError):
        nn.classify(np.zeros(3))


def _demo(demo_id: str, samples: list[np.ndarray], block=BLOCK, *, cup: bool = False) -> m.Demonstration:
    """A left-arm demonstration with the block in view throughout (and a cup seen from its last sample)."""
    n = len(samples)
    objects = {"block": [list(block)] * n}
    if cup:
        objects["cup"] = [None] * (n - 1) + [list(BLOCK)]
    return m.Demonstration(
        stamp_ns=0, demo_id=demo_id, start_ns=0, end_ns=(n - 1) * 100_000_000, times_ns=[k * 100_000_000 for k in range(n)],
        left=[list(s) for s in samples], right=[list(HOME)] * n, active_arm=["left"] * n, object_poses=objects,
    )  # fmt: skip


def _seg(entries: dict[str, list[tuple[int, int, int]]]) -> m.Segmentation:
    demos = [
        m.DemoSegmentation(demo_id=d, arm="left", labels=[], segments=[m.Segment(start=s, end=e, label=lab, skill=f"left/{lab}@torso", frame="torso") for lab, s, e in segs])
        for d, segs in entries.items()
    ]
    return m.Segmentation(stamp_ns=0, request_id="c", demos=demos, seed=0, chains=1, iterations=1, log_probability=0.0, chain_log_probabilities=[])


def test_transition_classifier_is_trained_on_final_observations_labelled_with_the_successor():
    """Node 0 is followed by node 1 where its exemplar ended with the gripper closed, by node 2
    where it ended open; the start node's classifier sees each demonstration's first sample."""
    closed, opened = moved(HOME, dxyz=(0.1, 0, 0), gripper=0.04), moved(HOME, dxyz=(0.1, 0, 0), gripper=0.08)
    far_start = moved(HOME, dxyz=(0, 0.3, 0))
    demos = {
        "d1": _demo("d1", [HOME] * 4 + [closed] + [HOME] * 5, cup=True),
        "d2": _demo("d2", [HOME] * 4 + [opened] + [HOME] * 5),
        "d3": _demo("d3", [far_start] * 5 + [HOME] * 5),
    }
    seg = _seg({"d1": [(0, 0, 5), (1, 5, 10)], "d2": [(0, 0, 5), (2, 5, 10)], "d3": [(3, 0, 5), (2, 5, 10)]})
    g = fsa_from_segmentation(seg)
    space = FeatureSpace(common_objects(list(demos.values())))
    assert space.object_names == ("block",), "only objects seen in every demonstration"
    observations = exemplar_observations(g, demos, space)
    classifiers = transition_classifiers(g, observations)
    assert set(classifiers) == {START, "left-0"}, "only nodes with several successors"
    assert classifiers["left-0"].labels == ("left-1", "left-2")
    x = space.features(obs(left=moved(HOME, dxyz=(0.12, 0.01, 0), gripper=0.045)))
    assert classifiers["left-0"].classify(x)[0] == "left-1"
    x = space.features(obs(left=moved(HOME, dxyz=(0.08, 0, 0), gripper=0.075)))
    assert classifiers["left-0"].classify(x)[0] == "left-2"
    assert classifiers[START].classify(space.features(obs(left=moved(HOME, dxyz=(0, 0.28, 0)))))[0] == "left-3"
    assert classifiers[START].classify(space.features(obs()))[0] == "left-0"
    assert g.children("left-1") == (END,)


def test_exemplar_choice_is_the_nearest_first_observation_that_can_run():
    starts = [moved(HOME, dxyz=(dx, 0, 0)) for dx in (0.0, 0.1, 0.2)]
    demos = {f"d{i}": _demo(f"d{i}", [s] * 6) for i, s in enumerate(starts)}
    g = fsa_from_segmentation(_seg({f"d{i}": [(0, 0, 6)] for i in range(3)}))
    space = FeatureSpace(("block",))
    first = exemplar_observations(g, demos, space).first
    x = space.features(obs(left=moved(HOME, dxyz=(0.13, 0, 0))))
    k, dist, n = choose_exemplar(g, "left-0", x, first, runnable=lambda k: "")
    assert g.exemplars[k].demo_id == "d1" and n == 3 and dist == pytest.approx(0.03 / 0.05)
    k, _, n = choose_exemplar(g, "left-0", x, first, runnable=lambda k: "no frame" if g.exemplars[k].demo_id == "d1" else "")
    assert g.exemplars[k].demo_id == "d2" and n == 2, "an exemplar that cannot run is passed over"
    with pytest.raises(FsaError, match="3 x no frame"):
        choose_exemplar(g, "left-0", x, first, runnable=lambda k: "no frame")


def test_exemplar_choice_prefers_the_exemplars_that_entered_the_node_from_where_the_replay_comes():
    """A loop the splitting keeps: node 1 is visited after node 0 (a carry) and after node 2 (a
    release). Entering from node 0, a release exemplar is passed over even when its first
    observation is the nearest; it is taken only when no exemplar that came from node 0 can run."""
    carry, release = moved(HOME, dxyz=(0.1, 0, 0)), moved(HOME, dxyz=(0.2, 0, 0))
    # label 0 for samples 0-2, label 1 (carry) 3-5, label 2 6-8, label 1 (release) 9-11
    samples = [HOME] * 3 + [carry] * 3 + [HOME] * 3 + [release] * 3
    demos = {"d0": _demo("d0", samples)}
    g = fsa_from_segmentation(_seg({"d0": [(0, 0, 3), (1, 3, 6), (2, 6, 9), (1, 9, 12)]}))
    assert g.parents("left-1") == ("left-0", "left-2")
    first = exemplar_observations(g, demos, FeatureSpace(("block",))).first
    x = FeatureSpace(("block",)).features(obs(left=release))
    segment = lambda k: g.exemplars[k].segment_index  # noqa: E731
    k, dist, n = choose_exemplar(g, "left-1", x, first, runnable=lambda k: "")
    assert segment(k) == 3 and dist == pytest.approx(0.0), "without the edge: the nearest, the release"
    k, dist, n = choose_exemplar(g, "left-1", x, first, runnable=lambda k: "", entered_from="left-0")
    assert segment(k) == 1 and n == 1 and dist == pytest.approx(0.1 / 0.05), "from node 0: the carry"
    k, _, _ = choose_exemplar(g, "left-1", x, first, runnable=lambda k: "", entered_from="left-2")
    assert segment(k) == 3
    k, _, n = choose_exemplar(g, "left-1", x, first, runnable=lambda k: "no frame" if segment(k) == 1 else "", entered_from="left-0")
    assert segment(k) == 3 and n == 1, "none from node 0 can run: any of the node's"
    k, _, _ = choose_exemplar(g, "left-1", x, first, runnable=lambda k: "", entered_from="left-9")
    assert segment(k) == 3, "an edge no exemplar took: any of the node's"


def test_where_attempts_look_alike_the_one_after_which_the_demonstration_moved_on_is_taken():
    """A retry loop: attempt (label 1) then lift (label 2) then attempt again, in demonstration d0
    (a miss, then the insertion) and d1 (a miss, then another miss, then the insertion). The
    attempts begin at nearly the same observation; within the tie margin the attempt its
    demonstration moved on after (its last visit of the node) is taken, beyond it the nearest."""
    hover = moved(HOME, dxyz=(0.1, 0, 0))
    near = moved(hover, dxyz=(0.005, 0, 0))
    # d0: 0 reach (0-3), 1 miss (3-6), 2 lift (6-9), 1 insertion (9-12), 3 home (12-15)
    d0 = [HOME] * 3 + [near] * 3 + [HOME] * 3 + [moved(hover, dxyz=(0.01, 0, 0))] * 3 + [HOME] * 3
    # d1: 0 reach, 1 miss, 2 lift, 1 miss, 2 lift, 1 insertion, 3 home
    d1 = [HOME] * 3 + [hover] * 3 + [HOME] * 3 + [hover] * 3 + [HOME] * 3 + [moved(hover, dxyz=(0.02, 0, 0))] * 3 + [HOME] * 3
    demos = {"d0": _demo("d0", d0), "d1": _demo("d1", d1)}
    seg = _seg({
        "d0": [(0, 0, 3), (1, 3, 6), (2, 6, 9), (1, 9, 12), (3, 12, 15)],
        "d1": [(0, 0, 3), (1, 3, 6), (2, 6, 9), (1, 9, 12), (2, 12, 15), (1, 15, 18), (3, 18, 21)],
    })  # fmt: skip
    g = fsa_from_segmentation(seg)
    last = {(g.exemplars[k].demo_id, g.exemplars[k].segment_index): not g.returns_to_node(k) for k in g.members["left-1"]}
    assert last == {("d0", 1): False, ("d0", 3): True, ("d1", 1): False, ("d1", 3): False, ("d1", 5): True}
    first = exemplar_observations(g, demos, FeatureSpace(("block",))).first
    x = FeatureSpace(("block",)).features(obs(left=hover))
    which = lambda k: (g.exemplars[k].demo_id, g.exemplars[k].segment_index)  # noqa: E731
    k, dist, _ = choose_exemplar(g, "left-1", x, first, runnable=lambda k: "", entered_from="left-2", tie=0.0)
    assert which(k) == ("d1", 3) and dist == pytest.approx(0.0), "no margin: the nearest, a miss"
    k, dist, n = choose_exemplar(g, "left-1", x, first, runnable=lambda k: "", entered_from="left-2", tie=1.0)
    assert which(k) == ("d0", 3) and n == 3, "within 1 unit (5 cm): the nearest attempt that worked"
    k, _, _ = choose_exemplar(g, "left-1", x, first, runnable=lambda k: "", entered_from="left-2", tie=0.1)
    assert which(k) == ("d1", 3), "the insertions begin 1 cm (0.2 unit) and more away: beyond this margin"
    k, _, _ = choose_exemplar(g, "left-1", x, first, runnable=lambda k: "" if which(k) != ("d0", 3) else "no frame",
                              entered_from="left-2", tie=1.0)  # fmt: skip
    assert which(k) == ("d1", 5), "the next attempt that worked when that one cannot run"
    with pytest.raises(FsaError, match="tie"):
        choose_exemplar(g, "left-1", x, first, runnable=lambda k: "", tie=-1.0)
