import numpy as np
import pytest

from schemas.messages import EndEffectorTarget, TeleopEvent
from sim.errors import TeacherError
from sim.tasks import make_task
from sim.teachers import make_teacher, teacher_names
from sim.teachers.runner import run_teacher


@pytest.fixture(scope="module")
def demo_run(shared_physics_world, kinematics):
    physics_world = shared_physics_world  # reset here; the fixture keeps only the run's outcome
    config = physics_world.reset("pick-place", config="demo-2")
    teacher = make_teacher("pick-place", config, seed=11)
    return run_teacher(physics_world, teacher, kinematics)


def test_teacher_solves_pick_place(demo_run):
    assert demo_run.success
    assert not demo_run.timed_out
    assert demo_run.ik_failures == 0


def test_teacher_publishes_only_what_a_person_would(demo_run):
    assert all(isinstance(m, (EndEffectorTarget, TeleopEvent)) for m in demo_run.messages)
    events = demo_run.events
    assert events[0].kind == "demo_start" and events[-1].kind == "demo_end"
    assert demo_run.messages[0] is events[0] and demo_run.messages[-1] is events[-1]
    assert {e.task for e in events} == {"pick-place"}
    stamps = [m.stamp_ns for m in demo_run.messages]
    assert stamps == sorted(stamps)


def test_teacher_never_idles(demo_run):
    """Between demo start and end, the commanded pose or gripper changes within every 0.3 s."""
    targets = [m for m in demo_run.messages if isinstance(m, EndEffectorTarget)]
    values = np.array([m.torso_from_tool.as_list() + [m.gripper_opening_m] for m in targets])
    stamps = np.array([m.stamp_ns for m in targets]) * 1e-9
    moving = np.any(np.abs(np.diff(values, axis=0)) > 1e-6, axis=1)
    still_since = stamps[0]
    longest = 0.0
    for t, m in zip(stamps[1:], moving):
        if m:
            still_since = t
        longest = max(longest, t - still_since)
    assert longest < 0.3


def test_speed_varies_between_runs_and_with_the_configuration():
    task = make_task("pick-place")
    c1, c5 = task.configuration("demo-1"), task.configuration("demo-5")
    speeds = {round(make_teacher("pick-place", c1, seed=s).speed, 6) for s in range(5)}
    assert len(speeds) == 5
    assert make_teacher("pick-place", c5, seed=0).speed > 1.4 * make_teacher("pick-place", c1, seed=0).speed
    assert make_teacher("pick-place", c1, seed=3).speed == make_teacher("pick-place", c1, seed=3).speed


def test_teacher_registry_errors():
    assert "pick-place" in teacher_names()
    config = make_task("pick-place").configuration("demo-1")
    with pytest.raises(TeacherError):
        make_teacher("juggling", config)
    with pytest.raises(TeacherError):
        make_teacher("pick-place", config, speed=0.0)


def test_peg_teacher_misses_then_inserts(physics_world, kinematics):
    from dataclasses import replace

    base = physics_world.reset("peg-in-hole", config="demo-2")
    config = replace(base, params={"missed_insertions": 3})
    teacher = make_teacher("peg-in-hole", config, seed=4)
    assert teacher.missed_insertions == 3
    checked = []

    def after_miss(world):
        if teacher.current_label.startswith("back off") and not checked[-1:] == [teacher.current_label]:
            checked.append(teacher.current_label)
            assert not world.success()

    run = run_teacher(physics_world, teacher, kinematics, on_tick=after_miss)
    assert checked == ["back off 1 and re-aim", "back off 2 and re-aim", "back off 3 and re-aim"]
    assert run.success
    labels = [s.label for s in teacher.segments]
    assert sum(label.startswith("insert ") for label in labels) == 3
    assert [label for label in labels if label.startswith("feel")] == ["feel 1 (out)", "feel 2 (out)", "feel 3 (out)", "feel (in)"]
    # every descent starts from a hold at the hover above its aim (the line-up)
    assert [labels[k - 1] for k, label in enumerate(labels) if label.startswith("insert")] == [
        "line up 1 (off)", "line up 2 (off)", "line up 3 (off)", "line up"
    ]


def test_peg_teacher_misses_vary_with_the_seed():
    config = make_task("peg-in-hole").configuration("demo-1")
    counts = {make_teacher("peg-in-hole", config, seed=s).missed_insertions for s in range(40)}
    assert counts == {0, 1, 2, 3}


def test_whiteboard_teacher_draws_an_x_in_the_robot_box(physics_world, kinematics):
    from sim.tasks.whiteboard import BOX_HALF_M, LABELS

    config = physics_world.reset("whiteboard", config="demo-3")
    run = run_teacher(physics_world, make_teacher("whiteboard", config, seed=2), kinematics)
    assert run.success
    ink = np.asarray(physics_world.task_state["ink"])
    assert ink.shape[0] > 50  # recorded from pen-tip contacts with the board
    task = physics_world.task
    for label in LABELS:
        inside = np.all(np.abs(ink - task.box_centre_on_board(config, label)) <= BOX_HALF_M, axis=1)
        assert inside.any() == (label == "robot")
    pen = physics_world.object_pose("pen")
    assert pen[2, 2] > 0.95  # put back upright in its holder


