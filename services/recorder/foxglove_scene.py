"""The objects and the table as ``foxglove.SceneUpdate`` boxes: pure logic, no I/O but the load.

Object shapes come from the document ``lfd markers --shapes`` writes (``deploy/object-shapes.json``;
format in :mod:`sim.object_shapes`): ``task -> object -> boxes``. The task is the latest ground
truth's (``GroundTruthPoses.task``); before one arrives, an object's shape is looked up in every
task (by task name order). Three channels:

- ``foxglove/scene/objects``: what perception says, one entity per object with a known pose
  (``objects/<name>``), opaque while visible and faded when only remembered;
- ``foxglove/scene/ground_truth``: the simulator's true poses (``ground_truth/<name>``), translucent;
- ``foxglove/scene/table``: the task's fixed objects (``torso_from_object`` in the document),
  sent with every ground-truth message so that a seek in Foxglove finds it again soon.

An object without a shape is drawn as a :data:`UNKNOWN_SIDE_M` grey cube (logged once per name).
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydantic import BaseModel

from robot.transforms import matrix_to_xyz_quat, xyz_quat_to_matrix
from schemas import foxglove as fg
from schemas.geometry import Pose
from schemas.messages import GroundTruthPoses, ObjectPoses

log = logging.getLogger(__name__)

#: side of the cube drawn for an object whose shape is unknown, m
UNKNOWN_SIDE_M = 0.05
_GREY = (0.6, 0.6, 0.6, 1.0)
#: alpha of a perceived object that is not visible now (its last seen pose)
REMEMBERED_ALPHA = 0.35
#: alpha of the ground-truth boxes (drawn over the perceived ones)
GROUND_TRUTH_ALPHA = 0.4
#: text label height above the object frame, m
LABEL_OFFSET_M = 0.08


class ShapesError(ValueError):
    """The object-shapes document cannot be read."""


@dataclass(frozen=True)
class Box:
    half_extents_m: tuple[float, float, float]
    object_from_box: np.ndarray  # (4, 4)
    color_rgba: tuple[float, float, float, float]


@dataclass(frozen=True)
class Shape:
    boxes: tuple[Box, ...]
    #: (4, 4) torso-from-object of an object that never moves (the table), else None
    torso_from_object: np.ndarray | None


class Shapes:
    """``task -> object -> Shape``."""

    def __init__(self, doc: dict | None = None) -> None:
        self.by_task: dict[str, dict[str, Shape]] = {}
        for task, objects in (doc or {}).items():
            self.by_task[task] = {}
            for name, body in objects.items():
                boxes = tuple(
                    Box(
                        tuple(float(h) for h in b["half_extents_m"]),  # type: ignore[arg-type]
                        xyz_quat_to_matrix(b["object_from_box"]),
                        tuple(b.get("color_rgba") or body["color_rgba"]),  # type: ignore[arg-type]
                    )
                    for b in body["boxes"]
                )
                fixed = body.get("torso_from_object")
                self.by_task[task][name] = Shape(boxes, None if fixed is None else xyz_quat_to_matrix(fixed))

    @classmethod
    def load(cls, path: Path) -> "Shapes":
        """Read the document; :class:`ShapesError` says which file and why."""
        try:
            return cls(json.loads(Path(path).read_text()))
        except OSError as exc:
            raise ShapesError(f"cannot read the object shapes {path}: {exc.strerror or exc} (write them with `lfd markers --shapes --out {path}`)") from exc
        except (ValueError, KeyError, TypeError, IndexError) as exc:
            raise ShapesError(f"object shapes {path} are not an `lfd markers --shapes` document: {exc!r}") from exc

    def shape(self, name: str, task: str | None) -> Shape | None:
        if task is not None and name in self.by_task.get(task, {}):
            return self.by_task[task][name]
        for t in sorted(self.by_task):
            if name in self.by_task[t]:
                return self.by_task[t][name]
        return None

    def fixed(self, task: str) -> dict[str, Shape]:
        return {n: s for n, s in self.by_task.get(task, {}).items() if s.torso_from_object is not None}


def _fg_pose(matrix: np.ndarray) -> fg.FoxglovePose:
    x, y, z, qx, qy, qz, qw = (float(v) for v in matrix_to_xyz_quat(matrix))
    return fg.FoxglovePose(position=fg.Vector3(x=x, y=y, z=z), orientation=fg.Quaternion(x=qx, y=qy, z=qz, w=qw))


def _matrix(pose: Pose) -> np.ndarray:
    return xyz_quat_to_matrix(pose.as_list())


class SceneBuilder:
    """Turns object poses and ground truth into scene updates; remembers the task."""

    def __init__(self, shapes: Shapes) -> None:
        self.shapes = shapes
        self.task: str | None = None
        self._unknown: set[str] = set()

    def _boxes(self, name: str, torso_from_object: np.ndarray, alpha: float | None) -> list[fg.CubePrimitive]:
        shape = self.shapes.shape(name, self.task)
        if shape is None:
            if name not in self._unknown:
                self._unknown.add(name)
                log.warning("no shape for object %r (task %s): drawn as a %.0f cm cube", name, self.task, UNKNOWN_SIDE_M * 100)
            boxes = (Box((UNKNOWN_SIDE_M / 2,) * 3, np.eye(4), _GREY),)  # type: ignore[arg-type]
        else:
            boxes = shape.boxes
        out = []
        for box in boxes:
            r, g, b, a = box.color_rgba
            out.append(
                fg.CubePrimitive(
                    pose=_fg_pose(torso_from_object @ box.object_from_box),
                    size=fg.Vector3(x=2 * box.half_extents_m[0], y=2 * box.half_extents_m[1], z=2 * box.half_extents_m[2]),
                    color=fg.Color(r=r, g=g, b=b, a=a if alpha is None else alpha),
                )
            )
        return out

    def _entity(self, stamp: fg.Time, entity_id: str, name: str, torso_from_object: np.ndarray, alpha: float | None) -> fg.SceneEntity:
        label = torso_from_object.copy()
        label[2, 3] += LABEL_OFFSET_M
        return fg.SceneEntity(
            timestamp=stamp,
            frame_id=fg.TORSO_FRAME,
            id=entity_id,
            lifetime=fg.Duration(sec=0, nsec=0),  # until replaced or deleted
            frame_locked=False,
            metadata=[fg.KeyValuePair(key="object", value=name)],
            cubes=self._boxes(name, torso_from_object, alpha),
            texts=[
                fg.TextPrimitive(
                    pose=_fg_pose(label),
                    billboard=True,
                    font_size=12.0,
                    scale_invariant=True,
                    color=fg.Color(r=1.0, g=1.0, b=1.0, a=1.0),
                    text=name,
                )
            ],
        )

    def objects(self, poses: ObjectPoses) -> list[tuple[str, BaseModel]]:
        """Perceived objects: one entity per object with a pose; never-seen ones are deleted."""
        stamp = fg.Time.from_ns(poses.stamp_ns)
        entities, deletions = [], []
        for obj in poses.objects:
            entity_id = f"objects/{obj.name}"
            if obj.torso_from_object is None:
                deletions.append(fg.SceneEntityDeletion(timestamp=stamp, type=0, id=entity_id))
                continue
            alpha = None if obj.visible else REMEMBERED_ALPHA
            entities.append(self._entity(stamp, entity_id, obj.name, _matrix(obj.torso_from_object), alpha))
        return [(fg.OBJECTS_SCENE_CHANNEL, fg.SceneUpdate(deletions=deletions, entities=entities))]

    def ground_truth(self, truth: GroundTruthPoses) -> list[tuple[str, BaseModel]]:
        """True poses, and the task's table (all of the task's fixed objects)."""
        stamp = fg.Time.from_ns(truth.stamp_ns)
        gone: list[fg.SceneEntityDeletion] = []
        if truth.task != self.task:
            if self.task is not None:  # another task: the last one's entities go
                gone = [fg.SceneEntityDeletion(timestamp=stamp, type=1, id="")]
            self.task = truth.task
        truth_entities = [
            self._entity(stamp, f"ground_truth/{o.name}", o.name, _matrix(o.torso_from_object), GROUND_TRUTH_ALPHA) for o in truth.objects
        ]
        table = [
            self._entity(stamp, f"table/{name}", name, shape.torso_from_object, None)  # type: ignore[arg-type]
            for name, shape in sorted(self.shapes.fixed(truth.task).items())
        ]
        out: list[tuple[str, BaseModel]] = [
            (fg.GROUND_TRUTH_SCENE_CHANNEL, fg.SceneUpdate(deletions=gone, entities=truth_entities)),
            (fg.TABLE_SCENE_CHANNEL, fg.SceneUpdate(deletions=list(gone), entities=table)),
        ]
        return out
