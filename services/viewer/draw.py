"""What each topic looks like in Rerun: pure mapping from a message to Rerun archetypes.

Entity paths: ``world`` is the torso frame; the timeline is ``sim_time`` (never ``log_time``,
which Rerun overwrites with wall time).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import rerun as rr

from schemas import messages as m
from schemas.geometry import Pose

TIMELINE = "sim_time"


def _transform(pose: Pose) -> rr.Transform3D:
    return rr.Transform3D(translation=pose.position.as_list(), quaternion=pose.orientation.as_list())


def draw(msg: m.Message, *, images: bool = True) -> Iterator[tuple[str, Any]]:
    """``(entity_path, archetype)`` pairs for one message; nothing for topics it cannot draw."""
    if isinstance(msg, m.RobotState):
        for arm in m.ARMS:
            state: m.ArmState = getattr(msg, arm)
            yield f"world/{arm}_tool", _transform(state.torso_from_tool)
            yield f"world/{arm}_tool/axes", rr.Arrows3D(vectors=[[0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]], colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]])
            yield f"plots/gripper/{arm}", rr.Scalars(state.gripper_opening_m)
    elif isinstance(msg, m.ObjectPoses):
        for obj in msg.objects:
            if obj.torso_from_object is None:
                continue
            yield f"world/objects/{obj.name}", _transform(obj.torso_from_object)
            yield f"world/objects/{obj.name}/marker", rr.Points3D([[0, 0, 0]], radii=0.01, colors=[[0, 200, 0] if obj.visible else [160, 160, 160]])
            yield f"plots/confidence/{obj.name}", rr.Scalars(obj.confidence)
    elif isinstance(msg, m.GroundTruthPoses):
        for obj in msg.objects:
            yield f"world/ground_truth/{obj.name}", _transform(obj.torso_from_object)
            yield f"world/ground_truth/{obj.name}/point", rr.Points3D([[0, 0, 0]], radii=0.006, colors=[[255, 200, 0]])
        if msg.success is not None:
            yield "plots/success", rr.Scalars(float(msg.success))
    elif isinstance(msg, m.CameraImage) and images:
        base = f"world/camera/{msg.camera}"
        k = msg.intrinsics
        yield base, _transform(msg.torso_from_camera)
        yield base, rr.Pinhole(focal_length=[k.fx, k.fy], principal_point=[k.cx, k.cy], width=k.width, height=k.height, camera_xyz=rr.ViewCoordinates.RDF)
        yield f"{base}/color", rr.EncodedImage(contents=msg.color, media_type=f"image/{msg.color_encoding}")
    elif isinstance(msg, m.DmpPlan):
        yield f"world/plan/{msg.arm}", rr.LineStrips3D([[p[:3] for p in msg.trajectory]], colors=[[0, 160, 255]])
    elif isinstance(msg, m.TeleopEvent):
        text = f"{msg.kind} arm={msg.arm} correction={msg.is_correction} {msg.note}".strip()
        yield "events/teleop", rr.TextLog(text, level="INFO")
    elif isinstance(msg, (m.ExecutorStatus, m.PlannerStatus)):
        yield f"events/{type(msg).__name__}", rr.TextLog(f"{msg.state}: {msg.detail}", level="INFO")
    elif isinstance(msg, m.SegmenterProgress):
        if msg.total_iterations:
            yield "plots/segmenter_progress", rr.Scalars(msg.iteration / msg.total_iterations)
    elif isinstance(msg, m.Segmentation):
        for demo in msg.demos:
            for seg in demo.segments:
                yield f"segmentation/{demo.demo_id}/{demo.arm}", rr.TextLog(
                    f"[{seg.start}, {seg.end}) {seg.skill} frame={seg.frame}", level="INFO"
                )
    elif isinstance(msg, m.LogLine):
        yield f"logs/{msg.service}", rr.TextLog(f"{msg.logger}: {msg.message}", level=msg.level)
