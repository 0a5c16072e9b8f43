"""Algorithm 1 of the paper, step 4 (section 3.2.4): which demonstration to replay, as skill requests.

Pure logic, no I/O. Given the assembled demonstrations, the latest segmentation (with a frame
per segment) and perception's current object poses:

1. Candidates: the demonstrations in the segmentation (corrections excluded unless
   configured), with segments shorter than ``min_segment_samples`` dropped, whose every
   remaining segment has a frame ('torso' or an object), whose frame objects were seen in
   that demonstration and are seen by perception now.
2. Object configuration: the positions (torso frame) of the compared objects, concatenated
   in sorted name order: in a demonstration, each object's pose at its start as the
   segmentation carries it (``Segmentation.object_poses_at_start``: what the segmenter's frame
   detection used, and what the goal shift uses); now, perception's latest estimate. The compared objects are those seen now and in every candidate.
3. The candidate nearest (Euclidean) to the current configuration is chosen (ties: the first
   one received).
4. One :class:`SkillRequest` per segment of that demonstration, in time order (both arms'
   segments interleaved by start sample): its samples as the exemplar (times from 0), its
   frame, the frame object's pose at the demonstration's start and its current pose.

Failures are :class:`ReplayError` with the reason: no segmentation, no object poses, no
eligible demonstration (each candidate's reason is listed), a frame object never seen.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from schemas import messages as m
from schemas.geometry import Pose
from services.planner.config import ReplayConfig
from services.planner.errors import ReplayError

log = logging.getLogger(__name__)

TORSO_FRAME = m.TORSO_FRAME


@dataclass(frozen=True)
class PlannedSegment:
    """One segment of a demonstration, in replay order."""

    arm: m.Arm
    index: int  #: position in its DemoSegmentation's segment list
    segment: m.Segment


@dataclass(frozen=True)
class Candidate:
    """A demonstration considered for replay: its distance (m) when eligible, else the reason."""

    demo_id: str
    distance_m: float | None
    reason: str = ""


@dataclass(frozen=True)
class ReplayPlan:
    """The chosen demonstration and its skills, ready to send one at a time."""

    demo_id: str
    distance_m: float
    object_names: tuple[str, ...]
    requests: tuple[m.SkillRequest, ...]
    candidates: tuple[Candidate, ...]
    dropped_segments: int


def seen_object_poses(objects: m.ObjectPoses | None) -> dict[str, Pose]:
    """Object name -> perception's latest pose (torso frame), for objects seen at least once."""
    if objects is None:
        return {}
    return {o.name: o.torso_from_object for o in objects.objects if o.torso_from_object is not None}


def start_poses(segmentation: m.Segmentation, demo_id: str) -> dict[str, Pose]:
    """Object name -> pose at the start of the demonstration, as the segmentation carries it;
    :class:`ReplayError` for a segmentation of schema 1.0, which did not carry them."""
    if demo_id not in segmentation.object_poses_at_start:
        raise ReplayError(
            f"the segmentation has no object poses for {demo_id} (made before schema 1.1): segment the demonstrations again"
        )
    return segmentation.object_poses_at_start[demo_id]


def configuration_vector(poses: dict[str, Pose], names: Sequence[str]) -> np.ndarray:
    """(3 n,) the positions (m) of ``names`` (in the given order) concatenated."""
    return np.array([c for name in names for c in poses[name].position.as_list()], dtype=float)


def ordered_segments(segmentation: m.Segmentation, demo_id: str, *, min_samples: int) -> tuple[list[PlannedSegment], int]:
    """The demonstration's segments of every arm in time order, and how many were dropped as too short."""
    planned: list[PlannedSegment] = []
    dropped = 0
    for entry in segmentation.demos:
        if entry.demo_id != demo_id:
            continue
        for index, segment in enumerate(entry.segments):
            if segment.end - segment.start < min_samples:
                dropped += 1
                continue
            planned.append(PlannedSegment(arm=entry.arm, index=index, segment=segment))
    planned.sort(key=lambda p: (p.segment.start, m.ARMS.index(p.arm)))
    return planned, dropped


def _ineligible_reason(
    demo: m.Demonstration | None,
    segments: list[PlannedSegment],
    starts: dict[str, Pose],
    seen_now: dict[str, Pose],
    config: ReplayConfig,
) -> str:
    if demo is None:
        return "demonstration not received"
    if demo.is_correction and not config.include_corrections:
        return "a correction"
    if not segments:
        return "no segments"
    n_samples = len(demo.times_ns)
    for p in segments:
        seg = p.segment
        if seg.end > n_samples:
            return f"segment {p.arm}/{p.index} ends at sample {seg.end} of {n_samples}"
        if seg.frame is None:
            return f"segment {p.arm}/{p.index} ({seg.skill}) has no frame"
        if seg.frame == TORSO_FRAME:
            continue
        if seg.frame not in starts:
            return f"frame object {seg.frame!r} never seen in the demonstration"
        if seg.frame not in seen_now:
            return f"frame object {seg.frame!r} never seen by perception"
    return ""


