"""What the viewer knows about the scene besides the bus: object shapes and the marker map.

Both are plain JSON documents written on the sim side (``lfd markers --shapes`` and ``lfd
markers``; ``deploy/object-shapes.json`` and ``deploy/marker-map.json`` in a deployment), as
perception gets its marker map: the viewer never reads the task registry. A missing file
only makes the drawing poorer (objects as points, no marker outlines).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from robot.transforms import xyz_quat_to_matrix

log = logging.getLogger(__name__)

DEFAULT_OBJECT_SHAPES = Path("deploy") / "object-shapes.json"
DEFAULT_MARKER_MAP = Path("deploy") / "marker-map.json"


@dataclass(frozen=True)
class Box:
    half_extents_m: tuple[float, float, float]
    #: [x, y, z, qx, qy, qz, qw] of the box in the object frame
    object_from_box: tuple[float, ...]
    color_rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class ObjectShape:
    name: str
    boxes: tuple[Box, ...]
    color_rgba: tuple[float, float, float, float]
    #: [x, y, z, qx, qy, qz, qw] in the torso frame for objects that never move, else None
    torso_from_object: tuple[float, ...] | None


class ObjectShapes:
    """``task -> object -> shape`` (see :mod:`sim.object_shapes` for the document)."""

    def __init__(self, doc: dict[str, dict[str, dict]] | None = None) -> None:
        self.by_task: dict[str, dict[str, ObjectShape]] = {}
        for task, objects in (doc or {}).items():
            self.by_task[task] = {
                name: ObjectShape(
                    name=name,
                    boxes=tuple(
                        Box(tuple(b["half_extents_m"]), tuple(b["object_from_box"]), tuple(b.get("color_rgba") or body["color_rgba"]))
                        for b in body["boxes"]
                    ),
                    color_rgba=tuple(body["color_rgba"]),
                    torso_from_object=tuple(body["torso_from_object"]) if body.get("torso_from_object") else None,
                )
                for name, body in objects.items()
            }

    @classmethod
    def load(cls, path: Path | None) -> "ObjectShapes":
        if path is None:
            return cls()
        try:
            return cls(json.loads(Path(path).read_text()))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("no object shapes (%s): objects are drawn as points", exc)
            return cls()

    def shape(self, name: str, task: str | None) -> ObjectShape | None:
        """The shape of ``name`` in ``task``; without a task, the first task (by name) that has it."""
        if task is not None and name in self.by_task.get(task, {}):
            return self.by_task[task][name]
        for objects in (self.by_task[t] for t in sorted(self.by_task)):
            if name in objects:
                return objects[name]
        return None

    def fixed_objects(self, task: str) -> list[ObjectShape]:
        """The task's objects that never move (drawn once per task: the table)."""
        return [s for s in self.by_task.get(task, {}).values() if s.torso_from_object is not None]


@dataclass(frozen=True)
class Marker:
    marker_id: int
    side_m: float
    object_from_marker: np.ndarray  # (4, 4)

    def corners_in_object(self) -> np.ndarray:
        """(4, 3) corners of the marker square in the object frame (the marker's z is its normal)."""
        h = 0.5 * self.side_m
        square = np.array([[-h, h, 0, 1], [h, h, 0, 1], [h, -h, 0, 1], [-h, -h, 0, 1]], dtype=float)
        return (self.object_from_marker @ square.T).T[:, :3]


class MarkerMap:
    """``object -> markers`` as perception reads it (``--marker-map``)."""

    def __init__(self, doc: dict[str, list[dict]] | None = None) -> None:
        self.by_object: dict[str, dict[int, Marker]] = {
            name: {int(mk["id"]): Marker(int(mk["id"]), float(mk["side_m"]), xyz_quat_to_matrix(mk["object_from_marker"])) for mk in markers}
            for name, markers in (doc or {}).items()
        }

    @classmethod
    def load(cls, path: Path | None) -> "MarkerMap":
        if path is None:
            return cls()
        try:
            return cls(json.loads(Path(path).read_text()))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            log.warning("no marker map (%s): marker outlines are not drawn", exc)
            return cls()

    def markers(self, name: str, ids: list[int]) -> list[Marker]:
        known = self.by_object.get(name, {})
        return [known[i] for i in ids if i in known]
