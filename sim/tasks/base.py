"""Task interface, configurations and the task registry.

A task is a class registered by name with :func:`register_task`. It describes, for a
:class:`TaskConfig`, the objects on the table (:class:`sim.objects.ObjectSpec`, poses in the
torso frame) and a success predicate over the physics state (a :class:`WorldView`).

Configurations are named: ``seed-<n>`` is the seeded sampler's draw ``n`` (any task), other
names (``demo-1`` ...) are task-defined; :meth:`Task.configuration_sets` groups names into
sets (``demo``, ``novel`` ...).
"""

from __future__ import annotations

import logging
import re
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Callable, ClassVar, Mapping, Protocol, TypeVar

import numpy as np

from robot.model import Arm
from sim.errors import TaskError
from sim.objects import BoxPart, ObjectSpec
from sim.registry import DuplicateNameError, Registry, UnknownNameError

logger = logging.getLogger(__name__)

#: Table top height in the torso frame (m) with the default torso lift of 0.15 m
#: (world z 0.72 m: a standard table).
TABLE_TOP_Z_TORSO_M = -0.221
#: Floor height in the torso frame (m) with the default torso lift.
FLOOR_Z_TORSO_M = -0.941
TABLE_COLOR = (0.62, 0.50, 0.36, 1.0)

_SEED_NAME = re.compile(r"^seed-(\d+)$")


@dataclass(frozen=True)
class TaskConfig:
    """One configuration of a task.

    name: its name (``demo-3``, ``seed-17``). seed: the sampler seed it came from, if any.
    object_poses: object name -> (4, 4) torso_from_object initial pose.
    params: task-specific numbers (board yaw, family ...). teacher_speed: speed factor a
    teacher demonstrating this configuration uses (the paper's 5th demonstration is faster).
    arm: the arm that demonstrates first.
    """

    task: str
    name: str
    object_poses: Mapping[str, np.ndarray]
    seed: int | None = None
    params: Mapping[str, float | str] = field(default_factory=dict)
    teacher_speed: float = 1.0
    arm: Arm = "left"

    def pose(self, name: str) -> np.ndarray:
        try:
            return np.asarray(self.object_poses[name], dtype=float).copy()
        except KeyError:
            raise TaskError(f"configuration '{self.name}' of '{self.task}' has no object '{name}'") from None


