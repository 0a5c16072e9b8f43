"""The bus runtime: Zenoh sessions, typed publishers/subscribers, liveliness, signals."""

from services.bus.config import BusConfig
from services.bus.errors import BusError, EndpointInUseError, RouterUnreachableError
from services.bus.node import Inbox, Node, TypedPublisher, decode, encode, live_processes, query_stats
from services.bus.signals import stop_on_signals

__all__ = [
    "BusConfig",
    "BusError",
    "EndpointInUseError",
    "Inbox",
    "Node",
    "RouterUnreachableError",
    "TypedPublisher",
    "decode",
    "encode",
    "live_processes",
    "query_stats",
    "stop_on_signals",
]
