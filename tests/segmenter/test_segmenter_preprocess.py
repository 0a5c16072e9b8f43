"""Preprocessing: quaternion continuity, resampling, idle removal, normalisation, arm breaks."""

import numpy as np
import pytest

from robot.transforms import quaternion_angles_rad
from services.segmenter.config import PreprocessConfig
from services.segmenter.errors import InputDataError
from services.segmenter.preprocess import (
    fit_normaliser,
    idle_mask,
    preprocess_demonstrations,
    quaternion_continuity,
    resample_stream,
    split_arm_streams,
)


def _stream(T, rng, moving=True):
    v = np.zeros((T, 8))
    v[:, :3] = np.cumsum(rng.normal(0, 0.01 if moving else 0.0, size=(T, 3)), axis=0)
    v[:, 6] = 1.0
    v[:, 7] = 0.04
    return v


def test_quaternion_continuity_flips():
    q = np.array([[0, 0, 0, 1.0], [0, 0, 0.1, -0.99], [0, 0, -0.2, 0.98]])
    out = quaternion_continuity(q)
    assert np.all(np.sum(out[1:] * out[:-1], axis=1) > 0)
    np.testing.assert_allclose(out[1], -q[1])


def test_resample_to_10hz():
    st = np.array([0, 30_000_000, 100_000_000, 250_000_000], np.int64)
    v = np.tile(np.array([0, 0, 0, 0, 0, 0, 1.0, 0]), (4, 1))
    v[:, 0] = [0.0, 0.3, 1.0, 2.5]
    grid, out = resample_stream(st, v, 10.0)
    np.testing.assert_array_equal(grid, [0, 100_000_000, 200_000_000])
    np.testing.assert_allclose(out[:, 0], [0.0, 1.0, 2.0])
    with pytest.raises(InputDataError):
        resample_stream(st[::-1], v, 10.0)


def test_idle_removal():
    rng = np.random.default_rng(0)
    v = np.vstack([_stream(20, rng), _stream(15, rng, moving=False) + 0.0, _stream(20, rng)])
    v[20:35, :3] = v[19, :3]
    v[35:, :3] += v[19, :3] - v[35, :3]
    keep = idle_mask(v, PreprocessConfig(idle_min_s=0.5))
    assert not keep[21:35].any() and keep[:20].all() and keep[36:].all()


def test_a_wrist_turning_in_place_is_not_idle():
    """Screwing: the hand barely translates (a thread lead per turn) but turns 2 rad/s."""
    rng = np.random.default_rng(3)
    v = np.vstack([_stream(20, rng), _stream(30, rng, moving=False), _stream(20, rng)])
    v[20:50, :3] = v[19, :3] + np.linspace(0, 1, 30)[:, None] * [0.0, 0.0, -0.005]  # 1.7 mm/s down
    v[50:, :3] += v[49, :3] - v[50, :3]
    half = 0.5 * 0.2 * np.arange(30)  # 0.2 rad per 0.1 s step, about z
    v[20:50, 3:7] = np.column_stack([np.zeros(30), np.zeros(30), np.sin(half), np.cos(half)])
    v[50:, 3:7] = v[49, 3:7]
    assert idle_mask(v, PreprocessConfig(idle_min_s=0.5)).all()
    # the same stretch without the turn is a pause, and is dropped
    v[20:50, 3:7] = v[19, 3:7]
    keep = idle_mask(v, PreprocessConfig(idle_min_s=0.5))
    assert not keep[21:50].any() and keep[:20].all() and keep[51:].all()
    # and with the angular threshold raised above the turn rate, the turn counts as idle again
    v[20:50, 3:7] = np.column_stack([np.zeros(30), np.zeros(30), np.sin(half), np.cos(half)])
    assert not idle_mask(v, PreprocessConfig(idle_min_s=0.5, idle_angular_rad_s=3.0))[21:50].any()


def test_rotation_angles_ignore_sign_and_norm():
    q = np.array([[0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 0.0]])
    r = np.array([[0.0, 0.0, -np.sin(0.25), -np.cos(0.25)], [0.0, 0.0, 0.0, 2.0], [0.0, 0.0, 0.0, 1.0]])
    np.testing.assert_allclose(quaternion_angles_rad(q, r), [0.5, 0.0, 0.0], atol=1e-7)
    assert abs(float(quaternion_angles_rad(q[0], r[0])) - 0.5) < 1e-7  # one pair, as the executor asks


def test_normaliser_pooled():
    rng = np.random.default_rng(1)
    a, b = rng.normal(3, 2, size=(50, 2)).cumsum(0), rng.normal(0, 5, size=(30, 2)).cumsum(0)
    n = fit_normaliser([a, b])
    d = np.vstack([np.diff(n.apply(a), axis=0), np.diff(n.apply(b), axis=0)])
    np.testing.assert_allclose(d.std(axis=0), 1.0, rtol=1e-10)
    np.testing.assert_allclose(np.vstack([n.apply(a), n.apply(b)]).mean(0), 0.0, atol=1e-10)


def test_split_at_arm_switches_and_pipeline():
    rng = np.random.default_rng(2)
    T = 60
    st = np.arange(T, dtype=np.int64) * 100_000_000
    left, right = _stream(T, rng), _stream(T, rng)
    arm = np.array(["left"] * 20 + ["right"] * 25 + ["left"] * 15)
    parts = split_arm_streams(st, left, right, arm)
    assert [(p.arm, p.values.shape[0]) for p in parts] == [("left", 20), ("right", 25), ("left", 15)]
    np.testing.assert_array_equal(parts[1].values, right[20:45])
    out = preprocess_demonstrations([(st, left, right, arm)], PreprocessConfig(orientation="rotation_vector"))
    assert len(out["left"].sequences) == 2 and len(out["right"].sequences) == 1
    assert out["left"].sequences[0].shape[1] == 4  # position, gripper: the tool never turns
    quaternion = preprocess_demonstrations([(st, left, right, arm)], PreprocessConfig(orientation="quaternion"))
    assert quaternion["left"].sequences[0].shape[1] == 8  # position, the quaternion's 4 components, gripper
    with pytest.raises(InputDataError):
        split_arm_streams(st, left, right, np.array(["up"] * T))
