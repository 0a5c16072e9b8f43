"""Transition classifiers that see the observation relative to the node's frame object
(``FeatureConfig.classifier_frame = 'node'``, docs/algorithms.md section 8.4).

The features relative to an object against hand-computed values; which object a node's
classifier takes; and the case it is for: an insertion node whose outcome (the peg in the hole
or 1.5 cm beside it, on the table top) is a few centimetres relative to the hole, while the
hole stands up to 12 cm elsewhere in each demonstration. In the torso frame the nearest final
observation is the demonstration whose hole stood nearest, whatever happened; relative to the
hole, in and out are told apart in every configuration."""

from __future__ import annotations

import math

import numpy as np
import pytest

from schemas import messages as m
from services.planner.errors import FsaError
from services.planner.fsa.classifier import classifier_frames
from services.planner.fsa.learned import learn_fsa
from services.planner.fsa.observation import FeatureConfig, FeatureSpace, Observation, live_observation
from tests.planner.fsa_scenes import HOME, demo, segmentation, state

Q_IDENTITY = [0.0, 0.0, 0.0, 1.0]


def _yaw_quat(yaw: float) -> list[float]:
    return [0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]


def test_features_relative_to_an_object_match_hand_computed_values():
    space = FeatureSpace(("hole", "peg"))
    hole = np.array([0.6, -0.1, -0.2, *_yaw_quat(math.pi / 2)])  # turned 90 degrees about z
    peg = np.array([0.6, -0.1, -0.15, *Q_IDENTITY])  # 5 cm above the hole, unturned
    tool = np.array([0.62, -0.1, -0.1, *Q_IDENTITY, 0.03])  # 2 cm in torso +x from the hole, 10 cm up
    obs = Observation(left=tool, right=np.array(HOME), objects={"hole": hole, "peg": peg})
    x = space.features(obs, frame="hole")
    scale = 0.05
    # torso +x is the hole's -y (the hole is turned +90 degrees): hole_from_tool = (0, -0.02, 0.1)
    np.testing.assert_allclose(x[0:3], np.array([0.0, -0.02, 0.1]) / scale, atol=1e-12)
    # the tool's rotation relative to the hole is a -90 degree yaw
    r_rel = x[3:12].reshape(3, 3) * math.sqrt(2) * 0.5
    np.testing.assert_allclose(r_rel, [[0, 1, 0], [-1, 0, 0], [0, 0, 1]], atol=1e-12)
    assert x[12] == pytest.approx(0.03 / 0.01)  # the gripper is not a pose: unchanged
    hole_at, peg_at = 26, 38  # per-object blocks after the two arms, in name order
    np.testing.assert_allclose(x[hole_at : hole_at + 3], 0.0, atol=1e-12)  # the frame object itself: the identity
    np.testing.assert_allclose(x[hole_at + 3 : hole_at + 12] * math.sqrt(2) * 0.5, np.eye(3).ravel(), atol=1e-12)
    np.testing.assert_allclose(x[peg_at : peg_at + 3], np.array([0.0, 0.0, 0.05]) / scale, atol=1e-12)
    right_at = 13  # the other arm keeps the torso frame
    np.testing.assert_allclose(x[right_at : right_at + 3], np.array(HOME[:3]) / scale, atol=1e-12)
    # moving and turning the arm's tool and the objects together changes nothing relative to the hole
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # +90 degrees about z, then 30 cm along y

    def moved(pose: np.ndarray) -> np.ndarray:
        q = pose[3:7]
        turned = np.array([*(turn @ pose[:3] + [0.0, 0.3, 0.0]), *_quat_mul(_yaw_quat(math.pi / 2), q)])
        return np.concatenate([turned, pose[7:]])

    x_moved = space.features(Observation(left=moved(tool), right=np.array(HOME), objects={"hole": moved(hole), "peg": moved(peg)}), frame="hole")
    np.testing.assert_allclose(x_moved, x, atol=1e-9)
    assert not np.allclose(space.features(obs), x), "the torso frame is another one"
    with pytest.raises(FsaError, match="not an object of the layout"):
        space.features(obs, frame="table")


