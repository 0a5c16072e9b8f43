"""The per-object temporal filter: never-seen state, confirmation, outlier rejection, motion,
occlusion and confidence decay (pure: observations built by hand)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.transforms import make_transform, rotation_angle_rad
from schemas.conversions import matrix_from_pose
from services.perception.config import TrackerConfig
from services.perception.fuse import ObjectObservation
from services.perception.track import Tracker

PERIOD_NS = 200_000_000  # 5 Hz


def _obs(position, *, yaw_deg: float = 0.0, quality: float = 0.9) -> ObjectObservation:
    pose = make_transform(Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix(), np.asarray(position, dtype=float))
    return ObjectObservation("block", pose, (0,), (), quality)


def _position(state) -> np.ndarray:
    return matrix_from_pose(state.torso_from_object)[:3, 3]


@pytest.fixture
def tracker() -> Tracker:
    return Tracker(["block"], TrackerConfig())


def test_perception_track_starts_never_seen_and_needs_confirmation(tracker: Tracker) -> None:
    (state,) = tracker.update(0, {})
    assert state.torso_from_object is None and not state.visible and state.last_seen_ns is None and state.confidence == 0.0
    (state,) = tracker.update(PERIOD_NS, {"block": _obs([0.5, 0.1, -0.2])})
    assert state.torso_from_object is None and not state.visible  # one frame alone is not trusted yet
    (state,) = tracker.update(2 * PERIOD_NS, {"block": _obs([0.5, 0.1, -0.2])})
    assert state.visible and state.last_seen_ns == 2 * PERIOD_NS and state.marker_ids == [0]
    np.testing.assert_allclose(_position(state), [0.5, 0.1, -0.2], atol=1e-9)


def test_perception_track_rejects_a_single_frame_outlier(tracker: Tracker) -> None:
    rng = np.random.default_rng(0)
    stamp = 0
    for _ in range(5):
        tracker.update(stamp, {"block": _obs([0.5, 0.1, -0.2] + rng.normal(0, 0.0005, 3))})
        stamp += PERIOD_NS
    (before,) = tracker.update(stamp, {"block": _obs([0.5, 0.1, -0.2])})
    stamp += PERIOD_NS
    (during,) = tracker.update(stamp, {"block": _obs([0.62, 0.02, -0.2], yaw_deg=40.0)})  # a flipped, jumped pose
    assert not during.visible
    assert during.torso_from_object == before.torso_from_object  # held, not moved towards the outlier
    assert during.last_seen_ns == before.last_seen_ns
    stamp += PERIOD_NS
    (after,) = tracker.update(stamp, {"block": _obs([0.5, 0.1, -0.2])})
    assert after.visible
    assert np.linalg.norm(_position(after) - [0.5, 0.1, -0.2]) < 0.002
    assert tracker.rejected_counts() == {"block": 1}


def test_perception_track_accepts_a_real_jump_one_frame_late(tracker: Tracker) -> None:
    for k in range(4):
        tracker.update(k * PERIOD_NS, {"block": _obs([0.5, 0.1, -0.2])})
    (first,) = tracker.update(4 * PERIOD_NS, {"block": _obs([0.7, -0.2, -0.2], yaw_deg=90.0)})
    assert not first.visible
    (second,) = tracker.update(5 * PERIOD_NS, {"block": _obs([0.7, -0.2, -0.2], yaw_deg=90.0)})
    assert second.visible
    estimate = matrix_from_pose(second.torso_from_object)
    np.testing.assert_allclose(estimate[:3, 3], [0.7, -0.2, -0.2], atol=1e-9)
    assert np.degrees(rotation_angle_rad(estimate, _obs([0, 0, 0], yaw_deg=90.0).torso_from_object)) < 1e-6


def test_perception_track_follows_a_carried_object_without_lag(tracker: Tracker) -> None:
    """0.3 m/s at 5 Hz moves 6 cm a frame: every frame is published as observed."""
    for k in range(10):
        position = [0.5 + 0.06 * k, 0.1, -0.2 + 0.01 * k]
        (state,) = tracker.update(k * PERIOD_NS, {"block": _obs(position, yaw_deg=3.0 * k)})
        if k >= 1:
            assert state.visible
            np.testing.assert_allclose(_position(state), position, atol=1e-9)


def test_perception_track_smooths_a_still_object(tracker: Tracker) -> None:
    rng = np.random.default_rng(1)
    raw, published = [], []
    for k in range(30):
        position = np.array([0.5, 0.1, -0.2]) + rng.normal(0.0, 0.001, 3)
        (state,) = tracker.update(k * PERIOD_NS, {"block": _obs(position)})
        raw.append(position)
        if state.visible:
            published.append(_position(state))
    assert len(published) >= 28
    truth = np.array([0.5, 0.1, -0.2])
    raw_error = np.linalg.norm(np.array(raw[5:]) - truth, axis=1).mean()
    published_error = np.linalg.norm(np.array(published[5:]) - truth, axis=1).mean()
    assert published_error < 0.7 * raw_error


def test_perception_track_occluded_object_keeps_its_pose_and_loses_confidence(tracker: Tracker) -> None:
    for k in range(5):
        (seen,) = tracker.update(k * PERIOD_NS, {"block": _obs([0.5, 0.1, -0.2])})
    assert seen.visible and seen.confidence > 0.5
    half_life_ns = int(TrackerConfig().confidence_half_life_s * 1e9)
    (hidden,) = tracker.update(4 * PERIOD_NS + half_life_ns, {})
    assert not hidden.visible
    assert hidden.torso_from_object == seen.torso_from_object
    assert hidden.last_seen_ns == 4 * PERIOD_NS
    assert hidden.confidence == pytest.approx(seen.confidence / 2.0)


def test_perception_track_resets_when_sim_time_goes_back(tracker: Tracker) -> None:
    for k in range(3):
        tracker.update((10 + k) * PERIOD_NS, {"block": _obs([0.5, 0.1, -0.2])})
    (state,) = tracker.update(0, {})
    assert state.torso_from_object is None and state.last_seen_ns is None


def test_perception_track_config_rejects_impossible_support() -> None:
    with pytest.raises(ValueError):
        TrackerConfig(window=2, min_support=3)
