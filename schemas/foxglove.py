"""Foxglove's well-known messages, as pydantic models, and converters from our messages.

The recorder writes these next to the topic-table channels, under channel names that are not
bus keys (:data:`FOXGLOVE_CHANNELS`), so an MCAP file shows in Foxglove: tool poses and object
transforms, the head camera (``CompressedImage``, ``CameraCalibration`` and its transform), log
lines (``Log``); the scene boxes (``SceneUpdate``) are built by the recorder, which knows the
objects' shapes. They are derived data: replay ignores them. The models only serialise; the
schemas a file declares for them come from ``foxglove-sdk`` (:mod:`schemas.foxglove_jsonschema`),
and the tests validate the models' output against those. Foxglove's JSON conventions: a
timestamp is ``{"sec", "nsec"}``, quaternions are ``(x, y, z, w)``, bytes are base64.
"""

from __future__ import annotations

import base64
from typing import Annotated

from pydantic import BaseModel, ConfigDict, PlainSerializer

from schemas.geometry import Pose
from schemas.messages import CameraImage, LogLine, ObjectPoses, RobotState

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


# --------------------------------------------------------------------------- camera, logs, scenes


class Duration(_Foxglove):
    sec: int
    nsec: int


class Color(_Foxglove):
    r: float
    g: float
    b: float
    a: float


#: bytes as JSON Schema's ``contentEncoding: base64`` means it: RFC 4648's standard alphabet with
#: padding (pydantic's own ``base64`` is the URL-safe one, which Foxglove need not read)
StandardBase64 = Annotated[bytes, PlainSerializer(lambda b: base64.b64encode(b).decode("ascii"), return_type=str, when_used="json")]


class CompressedImage(_Foxglove):
    """foxglove.CompressedImage: ``data`` is the PNG or JPEG file, standard base64 in JSON."""

    model_config = ConfigDict(extra="forbid", val_json_bytes="base64")

    timestamp: Time
    frame_id: str
    data: StandardBase64
    format: str


class CameraCalibration(_Foxglove):
    """foxglove.CameraCalibration: pinhole intrinsics, row-major ``K`` (3x3), ``R`` (3x3), ``P`` (3x4)."""

    timestamp: Time
    frame_id: str
    width: int
    height: int
    distortion_model: str
    D: list[float]
    K: list[float]
    R: list[float]
    P: list[float]


class Log(_Foxglove):
    """foxglove.Log: ``level`` is Foxglove's enum value (1 DEBUG ... 5 FATAL)."""

    timestamp: Time
    level: int
    message: str
    name: str
    file: str
    line: int


class KeyValuePair(_Foxglove):
    key: str
    value: str


class CubePrimitive(_Foxglove):
    pose: FoxglovePose
    size: Vector3
    color: Color


class TextPrimitive(_Foxglove):
    pose: FoxglovePose
    billboard: bool
    font_size: float
    scale_invariant: bool
    color: Color
    text: str


class SceneEntity(_Foxglove):
    """foxglove.SceneEntity with cubes and texts (every other primitive list stays empty)."""

    timestamp: Time
    frame_id: str
    id: str
    lifetime: Duration
    frame_locked: bool
    metadata: list[KeyValuePair] = []
    arrows: list[dict] = []
    cubes: list[CubePrimitive] = []
    spheres: list[dict] = []
    cylinders: list[dict] = []
    lines: list[dict] = []
    triangles: list[dict] = []
    texts: list[TextPrimitive] = []
    models: list[dict] = []


class SceneEntityDeletion(_Foxglove):
    timestamp: Time
    type: int  # 0 MATCHING_ID, 1 ALL
    id: str


class SceneUpdate(_Foxglove):
    deletions: list[SceneEntityDeletion] = []
    entities: list[SceneEntity] = []


SCHEMAS.update(
    {
        "foxglove.CompressedImage": CompressedImage,
        "foxglove.CameraCalibration": CameraCalibration,
        "foxglove.Log": Log,
        "foxglove.SceneUpdate": SceneUpdate,
    }
)

CAMERA_IMAGE_CHANNEL = "foxglove/camera/head/image"
CAMERA_CALIBRATION_CHANNEL = "foxglove/camera/head/calibration"
CAMERA_TF_CHANNEL = "foxglove/tf/camera"
OBJECTS_SCENE_CHANNEL = "foxglove/scene/objects"
GROUND_TRUTH_SCENE_CHANNEL = "foxglove/scene/ground_truth"
TABLE_SCENE_CHANNEL = "foxglove/scene/table"
LOG_CHANNEL = "foxglove/log"
FOXGLOVE_CHANNELS.update(
    {
        CAMERA_IMAGE_CHANNEL: "foxglove.CompressedImage",
        CAMERA_CALIBRATION_CHANNEL: "foxglove.CameraCalibration",
        CAMERA_TF_CHANNEL: "foxglove.FrameTransform",
        OBJECTS_SCENE_CHANNEL: "foxglove.SceneUpdate",
        GROUND_TRUTH_SCENE_CHANNEL: "foxglove.SceneUpdate",
        TABLE_SCENE_CHANNEL: "foxglove.SceneUpdate",
        LOG_CHANNEL: "foxglove.Log",
    }
)

#: LogLine level -> foxglove.Log level (its enum: 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL)
LOG_LEVELS: dict[str, int] = {"DEBUG": 1, "INFO": 2, "WARNING": 3, "ERROR": 4, "CRITICAL": 5}


def camera_frame_id(camera: str) -> str:
    """The optical frame of a camera (z forward, x right, y down): ``head`` -> ``head_camera_optical``."""
    return f"{camera}_camera_optical"


def camera_frames(image: CameraImage) -> list[tuple[str, BaseModel]]:
    """The colour image, its calibration and the torso-from-camera transform of one frame."""
    stamp = Time.from_ns(image.stamp_ns)
    frame = camera_frame_id(image.camera)
    k = image.intrinsics
    distortion = list(k.distortion)
    p, q = image.torso_from_camera.position, image.torso_from_camera.orientation
    return [
        (CAMERA_IMAGE_CHANNEL, CompressedImage(timestamp=stamp, frame_id=frame, data=image.color, format=image.color_encoding)),
        (
            CAMERA_CALIBRATION_CHANNEL,
            CameraCalibration(
                timestamp=stamp,
                frame_id=frame,
                width=k.width,
                height=k.height,
                distortion_model="plumb_bob" if distortion else "",
                D=distortion,
                K=[k.fx, 0.0, k.cx, 0.0, k.fy, k.cy, 0.0, 0.0, 1.0],
                R=[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
                P=[k.fx, 0.0, k.cx, 0.0, 0.0, k.fy, k.cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            ),
        ),
        (
            CAMERA_TF_CHANNEL,
            FrameTransform(
                timestamp=stamp,
                parent_frame_id=TORSO_FRAME,
                child_frame_id=frame,
                translation=Vector3(x=p.x, y=p.y, z=p.z),
                rotation=Quaternion(x=q.x, y=q.y, z=q.z, w=q.w),
            ),
        ),
    ]


def log_record(line: LogLine) -> list[tuple[str, Log]]:
    """One log line as ``foxglove.Log``, named ``<service>/<logger>``."""
    level = LOG_LEVELS.get(line.level, 0)
    return [(LOG_CHANNEL, Log(timestamp=Time.from_ns(line.stamp_ns), level=level, message=line.message, name=f"{line.service}/{line.logger}", file="", line=0))]
