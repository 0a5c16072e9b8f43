"""The exception family of the ``robot`` package: every error raised on purpose derives from
:class:`RobotError`."""

from __future__ import annotations


class RobotError(Exception):
    """Base class of every error raised by ``robot``."""


class RobotModelError(RobotError):
    """The PR2 description could not be found, prepared or loaded."""


class KinematicsError(RobotError):
    """Bad input to a kinematics call (wrong shape, unknown arm, non-finite numbers)."""


class TransformError(RobotError, ValueError):
    """A pose, transform or quaternion that is malformed (wrong shape, NaN, zero norm, not rigid)."""