def _quat_mul(a, b) -> list[float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return [aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz]  # fmt: skip


# -- an insertion node: OVER (move over the hole) -> ATTEMPT -> LIFT -> ATTEMPT ... -> ATTEMPT -> RELEASE
OVER, ATTEMPT, LIFT, RELEASE = range(4)
IN_Z, OUT_Z, HOVER_Z = -0.03, 0.0, 0.05  # the tool above the hole's top at the end of an insertion, a miss, the hover


def _p(x: float, y: float, z: float) -> list[float]:
    return [x, y, z, *HOME[3:7], 0.0]


def _peg_rows(hole_xs: list[float], misses: list[int]):
    rows = {}
    for k, (hole_x, n_miss) in enumerate(zip(hole_xs, misses)):
        hole = [hole_x, 0.0, -0.2, *Q_IDENTITY]
        over = lambda dz, dx=0.0: _p(hole_x + dx, 0.0, -0.2 + dz)  # noqa: E731
        waypoints, labels = [over(HOVER_Z)], [OVER]
        for j in range(n_miss):
            waypoints += [over(OUT_Z, 0.015 * (-1) ** j), over(HOVER_Z)]
            labels += [ATTEMPT, LIFT]
        waypoints += [over(IN_Z), HOME]
        labels += [ATTEMPT, RELEASE]
        d, bounds = demo(f"d{k}", waypoints, block=hole)
        d = d.model_copy(update={"object_poses": {"hole": d.object_poses["block"]}})
        rows[d.demo_id] = (d, bounds, labels)
    return rows


#: the clean demonstrations' holes stand where the retrying ones' do not (x in m)
HOLE_XS = [0.50, 0.52, 0.54, 0.60, 0.62, 0.64]
MISSES = [0, 0, 0, 1, 2, 1]


def _learned(frame: str):
    rows = _peg_rows(HOLE_XS, MISSES)
    demos = {d: r[0] for d, r in rows.items()}
    return learn_fsa(segmentation(rows, frame="hole"), demos, split=False, features=FeatureConfig(classifier_frame=frame))


def _classify(learned, hole_x: float, tool) -> str:
    hole = m.ObjectPoses(stamp_ns=0, objects=[m.ObjectPose(name="hole", torso_from_object=_pose(hole_x), visible=True)])
    obs = live_observation(state(0, tool), hole)
    node = f"left-{ATTEMPT}"
    arm, frame = learned.observations.frames.get(node, ("left", None))
    return learned.classifiers[node].classify(learned.space.features(obs, frame=frame, arm=arm))[0]


def _pose(hole_x: float):
    from schemas.geometry import Pose

    return Pose.from_list([hole_x, 0.0, -0.2, *Q_IDENTITY])


def test_the_node_frame_is_the_object_most_of_its_exemplars_are_framed_in():
    learned = _learned("node")
    assert learned.observations.frames == {f"left-{ATTEMPT}": ("left", "hole")}, "only the attempt node has several successors"
    assert classifier_frames(learned.graph, learned.space) == {f"left-{ATTEMPT}": ("left", "hole")}
    assert _learned("torso").observations.frames == {}


@pytest.mark.parametrize("hole_x", [0.51, 0.53, 0.61, 0.63])
def test_relative_to_the_hole_in_and_out_are_told_apart_wherever_the_hole_stands(hole_x):
    learned = _learned("node")
    out_tool = _p(hole_x + 0.015, 0.0, -0.2 + OUT_Z)
    in_tool = _p(hole_x, 0.0, -0.2 + IN_Z)
    assert _classify(learned, hole_x, out_tool) == f"left-{LIFT}", "beside the hole: lift and retry"
    assert _classify(learned, hole_x, in_tool) == f"left-{RELEASE}", "in the hole: release"


def test_in_the_torso_frame_the_nearest_hole_decides_instead():
    learned = _learned("torso")
    # a miss where only clean demonstrations stood: their insertion is nearest, and the peg is let go beside the hole
    assert _classify(learned, 0.52, _p(0.52 + 0.015, 0.0, -0.2 + OUT_Z)) == f"left-{RELEASE}"
