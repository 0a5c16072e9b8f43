"""The tasks' object shapes as the viewer gets them: written by the sim side, read by the viewer."""

from __future__ import annotations

import json

import numpy as np
import pytest

from robot.transforms import xyz_quat_to_matrix
from services.viewer.scene import ObjectShapes
from sim.errors import TaskError
from sim.object_shapes import DEPLOYED_OBJECT_SHAPES, object_shapes_document, object_shapes_json
from sim.tasks import make_task
from tools.launcher import REPO_ROOT


def test_a_task_document_has_every_object_with_its_boxes():
    task = make_task("pick-place")
    objects = {o.name: o for o in task.objects(task.configuration("seed-0"))}
    doc = object_shapes_document("pick-place")["pick-place"]
    assert sorted(doc) == sorted(objects)
    for name, shape in doc.items():
        boxes = objects[name].boxes
        assert len(shape["boxes"]) == len(boxes)
        for got, box in zip(shape["boxes"], boxes, strict=True):
            np.testing.assert_allclose(got["half_extents_m"], box.half_extents_m, atol=1e-9)
            np.testing.assert_allclose(xyz_quat_to_matrix(got["object_from_box"]), box.object_from_box, atol=1e-8)
    # the table never moves and is not reported: its pose is in the document; the blocks' are not
    assert doc["table"]["torso_from_object"] is not None
    np.testing.assert_allclose(xyz_quat_to_matrix(doc["table"]["torso_from_object"]), objects["table"].torso_from_object, atol=1e-8)
    assert doc["red_block"]["torso_from_object"] is None and doc["green_block"]["torso_from_object"] is None


def test_the_viewer_reads_the_written_document():
    shapes = ObjectShapes(json.loads(object_shapes_json(None)))
    assert shapes.shape("red_block", "pick-place").boxes[0].half_extents_m == pytest.approx((0.0225, 0.0225, 0.0225))
    assert [s.name for s in shapes.fixed_objects("pick-place")] == ["table"]
    assert shapes.shape("table", "peg-in-hole") is not shapes.shape("table", "pick-place"), "each task its own table"


def test_the_deployed_document_is_what_the_tasks_say():
    """deploy/object-shapes.json (what lfd up and docker compose give the viewer) is regenerated
    with `lfd markers --shapes --out deploy/object-shapes.json` whenever a task's objects change."""
    assert (REPO_ROOT / DEPLOYED_OBJECT_SHAPES).read_text() == object_shapes_json(None)


def test_unknown_task_is_refused():
    with pytest.raises(TaskError):
        object_shapes_document("nope")
