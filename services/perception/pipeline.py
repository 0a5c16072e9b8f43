"""The perception pipeline: one :class:`CameraImage` in, one :class:`ObjectPoses` out (pure:
no bus, no wall clock; RANSAC generators are seeded from the config, the frame's stamp and
the marker, so the output is a function of the ordered input stream).

The service (``__main__``), the benchmark and replay all run this same class.
"""

from __future__ import annotations

import collections
import dataclasses
import logging

import numpy as np

from schemas.conversions import matrix_from_pose
from schemas.messages import CameraImage, ObjectPoses, PerceptionControl
from services.perception.config import PerceptionConfig
from services.perception.detect import MarkerDetector, MarkerPose, decode_frame, estimate_marker_pose
from services.perception.errors import BadImageError
from services.perception.fuse import observe_objects
from services.perception.track import Tracker

log = logging.getLogger(__name__)


class BadInputCounter:
    """Counts problems by kind and logs the first of each kind once."""

    def __init__(self) -> None:
        self.counts: collections.Counter[str] = collections.Counter()

    def record(self, kind: str, detail: str) -> None:
        self.counts[kind] += 1
        if self.counts[kind] == 1:
            log.warning("%s: %s (further ones counted silently)", kind, detail)

    def total(self) -> int:
        return sum(self.counts.values())


def camera_pose_matrix(image: CameraImage) -> np.ndarray:
    """``torso_from_camera`` ``(4, 4)`` of a frame; :class:`BadImageError` if it is not a rigid pose."""
    values = image.torso_from_camera.as_list()
    if not all(np.isfinite(values)):
        raise BadImageError("bad_camera_pose", "torso_from_camera holds a non-finite number")
    norm = image.torso_from_camera.orientation.norm()
    if abs(norm - 1.0) > 1e-3:
        raise BadImageError("bad_camera_pose", f"torso_from_camera's quaternion has norm {norm:.4f}, not 1")
    return matrix_from_pose(image.torso_from_camera)


class PerceptionPipeline:
    """Decode -> detect -> marker poses -> object observations -> per-object tracks."""

    def __init__(self, cfg: PerceptionConfig) -> None:
        self.cfg = cfg
        self.detector = MarkerDetector(cfg.detector)
        self.marker_owner = cfg.marker_owner()
        self.tracker = Tracker(cfg.marker_map.keys(), cfg.tracker)
        self.problems = BadInputCounter()
        self.frames = 0
        self.unknown_ids: set[int] = set()
        #: markers whose depth was not used, by reason (normal: occluders, holes; a steady
        #: ``position_mismatch`` means a wrong marker size or wrong intrinsics)
        self.depth_fallbacks: collections.Counter[str] = collections.Counter()
        #: marker poses (camera frame) of the last frame, for the benchmark and the viewer
        self.last_marker_poses: list[MarkerPose] = []
        #: an experiment's errors in objects' reported positions (torso frame, m), by object name
        self.object_error_m: dict[str, np.ndarray] = {}

    def control(self, msg: PerceptionControl) -> None:
        """Apply a :class:`~schemas.messages.PerceptionControl` (validated by its model): an
        ``object_error`` puts every later observation of ``msg.object`` that far off (zero clears
        it). The tracker filters the observations as it filters true ones."""
        offset = np.asarray(msg.offset_m, dtype=float)
        if np.any(offset):
            self.object_error_m[msg.object] = offset
        else:
            self.object_error_m.pop(msg.object, None)
        if msg.object not in self.cfg.marker_map:
            log.warning("object error for %r, which is on no marker of the marker map (it is never seen)", msg.object)

    def marker_poses(self, image: CameraImage) -> list[MarkerPose]:
        """The known markers' poses in the camera frame (bad input is counted, never raised)."""
        try:
            frame = decode_frame(image, depth_cfg=self.cfg.depth)
        except BadImageError as exc:
            self.problems.record(exc.kind, exc.detail)
            return []
        if frame.depth_problem is not None:
            self.problems.record(frame.depth_problem.kind, frame.depth_problem.detail + " (PnP only)")
        poses = []
        for index, marker in enumerate(self.detector.detect(frame.gray)):
            owner = self.marker_owner.get(marker.marker_id)
            if owner is None:
                self.unknown_ids.add(marker.marker_id)
                self.problems.record("unknown_marker_id", f"marker {marker.marker_id} is on no object of the marker map")
                continue
            rng = np.random.default_rng([self.cfg.depth.seed, image.stamp_ns, marker.marker_id, index])
            pose = estimate_marker_pose(
                marker,
                side_m=owner[1].side_m,
                frame=frame,
                detector_cfg=self.cfg.detector,
                depth_cfg=self.cfg.depth,
                rng=rng,
            )
            if pose is None:
                self.problems.record("marker_pose_failed", f"marker {marker.marker_id}: no PnP solution within the reprojection limit")
                continue
            if not pose.depth_used and frame.depth_m is not None:
                self.depth_fallbacks[pose.depth_status] += 1
                if pose.depth_status == "position_mismatch" and self.depth_fallbacks[pose.depth_status] == 1:
                    log.warning(
                        "marker %d: depth and PnP disagree on its distance by more than %.0f mm "
                        "(a wrong side_m in the marker map, or wrong intrinsics?); using PnP",
                        marker.marker_id, 1000 * self.cfg.depth.max_pnp_disagreement_m,
                    )
            poses.append(pose)
        return poses

    def process(self, image: CameraImage) -> ObjectPoses:
        """Every object's state after this frame, stamped with the frame's stamp."""
        self.frames += 1
        try:
            torso_from_camera = camera_pose_matrix(image)
        except BadImageError as exc:
            self.problems.record(exc.kind, exc.detail)
            poses = []
            torso_from_camera = np.eye(4)
        else:
            poses = self.marker_poses(image)
        self.last_marker_poses = poses
        observations = observe_objects(
            poses,
            torso_from_camera=torso_from_camera,
            marker_owner=self.marker_owner,
            cfg=self.cfg.fusion,
        )
        for name, offset in self.object_error_m.items():
            seen = observations.get(name)
            if seen is not None:
                moved = seen.torso_from_object.copy()
                moved[:3, 3] += offset
                observations[name] = dataclasses.replace(seen, torso_from_object=moved)
        return ObjectPoses(stamp_ns=image.stamp_ns, objects=self.tracker.update(image.stamp_ns, observations))
