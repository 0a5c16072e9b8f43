"""Every message that travels on the bus, one pydantic model per topic family.

Conventions: poses are ``parent_from_child`` transforms in the torso frame (``torso_lift_link``)
unless a name says otherwise; lengths in metres, angles in radians, times in ns of sim time.
The 8-D arm sample used by demonstrations and skills is
``[x, y, z, qx, qy, qz, qw, gripper_opening_m]`` of the tool frame in the torso frame.
"""

from __future__ import annotations

import math
from typing import ClassVar, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from robot.model import ARMS, Arm
from schemas.base import Message
from schemas.geometry import Pose

__all__ = ["ARMS", "Arm", "TORSO_FRAME"]  # re-exported: the arms are the robot model's

#: Name of the robot's own frame in segment frames, skill requests and FSA nodes (every pose on
#: the bus is already in it: ``torso_lift_link``); the other frames are object names.
TORSO_FRAME = "torso"


class _Part(BaseModel):
    """A nested part of a message (no stamp of its own)."""

    model_config = ConfigDict(extra="forbid", ser_json_inf_nan="strings")


# --------------------------------------------------------------------------- clock


class Clock(Message):
    """Sim time, published by the simulator every control tick."""

    WALL_CLOCK_FIELDS: ClassVar[frozenset[str]] = frozenset({"real_time_factor"})

    paused: bool = False
    mode: Literal["realtime", "fast", "lockstep"] = "realtime"
    control_period_ns: int = Field(gt=0, description="sim time between control ticks")
    real_time_factor: float | None = Field(
        default=None, description="measured sim/wall speed; host-dependent, excluded from replay comparison"
    )


# --------------------------------------------------------------------------- robot


class ArmState(_Part):
    torso_from_tool: Pose
    gripper_opening_m: float = Field(ge=0.0, description="distance between the finger pads")


class RobotState(Message):
    """Measured robot state at one control tick."""

    joint_names: list[str]
    joint_positions_rad: list[float]
    joint_velocities_rad_s: list[float]
    left: ArmState
    right: ArmState
    joint_efforts_nm: list[float] | None = Field(
        default=None, json_schema_extra={"since": "1.5"},
        description="what each joint's drive exerts (Nm; N for a prismatic joint), in joint_names order, gravity compensation "
        "not included; None: not measured",
    )


class JointCommand(Message):
    """Joint position targets; ``stamp_ns`` is the sim tick they are to be applied at."""

    joint_names: list[str]
    joint_positions_rad: list[float]
    left_gripper_opening_m: float | None = Field(default=None, ge=0.0)
    right_gripper_opening_m: float | None = Field(default=None, ge=0.0)
    source: Literal["teleop", "skill", "hold"] = "teleop"


class EndEffectorTarget(Message):
    """A tool pose (and gripper opening) for one arm, in the torso frame: teleop and teachers."""

    arm: Arm
    torso_from_tool: Pose
    gripper_opening_m: float = Field(ge=0.0)


# --------------------------------------------------------------------------- camera


class CameraIntrinsics(_Part):
    width: int = Field(gt=0)
    height: int = Field(gt=0)
    fx: float = Field(gt=0)
    fy: float = Field(gt=0)
    cx: float
    cy: float
    distortion: list[float] = Field(default_factory=list, description="OpenCV order k1 k2 p1 p2 [k3]")


class CameraImage(Message):
    """One RGB-D frame. ``torso_from_camera`` is the optical frame (z forward, x right, y down)."""

    camera: str = "head"
    intrinsics: CameraIntrinsics
    torso_from_camera: Pose
    color_encoding: Literal["png", "jpeg"]
    color: bytes
    depth_encoding: Literal["png16"] | None = None
    depth: bytes | None = None
    depth_scale_m: float = Field(default=0.001, gt=0, description="metres per depth unit")


# --------------------------------------------------------------------------- objects


class ObjectPose(_Part):
    name: str
    torso_from_object: Pose | None = Field(default=None, description="None: never seen")
    visible: bool = False
    last_seen_ns: int | None = None
    confidence: float = Field(default=0.0, ge=0.0, le=1.0)
    marker_ids: list[int] = Field(default_factory=list)


class ObjectPoses(Message):
    """Object poses estimated by perception from fiducials (torso frame)."""

    objects: list[ObjectPose]


class GroundTruthObject(_Part):
    name: str
    torso_from_object: Pose


class GroundTruthPoses(Message):
    """The simulator's true object poses: evaluation only, never an input to learning or control."""

    task: str
    config: str | None = None
    objects: list[GroundTruthObject]
    success: bool | None = Field(default=None, description="the task's success predicate now")


# --------------------------------------------------------------------------- teleop


TeleopEventKind = Literal[
    "demo_start",  # a demonstration (or a correction, with is_correction) begins
    "demo_end",
    "arm_switch",  # the demonstrated arm changes to `arm`
    "stop",  # halt the robot now (also starts a correction when is_correction)
    "resume",
    "replay_task",  # ask the planner to perform the learned task
]


#: How the planner sequences skills (paper 4.3.2): Algorithm 1's fixed order of the nearest
#: demonstration, the associative skill memory baseline, the FSA before and after node
#: splitting, and the FSA with interactive corrections.
SequencingMethod = Literal["sequence", "asm", "fsa-basic", "fsa-split", "fsa-ic"]


class TeleopEvent(Message):
    #: the sender's random id: runs of the same session differ in it
    WALL_CLOCK_FIELDS: ClassVar[frozenset[str]] = frozenset({"event_id"})

    kind: TeleopEventKind
    arm: Arm | None = None
    task: str | None = None
    demo_id: str | None = None
    is_correction: bool = False
    note: str = ""
    method: SequencingMethod | None = Field(
        default=None,
        description="replay_task: how to sequence the skills; None: the planner's configured default",
        json_schema_extra={"since": "1.2"},
    )
    event_id: str = Field(
        default="",
        description="chosen by the sender; the acknowledgements (TeleopAck) of the event carry it back. Empty: nobody waits for them",
        json_schema_extra={"since": "1.2"},
    )


class TeleopAck(Message):
    """A service's answer to a teleop event it acts on (``schemas.topics.TELEOP_ACTORS``):
    accepted, or refused with the reason. Stamped with the event's sim time."""

    event_id: str = Field(description="the event's ``event_id`` (empty when its sender gave none)")
    kind: TeleopEventKind = Field(description="the event's kind")
    service: str = Field(description="the service answering")
    accepted: bool = Field(description="False: the event was refused or ignored; ``detail`` says why")
    detail: str = Field(default="", description="what the service did with the event, or why it did nothing")
    demo_id: str | None = Field(default=None, description="the demonstration (recording) the event concerns, when the service keeps one")

    @classmethod
    def answer(cls, event: TeleopEvent, service: str, *, accepted: bool, detail: str, demo_id: str | None = None) -> TeleopAck:
        """``service``'s answer to ``event``."""
        return cls(stamp_ns=event.stamp_ns, event_id=event.event_id, kind=event.kind, service=service, accepted=accepted,
                   detail=detail, demo_id=demo_id)


# --------------------------------------------------------------------------- sim control


#: the most an assist may move an object (m): the paper's operator "by at most 5 cm" (section 4.3.2)
MAX_ASSIST_M = 0.05


#: The largest error a ``camera_error`` sim control puts into the head camera's reported position (m).
MAX_CAMERA_ERROR_M = 0.05


def _offset_beyond(offset_m, limit_m: float) -> float | None:
    """The length (m) of ``offset_m`` (3 floats, m) when it is not a finite offset of at most
    ``limit_m`` (NaN when it is not 3 numbers), else None."""
    length = math.hypot(*offset_m) if len(offset_m) == 3 else float("nan")
    return None if math.isfinite(length) and length <= limit_m + 1e-9 else length


