"""Coordinate frame detection for segments (paper section 3.2.3, docs/algorithms.md section 4).

Each segment's final point is expressed in every candidate frame (one per object plus the
torso). For each skill label and frame, the final points of that label's segments are
clustered with a Euclidean distance threshold (single linkage); singleton clusters are
dropped. A segment that lies in a kept cluster of exactly one frame gets that frame; in kept
clusters of several frames, the frame whose cluster is largest; among equally large ones the
tightest (the smallest RMS distance of the cluster's points to their mean), unless an earlier
frame is within ``FrameConfig.tighter_by_m`` of it (docs/algorithms.md section 4 says why); else
'none'. Labels whose segments use different frames become distinct (label, frame) skills.

Segments can be marked as not voting (a correction's): the clusters that frame the voting
segments are found among the voting segments alone, and a segment that does not vote is framed
by the clusters it would join were it the only one added. A correction then never reframes the
demonstrations (docs/algorithms.md section 4 says what went wrong when it did). A label with no
voting segment at all (a motion only corrections show) is clustered among all of its segments.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from services.segmenter.config import FrameConfig
from services.segmenter.errors import InputDataError

logger = logging.getLogger(__name__)

NO_FRAME = "none"


@dataclass(frozen=True)
class FrameAssignment:
    """frames (S,) frame name per segment; skills (S,) id of the (label, frame) combination;
    combos: skill id -> (label, frame)."""

    frames: tuple[str, ...]
    skills: tuple[int, ...]
    combos: dict[int, tuple[int, str]]


def points_in_frames(world_point: np.ndarray, world_from_frames: np.ndarray) -> np.ndarray:
    """Express a point (3,) given in the world/torso frame in F frames with poses (F, 4, 4)
    (world_from_frame homogeneous transforms). Returns (F, 3)."""
    p = np.asarray(world_point, float)
    T = np.asarray(world_from_frames, float)
    if p.shape != (3,) or T.ndim != 3 or T.shape[1:] != (4, 4):
        raise InputDataError(f"expected a (3,) point and (F, 4, 4) poses, got {p.shape} and {T.shape}")
    R = T[:, :3, :3]
    t = T[:, :3, 3]
    return np.einsum("fji,fj->fi", R, p[None] - t)  # R^T (p - t)


def _clusters(points: np.ndarray, threshold: float) -> np.ndarray:
    """Single-linkage cluster ids of points (n, 3) with the given linking distance."""
    n = points.shape[0]
    ids = np.arange(n)
    d = np.linalg.norm(points[:, None] - points[None], axis=-1)
    adj = d <= threshold
    for i in range(n):  # union-find by repeated relabelling; n is small (segments per label)
        for j in np.flatnonzero(adj[i]):
            a, b = ids[i], ids[j]
            if a != b:
                ids[ids == max(a, b)] = min(a, b)
    return ids


def nearest_object_frame(endpoint_in_frames: np.ndarray, frame_names: list[str], within_m: float) -> str:
    """The frame of a segment shown only once (a correction's), which no cluster can give: the
    object whose origin its end point (F, 3; in every frame, the torso first) is nearest to,
    when within ``within_m``; else the torso (``frame_names[0]``)."""
    distances = np.linalg.norm(np.asarray(endpoint_in_frames, float)[1:], axis=1)
    if distances.shape[0] == 0 or float(distances.min()) > within_m:
        return frame_names[0]
    return frame_names[1 + int(np.argmin(distances))]


def _cluster_stats(points: np.ndarray, settings: FrameConfig) -> tuple[np.ndarray, np.ndarray]:
    """Per point (n, 3): the size of its single-linkage cluster (0 when the cluster is smaller
    than ``min_cluster``) and the cluster's spread (RMS distance of its points to their mean, m;
    inf when dropped)."""
    size = np.zeros(points.shape[0], np.int64)
    spread = np.full(points.shape[0], np.inf)
    cid = _clusters(points, settings.threshold_m)
    for c in np.unique(cid):
        members = cid == c
        n = int(members.sum())
        if n < settings.min_cluster:
            continue
        size[members] = n
        centred = points[members] - points[members].mean(axis=0)
        spread[members] = float(np.sqrt(np.mean(np.sum(centred**2, axis=1))))
    return size, spread


def assign_frames(labels: np.ndarray, endpoints: np.ndarray, frame_names: list[str],
                  settings: FrameConfig = FrameConfig(), *, votes: np.ndarray | None = None) -> FrameAssignment:
    """Frame per segment.

    labels (S,) skill label of each segment; endpoints (S, F, 3) the final position (m) of
    each segment expressed in each of the F frames named by ``frame_names``; votes (S,) bool,
    False for a segment whose end point must not change the others' frames (a correction's;
    default: every segment votes).
    """
    labels = np.asarray(labels)
    ep = np.asarray(endpoints, float)
    if ep.ndim != 3 or ep.shape[2] != 3 or ep.shape[0] != labels.shape[0] or ep.shape[1] != len(frame_names):
        raise InputDataError(
            f"endpoints must be (S={labels.shape[0]}, F={len(frame_names)}, 3), got {ep.shape}")
    if not np.all(np.isfinite(ep)):
        raise InputDataError("endpoints contain NaN or inf")
    S, F = labels.shape[0], len(frame_names)
    voting = np.ones(S, bool) if votes is None else np.asarray(votes, bool)
    if voting.shape != (S,):
        raise InputDataError(f"votes must be ({S},), got {voting.shape}")
    # cluster size of each segment in each frame (0 when its cluster is dropped), and the
    # cluster's spread (RMS distance of its points to their mean, m)
    size = np.zeros((S, F), np.int64)
    spread = np.full((S, F), np.inf)
    for lab in np.unique(labels):
        idx = np.flatnonzero(labels == lab)
        voters = idx[voting[idx]]
        if voters.shape[0] == 0:  # a motion only non-voting segments show: they are all the evidence
            voters = idx
        others = np.setdiff1d(idx, voters)
        for f in range(F):
            size[voters, f], spread[voters, f] = _cluster_stats(ep[voters, f], settings)
            for s in others:  # each as if it were the only one added to the voters
                group = np.append(voters, s)
                n, sd = _cluster_stats(ep[group, f], settings)
                size[s, f], spread[s, f] = n[-1], sd[-1]
    frames = []
    for s in range(S):
        good = np.flatnonzero(size[s] > 0)
        if good.shape[0] == 0:
            frames.append(NO_FRAME)
        else:
            largest = good[size[s, good] == size[s, good].max()]
            # the first of them (frame order) within the margin of the tightest: two end points of
            # one demonstration are as far apart in every frame, so a spread that is not clearly
            # smaller is a tie, and the earlier frame (the torso first) keeps it
            tight = spread[s, largest] <= spread[s, largest].min() + settings.tighter_by_m
            frames.append(frame_names[int(largest[np.flatnonzero(tight)[0]])])
    combos: dict[tuple[int, str], int] = {}
    skills = []
    for lab, fr in zip(labels.tolist(), frames):
        skills.append(combos.setdefault((int(lab), fr), len(combos)))
    logger.debug("frame assignment: %s", combos)
    return FrameAssignment(frames=tuple(frames), skills=tuple(skills),
                           combos={v: k for k, v in combos.items()})
