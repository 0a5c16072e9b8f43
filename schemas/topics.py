"""The topic table: the single source of truth for every key on the bus.

Publishers, subscribers, the recorder, the replayer, the launcher and the viewer look keys up
here; nothing else spells a key string. ``producers``/``consumers`` name services (see
:data:`SERVICES`); the recorder and the viewer take every topic and are not listed.
"""

from __future__ import annotations

from dataclasses import dataclass

from schemas import messages as m
from schemas.base import SCHEMA_MAJOR, Message

PREFIX = f"lfd/v{SCHEMA_MAJOR}"
#: Key expression matching every topic (what the recorder subscribes to).
ALL_TOPICS = f"{PREFIX}/**"
#: Liveliness tokens: ``lfd/v1/alive/<service>/<instance>``.
ALIVE_PREFIX = f"{PREFIX}/alive"
#: Per-process control queryables: ``lfd/v1/ctl/<service>/<name>``.
CONTROL_PREFIX = f"{PREFIX}/ctl"

#: Payloads above this size are refused unread and counted (a topic may allow more), bytes.
DEFAULT_MAX_PAYLOAD_BYTES = 8 * 1024 * 1024

#: Every process of the stack, in start order.
SERVICES: tuple[str, ...] = (
    "router",
    "recorder",
    "simulator",
    "perception",
    "segmenter",
    "planner",
    "executor",
    "teleop",
    "viewer",
)
#: Services that take every topic rather than a listed set.
TAKES_EVERYTHING: frozenset[str] = frozenset({"recorder", "viewer"})


@dataclass(frozen=True)
class Topic:
    """One row of the topic table."""

    key: str
    model: type[Message]
    producers: tuple[str, ...]
    consumers: tuple[str, ...]
    description: str
    #: a larger payload on this key is refused before parsing, and counted
    max_payload_bytes: int = DEFAULT_MAX_PAYLOAD_BYTES
    since: str = "1.0"  #: the wire contract version that added the topic (a recording made before cannot hold it)
    #: a put made while no subscriber matches is held this long (s) for one to appear, then
    #: dropped: for answers to a sender whose subscription may still be reaching the publisher
    hold_unmatched_s: float = 0.0

    @property
    def schema_name(self) -> str:
        """Name of the JSON Schema in MCAP files, e.g. ``lfd.v1.RobotState``."""
        return f"lfd.v{SCHEMA_MAJOR}.{self.model.__name__}"


def _k(family: str, name: str) -> str:
    return f"{PREFIX}/{family}/{name}"


CLOCK = Topic(_k("sim", "clock"), m.Clock, ("simulator",), ("executor", "teleop", "planner"), "sim time, every control tick")
SIM_CONTROL = Topic(_k("sim", "control"), m.SimControl, ("teleop",), ("simulator",), "reset/pause/step/mode of the simulator")
ROBOT_STATE = Topic(
    _k("robot", "state"), m.RobotState, ("simulator",), ("segmenter", "planner", "executor"), "joints, tool poses, grippers"
)
JOINT_COMMAND = Topic(_k("robot", "joint_command"), m.JointCommand, ("executor",), ("simulator",), "joint position targets")
EE_TARGET = Topic(_k("teleop", "ee_target"), m.EndEffectorTarget, ("teleop",), ("executor",), "tool pose targets from a person or a teacher")
TELEOP_EVENT = Topic(
    _k("teleop", "event"),
    m.TeleopEvent,
    ("teleop",),
    ("segmenter", "planner", "executor"),
    "demonstration boundaries, arm switches, stop, corrections",
)
TELEOP_ACK = Topic(
    _k("teleop", "ack"),
    m.TeleopAck,
    ("segmenter", "planner", "executor"),
    ("teleop",),
    "each acting service's answer to a teleop event: accepted, or refused and why",
    since="1.2",
    hold_unmatched_s=3.0,
)
#: Who acts on each teleop event kind, so answers it with a TeleopAck (a TELEOP_ACK producer
#: each); `lfd teleop` waits for their answers.
TELEOP_ACTORS: dict[str, tuple[str, ...]] = {
    "demo_start": ("segmenter", "executor"),
    "demo_end": ("segmenter", "executor"),
    "arm_switch": ("segmenter",),
    "stop": ("executor", "planner", "segmenter"),
    "resume": ("executor",),
    "replay_task": ("planner", "segmenter"),
}
HEAD_IMAGE = Topic(
    _k("camera", "head"), m.CameraImage, ("simulator",), ("perception",), "head RGB-D frames, compressed", 32 * 1024 * 1024
)
PERCEPTION_CONTROL = Topic(
    _k("perception", "control"), m.PerceptionControl, ("teleop",), ("perception",),
    "an experiment's error in one object's reported pose (object_error)", since="1.7",
)
OBJECT_POSES = Topic(
    _k("perception", "objects"), m.ObjectPoses, ("perception",), ("segmenter", "planner"), "object poses from fiducials"
)
GROUND_TRUTH = Topic(
    _k("eval", "ground_truth"), m.GroundTruthPoses, ("simulator",), (), "true object poses and task success: evaluation only"
)
DEMONSTRATION = Topic(
    _k("segmenter", "demonstration"), m.Demonstration, ("segmenter",), ("planner",), "assembled demonstrations at 10 Hz"
)
SEGMENT_REQUEST = Topic(_k("segmenter", "request"), m.SegmentRequest, ("planner", "teleop"), ("segmenter",), "segment on request")
SEGMENTER_PROGRESS = Topic(_k("segmenter", "progress"), m.SegmenterProgress, ("segmenter",), ("planner",), "sampler progress")
SEGMENTATION = Topic(
    _k("segmenter", "segmentation"), m.Segmentation, ("segmenter",), ("planner",), "skills, segments and frames"
)
TASK_FSA = Topic(_k("planner", "fsa"), m.TaskFSA, ("planner",), (), "the learned task automaton")
SKILL_REQUEST = Topic(_k("planner", "skill_request"), m.SkillRequest, ("planner",), ("executor", "segmenter"), "run this skill")
PLANNER_STATUS = Topic(
    _k("planner", "status"),
    m.PlannerStatus,
    ("planner",),
    ("segmenter",),
    "planner state",
    # a restarted planner's first status (the replay it lost) goes out before its publisher matches
    hold_unmatched_s=10.0,
)
PLANNER_DECISION = Topic(
    _k("planner", "decision"),
    m.PlannerDecision,
    ("planner",),
    (),
    "every sequencing decision of a replay: node, candidates, distances, choice",
    since="1.2",
)
DMP_PLAN = Topic(_k("executor", "plan"), m.DmpPlan, ("executor",), (), "the DMP plan being executed")
EXECUTOR_STATUS = Topic(_k("executor", "status"), m.ExecutorStatus, ("executor",), ("planner",), "executor state")
LOG = Topic(
    _k("log", "lines"),
    m.LogLine,
    ("simulator", "perception", "segmenter", "planner", "executor", "teleop", "recorder"),
    (),
    "warnings and errors of every process",
)

