"""A typed name -> value registry, shared by the task and teacher registries.

Usage (the value is usually a class, registered by a decorator of the owning module)::

    class UnknownTaskError(TaskError, UnknownNameError): ...
    class DuplicateTaskError(TaskError, DuplicateNameError): ...

    TASKS: Registry[type[Task]] = Registry(
        "task", unknown_error=UnknownTaskError, duplicate_error=DuplicateTaskError
    )
    TASKS.register("pick-place", PickPlaceTask)
    TASKS.get("pick-place")  # -> PickPlaceTask

Errors: every registry error derives from :class:`RegistryError` (a :class:`SimError`). A
registry raises the subclasses it is given, so an owning module's callers keep catching its
own family (``TaskError``, ``TeacherError``) as well.
"""

from __future__ import annotations

import logging
from typing import Generic, TypeVar

from sim.errors import SimError

logger = logging.getLogger(__name__)

T = TypeVar("T")


class RegistryError(SimError):
    """Base class of registry errors."""


class UnknownNameError(RegistryError, LookupError):
    """No value is registered under the name asked for."""


class DuplicateNameError(RegistryError):
    """A second, different value was registered under a name already taken."""


class Registry(Generic[T]):
    """Values of type ``T`` by name.

    kind: what a name names, for error messages (``"task"`` gives "unknown task 'x'").
    unknown_error / duplicate_error: the exception classes raised for an unknown name and for
    a name registered twice (defaults: :class:`UnknownNameError`, :class:`DuplicateNameError`).
    """

    def __init__(
        self,
        kind: str,
        *,
        unknown_error: type[UnknownNameError] = UnknownNameError,
        duplicate_error: type[DuplicateNameError] = DuplicateNameError,
    ) -> None:
        self.kind = kind
        self._unknown_error = unknown_error
        self._duplicate_error = duplicate_error
        self._values: dict[str, T] = {}

    def register(self, name: str, value: T) -> T:
        """Register ``value`` under ``name`` and return it; registering the same value again is
        a no-op (a module imported twice), a different one raises the duplicate error."""
        if name in self._values and self._values[name] is not value:
            raise self._duplicate_error(f"{self.kind} '{name}' registered twice")
        self._values[name] = value
        logger.debug("registered %s '%s'", self.kind, name)
        return value

    def get(self, name: str) -> T:
        """The value registered as ``name``; raises the unknown-name error otherwise."""
        try:
            return self._values[name]
        except KeyError:
            raise self._unknown_error(f"unknown {self.kind} '{name}' (known: {', '.join(self.names())})") from None

    def names(self) -> tuple[str, ...]:
        """Every registered name, sorted."""
        return tuple(sorted(self._values))

    def __contains__(self, name: object) -> bool:
        return name in self._values

    def __len__(self) -> int:
        return len(self._values)
