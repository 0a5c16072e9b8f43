"""The DMP exception family: every user-facing DMP failure is a `DmpError`."""

from __future__ import annotations


class DmpError(Exception):
    """Base class of every error raised by `services.executor.dmp`."""


class DemonstrationError(DmpError, ValueError):
    """A demonstration is unusable as given (wrong shape, bad times, not finite)."""


class TooFewSamplesError(DemonstrationError):
    """A demonstration has fewer samples than the fit needs (velocity and acceleration)."""


class NonFiniteInputError(DemonstrationError):
    """An input array holds NaN or infinity."""


class TimeStampError(DemonstrationError):
    """Sample times are not strictly increasing or span zero seconds."""


class GoalError(DmpError, ValueError):
    """A start or goal does not match the model (wrong length, not finite, not a pose)."""


class FrameError(DmpError, ValueError):
    """A coordinate-frame pose is malformed (not a rigid transform, zero quaternion)."""


class DmpFileError(DmpError, ValueError):
    """A trajectory text file cannot be read or has the wrong layout."""