def assist_offset_problem(offset_m) -> str | None:
    """Why ``offset_m`` (3 floats, m) is no assist, or None when it is one (finite, at most MAX_ASSIST_M)."""
    moved = _offset_beyond(offset_m, MAX_ASSIST_M)
    return None if moved is None else f"an assist moves an object at most {MAX_ASSIST_M * 100:.0f} cm, not {moved * 100:.1f} cm"


def camera_error_problem(offset_m) -> str | None:
    """Why ``offset_m`` (3 floats, m) is no camera error, or None when it is one (finite, at most MAX_CAMERA_ERROR_M)."""
    error = _offset_beyond(offset_m, MAX_CAMERA_ERROR_M)
    return None if error is None else f"a camera error is at most {MAX_CAMERA_ERROR_M * 100:.0f} cm, not {error * 100:.1f} cm"


class SimControl(Message):
    command: Literal["reset", "pause", "resume", "step", "set_mode", "assist", "camera_error"]
    task: str | None = None
    config: str | None = Field(default=None, description="a named configuration of the task")
    seed: int | None = Field(default=None, description="seed of the task's configuration sampler")
    steps: int = Field(default=1, ge=1, description="control ticks to advance, with `step`")
    mode: Literal["realtime", "fast", "lockstep"] | None = None
    object: str | None = Field(
        default=None, description="with `assist`: the object a person moves by hand", json_schema_extra={"since": "1.3"}
    )
    offset_m: tuple[float, float, float] | None = Field(
        default=None,
        description=(
            f"with `assist`: how far it is moved (torso frame, m), at most MAX_ASSIST_M = {MAX_ASSIST_M} m; with "
            f"`camera_error` (since 1.4): how far the head camera's reported position is off (torso frame, m; zero "
            f"clears it; at most MAX_CAMERA_ERROR_M = {MAX_CAMERA_ERROR_M} m)"
        ),
        json_schema_extra={"since": "1.3"},
    )

    @model_validator(mode="after")
    def _offsets_are_small(self) -> "SimControl":
        if self.command == "assist":
            if not self.object or self.offset_m is None:
                raise ValueError("an assist needs the object and the offset_m it is moved by")
            problem = assist_offset_problem(self.offset_m)
            if problem:
                raise ValueError(problem)
        if self.command == "camera_error":
            if self.offset_m is None:
                raise ValueError("a camera_error needs the offset_m of the camera's reported position (zero clears it)")
            problem = camera_error_problem(self.offset_m)
            if problem:
                raise ValueError(problem)
        return self


# --------------------------------------------------------------------------- perception control


#: The largest error an ``object_error`` perception control puts into one object's reported position (m).
MAX_OBJECT_ERROR_M = 0.05


def object_error_problem(offset_m) -> str | None:
    """Why ``offset_m`` (3 floats, m) is no object error, or None when it is one (finite, at most MAX_OBJECT_ERROR_M)."""
    error = _offset_beyond(offset_m, MAX_OBJECT_ERROR_M)
    return None if error is None else f"an object error is at most {MAX_OBJECT_ERROR_M * 100:.0f} cm, not {error * 100:.1f} cm"


class PerceptionControl(Message):
    """An experiment's error in what perception reports (since 1.7): ``object_error`` puts one
    object's reported position ``offset_m`` off (torso frame, m; zero clears it), as a
    mis-detected or mis-mapped marker would, while everything else is seen right. The
    peg-in-hole experiment's missed first insertion uses it on the hole (the held peg stays
    true, so aiming the peg cannot cancel it as it cancels a camera error)."""

    command: Literal["object_error"]
    object: str = Field(min_length=1, description="the object whose reported pose is off")
    offset_m: tuple[float, float, float] = Field(
        description=f"how far its reported position is off (torso frame, m; zero clears it; at most MAX_OBJECT_ERROR_M = {MAX_OBJECT_ERROR_M} m)"
    )

    @model_validator(mode="after")
    def _offset_is_small(self) -> "PerceptionControl":
        problem = object_error_problem(self.offset_m)
        if problem:
            raise ValueError(problem)
        return self


# --------------------------------------------------------------------------- demonstrations


