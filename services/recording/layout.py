"""What a session file holds, as the writer and the reader agree on it.

* File names: ``<dir>/<session>.mcap``, then ``<session>.001.mcap``, ... as the writer rotates.
* Encodings: schema encoding ``jsonschema`` (each model's ``model_json_schema()``), message
  encoding ``json`` (the payload bytes exactly as they travelled on the bus).
* Channels: one per topic-table key, then (optionally) the Foxglove channels, whose JSON
  Schemas are derived from ``foxglove-sdk``'s (:mod:`schemas.foxglove_jsonschema`); every one
  is registered when a file is opened.
* Metadata records, written outside any chunk: ``lfd.session`` (session id, wire-contract
  version, file index) and ``lfd.channels`` (channel id -> topic and schema), so a reader can
  still attribute messages when the chunk that carried the channel records is lost.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from schemas import foxglove
from schemas.foxglove_jsonschema import json_schema
from schemas.topics import TOPICS

#: the 8 bytes every MCAP file starts (and, when finished, ends) with
MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))
SCHEMA_ENCODING = "jsonschema"
MESSAGE_ENCODING = "json"
#: Metadata record mapping channel id -> {"topic", "schema"}: lets a reader attribute messages
#: whose channel records were lost with a damaged chunk.
CHANNELS_METADATA = "lfd.channels"
#: Metadata record describing the recording: session id, wire-contract version, file index.
SESSION_METADATA = "lfd.session"


@dataclass(frozen=True)
class ChannelSpec:
    """A channel to register in every file: topic name and its JSON Schema."""

    topic: str
    schema_name: str
    schema: dict
    message_encoding: str = MESSAGE_ENCODING


def channel_specs(*, with_foxglove: bool) -> list[ChannelSpec]:
    """Every channel a recording file declares: the topic table, then the Foxglove extras."""
    specs = [ChannelSpec(t.key, t.schema_name, t.model.model_json_schema()) for t in TOPICS]
    if with_foxglove:
        specs.extend(
            ChannelSpec(channel, schema_name, json_schema(schema_name))
            for channel, schema_name in foxglove.FOXGLOVE_CHANNELS.items()
        )
    return specs


def session_file_path(directory: Path, session_id: str, index: int) -> Path:
    """``<dir>/<session>.mcap`` for index 0, then ``<dir>/<session>.001.mcap``, ..."""
    if index == 0:
        return directory / f"{session_id}.mcap"
    return directory / f"{session_id}.{index:03d}.mcap"