class WorldView(Protocol):
    """What a success predicate may read from the physics state."""

    def object_pose(self, name: str) -> np.ndarray:
        """(4, 4) torso_from_object now."""

    def object_velocity(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Linear (3,) m/s and angular (3,) rad/s velocity in the torso frame."""

    def in_contact(self, name_a: str, name_b: str) -> bool:
        """True if the two bodies (object names, or ``gripper:left`` / ``gripper:right``) touch."""

    def gripper_opening(self, arm: Arm) -> float:
        """Measured pad gap (m)."""

    @property
    def task_state(self) -> dict:
        """The task's own per-episode record (e.g. ink drawn), updated by :meth:`Task.on_tick`."""


class Task(ABC):
    """A manipulation task: objects, configurations and a success predicate."""

    name: ClassVar[str]
    version: ClassVar[int] = 1

    # -------------------------------------------------------------- configurations

    @abstractmethod
    def sample(self, seed: int) -> TaskConfig:
        """A novel configuration drawn from the task's distribution with ``numpy`` seed ``seed``."""

    def named_configurations(self) -> dict[str, TaskConfig]:
        """Fixed configurations by name (besides ``seed-<n>``)."""
        return {}

    def configuration_sets(self) -> dict[str, tuple[str, ...]]:
        """Named sets of configuration names."""
        return {"novel": tuple(f"seed-{1000 + i}" for i in range(20))}

    def configuration(self, name: str) -> TaskConfig:
        """The configuration called ``name`` (``seed-<n>`` or a named one)."""
        match = _SEED_NAME.match(name)
        if match:
            return self.sample(int(match.group(1)))
        named = self.named_configurations()
        if name not in named:
            raise TaskError(
                f"task '{self.name}' has no configuration '{name}' "
                f"(known: {', '.join(sorted(named)) or 'none'}, or seed-<n>)"
            )
        return named[name]

    # -------------------------------------------------------------- scene

    @abstractmethod
    def objects(self, config: TaskConfig) -> list[ObjectSpec]:
        """Every object of the scene for ``config`` (the table included), torso-frame poses."""

    @abstractmethod
    def success(self, world: WorldView, config: TaskConfig) -> bool:
        """The task's success predicate on the current physics state."""

    def initial_state(self, config: TaskConfig) -> dict:
        """A fresh per-episode record for :meth:`on_tick` (physics history a predicate needs)."""
        return {}

    def on_tick(self, world: WorldView, config: TaskConfig, state: dict) -> None:
        """Called after every control tick; tasks that need history (ink) record it in ``state``."""

    def ground_truth_objects(self, config: TaskConfig) -> tuple[str, ...]:
        """Names of the objects whose poses are reported (dynamic ones by default)."""
        return tuple(o.name for o in self.objects(config) if not o.is_static)


# ------------------------------------------------------------------ registry


class UnknownTaskError(TaskError, UnknownNameError):
    """No task is registered under the name asked for."""


class DuplicateTaskError(TaskError, DuplicateNameError):
    """Two different task classes were registered under one name."""


_TASKS: Registry[type[Task]] = Registry("task", unknown_error=UnknownTaskError, duplicate_error=DuplicateTaskError)
T = TypeVar("T", bound=type[Task])


def register_task(name: str) -> Callable[[T], T]:
    """Class decorator: register a :class:`Task` subclass under ``name``."""

    def decorator(cls: T) -> T:
        _TASKS.register(name, cls)
        cls.name = name
        return cls

    return decorator


def task_names() -> tuple[str, ...]:
    """Names of every registered task."""
    return _TASKS.names()


def make_task(name: str) -> Task:
    """An instance of the task registered as ``name``."""
    return _TASKS.get(name)()


# ------------------------------------------------------------------ helpers


def pose_xyz_yaw(x: float, y: float, z: float, yaw_rad: float = 0.0) -> np.ndarray:
    """(4, 4) pose at (x, y, z) rotated by ``yaw_rad`` about z."""
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    out[:3, 3] = (x, y, z)
    return out


def table_spec(
    *, name: str = "table", x_min_m: float = 0.40, x_max_m: float = 1.00, half_width_m: float = 0.60,
    top_z_m: float = TABLE_TOP_Z_TORSO_M, thickness_m: float = 0.04,
) -> ObjectSpec:
    """A static table top (a slab on a visual-only block leg) in front of the robot, torso frame."""
    half_depth = 0.5 * (x_max_m - x_min_m)
    centre = pose_xyz_yaw(0.5 * (x_min_m + x_max_m), 0.0, top_z_m - 0.5 * thickness_m)
    leg_half_height = 0.5 * (top_z_m - thickness_m - FLOOR_Z_TORSO_M)
    leg = np.eye(4)
    leg[2, 3] = -0.5 * thickness_m - leg_half_height
    return ObjectSpec(
        name=name,
        boxes=(
            BoxPart((half_depth, half_width_m, 0.5 * thickness_m)),
            BoxPart(
                (half_depth * 0.8, half_width_m * 0.8, leg_half_height),
                object_from_box=leg,
                color_rgba=(0.45, 0.36, 0.26, 1.0),
                collision=False,  # visual only: keeps the fixed base clear of contacts
            ),
        ),
        color_rgba=TABLE_COLOR,
        torso_from_object=centre,
    )


def sample_separated_xy(
    rng: np.random.Generator, *, n: int, x_range: tuple[float, float], y_range: tuple[float, float],
    min_separation_m: float, max_tries: int = 1000,
) -> np.ndarray:
    """(n, 2) positions uniform in the box with pairwise distance >= ``min_separation_m``."""
    for _ in range(max_tries):
        xy = np.column_stack([rng.uniform(*x_range, size=n), rng.uniform(*y_range, size=n)])
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(n) * 1e9
        if d.min() >= min_separation_m:
            return xy
    raise TaskError(f"cannot place {n} objects {min_separation_m} m apart in {x_range} x {y_range}")
