"""The generic name registry and the marked-box object helper."""

from __future__ import annotations

import numpy as np
import pytest

from sim.errors import SimError, TaskError, TeacherError
from sim.fiducials import face_marker
from sim.objects import marked_box
from sim.registry import DuplicateNameError, Registry, RegistryError, UnknownNameError
from sim.tasks import make_task
from sim.teachers import make_teacher


class _UnknownThing(TaskError, UnknownNameError):
    pass


def test_registry_registers_gets_and_lists_sorted_names():
    registry: Registry[int] = Registry("thing")
    assert registry.register("b", 2) == 2
    registry.register("a", 1)
    registry.register("a", 1)  # the same value again: a no-op
    assert registry.get("a") == 1 and registry.get("b") == 2
    assert registry.names() == ("a", "b")
    assert "a" in registry and "c" not in registry and len(registry) == 2


def test_registry_errors_name_the_kind_and_the_known_names():
    registry: Registry[str] = Registry("thing")
    registry.register("x", "first")
    with pytest.raises(UnknownNameError, match=r"unknown thing 'y' \(known: x\)") as unknown:
        registry.get("y")
    assert isinstance(unknown.value, (RegistryError, SimError, LookupError))
    with pytest.raises(DuplicateNameError, match="thing 'x' registered twice"):
        registry.register("x", "second")
    assert registry.get("x") == "first"


def test_registry_raises_the_owner_error_family():
    registry: Registry[int] = Registry("thing", unknown_error=_UnknownThing)
    with pytest.raises(TaskError):
        registry.get("nothing")


def test_task_and_teacher_registries_raise_their_families():
    with pytest.raises(TaskError, match="unknown task 'juggling'") as task_error:
        make_task("juggling")
    assert isinstance(task_error.value, UnknownNameError)
    config = make_task("pick-place").configuration("demo-1")
    with pytest.raises(TeacherError, match="juggling") as teacher_error:
        make_teacher("juggling", config)
    assert isinstance(teacher_error.value, UnknownNameError)


def test_marked_box_places_one_marker_per_face():
    half = (0.02, 0.03, 0.05)
    pose = np.eye(4)
    pose[:3, 3] = (0.5, 0.1, -0.2)
    spec = marked_box(
        name="peg", half_extents_m=half, color_rgba=(0.1, 0.2, 0.3, 1.0), torso_from_object=pose, mass_kg=0.2,
        marker_ids=(3, 4), marker_size_m=0.03, marker_offsets_m=((0.0, 0.0), (0.0, 0.01)),
    )
    assert spec.mass_kg == 0.2 and not spec.is_static
    assert len(spec.boxes) == 1 and spec.boxes[0].half_extents_m == half
    assert np.array_equal(spec.torso_from_object, pose)
    top, front = spec.fiducials
    expected_front = face_marker(marker_id=4, size_m=0.03, face="-x", half_extents_m=half, offset_m=(0.0, 0.01))
    assert top.marker_id == 3 and np.allclose(top.object_from_marker[:3, 3], (0.0, 0.0, 0.05))
    assert front.marker_id == 4 and np.array_equal(front.object_from_marker, expected_front.object_from_marker)
    assert np.allclose(front.object_from_marker[:3, 3], (-0.02, 0.0, 0.01))


def test_marked_box_rejects_mismatched_marker_lists():
    with pytest.raises(TaskError, match="one of each per marker"):
        marked_box(
            name="block", half_extents_m=(0.02,) * 3, color_rgba=(1.0, 0.0, 0.0, 1.0), torso_from_object=np.eye(4),
            mass_kg=0.1, marker_ids=(1, 2, 3), marker_size_m=0.03,
        )
