"""MCAP session files, shared by the recorder and the tools: the writer and the salvaging reader.

Not a process: imported by services and tools. ``layout`` is what both sides agree on (file
names, encodings, channels, metadata), ``writer`` writes a session (rotation, periodic
flushing, log times), ``reader`` reads finished, unfinished and damaged files back.
"""

from services.recording.errors import McapReadError, McapWriteError, RecordingError, SchemaVersionError
from services.recording.layout import (
    CHANNELS_METADATA,
    SESSION_METADATA,
    ChannelSpec,
    channel_specs,
    session_file_path,
)
from services.recording.reader import ChannelInfo, ReadReport, RecordedMessage, Recording, read_file, read_recording
from services.recording.writer import LogTimeAssigner, SessionWriter

__all__ = [
    "CHANNELS_METADATA",
    "SESSION_METADATA",
    "ChannelInfo",
    "ChannelSpec",
    "LogTimeAssigner",
    "McapReadError",
    "McapWriteError",
    "ReadReport",
    "RecordedMessage",
    "Recording",
    "RecordingError",
    "SchemaVersionError",
    "SessionWriter",
    "channel_specs",
    "read_file",
    "read_recording",
    "session_file_path",
]