def skill_request(
    demo: m.Demonstration, p: PlannedSegment, *, starts: dict[str, Pose], seen_now: dict[str, Pose], request_id: str, stamp_ns: int
) -> m.SkillRequest:
    """The skill request of one segment: its samples as the exemplar (times from 0), its frame,
    the frame object's pose at the demonstration's start (``starts``) and now (``seen_now``)."""
    seg = p.segment
    times_ns = np.asarray(demo.times_ns[seg.start : seg.end], dtype=np.int64)
    samples = getattr(demo, p.arm)[seg.start : seg.end]
    frame = seg.frame
    is_object = frame is not None and frame != TORSO_FRAME
    return m.SkillRequest(
        stamp_ns=stamp_ns,
        request_id=request_id,
        arm=p.arm,
        skill=seg.skill,
        exemplar=m.ExemplarRef(demo_id=demo.demo_id, arm=p.arm, segment_index=p.index),
        times_s=((times_ns - times_ns[0]) * 1e-9).tolist(),
        trajectory=[list(map(float, row)) for row in samples],
        frame=frame,
        frame_pose_at_demo_start=starts[frame] if is_object else None,
        frame_pose_now=seen_now[frame] if is_object else None,
    )


def plan_replay(
    demos: Sequence[m.Demonstration],
    segmentation: m.Segmentation | None,
    objects: m.ObjectPoses | None,
    *,
    config: ReplayConfig = ReplayConfig(),
    request_prefix: str = "replay",
    stamp_ns: int = 0,
) -> ReplayPlan:
    """Choose the demonstration to replay and build its skill requests (see the module docstring).

    Request ids are ``<request_prefix>-<k>`` (k from 0, replay order).
    """
    if segmentation is None:
        raise ReplayError("no segmentation yet: segment the demonstrations first")
    if objects is None:
        raise ReplayError("no object poses from perception yet")
    seen_now = seen_object_poses(objects)
    by_id = {d.demo_id: d for d in demos}
    demo_ids = list(dict.fromkeys(e.demo_id for e in segmentation.demos))
    arrival = {demo_id: k for k, demo_id in enumerate(by_id)}
    demo_ids.sort(key=lambda i: arrival.get(i, len(arrival)))

    eligible: list[tuple[m.Demonstration, list[PlannedSegment], int]] = []
    rejected: list[Candidate] = []
    for demo_id in demo_ids:
        segments, dropped = ordered_segments(segmentation, demo_id, min_samples=config.min_segment_samples)
        reason = _ineligible_reason(by_id.get(demo_id), segments, start_poses(segmentation, demo_id), seen_now, config)
        if reason:
            rejected.append(Candidate(demo_id, None, reason))
        else:
            eligible.append((by_id[demo_id], segments, dropped))
    if not eligible:
        detail = "; ".join(f"{c.demo_id}: {c.reason}" for c in rejected) or "the segmentation is empty"
        raise ReplayError(f"no demonstration has a frame for every segment and its objects in view ({detail})")

    starts = {d.demo_id: start_poses(segmentation, d.demo_id) for d, _s, _n in eligible}
    names = sorted(set(seen_now).intersection(*(set(starts[d.demo_id]) for d, _s, _n in eligible)))
    if not names:
        raise ReplayError("no object is seen both now and in the demonstrations: cannot compare configurations")
    current = configuration_vector(seen_now, names)
    scored = [
        (float(np.linalg.norm(configuration_vector(starts[d.demo_id], names) - current)), i) for i, (d, _s, _n) in enumerate(eligible)
    ]
    distance, best = min(scored)
    demo, segments, dropped = eligible[best]
    requests = tuple(
        skill_request(demo, p, starts=starts[demo.demo_id], seen_now=seen_now, request_id=f"{request_prefix}-{k}", stamp_ns=stamp_ns)
        for k, p in enumerate(segments)
    )
    candidates = tuple(Candidate(eligible[i][0].demo_id, dist) for dist, i in scored) + tuple(rejected)
    log.info(
        "replay %s: demonstration %s at %.3f m (objects %s), %d skills, %d short segments dropped",
        request_prefix, demo.demo_id, distance, ", ".join(names), len(requests), dropped,
    )  # fmt: skip
    return ReplayPlan(
        demo_id=demo.demo_id,
        distance_m=distance,
        object_names=tuple(names),
        requests=requests,
        candidates=candidates,
        dropped_segments=dropped,
    )


def with_current_frame(request: m.SkillRequest, objects: m.ObjectPoses | None, *, stamp_ns: int) -> m.SkillRequest:
    """The request restamped, with ``frame_pose_now`` from perception's latest poses (object
    frames only); :class:`ReplayError` when that object is no longer known."""
    update: dict[str, object] = {"stamp_ns": stamp_ns}
    if request.frame is not None and request.frame != TORSO_FRAME:
        pose = seen_object_poses(objects).get(request.frame)
        if pose is None:
            raise ReplayError(f"frame object {request.frame!r} of skill {request.skill} never seen by perception")
        update["frame_pose_now"] = pose
    return request.model_copy(update=update)


def sequence_fsa(plan: ReplayPlan, *, fsa_id: str, stamp_ns: int) -> m.TaskFSA:
    """The chosen demonstration's skills as a chain: start -> s0 -> ... -> end (variant 'sequence')."""
    nodes = [m.FsaNode(node_id="start")]
    for k, req in enumerate(plan.requests):
        nodes.append(m.FsaNode(node_id=f"s{k}", skill=req.skill, frame=req.frame, exemplars=[req.exemplar]))
    nodes.append(m.FsaNode(node_id="end"))
    edges = [m.FsaEdge(source=a.node_id, target=b.node_id, count=1) for a, b in zip(nodes, nodes[1:])]
    return m.TaskFSA(stamp_ns=stamp_ns, fsa_id=fsa_id, variant="sequence", nodes=nodes, edges=edges, start="start", end="end")
