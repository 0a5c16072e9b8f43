"""Scripted teachers by task name. Importing this package registers every built-in teacher."""

from sim.teachers import assembly as _assembly  # noqa: F401  (registers "assembly")
from sim.teachers import peg_in_hole as _peg_in_hole  # noqa: F401  (registers "peg-in-hole")
from sim.teachers import pick_place as _pick_place  # noqa: F401  (registers "pick-place")
from sim.teachers import whiteboard as _whiteboard  # noqa: F401  (registers "whiteboard")
from sim.teachers.base import (
    ObservedRobot,
    Segment,
    Teacher,
    TeacherMessage,
    make_teacher,
    register_teacher,
    teacher_names,
)

__all__ = [
    "ObservedRobot",
    "Segment",
    "Teacher",
    "TeacherMessage",
    "make_teacher",
    "register_teacher",
    "teacher_names",
]
