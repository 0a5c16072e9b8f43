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
