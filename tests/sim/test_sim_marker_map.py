"""The tasks' marker map as perception gets it: written by the sim side, read by perception."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robot.transforms import xyz_quat_to_matrix
from services.perception.config import PerceptionConfig, parse_marker_map
from sim.errors import TaskError
from sim.marker_map import DEPLOYED_MARKER_MAP, marker_map_document, marker_map_json
from sim.tasks import make_task
from tools.launcher import REPO_ROOT


def test_a_task_map_lists_every_fiducial_of_its_objects():
    task = make_task("pick-place")
    objects = {o.name: o for o in task.objects(task.configuration("seed-0")) if o.fiducials}
    doc = marker_map_document("pick-place")
    assert sorted(doc) == sorted(objects)
    for name, markers in doc.items():
        fiducials = {f.marker_id: f for f in objects[name].fiducials}
        assert [m["id"] for m in markers] == sorted(fiducials)
        for m in markers:
            np.testing.assert_allclose(xyz_quat_to_matrix(m["object_from_marker"]), fiducials[m["id"]].object_from_marker, atol=1e-9)
            assert m["side_m"] == pytest.approx(fiducials[m["id"]].size_m)


def test_perception_reads_the_written_map():
    config = PerceptionConfig(marker_map=parse_marker_map(json.loads(marker_map_json(None))))
    owner = config.marker_owner()
    assert owner[10][0] == "green_block" and len(owner) == sum(len(v) for v in marker_map_document(None).values())


def test_the_deployed_map_is_what_the_tasks_say():
    """deploy/marker-map.json (what lfd up and docker compose give perception) is regenerated
    with `lfd markers --out deploy/marker-map.json` whenever a task's fiducials change."""
    assert (REPO_ROOT / DEPLOYED_MARKER_MAP).read_text() == marker_map_json(None)


def test_unknown_task_is_refused():
    with pytest.raises(TaskError):
        marker_map_document("nope")
