"""Errors of MCAP session files: writing them and reading them back."""


class RecordingError(RuntimeError):
    """Base of every session-file error. Its message is one readable line."""


class McapWriteError(RecordingError):
    """The recording could not be written (directory, disk, bad configuration)."""


class McapReadError(RecordingError):
    """A file could not be read at all (missing, not MCAP). Damaged files are salvaged, not refused."""


class SchemaVersionError(McapReadError):
    """A file recorded with another major version of the wire contract."""
