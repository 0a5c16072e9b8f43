"""Tasks registered by name. Importing this package registers every built-in task."""

from sim.tasks import assembly as _assembly  # noqa: F401  (registers "assembly")
from sim.tasks import peg_in_hole as _peg_in_hole  # noqa: F401  (registers "peg-in-hole")
from sim.tasks import pick_place as _pick_place  # noqa: F401  (registers "pick-place")
from sim.tasks import whiteboard as _whiteboard  # noqa: F401  (registers "whiteboard")
from sim.tasks.base import (
    TABLE_TOP_Z_TORSO_M,
    Task,
    TaskConfig,
    WorldView,
    make_task,
    register_task,
    task_names,
)

__all__ = [
    "TABLE_TOP_Z_TORSO_M",
    "Task",
    "TaskConfig",
    "WorldView",
    "make_task",
    "register_task",
    "task_names",
]
