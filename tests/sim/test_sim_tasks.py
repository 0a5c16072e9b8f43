import numpy as np
import pytest

from sim.errors import TaskError
from sim.objects import check_unique_marker_ids
from sim.tasks import TABLE_TOP_Z_TORSO_M, make_task, register_task, task_names
from sim.tasks.base import Task


def test_registry_knows_pick_place_and_rejects_unknown_names():
    assert "pick-place" in task_names()
    with pytest.raises(TaskError, match="unknown task"):
        make_task("juggling")
    with pytest.raises(TaskError, match="registered twice"):
        @register_task("pick-place")
        class _Other(Task):  # noqa: F841
            pass


def test_sampler_is_seeded_and_varied():
    task = make_task("pick-place")
    a, b, c = task.sample(5), task.sample(5), task.sample(6)
    assert a.name == "seed-5" and a.seed == 5
    for name in ("red_block", "green_block"):
        assert np.array_equal(a.pose(name), b.pose(name))
    assert not np.allclose(a.pose("red_block"), c.pose("red_block"))
    assert np.array_equal(task.configuration("seed-5").pose("red_block"), a.pose("red_block"))
    for seed in range(30):
        cfg = task.sample(seed)
        red, green = cfg.pose("red_block"), cfg.pose("green_block")
        assert np.linalg.norm(red[:2, 3] - green[:2, 3]) >= 0.15
        assert red[2, 3] == pytest.approx(TABLE_TOP_Z_TORSO_M + 0.0225)


def test_demonstration_set_is_like_figure_4():
    task = make_task("pick-place")
    names = task.configuration_sets()["demo"]
    assert names == ("demo-1", "demo-2", "demo-3", "demo-4", "demo-5")
    demos = [task.configuration(n) for n in names]
    for name in ("red_block", "green_block"):
        assert np.array_equal(demos[0].pose(name), demos[4].pose(name))
    assert demos[4].teacher_speed > demos[0].teacher_speed
    layouts = {tuple(np.round(d.pose("red_block")[:2, 3], 3)) for d in demos}
    assert len(layouts) == 4
    assert len(task.configuration_sets()["novel"]) == 20
    with pytest.raises(TaskError, match="no configuration"):
        task.configuration("demo-9")


def test_objects_have_unique_markers_and_the_table_is_static():
    task = make_task("pick-place")
    specs = task.objects(task.configuration("demo-2"))
    check_unique_marker_ids(specs)
    by_name = {s.name: s for s in specs}
    assert by_name["table"].is_static
    assert len(by_name["red_block"].fiducials) == 2 and len(by_name["green_block"].fiducials) == 2


def test_predicate_is_false_after_a_do_nothing_run(physics_world):
    physics_world.reset("pick-place", config="demo-1")
    physics_world.step(ticks=300)
    assert not physics_world.success()


def test_predicate_reads_the_physics_state(physics_world):
    physics_world.reset("pick-place", config="demo-1")
    green = physics_world.object_pose("green_block")
    stacked = green.copy()
    stacked[2, 3] += 0.035 + 0.0225 + 0.001
    physics_world.set_object_pose("red_block", stacked)
    physics_world.step(ticks=100)
    assert physics_world.in_contact("red_block", "green_block")
    assert physics_world.success()
    beside = green.copy()
    beside[1, 3] += 0.06  # hanging over the edge: falls off, not resting on top
    beside[2, 3] = stacked[2, 3]
    physics_world.set_object_pose("red_block", beside)
    physics_world.step(ticks=100)
    assert not physics_world.success()


@pytest.mark.parametrize("task_name", task_names())
def test_every_task_is_seeded_has_unique_markers_and_fails_when_nothing_is_done(task_name, physics_world):
    task = make_task(task_name)
    a, b = task.sample(11), task.sample(11)
    assert a.object_poses.keys() == b.object_poses.keys()
    assert all(np.array_equal(a.pose(n), b.pose(n)) for n in a.object_poses)
    assert "demo" in task.configuration_sets() and "novel" in task.configuration_sets()
    for name in task.configuration_sets()["demo"]:
        specs = task.objects(task.configuration(name))
        check_unique_marker_ids(specs)
        assert sum(len(s.fiducials) for s in specs) >= 2
    physics_world.reset(task_name, config=task.configuration_sets()["demo"][0])
    physics_world.step(ticks=200)
    assert not physics_world.success()


def test_peg_predicate_needs_the_peg_in_the_hole(physics_world):
    from sim.tasks.peg_in_hole import PEG_HALF_M

    config = physics_world.reset("peg-in-hole", config="demo-1")
    hole = config.pose("hole")
    inside = hole.copy()
    inside[2, 3] += PEG_HALF_M[2] - 0.05 + 0.002  # bottom just above the pocket's floor
    physics_world.set_object_pose("peg", inside)
    physics_world.step(ticks=100)
    assert physics_world.success()
    beside = hole.copy()
    beside[0, 3] += 0.1
    beside[2, 3] += PEG_HALF_M[2] + 0.001  # standing on the table next to the hole
    physics_world.set_object_pose("peg", beside)
    physics_world.step(ticks=100)
    assert not physics_world.success()