def test_whiteboard_pen_draws_while_its_spring_loaded_tip_is_pushed_in_over_the_board():
    """Ink is laid from the moment the tip's end reaches the surface until the pen's body is
    pressed into it, and only over the board (pure geometry of sim.tasks.whiteboard.tip_on_board)."""
    from sim.tasks.whiteboard import BOARD_HALF_M, INK_CONTACT_M, PEN_HALF_M, TIP_TRAVEL_M, tip_on_board

    task = make_task("whiteboard")
    board = task.configuration("demo-2").pose("board")  # turned 0.2 rad on the table
    surface_z = BOARD_HALF_M[2]

    def pen_at(x: float, y: float, tip_end_above_surface_m: float) -> np.ndarray:
        on_board = np.eye(4)
        on_board[:3, 3] = (x, y, surface_z + tip_end_above_surface_m + TIP_TRAVEL_M + PEN_HALF_M[2])
        return board @ on_board

    assert tip_on_board(pen_at(0.01, -0.02, 0.0005), board) is None  # hovering half a millimetre above
    for pushed_in in (0.0001, 0.001, TIP_TRAVEL_M, TIP_TRAVEL_M + INK_CONTACT_M - 0.0001):
        drawn = tip_on_board(pen_at(0.01, -0.02, -pushed_in), board)
        assert drawn is not None and np.allclose(drawn, (0.01, -0.02))
    assert tip_on_board(pen_at(0.01, -0.02, -(TIP_TRAVEL_M + INK_CONTACT_M + 0.001)), board) is None  # through the board
    assert tip_on_board(pen_at(BOARD_HALF_M[0] + 0.002, 0.0, -0.002), board) is None  # beside the board
    standing_in_holder = task.configuration("demo-2").pose("pen")
    assert tip_on_board(standing_in_holder, board) is None


def test_whiteboard_predicate_rejects_strokes_elsewhere(physics_world):
    from sim.tasks.whiteboard import BOX_HALF_M

    config = physics_world.reset("whiteboard", config="demo-1")
    task = physics_world.task
    centre = task.box_centre_on_board(config, "robot")
    t = np.linspace(-0.8, 0.8, 40) * BOX_HALF_M
    x_strokes = [tuple(centre + [s, s]) for s in t] + [tuple(centre + [s, -s]) for s in t]
    physics_world.task_state["ink"].extend(x_strokes)
    assert physics_world.success()
    physics_world.task_state["ink"].append(tuple(task.box_centre_on_board(config, "human")))
    assert not physics_world.success()
    physics_world.task_state["ink"].clear()
    physics_world.task_state["ink"].extend(x_strokes[:40])  # one diagonal only
    assert not physics_world.success()


def test_whiteboard_checkbox_markers_follow_their_labels():
    """Each checkbox is a print of its own with its marker beside it: the marker of the "robot"
    box is the same id in every configuration and sits beside wherever that box is printed."""
    from sim.tasks import make_task
    from sim.tasks.whiteboard import CHECKBOX_MARKER_IDS, MARKER_Y_M, checkbox_name

    task = make_task("whiteboard")
    for name in ("demo-1", "demo-2", "demo-3", "seed-4"):
        config = task.configuration(name)
        specs = {s.name: s for s in task.objects(config)}
        assert not specs["board"].fiducials
        for label, marker_id in CHECKBOX_MARKER_IDS.items():
            spec = specs[checkbox_name(label)]
            assert spec.is_static and [f.marker_id for f in spec.fiducials] == [marker_id]
            centre = config.pose("board") @ np.array([*task.box_centre_on_board(config, label), 0.005, 1.0])
            np.testing.assert_allclose(spec.torso_from_object[:3, 3], centre[:3], atol=1e-12)
            marker = spec.torso_from_object @ spec.fiducials[0].object_from_marker
            np.testing.assert_allclose(np.linalg.inv(config.pose("board")) @ marker[:, 3] - [0, 0, 0, 0],
                                       [*(task.box_centre_on_board(config, label) + [0, MARKER_Y_M]), 0.005, 1.0], atol=1e-9)
    orders = {task.configuration(n).params["order"] for n in ("demo-1", "demo-2", "demo-3")}
    assert len(orders) == 3, "the demonstrations put the robot box in different rows"


