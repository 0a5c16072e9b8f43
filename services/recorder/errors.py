"""Errors of the recorder service (those of the files it writes are in :mod:`services.recording.errors`)."""


class RecorderError(RuntimeError):
    """Base of every recorder error. Its message is one readable line."""
