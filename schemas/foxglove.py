"""Foxglove's well-known schemas for poses and transforms, and converters from our messages.

The recorder can write these next to the topic-table channels, under channel names that are
not bus keys (:data:`FOXGLOVE_CHANNELS`), so an MCAP file renders in Foxglove's 3D panel.
They are derived data: replay ignores them. Field names follow Foxglove's JSON schemas
(https://docs.foxglove.dev/docs/visualization/message-schemas): a timestamp is
``{"sec", "nsec"}``, quaternions are ``(x, y, z, w)``.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict

from schemas.geometry import Pose
from schemas.messages import ObjectPoses, RobotState

#: Frame every pose of the wire contract is expressed in.
TORSO_FRAME = "torso_lift_link"


class _Foxglove(BaseModel):
    model_config = ConfigDict(extra="forbid")


class Time(_Foxglove):
    sec: int
    nsec: int

    @classmethod
    def from_ns(cls, stamp_ns: int) -> "Time":
        sec, nsec = divmod(stamp_ns, 1_000_000_000)
        return cls(sec=sec, nsec=nsec)


class Vector3(_Foxglove):
    x: float
    y: float
    z: float


class Quaternion(_Foxglove):
    x: float
    y: float
    z: float
    w: float


class FoxglovePose(_Foxglove):
    position: Vector3
    orientation: Quaternion


class PoseInFrame(_Foxglove):
    """foxglove.PoseInFrame: a timestamped pose in a named frame."""

    timestamp: Time
    frame_id: str
    pose: FoxglovePose


class FrameTransform(_Foxglove):
    """foxglove.FrameTransform: ``parent_frame_id``-from-``child_frame_id`` at ``timestamp``."""

    timestamp: Time
    parent_frame_id: str
    child_frame_id: str
    translation: Vector3
    rotation: Quaternion


#: Foxglove schema name -> model.
SCHEMAS: dict[str, type[BaseModel]] = {
    "foxglove.PoseInFrame": PoseInFrame,
    "foxglove.FrameTransform": FrameTransform,
}

LEFT_TOOL_CHANNEL = "foxglove/robot/left_tool"
RIGHT_TOOL_CHANNEL = "foxglove/robot/right_tool"
OBJECTS_TF_CHANNEL = "foxglove/tf/objects"
#: extra channel -> Foxglove schema name
FOXGLOVE_CHANNELS: dict[str, str] = {
    LEFT_TOOL_CHANNEL: "foxglove.PoseInFrame",
    RIGHT_TOOL_CHANNEL: "foxglove.PoseInFrame",
    OBJECTS_TF_CHANNEL: "foxglove.FrameTransform",
}


def _pose(pose: Pose) -> FoxglovePose:
    p, q = pose.position, pose.orientation
    return FoxglovePose(position=Vector3(x=p.x, y=p.y, z=p.z), orientation=Quaternion(x=q.x, y=q.y, z=q.z, w=q.w))


def tool_poses(state: RobotState) -> list[tuple[str, PoseInFrame]]:
    """``(channel, PoseInFrame)`` for the left and the right tool, in the torso frame."""
    stamp = Time.from_ns(state.stamp_ns)
    return [
        (channel, PoseInFrame(timestamp=stamp, frame_id=TORSO_FRAME, pose=_pose(arm.torso_from_tool)))
        for channel, arm in ((LEFT_TOOL_CHANNEL, state.left), (RIGHT_TOOL_CHANNEL, state.right))
    ]


def object_transforms(poses: ObjectPoses) -> list[tuple[str, FrameTransform]]:
    """``(channel, FrameTransform)`` torso-from-object for every object with a known pose."""
    stamp = Time.from_ns(poses.stamp_ns)
    out = []
    for obj in poses.objects:
        if obj.torso_from_object is None:
            continue
        p, q = obj.torso_from_object.position, obj.torso_from_object.orientation
        out.append(
            (
                OBJECTS_TF_CHANNEL,
                FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=TORSO_FRAME,
                    child_frame_id=obj.name,
                    translation=Vector3(x=p.x, y=p.y, z=p.z),
                    rotation=Quaternion(x=q.x, y=q.y, z=q.z, w=q.w),
                ),
            )
        )
    return out
