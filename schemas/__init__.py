"""The wire contract: message models, the topic table, schema version."""

from schemas.base import SCHEMA_MAJOR, SCHEMA_VERSION, Message
from schemas.geometry import Pose, Quaternion, Vector3
from schemas.topics import BY_KEY, SERVICES, TOPICS, Topic, consumed_by, produced_by, topic

__all__ = [
    "BY_KEY",
    "Message",
    "Pose",
    "Quaternion",
    "SCHEMA_MAJOR",
    "SCHEMA_VERSION",
    "SERVICES",
    "TOPICS",
    "Topic",
    "Vector3",
    "consumed_by",
    "produced_by",
    "topic",
]
