"""The marker map of the simulated tasks, written out for perception.

Perception sees images and a marker map, never the simulator's memory: this module turns
the fiducials the tasks glue on their objects into the plain document perception reads with
``--marker-map FILE`` (:func:`services.perception.config.parse_marker_map`)::

    {"<object>": [{"id": 3, "side_m": 0.03, "object_from_marker": [x, y, z, qx, qy, qz, qw]}, ...]}

``lfd markers [--task NAME] --out FILE`` writes it; ``deploy/marker-map.json`` (every task
at once, what ``lfd up`` and ``docker compose up`` give perception) is such a file, and a
test keeps it equal to what the tasks say. Fiducials do not move between configurations,
so any configuration (``seed-0``) gives them. Every marker is of
:data:`sim.fiducials.ARUCO_DICTIONARY`, perception's default dictionary.
"""

from __future__ import annotations

import json
from pathlib import Path

from robot.transforms import matrix_to_xyz_quat
from sim.errors import TaskError
from sim.tasks import make_task, task_names

#: The file every deployment hands perception (relative to the repository / image root).
DEPLOYED_MARKER_MAP = Path("deploy") / "marker-map.json"


def marker_map_document(task_name: str | None = None) -> dict[str, list[dict]]:
    """``{object: [marker, ...]}`` of one task, or of every registered task (``None``).

    The union needs every marker id to name one object in all tasks; an id glued on two
    different objects raises :class:`~sim.errors.TaskError` (name a task then).
    """
    names = list(task_names()) if task_name is None else [task_name]
    merged: dict[str, list[dict]] = {}
    owner: dict[int, tuple[str, str]] = {}
    for name in names:
        task = make_task(name)
        for obj in task.objects(task.configuration("seed-0")):
            for fid in obj.fiducials:
                marker_id = int(fid.marker_id)
                previous = owner.get(marker_id)
                if previous is not None and previous[1] != obj.name:
                    raise TaskError(
                        f"marker {marker_id} is {previous[1]!r} in {previous[0]!r} but {obj.name!r} in {name!r}: choose one task"
                    )
                if previous is not None:
                    continue
                owner[marker_id] = (name, obj.name)
                merged.setdefault(obj.name, []).append(
                    {
                        "id": marker_id,
                        "side_m": float(fid.size_m),
                        "object_from_marker": [round(float(v), 12) for v in matrix_to_xyz_quat(fid.object_from_marker)],
                    }
                )
    if not merged:
        raise TaskError(f"no object of {', '.join(names)} carries a fiducial")
    return {obj: sorted(markers, key=lambda m: m["id"]) for obj, markers in sorted(merged.items())}


def marker_map_json(task_name: str | None = None) -> str:
    """The document as the JSON text written to disk (stable: sorted, indented)."""
    return json.dumps(marker_map_document(task_name), indent=1) + "\n"