class Demonstration(Message):
    """One assembled demonstration, sampled at 10 Hz (paper 3.2.1)."""

    demo_id: str
    task: str | None = None
    is_correction: bool = False
    start_ns: int
    end_ns: int
    times_ns: list[int] = Field(description="(T,) sample times")
    left: list[list[float]] = Field(description="(T, 8) left tool pose + gripper")
    right: list[list[float]] = Field(description="(T, 8) right tool pose + gripper")
    active_arm: list[Arm] = Field(description="(T,) the arm being demonstrated at each sample")
    object_poses: dict[str, list[list[float] | None]] = Field(
        default_factory=dict, description="name -> (T, 7) torso_from_object, None where never seen"
    )
    correction_start_ns: int | None = Field(
        default=None,
        description="a correction: where the person took over (the stop); the samples before it are the robot's replay",
        json_schema_extra={"since": "1.2"},
    )
    correction_node: str | None = Field(
        default=None,
        description="a correction: the FSA node the planner was running when the stop came",
        json_schema_extra={"since": "1.2"},
    )

    def first_seen_object_poses(self) -> dict[str, Pose]:
        """Object name -> its pose at the first sample where it was seen (objects never seen are
        absent): the pose a segment's frame has at the start of the demonstration (paper 3.2.4)."""
        out: dict[str, Pose] = {}
        for name, series in self.object_poses.items():
            first = next((p for p in series if p is not None), None)
            if first is not None:
                out[name] = Pose.from_list(first)
        return out


class Segment(_Part):
    start: int = Field(ge=0, description="first sample, inclusive")
    end: int = Field(description="last sample, exclusive")
    label: int = Field(ge=0, description="skill id in the arm's library")
    skill: str = Field(description="stable skill name, e.g. 'left/3' or 'left/3@red_block'")
    frame: str | None = Field(default=None, description="TORSO_FRAME ('torso'), an object name, or None")


class DemoSegmentation(_Part):
    demo_id: str
    arm: Arm
    labels: list[int]
    segments: list[Segment]


class SegmentRequest(Message):
    request_id: str
    demo_ids: list[str] = Field(default_factory=list, description="empty: every demonstration")
    chains: int | None = Field(default=None, ge=1)
    iterations: int | None = Field(default=None, ge=1)
    seed: int | None = None
    library_demo_ids: list[str] = Field(
        default_factory=list,
        description=(
            "segment demo_ids against a skill library (paper 3.3.2): these demonstrations' segmentation (same seed and "
            "settings) frozen as known skills; empty: no library"
        ),
        json_schema_extra={"since": "1.2"},
    )


class SegmenterProgress(Message):
    request_id: str
    phase: Literal["queued", "preprocessing", "sampling", "frames", "done", "failed"]
    iteration: int = 0
    total_iterations: int = 0
    detail: str = ""


class Segmentation(Message):
    request_id: str
    demos: list[DemoSegmentation]
    seed: int
    chains: int
    iterations: int
    log_probability: float
    chain_log_probabilities: list[float]
    object_poses_at_start: dict[str, dict[str, Pose]] = Field(
        default_factory=dict,
        description=(
            "demo_id -> object name -> torso_from_object at the first sample where it was seen "
            "(Demonstration.first_seen_object_poses): the frames of the segmentation and of every goal shift"
        ),
        json_schema_extra={"since": "1.1"},
    )
    library_skills: dict[str, int] = Field(
        default_factory=dict,
        description=(
            "arm -> number of frozen library skills the demonstrations were segmented against (SegmentRequest."
            "library_demo_ids): labels below it are those skills, numbered as in the library's own segmentation; "
            "higher labels are new skills. Empty: no library"
        ),
        json_schema_extra={"since": "1.2"},
    )


# --------------------------------------------------------------------------- planner


class ExemplarRef(_Part):
    demo_id: str
    arm: Arm
    segment_index: int = Field(ge=0)


class FsaNode(_Part):
    node_id: str
    skill: str | None = Field(default=None, description="None for the start and end nodes")
    frame: str | None = None
    exemplars: list[ExemplarRef] = Field(default_factory=list)


