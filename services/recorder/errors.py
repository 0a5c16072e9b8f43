"""Errors of the recorder and of the MCAP files it writes and reads."""


class RecorderError(RuntimeError):
    """Base of every recorder error. Its message is one readable line."""


class McapWriteError(RecorderError):
    """The recording could not be written (directory, disk, bad configuration)."""


class McapReadError(RecorderError):
    """A file could not be read at all (missing, not MCAP). Damaged files are salvaged, not refused."""


class SchemaVersionError(McapReadError):
    """A file recorded with another major version of the wire contract."""