def test_whiteboard_short_demonstration_sets_tell_the_robot_box_from_the_others():
    """Frame detection sees the X's end point in every checkbox's frame: from the first 3 and
    the first 4 of the paper's demonstrations it must cluster in the robot box's frame alone.
    In demo-1 and demo-2 the "nobody" box is printed one row after the "robot" box in both, so
    those two alone (the set's first four before it was interleaved) cannot tell them apart."""
    from services.segmenter.config import FrameConfig
    from services.segmenter.frames import assign_frames, points_in_frames
    from sim.tasks import make_task
    from sim.tasks.whiteboard import LABELS, checkbox_name

    task = make_task("whiteboard")
    names = [checkbox_name(label) for label in sorted(LABELS)]  # the segmenter's frame order

    def x_frames(configs):
        ends = []
        for name in configs:
            config = task.configuration(name)
            boxes = np.stack([task.checkbox_pose(config, label) for label in sorted(LABELS)])
            end = task.checkbox_pose(config, "robot")[:3, 3] + [0.0, 0.0, 0.02]  # lifted off the X's last stroke
            ends.append(points_in_frames(end, boxes))
        return set(assign_frames(np.zeros(len(configs), int), np.stack(ends), names, FrameConfig()).frames)

    paper = task.configuration_sets()["paper-demos"]
    for n in (3, 4, 6):
        assert x_frames(paper[:n]) == {"checkbox_robot"}, paper[:n]
    assert x_frames(["demo-1", "demo-1", "demo-2", "demo-2"]) == {"checkbox_nobody"}, "the ambiguity the order avoids"


def test_whiteboard_overhead_demonstration_lifts_the_pen_above_the_head(physics_world, kinematics):
    """The paper's seventh demonstration: pick the pen up and lift it above the head (no ink)."""
    from sim.tasks.whiteboard import OVERHEAD_MIN_Z_M

    config = physics_world.reset("whiteboard", config="overhead-1")
    teacher = make_teacher("whiteboard", config, seed=6)
    run = run_teacher(physics_world, teacher, kinematics)
    assert run.success and run.ik_failures == 0
    assert physics_world.object_pose("pen")[2, 3] >= OVERHEAD_MIN_Z_M
    assert not physics_world.task_state["ink"]
    assert [s.skill for s in teacher.segments][-1] == "lift overhead"
    # the drawing configurations' predicate is not satisfied by lifting the pen
    drawing = physics_world.task.configuration("demo-1")
    assert not physics_world.task.success(physics_world, drawing)


def test_peg_teacher_styles_the_holds_that_cut_a_retry_and_the_papers_flowing_one():
    """The default teacher holds still above every aim point before descending and at the bottom
    of every attempt; the fluid one (the paper's person) has no holds and re-aims 1 cm above the
    table top. Both aim the misses 1.2-2 cm off the hole and the last attempt at it."""
    from dataclasses import dataclass, replace

    from sim.teachers.peg_in_hole import FLUID_LIFT_M, HOVER_CLEARANCE_M

    @dataclass
    class Robot:
        torso_from_tool: dict
        gripper_opening_m: dict

    base = make_task("peg-in-hole").configuration("demo-1")
    robot = Robot({"left": np.eye(4), "right": np.eye(4)}, {"left": 0.08, "right": 0.08})
    hole = base.pose("hole")
    plans = {}
    for style in ("feel", "fluid"):
        config = replace(base, params={"missed_insertions": 2, "retry_style": style})
        plans[style] = make_teacher("peg-in-hole", config, seed=1).plan(robot)
    feel, fluid = ([s.label for s in plans[k]] for k in ("feel", "fluid"))
    assert [label for label in feel if label.startswith(("line up", "feel"))] == [
        "line up 1 (off)", "feel 1 (out)", "line up 2 (off)", "feel 2 (out)", "line up", "feel (in)"
    ]
    assert not [label for label in fluid if label.startswith(("line up", "feel"))]
    assert [label for label in fluid if "insert" in label or "re-aim" in label] == [
        "insert 1 (misses)", "re-aim 1", "insert 2 (misses)", "re-aim 2", "insert"
    ]
    fluid_steps = {s.label: s for s in plans["fluid"]}
    feel_steps = {s.label: s for s in plans["feel"]}
    for k in (1, 2):  # the same aim points in both styles: the misses' offsets come from the same draws
        np.testing.assert_allclose(fluid_steps[f"insert {k} (misses)"].target[:2, 3], feel_steps[f"insert {k} (misses)"].target[:2, 3])
        off = np.hypot(*(feel_steps[f"insert {k} (misses)"].target[:2, 3] - hole[:2, 3]))
        assert 0.012 - 1e-9 <= off <= 0.02 + 1e-9
    lift_above_hover = feel_steps["back off 1 and re-aim"].target[2, 3] - fluid_steps["re-aim 1"].target[2, 3]
    assert lift_above_hover == pytest.approx(HOVER_CLEARANCE_M - FLUID_LIFT_M)
    np.testing.assert_allclose(fluid_steps["insert"].target[:2, 3], hole[:2, 3], atol=1e-12)
    with pytest.raises(TeacherError, match="retry_style"):
        make_teacher("peg-in-hole", replace(base, params={"retry_style": "wiggle"}))