PRESENCE = Topic(
    _k("bus", "presence"),
    m.Presence,
    ("router",),
    ("planner",),
    "a process joined or left the bus (its liveliness token, as a router saw it)",
    since="1.2",
)
RECORDING_GAP = Topic(
    _k("recorder", "gap"), m.RecordingGap, ("recorder",), (), "where the recording may miss messages (written by the recorder)", since="1.2"
)

TOPICS: tuple[Topic, ...] = (
    CLOCK,
    SIM_CONTROL,
    ROBOT_STATE,
    JOINT_COMMAND,
    EE_TARGET,
    TELEOP_EVENT,
    TELEOP_ACK,
    HEAD_IMAGE,
    PERCEPTION_CONTROL,
    OBJECT_POSES,
    GROUND_TRUTH,
    DEMONSTRATION,
    SEGMENT_REQUEST,
    SEGMENTER_PROGRESS,
    SEGMENTATION,
    TASK_FSA,
    SKILL_REQUEST,
    PLANNER_STATUS,
    PLANNER_DECISION,
    DMP_PLAN,
    EXECUTOR_STATUS,
    LOG,
    PRESENCE,
    RECORDING_GAP,
)

BY_KEY: dict[str, Topic] = {t.key: t for t in TOPICS}
BY_MODEL: dict[type[Message], Topic] = {t.model: t for t in TOPICS}


class UnknownTopicError(KeyError):
    """A key or service that is not in the topic table."""

    def __str__(self) -> str:  # KeyError quotes its argument; we want a readable sentence
        return str(self.args[0])


def topic(key: str) -> Topic:
    """The table row for ``key``; a clear error listing the known keys otherwise."""
    try:
        return BY_KEY[key]
    except KeyError:
        known = "\n  ".join(sorted(BY_KEY))
        raise UnknownTopicError(f"unknown topic {key!r}; known topics:\n  {known}") from None


def _check_service(service: str) -> None:
    if service not in SERVICES:
        raise UnknownTopicError(f"unknown service {service!r}; known services: {', '.join(SERVICES)}")


def consumed_by(service: str) -> tuple[Topic, ...]:
    """Topics ``service`` subscribes to (every topic for the recorder and the viewer)."""
    _check_service(service)
    if service in TAKES_EVERYTHING:
        return TOPICS
    return tuple(t for t in TOPICS if service in t.consumers)


def produced_by(service: str) -> tuple[Topic, ...]:
    """Topics ``service`` publishes."""
    _check_service(service)
    return tuple(t for t in TOPICS if service in t.producers)


def alive_key(service: str, instance: str) -> str:
    return f"{ALIVE_PREFIX}/{service}/{instance}"


def control_key(service: str, name: str) -> str:
    return f"{CONTROL_PREFIX}/{service}/{name}"