class FsaEdge(_Part):
    source: str
    target: str
    count: int = Field(ge=0)
    corrections: int = Field(
        default=0, ge=0, description="how many of ``count`` were made by correction demonstrations", json_schema_extra={"since": "1.2"}
    )


class FsaCorrection(_Part):
    """Where one correction demonstration attaches to a learned FSA (paper 4.2.4)."""

    demo_id: str
    takeover_sample: int = Field(ge=0, description="first 10 Hz sample of the person's part (at or after correction_start_ns)")
    attach_node: str = Field(description="the node of the segment running when the person took over ('start': none had begun)")
    next_node: str = Field(description="the node of the correction's segment after it (the branch the correction adds)")
    robot_nodes: list[str] = Field(default_factory=list, description="nodes of the correction's segments that began before the takeover")
    cut_exemplar: ExemplarRef | None = Field(
        default=None, description="the segment the takeover cut short (a transition example, never run as a skill)"
    )
    replay_node: str | None = Field(default=None, description="the node the planner reported running at the stop (its automaton then)")


class FsaNodeDetail(_Part):
    """What a node of a learned FSA is made of (drawing and inspection)."""

    arm: Arm
    label: int = Field(ge=0, description="the motion category (BP-AR-HMM label of the arm's library)")
    frames: dict[str, int] = Field(description="frame -> exemplars with it ('none': no frame)")
    lengths: list[int] = Field(description="(E,) exemplar lengths in 10 Hz samples, in exemplar order")
    classifier_examples: int = Field(default=0, ge=0, description="training examples of its transition classifier (0: none)")


class FsaSplit(_Part):
    """One node split (paper 4.2.2): ``node`` became ``into[0]`` (parents ``p_in``) and ``into[1]`` (``p_out``)."""

    node: str
    into: list[str]
    criteria: list[Literal["frames", "successors", "lengths"]]
    p_in: list[str]
    p_out: list[str]
    frames_in: list[str]
    frames_out: list[str]
    successors_in: list[str]
    successors_out: list[str]
    ks_statistic: float = Field(description="sup |F_in - F_out| of the segment lengths")
    ks_z: float = Field(description="ks_statistic * sqrt(n_in n_out / (n_in + n_out))")
    ks_critical: float = Field(description="K_alpha: the lengths differ when ks_z exceeds it")
    n_in: int
    n_out: int


class TaskFSA(Message):
    fsa_id: str
    variant: SequencingMethod
    nodes: list[FsaNode]
    edges: list[FsaEdge]
    start: str
    end: str
    segmentation_id: str | None = Field(
        default=None, description="request id of the segmentation it was learned from", json_schema_extra={"since": "1.2"}
    )
    alpha: float | None = Field(default=None, description="significance level of the length test of node splitting", json_schema_extra={"since": "1.2"})
    objects: list[str] = Field(
        default_factory=list, description="objects of the observation feature space, in order", json_schema_extra={"since": "1.2"}
    )
    details: dict[str, FsaNodeDetail] = Field(
        default_factory=dict, description="node_id -> what the node is made of (learned nodes only)", json_schema_extra={"since": "1.2"}
    )
    splits: list[FsaSplit] = Field(default_factory=list, description="every node split, in order", json_schema_extra={"since": "1.2"})
    demonstrations: list[str] = Field(
        default_factory=list, description="ids of the demonstrations it was learned from", json_schema_extra={"since": "1.2"}
    )
    left_out: dict[str, str] = Field(
        default_factory=dict, description="demo_id -> why that demonstration is not part of it", json_schema_extra={"since": "1.2"}
    )
    corrections: list[FsaCorrection] = Field(
        default_factory=list, description="where each correction in it attaches (fsa-ic)", json_schema_extra={"since": "1.2"}
    )


