"""Temporal filtering per object (pure; time is the frames' ``stamp_ns``, never the wall clock).

ar_track_alvar smoothed each marker with a median over a window of poses; a plain median
lags a carried object by half its window. Here an observation is accepted when it agrees with
the last accepted pose within a gate that grows with the time since at the largest plausible
speed (``max_speed_m_s``, ``max_angular_speed_deg_s``), or, failing that, when enough
unconfirmed observations since then agree with it (``min_support``, itself included: a real
jump, or the first sighting). An accepted observation is published at once (no lag while an
object moves); while the object stands still, the window's observations within the small
smoothing gate of it are averaged in. A rejected one (a single-frame outlier: a mis-decoded
marker, a flipped pose, an occluder's depth) is not published; the last accepted pose is
held. If the object really jumped, the next frame confirms the jump, one frame late.

States of a published :class:`schemas.messages.ObjectPose`:

* never seen: ``torso_from_object`` is ``None``, not visible, ``last_seen_ns`` ``None``,
  confidence 0;
* visible: the pose is from this frame (``last_seen_ns`` = this frame's stamp);
* not visible (occluded, out of view, or this frame's observation rejected as an outlier):
  the last accepted pose, ``last_seen_ns`` when it was accepted, and a confidence halving
  every ``confidence_half_life_s`` of sim time since.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from robot.transforms import average_transforms, rotation_angle_rad
from schemas.conversions import pose_from_matrix
from schemas.messages import ObjectPose
from services.perception.config import TrackerConfig
from services.perception.fuse import ObjectObservation

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class _Entry:
    stamp_ns: int
    torso_from_object: np.ndarray
    quality: float
    marker_ids: tuple[int, ...]
    accepted: bool


class ObjectTrack:
    """The filter state of one object."""

    def __init__(self, name: str, cfg: TrackerConfig) -> None:
        self.name = name
        self.cfg = cfg
        self._window: deque[_Entry] = deque(maxlen=cfg.window)
        self._pose: np.ndarray | None = None
        self._last_seen_ns: int | None = None
        self._confidence_at_seen = 0.0
        self._marker_ids: tuple[int, ...] = ()
        self.rejected = 0

    def _agrees(self, pose: np.ndarray, entry: _Entry, stamp_ns: int) -> bool:
        dt_s = abs(stamp_ns - entry.stamp_ns) * 1e-9
        gate_m = min(self.cfg.position_gate_m + self.cfg.max_speed_m_s * dt_s, self.cfg.max_position_gate_m)
        gate_deg = min(self.cfg.angle_gate_deg + self.cfg.max_angular_speed_deg_s * dt_s, self.cfg.max_angle_gate_deg)
        return (
            float(np.linalg.norm(pose[:3, 3] - entry.torso_from_object[:3, 3])) <= gate_m
            and np.degrees(rotation_angle_rad(pose, entry.torso_from_object)) <= gate_deg
        )

    def _support(self, pose: np.ndarray, stamp_ns: int) -> int:
        """Observations agreeing with ``pose``, itself included. Agreeing with the last accepted
        one counts as full support (the object moved no faster than the gate allows since);
        otherwise only the unconfirmed observations since then can vouch for it (a jump)."""
        accepted = [e for e in self._window if e.accepted]
        if accepted and self._agrees(pose, accepted[-1], stamp_ns):
            return max(self.cfg.min_support, 1 + sum(self._agrees(pose, e, stamp_ns) for e in self._window))
        last_accepted_ns = accepted[-1].stamp_ns if accepted else -1
        pending = [e for e in self._window if not e.accepted and e.stamp_ns > last_accepted_ns]
        return 1 + sum(self._agrees(pose, e, stamp_ns) for e in pending)

    def _smoothed(self, newest: _Entry) -> np.ndarray:
        close = [newest] + [
            e for e in self._window
            if float(np.linalg.norm(e.torso_from_object[:3, 3] - newest.torso_from_object[:3, 3])) <= self.cfg.smoothing_position_m
            and np.degrees(rotation_angle_rad(e.torso_from_object, newest.torso_from_object)) <= self.cfg.smoothing_angle_deg
        ]
        if len(close) == 1:
            return newest.torso_from_object
        return average_transforms([e.torso_from_object for e in close], np.array([e.quality for e in close]))

    def update(self, stamp_ns: int, observation: ObjectObservation | None) -> ObjectPose:
        """Fold in this frame's observation (``None``: not seen) and return the published state."""
        visible = False
        if observation is not None:
            pose = observation.torso_from_object
            support = self._support(pose, stamp_ns)
            entry = _Entry(stamp_ns, pose, observation.quality, observation.marker_ids, support >= self.cfg.min_support)
            if entry.accepted:
                self._pose = self._smoothed(entry)
                self._last_seen_ns = stamp_ns
                self._confidence_at_seen = float(observation.quality * min(1.0, support / self.cfg.window))
                self._marker_ids = observation.marker_ids
                visible = True
            elif self._pose is not None:  # a first sighting waiting for confirmation is no outlier
                self.rejected += 1
            self._window.append(entry)
        return self.state(stamp_ns, visible=visible)

    def state(self, stamp_ns: int, *, visible: bool) -> ObjectPose:
        if self._pose is None or self._last_seen_ns is None:
            return ObjectPose(name=self.name)
        age_s = max(stamp_ns - self._last_seen_ns, 0) * 1e-9
        confidence = self._confidence_at_seen * 0.5 ** (age_s / self.cfg.confidence_half_life_s)
        return ObjectPose(
            name=self.name,
            torso_from_object=pose_from_matrix(self._pose),
            visible=visible,
            last_seen_ns=self._last_seen_ns,
            confidence=float(np.clip(confidence, 0.0, 1.0)),
            marker_ids=list(self._marker_ids),
        )


class Tracker:
    """One :class:`ObjectTrack` per object of the marker map, updated once per frame."""

    def __init__(self, names: Iterable[str], cfg: TrackerConfig) -> None:
        self.cfg = cfg
        self._names = tuple(sorted(names))
        self._tracks = {name: ObjectTrack(name, cfg) for name in self._names}
        self._last_stamp_ns: int | None = None

    @property
    def names(self) -> tuple[str, ...]:
        return self._names

    def reset(self) -> None:
        """Forget everything: every object back to never seen."""
        self._tracks = {name: ObjectTrack(name, self.cfg) for name in self._names}
        self._last_stamp_ns = None

    def update(self, stamp_ns: int, observations: Mapping[str, ObjectObservation]) -> list[ObjectPose]:
        """Every object's state after the frame at ``stamp_ns``, in name order. A stamp older
        than the previous frame's (the simulator was reset) resets the tracker first."""
        if self._last_stamp_ns is not None and stamp_ns < self._last_stamp_ns:
            log.info("sim time went back from %d to %d ns: forgetting every object", self._last_stamp_ns, stamp_ns)
            self.reset()
        self._last_stamp_ns = stamp_ns
        return [self._tracks[name].update(stamp_ns, observations.get(name)) for name in self._names]

    def rejected_counts(self) -> dict[str, int]:
        """Observations rejected as outliers so far, per object."""
        return {name: track.rejected for name, track in self._tracks.items()}
