"""The exception family of the ``sim`` package: every error raised on purpose derives from
:class:`SimError`, so a caller can catch user mistakes (unknown task, bad config, bad
command) in one place. Errors of the robot model, kinematics and transforms are
:class:`robot.errors.RobotError` s."""

from __future__ import annotations


class SimError(Exception):
    """Base class of every error raised by ``sim``."""


class WorldError(SimError):
    """Bad use of the simulated world: wrong command shape, unknown joint, not reset."""


class CameraError(SimError):
    """Bad camera configuration or image encoding failure."""


class TaskError(SimError):
    """Unknown task or configuration, bad task parameters."""


class TeacherError(SimError):
    """Unknown teacher or a teacher used against the wrong task."""