class SkillRequest(Message):
    """Execute one skill: fit a DMP on the exemplar and run it with its goal shifted by the frame."""

    request_id: str
    arm: Arm
    skill: str
    exemplar: ExemplarRef
    times_s: list[float] = Field(description="(T,) exemplar sample times from 0")
    trajectory: list[list[float]] = Field(description="(T, 8) exemplar tool pose + gripper, torso frame")
    frame: str | None = None
    frame_pose_at_demo_start: Pose | None = None
    frame_pose_now: Pose | None = None


class DecisionCandidate(_Part):
    node_id: str
    distance: float | None = Field(
        default=None, description="feature-space distance of the observation to this choice's nearest training example; None: not classified"
    )


class PlannerDecision(Message):
    """One sequencing decision of a replay (Algorithm 2, step 5): from ``node_id``, which node
    next and which of its exemplars; published before the skill request it leads to."""

    fsa_id: str
    method: SequencingMethod
    replay_id: str
    step: int = Field(ge=0, description="decisions of this replay before this one")
    node_id: str = Field(description="the node decided from ('start' first)")
    rule: Literal["nearest-neighbour", "single-successor", "fixed-order"]
    candidates: list[DecisionCandidate]
    chosen: str = Field(description="the next node ('end': the replay is done)")
    passed: list[str] = Field(
        default_factory=list,
        description="nodes passed through on the way to ``chosen``, in order, without running: where a correction's person took "
        "over (only segments its takeover cut short, or none other that can run), so the decision went on as the person did "
        "(``rule`` and ``candidates`` are those of the last choice among successors)",
        json_schema_extra={"since": "1.6"},
    )
    exemplar: ExemplarRef | None = Field(default=None, description="the exemplar to run (None at the end)")
    exemplar_distance: float | None = Field(default=None, description="distance of its first observation to the current one")
    exemplar_candidates: int = Field(default=0, ge=0, description="exemplars of the chosen node that could run now")
    request_id: str | None = Field(default=None, description="the skill request it leads to")
    features: list[float] = Field(default_factory=list, description="(D,) the observation's feature vector (TaskFSA.objects layout)")


class PlannerStatus(Message):
    state: Literal["idle", "waiting", "running", "done", "failed", "stopped"]
    fsa_id: str | None = None
    node_id: str | None = None
    detail: str = ""


# --------------------------------------------------------------------------- executor


class DmpPlan(Message):
    request_id: str
    arm: Arm
    dt_s: float = Field(gt=0)
    trajectory: list[list[float]] = Field(description="(N, 8) planned tool pose + gripper, torso frame")
    converged: bool


class ExecutorStatus(Message):
    state: Literal["idle", "teleop", "executing", "stopped", "done", "failed", "refused"]
    request_id: str | None = None
    arm: Arm | None = None
    progress: float = Field(default=0.0, ge=0.0, le=1.0)
    detail: str = ""


# --------------------------------------------------------------------------- logs


class LogLine(Message):
    WALL_CLOCK_FIELDS: ClassVar[frozenset[str]] = frozenset({"wall_time_s"})

    service: str
    level: Literal["DEBUG", "INFO", "WARNING", "ERROR", "CRITICAL"]
    logger: str
    message: str
    wall_time_s: float | None = None


# --------------------------------------------------------------------------- the bus itself (since 1.2)


class Presence(Message):
    """A process of the stack joined or left the bus: a router saw its liveliness token come
    or go (a crash, a kill, a lost link). ``stamp_ns`` is 0: a router has no sim time.
    Several routers (one per host) may each report the same change: it is a state, not an event."""

    service: str
    instance: str
    alive: bool
    router: str = Field(default="", description="instance of the router that saw it")


class RecordingGap(Message):
    """Where a recording may miss messages, written by the recorder into its file: it lost its
    router (until ``router_back``), or it was started again (a new file part after a crash).
    ``stamp_ns`` is the latest sim time the recorder had seen."""

    WALL_CLOCK_FIELDS: ClassVar[frozenset[str]] = frozenset({"wall_time_s"})

    kind: Literal["router_lost", "router_back", "recorder_restarted"]
    detail: str = ""
    wall_time_s: float = Field(description="when the recorder saw it (Unix time, s)")
