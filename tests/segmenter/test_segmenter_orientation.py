"""Orientation features for segmentation: rotation vectors against hand-computed values, and the
rigid-body normalisation (docs/algorithms.md section 2)."""

import numpy as np
import pytest

from services.segmenter.config import PreprocessConfig
from services.segmenter.errors import InputDataError
from services.segmenter.preprocess import (
    feature_projection,
    fit_normaliser,
    normaliser_groups,
    preprocess_demonstrations,
    rotation_basis,
    rotation_vectors_rad,
    segmentation_features,
)


def _quat(axis, angle_rad):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([np.sin(angle_rad / 2) * axis, [np.cos(angle_rad / 2)]])


def test_rotation_vectors_hand_computed():
    ref = np.array([0.0, 0.0, 0.0, 1.0])
    q = np.stack([ref, _quat([0, 0, 1], np.pi / 2), _quat([1, 0, 0], 0.3), _quat([0, 1, 1], 1.0)])
    r = rotation_vectors_rad(q, ref)
    # each row separately (no unwrapping between unrelated rows matters: all angles < pi)
    np.testing.assert_allclose(r[0], [0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(r[1], [0, 0, np.pi / 2], atol=1e-12)
    np.testing.assert_allclose(r[2], [0.3, 0, 0], atol=1e-12)
    np.testing.assert_allclose(r[3], np.array([0, 1, 1]) / np.sqrt(2), atol=1e-12)


def test_rotation_is_relative_to_the_reference_in_the_torso_frame():
    # reference: a top-down tool (90 deg about torso y); the sample: that, then 0.4 rad about torso z
    ref = _quat([0, 1, 0], np.pi / 2)
    yawed = np.array([0, 0, np.sin(0.2), np.cos(0.2)])  # 0.4 rad about z
    x, y, z, w = yawed
    a, b, c, d = ref
    q = np.array([w * a + x * d + y * c - z * b, w * b - x * c + y * d + z * a, w * c + x * b - y * a + z * d,
                  w * d - x * a - y * b - z * c])  # yawed * ref (Hamilton product, x y z w)
    np.testing.assert_allclose(rotation_vectors_rad(q[None], ref)[0], [0, 0, 0.4], atol=1e-12)


def test_sign_flips_of_a_quaternion_change_nothing():
    rng = np.random.default_rng(4)
    angles = np.cumsum(rng.uniform(0.0, 0.2, size=40))
    q = np.stack([_quat([0.2, -0.1, 1.0], a) for a in angles])
    ref = _quat([1, 2, 3], 0.7)
    base = rotation_vectors_rad(q, ref)
    flips = rng.random(40) < 0.5
    np.testing.assert_allclose(rotation_vectors_rad(np.where(flips[:, None], -q, q), -ref), base, atol=1e-12)


def test_a_turn_past_pi_is_unwrapped_into_one_growing_channel():
    """Screwing: four turns about z read 0 .. 8 pi, not a saw tooth; the other channels stay 0."""
    angles = np.linspace(0.0, 8 * np.pi, 161)
    q = np.stack([_quat([0, 0, 1], a) for a in angles])
    r = rotation_vectors_rad(q, [0, 0, 0, 1.0])
    np.testing.assert_allclose(r[:, 2], angles, atol=1e-9)
    np.testing.assert_allclose(r[:, :2], 0.0, atol=1e-12)
    backwards = rotation_vectors_rad(q[::-1], q[-1])
    np.testing.assert_allclose(backwards[:, 2], angles[::-1] - angles[-1], atol=1e-9)
    with pytest.raises(InputDataError):
        rotation_vectors_rad(q, [0, 0, 0, 0.0])


def test_features_are_position_rotation_gripper():
    T = 5
    v = np.zeros((T, 8))
    v[:, 0] = np.arange(T) * 0.01
    v[:, 3:7] = np.stack([_quat([0, 0, 1], 0.1 * t) for t in range(T)])
    v[:, 7] = 0.04
    reference = v[0].copy()
    reference[3:7] = _quat([0, 0, 1], -0.2)
    rv = PreprocessConfig(orientation="rotation_vector")
    f = segmentation_features(v, reference, rv)
    assert f.shape == (T, 7)
    np.testing.assert_array_equal(f[:, :3], v[:, :3])
    np.testing.assert_allclose(f[:, 5], 0.2 + 0.1 * np.arange(T), atol=1e-12)
    np.testing.assert_array_equal(f[:, 6], v[:, 7])
    np.testing.assert_array_equal(segmentation_features(v, reference, PreprocessConfig(orientation="quaternion")), v)
    np.testing.assert_allclose(segmentation_features(v, None, rv)[:, 5], 0.1 * np.arange(T), atol=1e-12)  # the first sample


def test_rigid_body_normalisation_by_hand():
    """Position channels share their RMS first-difference std; 1 rad counts as lever_m metres on
    that scale; the gripper keeps its own."""
    steps = np.array([[1.0], [3.0], [-2.0], [0.0], [2.0], [-1.0]])  # first differences: mean 0.5, std sqrt(35 / 12)
    f = np.cumsum(np.vstack([np.zeros((1, 7)), steps * [0.01, 0.03, 0.02, 0.0, 0.0, 0.002, 0.005]]), axis=0)
    sd = np.diff(f, axis=0).std(axis=0)
    np.testing.assert_allclose(sd[[0, 1, 2]], np.array([0.01, 0.03, 0.02]) * np.sqrt(35 / 12))
    position = np.sqrt(np.mean(sd[:3] ** 2))
    n = fit_normaliser([f], shared=normaliser_groups(PreprocessConfig(orientation="rotation_vector", normalisation="rigid_body", orientation_lever_m=0.1), 7))
    np.testing.assert_allclose(n.scale[:3], position)
    np.testing.assert_allclose(n.scale[3:6], position / 0.1)
    np.testing.assert_allclose(n.scale[6], sd[6])
    paper = fit_normaliser([f], shared=normaliser_groups(PreprocessConfig(orientation="rotation_vector", normalisation="first_difference"), 7))
    np.testing.assert_allclose(paper.scale[[0, 1, 2, 5, 6]], sd[[0, 1, 2, 5, 6]])
    assert paper.scale[3] == paper.scale[4] == 1.0  # constant channels keep scale 1


def test_only_the_rotation_components_that_move_are_kept():
    """A tool that only yaws: its rotation vectors' other two components are the tracking's
    jitter (about a milliradian) and are left out; the yaw axis is kept, signed positive."""
    rng = np.random.default_rng(5)
    yaw = np.linspace(0.0, 0.6, 50)
    r = np.column_stack([rng.normal(0, 1e-3, 50), rng.normal(0, 1e-3, 50), -yaw])
    basis = rotation_basis([r[:25], r[25:]], floor_rad=0.02)
    assert basis.shape == (3, 1)
    np.testing.assert_allclose(basis[:, 0], [0, 0, 1], atol=1e-2)
    assert rotation_basis([r], floor_rad=0.0).shape == (3, 3)
    f = np.column_stack([np.zeros((50, 3)), r, np.zeros(50)])
    P = feature_projection([f], PreprocessConfig(orientation="rotation_vector", orientation_floor_rad=0.02))
    assert P.shape == (7, 5)
    np.testing.assert_allclose((f @ P)[:, 3], r @ basis[:, 0])
    np.testing.assert_allclose((f @ P)[:, [0, 1, 2, 4]], f[:, [0, 1, 2, 6]])
    assert feature_projection([f], PreprocessConfig(orientation="rotation_vector", orientation_floor_rad=0.0)) is None
    assert feature_projection([f], PreprocessConfig(orientation="quaternion")) is None


def test_the_pipeline_turns_8d_samples_into_position_yaw_gripper():
    rng = np.random.default_rng(2)
    T = 40
    st = np.arange(T, dtype=np.int64) * 100_000_000
    left = np.zeros((T, 8))
    left[:, :3] = np.cumsum(rng.normal(0, 0.01, size=(T, 3)), axis=0)
    left[:, 3:7] = np.stack([_quat([0, 0, 1], 0.05 * k) for k in range(T)])
    left[:, 7] = 0.04
    right = left.copy()
    out = preprocess_demonstrations([(st, left, right, np.array(["left"] * T))], PreprocessConfig(orientation="rotation_vector"))
    seq = out["left"].sequences[0]
    assert seq.shape == (T, 5), "position, the one rotation axis that moves (yaw), gripper"
    # the yaw channel grows linearly (after smoothing, away from the ends)
    yaw = out["left"].normaliser.invert(seq)[:, 3]
    np.testing.assert_allclose(np.diff(yaw[5:-5]), 0.05, atol=1e-6)
    all_three = preprocess_demonstrations([(st, left, right, np.array(["left"] * T))], PreprocessConfig(orientation="rotation_vector", orientation_floor_rad=0))
    assert all_three["left"].sequences[0].shape == (T, 7)
