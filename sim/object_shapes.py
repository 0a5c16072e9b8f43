"""The shapes of the simulated tasks' objects, written out for the viewer.

The viewer draws boxes where perception and the simulator say objects are; like perception
with its marker map, it never reads the task registry. This module turns the tasks' object
descriptions into the plain document ``python -m services.viewer --object-shapes FILE`` (and
``lfd view``) read::

    {"<task>": {"<object>": {
        "color_rgba": [r, g, b, a],                  # 0..1
        "boxes": [{"half_extents_m": [hx, hy, hz],
                   "object_from_box": [x, y, z, qx, qy, qz, qw],
                   "color_rgba": [r, g, b, a]}, ...],
        "torso_from_object": [x, y, z, qx, qy, qz, qw] | null}}}

``torso_from_object`` is given for objects that never move and are not reported in ground
truth (the pick-place table): the same pose in every configuration. Objects whose pose the
simulator reports, or that move between configurations, have ``null``: the viewer places them
where ground truth or perception puts them.

``lfd markers --shapes [--task NAME] --out FILE`` writes it; ``deploy/object-shapes.json``
(every task) is such a file, and a test keeps it equal to what the tasks say.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from robot.transforms import matrix_to_xyz_quat
from sim.objects import ObjectSpec
from sim.tasks import make_task, task_names

#: The file every deployment hands the viewer (relative to the repository / image root).
DEPLOYED_OBJECT_SHAPES = Path("deploy") / "object-shapes.json"

#: configurations compared to decide that an object's pose does not depend on the configuration
_PROBE_CONFIGURATIONS = ("seed-0", "seed-1", "seed-2")


def _pose(matrix: np.ndarray) -> list[float]:
    return [round(float(v), 9) for v in matrix_to_xyz_quat(np.asarray(matrix, dtype=float))]


def _colour(rgba) -> list[float]:
    return [round(float(c), 6) for c in rgba]


def _object_document(obj: ObjectSpec, fixed_pose: np.ndarray | None) -> dict:
    return {
        "color_rgba": _colour(obj.color_rgba),
        "boxes": [
            {
                "half_extents_m": [round(float(h), 9) for h in box.half_extents_m],
                "object_from_box": _pose(box.object_from_box),
                "color_rgba": _colour(box.color_rgba or obj.color_rgba),
            }
            for box in obj.boxes
        ],
        "torso_from_object": None if fixed_pose is None else _pose(fixed_pose),
    }


def object_shapes_document(task_name: str | None = None) -> dict[str, dict[str, dict]]:
    """``{task: {object: shape}}`` of one task, or of every registered task (``None``)."""
    names = sorted(task_names()) if task_name is None else [task_name]
    doc: dict[str, dict[str, dict]] = {}
    for name in names:
        task = make_task(name)
        scenes = [task.objects(task.configuration(c)) for c in _PROBE_CONFIGURATIONS]
        reported = set(task.ground_truth_objects(task.configuration(_PROBE_CONFIGURATIONS[0])))
        shapes: dict[str, dict] = {}
        for obj in scenes[0]:
            poses = [next(o.torso_from_object for o in scene if o.name == obj.name) for scene in scenes]
            fixed = obj.name not in reported and all(np.allclose(p, poses[0], atol=1e-9) for p in poses)
            shapes[obj.name] = _object_document(obj, poses[0] if fixed else None)
        doc[name] = dict(sorted(shapes.items()))
    return doc


def object_shapes_json(task_name: str | None = None) -> str:
    """The document as the JSON text written to disk (stable: sorted, indented)."""
    return json.dumps(object_shapes_document(task_name), indent=1) + "\n"
