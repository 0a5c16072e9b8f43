"""Markers -> objects (pure): each detected marker votes for its object's pose through its
known offset; an object's votes are fused robustly (medoid, gate, weighted mean).

Frames: ``torso_from_object = torso_from_camera @ camera_from_marker @ inv(object_from_marker)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from robot.transforms import average_transforms, invert_transform, rotation_angle_rad
from schemas.conversions import matrix_from_pose
from services.perception.config import FusionConfig, MarkerSpec
from services.perception.detect import MarkerPose


@dataclass(frozen=True)
class ObjectObservation:
    """One object's pose measured in one frame.

    ``torso_from_object``: ``(4, 4)``. ``marker_ids``: markers that agreed and were fused,
    ascending. ``rejected_ids``: markers of this object that disagreed with the consensus.
    ``quality`` in (0, 1].
    """

    name: str
    torso_from_object: np.ndarray
    marker_ids: tuple[int, ...]
    rejected_ids: tuple[int, ...]
    quality: float


@dataclass(frozen=True)
class _Vote:
    marker_id: int
    torso_from_object: np.ndarray
    quality: float


def pose_distance(a: np.ndarray, b: np.ndarray, *, rotation_weight_m_per_rad: float) -> float:
    """Translation distance (m) plus the rotation angle weighted to metres."""
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3]) + rotation_weight_m_per_rad * rotation_angle_rad(a, b))


def fuse_votes(name: str, votes: Sequence[_Vote], cfg: FusionConfig) -> ObjectObservation:
    """The consensus of one object's votes: the quality-weighted medoid, the votes within the
    position and angle gates of it, and their weighted mean (Markley's mean for rotations)."""
    if len(votes) == 1:
        vote = votes[0]
        return ObjectObservation(name, vote.torso_from_object, (vote.marker_id,), (), vote.quality)
    weights = np.array([v.quality for v in votes])
    n = len(votes)
    distance = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            d = pose_distance(votes[i].torso_from_object, votes[j].torso_from_object,
                              rotation_weight_m_per_rad=cfg.rotation_weight_m_per_rad)
            distance[i, j] = distance[j, i] = d
    medoid = votes[int(np.argmin(distance @ weights))]
    gate_rad = np.radians(cfg.angle_gate_deg)
    inliers = [
        v for v in votes
        if np.linalg.norm(v.torso_from_object[:3, 3] - medoid.torso_from_object[:3, 3]) <= cfg.position_gate_m
        and rotation_angle_rad(v.torso_from_object, medoid.torso_from_object) <= gate_rad
    ]
    outliers = [v for v in votes if all(v is not w for w in inliers)]
    fused = average_transforms([v.torso_from_object for v in inliers], np.array([v.quality for v in inliers]))
    # independent markers agreeing: the chance that all of them are wrong shrinks
    quality = 1.0 - float(np.prod([1.0 - v.quality for v in inliers]))
    quality *= len(inliers) / n
    return ObjectObservation(
        name,
        fused,
        tuple(sorted(v.marker_id for v in inliers)),
        tuple(sorted(v.marker_id for v in outliers)),
        max(quality, 1e-6),
    )


def observe_objects(
    marker_poses: Sequence[MarkerPose],
    *,
    torso_from_camera: np.ndarray,
    marker_owner: Mapping[int, tuple[str, MarkerSpec]],
    cfg: FusionConfig,
) -> dict[str, ObjectObservation]:
    """Object observations, by name, from the known markers' poses of one frame (markers not in
    ``marker_owner`` are the caller's to count; they are skipped here)."""
    votes: dict[str, list[_Vote]] = {}
    for marker in marker_poses:
        owner = marker_owner.get(marker.marker_id)
        if owner is None:
            continue
        name, spec = owner
        torso_from_object = torso_from_camera @ marker.camera_from_marker @ invert_transform(matrix_from_pose(spec.object_from_marker))
        votes.setdefault(name, []).append(_Vote(marker.marker_id, torso_from_object, marker.quality))
    return {name: fuse_votes(name, object_votes, cfg) for name, object_votes in sorted(votes.items())}
