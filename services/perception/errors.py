"""The exception family of ``services.perception``: everything raised on purpose derives from
:class:`PerceptionError`, so callers catch bad configuration and bad input in one place."""

from __future__ import annotations


class PerceptionError(Exception):
    """Base class of every error raised by the perception service."""


class PerceptionConfigError(PerceptionError):
    """A bad perception configuration: marker map, dictionary, thresholds."""


class BadImageError(PerceptionError):
    """One camera frame that cannot be used. ``kind`` names the failure for counting
    (``empty_color``, ``undecodable_color``, ``bad_intrinsics``, ...)."""

    def __init__(self, kind: str, detail: str) -> None:
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail
