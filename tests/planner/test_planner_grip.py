"""Aiming the held object (services/planner/grip.py, docs/algorithms.md section 8.12): the
demonstration's grip from perception's fresh samples, the tracker's current grip, and the
goal the executor then reaches (its own goal shift, services/executor/dmp/frames.py)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.transforms import invert_transform, make_transform, matrix_to_xyz_quat, xyz_quat_to_matrix
from schemas import messages as m
from schemas import topics as T
from schemas.conversions import matrix_from_pose, pose_from_matrix
from services.executor.dmp.frames import shift_goal_pose
from services.planner.config import ReplayConfig
from services.planner.grip import GripTracker, HeldAimConfig, aim_request, approach_split, demo_grip
from services.planner.replay import PlannerCore

CFG = HeldAimConfig(enabled=True)
DOWN = Rotation.from_euler("y", 90, degrees=True).as_matrix()  #: the tool's x axis pointing down
#: the demonstration's grip: the leg 3 mm behind the tool point, turned half a turn about the tool's x axis
DEMO_GRIP = make_transform(Rotation.from_euler("x", 180, degrees=True).as_matrix(), np.array([-0.003, 0.0, 0.0]))
TOP = make_transform(np.eye(3), np.array([0.6, -0.1, -0.2]))  #: the frame object (a table top)


def _row(pose: np.ndarray, gripper: float) -> list[float]:
    return [*matrix_to_xyz_quat(pose), gripper]


def carry_demo(*, grip=DEMO_GRIP, lag_m: float = 0.01) -> m.Demonstration:
    """The left tool holds 'leg' (``grip``) still for 3 samples, lifts it 20 cm in 6, carries
    it 20 cm sideways in 6 and stands 3 more; the gripper closed at 4.9 cm throughout. Perception
    sees the leg every other sample; while the tool moves its pose lags by ``lag_m`` (an image
    a frame older than the tool's sample), and in between the last pose is held. 'top' lies
    still, seen every sample."""
    start = make_transform(DOWN, np.array([0.55, 0.25, -0.2]))
    path = [start] * 3
    path += [make_transform(DOWN, start[:3, 3] + [0, 0, 0.2 * k / 6]) for k in range(1, 7)]
    path += [make_transform(DOWN, path[-1][:3, 3] + [0, -0.2 * k / 6, 0]) for k in range(1, 7)]
    path += [path[-1]] * 3
    legs, last = [], None
    for k, tool in enumerate(path):
        if k % 2 == 0:
            moving = 0 < k < len(path) - 1 and not np.allclose(path[k - 1][:3, 3], path[k + 1][:3, 3])
            leg = tool @ grip
            if moving:
                leg = leg.copy()
                leg[2, 3] -= lag_m
            last = list(matrix_to_xyz_quat(leg))
        legs.append(last)
    n = len(path)
    return m.Demonstration(
        stamp_ns=0, demo_id="d1", start_ns=0, end_ns=(n - 1) * 100_000_000, times_ns=[k * 100_000_000 for k in range(n)],
        left=[_row(p, 0.049) for p in path], right=[_row(make_transform(DOWN, np.array([0.5, -0.3, 0.0])), 0.08)] * n,
        active_arm=["left"] * n, object_poses={"leg": legs, "top": [list(matrix_to_xyz_quat(TOP))] * n},
    )  # fmt: skip


def test_the_demonstrations_grip_comes_from_the_samples_where_the_tool_stood_still():
    demo = carry_demo()
    grip = demo_grip(demo, "left", 3, 18, exclude=("top",), config=CFG)
    assert grip is not None and grip.name == "leg"
    np.testing.assert_allclose(grip.tool_from_object, DEMO_GRIP, atol=1e-9)  # the lagging samples left out
    # samples 0 (before the lift) and 16 (after it); sample 2 repeats sample 0's pose exactly, as a held pose does
    assert grip.samples == 2


def test_nothing_is_carried_by_a_still_tool_or_past_a_still_object_or_in_the_frame_object():
    demo = carry_demo()
    assert demo_grip(demo, "left", 0, 3, config=CFG) is None, "the tool does not travel"
    assert demo_grip(demo, "left", 3, 18, exclude=("leg", "top"), config=CFG) is None
    # the top lies still while the tool travels past it: seen, not carried
    assert demo_grip(demo, "left", 3, 18, exclude=("leg",), config=CFG) is None
    # the right arm stands still with its gripper open
    assert demo_grip(demo, "right", 3, 18, config=CFG) is None


def test_a_segment_in_which_the_gripper_opens_carries_nothing_to_its_goal():
    demo = carry_demo()
    rows = [list(r) for r in demo.left]
    for k in (16, 17):
        rows[k][7] = 0.08  # the fingers open at the end: the leg is let go before the goal
    demo = demo.model_copy(update={"left": rows})
    assert demo_grip(demo, "left", 3, 18, exclude=("top",), config=CFG) is None
    assert demo_grip(demo, "left", 3, 16, exclude=("top",), config=CFG) is not None


def test_a_grip_that_changes_along_the_carry_is_the_one_at_its_end():
    """The leg slid 2 cm in the fingers during the carry: it landed in the grip it had at the
    end, so that one is the demonstration's; a segment that ends before the slide keeps the
    grip from before it."""
    demo = carry_demo()
    legs = list(demo.object_poses["leg"])
    slid = xyz_quat_to_matrix(legs[16][:7])
    slid[2, 3] += 0.02  # the leg slid 2 cm in the fingers by the end
    legs[16] = list(matrix_to_xyz_quat(slid))
    legs[17] = legs[16]
    demo = demo.model_copy(update={"object_poses": {**demo.object_poses, "leg": legs}})
    grip = demo_grip(demo, "left", 3, 18, exclude=("top",), config=CFG)
    assert grip is not None
    np.testing.assert_allclose(grip.tool_from_object[:3, 3], (np.linalg.inv(xyz_quat_to_matrix(demo.left[16][:7])) @ slid)[:3, 3], atol=1e-9)
    before = demo_grip(demo, "left", 3, 15, exclude=("top",), config=CFG)
    assert before is not None
    np.testing.assert_allclose(before.tool_from_object[:3, 3], DEMO_GRIP[:3, 3], atol=1e-9)


# --------------------------------------------------------------------------- the tracker


def state(stamp_ns: int, left: np.ndarray, opening: float = 0.049) -> m.RobotState:
    arm = lambda p, g: m.ArmState(torso_from_tool=pose_from_matrix(p), gripper_opening_m=g)  # noqa: E731
    right = make_transform(DOWN, np.array([0.5, -0.3, 0.0]))
    return m.RobotState(stamp_ns=stamp_ns, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=arm(left, opening), right=arm(right, 0.08))


def sighting(stamp_ns: int, leg: np.ndarray | None, visible: bool = True) -> m.ObjectPoses:
    objects = [] if leg is None else [m.ObjectPose(name="leg", torso_from_object=pose_from_matrix(leg), visible=visible)]
    return m.ObjectPoses(stamp_ns=stamp_ns, objects=objects)


def tool_at(t: float) -> np.ndarray:
    return make_transform(DOWN, np.array([0.55, 0.25 - 0.1 * t, -0.2 + 0.05 * t]))


NOW_GRIP = make_transform(Rotation.from_euler("xz", [180, 2], degrees=True).as_matrix(), np.array([-0.003, 0.001, 0.004]))


def stream(grip=NOW_GRIP, *, outlier_at: int | None = None):
    """States every 10 ms over 2 s (the gripper closing to 4.9 cm over the first 0.3 s) and
    perception frames every 200 ms: the leg at ``grip`` in the hand (one frame mis-decoded 4 cm off)."""
    states = []
    for k in range(201):
        opening = max(0.049, 0.08 - 0.1 * k * 0.01)
        states.append(state(k * 10_000_000, tool_at(k * 0.01), opening))
    frames = []
    for j in range(11):
        k = 20 * j
        leg = tool_at(k * 0.01) @ grip
        if k * 0.01 < 0.31:  # the fingers still closing: the leg not yet where they leave it
            leg = leg @ make_transform(np.eye(3), np.array([0.0, 0.0, 0.01]))
        if j == outlier_at:
            leg = leg.copy()
            leg[0, 3] += 0.04
        frames.append(sighting(k * 10_000_000 + 3_000_000, leg))  # 3 ms after a state
    return states, frames


def feed(tracker: GripTracker, states, frames, *, frames_first: bool) -> None:
    """Both streams in stamp order, merged with perception's frames ahead of (or behind) the states of the same 10 ms."""
    items = [(s.stamp_ns, 1, s) for s in states] + [(f.stamp_ns - (10_000_000 if frames_first else 0), 0 if frames_first else 2, f) for f in frames]
    for _t, _o, msg in sorted(items, key=lambda x: (x[0], x[1])):
        tracker.on_state(msg) if isinstance(msg, m.RobotState) else tracker.on_objects(msg)


def test_the_current_grip_is_the_median_of_the_sightings_since_the_gripper_settled_and_ignores_the_interleaving():
    states, frames = stream(outlier_at=8)
    a, b = GripTracker(CFG), GripTracker(CFG)
    feed(a, states, frames, frames_first=True)
    feed(b, states, frames, frames_first=False)
    until = 2_000_000_000
    ga, gb = a.grips(until)[("left", "leg")], b.grips(until)[("left", "leg")]
    np.testing.assert_array_equal(ga.tool_from_object, gb.tool_from_object)
    # sightings are 3 ms from their state, the tool moving 11 cm/s: 0.3 mm, within the median's
    np.testing.assert_allclose(ga.tool_from_object[:3, 3], NOW_GRIP[:3, 3], atol=5e-4)
    # the last frame (2.003 s) waits for a state stamped at or after it: none came
    assert ga.stamp_ns == frames[-2].stamp_ns and len(a.pending) == len(b.pending) == 1
    # only sightings up to the moment asked for count, and none from before the gripper settled
    # (0.003 and 0.203 s, the leg 1 cm off: with them the median would be too)
    early = a.grips(frames[2].stamp_ns)[("left", "leg")]
    assert early.stamp_ns == frames[2].stamp_ns
    np.testing.assert_allclose(early.tool_from_object[:3, 3], NOW_GRIP[:3, 3], atol=5e-4)


def test_opening_the_gripper_forgets_the_grip():
    states, frames = stream()
    tracker = GripTracker(CFG)
    feed(tracker, states, frames, frames_first=False)
    tracker.on_state(state(2_010_000_000, tool_at(2.01), 0.08))
    assert ("left", "leg") not in tracker.grips(2_010_000_000)
    assert ("left", "leg") in tracker.grips(2_000_000_000)


# --------------------------------------------------------------------------- the aim


def carry_request(demo: m.Demonstration, *, top_now: np.ndarray) -> tuple[m.SkillRequest, m.Segment]:
    seg = m.Segment(start=3, end=18, label=4, skill="left/4@top", frame="top")
    rows = demo.left[seg.start : seg.end]
    return m.SkillRequest(
        stamp_ns=0, request_id="r1", arm="left", skill=seg.skill, exemplar=m.ExemplarRef(demo_id="d1", arm="left", segment_index=0),
        times_s=[0.1 * k for k in range(len(rows))], trajectory=rows, frame="top", frame_pose_at_demo_start=pose_from_matrix(TOP),
        frame_pose_now=pose_from_matrix(top_now),
    ), seg  # fmt: skip


def executor_goal(request: m.SkillRequest) -> np.ndarray:
    """The goal the executor reaches for the request (its own goal shift)."""
    goal = shift_goal_pose(
        np.asarray(request.trajectory[-1]), torso_from_object_demo=matrix_from_pose(request.frame_pose_at_demo_start),
        torso_from_object_now=matrix_from_pose(request.frame_pose_now),
    )  # fmt: skip
    return xyz_quat_to_matrix(goal[:7])


def test_the_aimed_goal_brings_the_held_object_where_the_demonstration_brought_it():
    demo = carry_demo()
    top_now = TOP @ make_transform(Rotation.from_euler("z", 20, degrees=True).as_matrix(), np.array([0.03, -0.02, 0.0]))
    request, seg = carry_request(demo, top_now=top_now)
    grip = NOW_GRIP
    aimed, aim, why = aim_request(request, demo, seg, {("left", "leg"): _grip(grip)}, stamp_ns=1_000_000_000, config=CFG)
    assert aim is not None and why == "" and aim.name == "leg"
    # where the demonstration left the leg, relative to the top, is where it is left now
    demo_leg_in_top = invert_transform(TOP) @ xyz_quat_to_matrix(demo.left[seg.end - 1][:7]) @ DEMO_GRIP
    now_leg_in_top = invert_transform(top_now) @ executor_goal(aimed) @ grip
    np.testing.assert_allclose(now_leg_in_top, demo_leg_in_top, atol=1e-9)
    # without the aim the tool would have gone there, and the leg 4 mm and 2 degrees off
    plain_leg_in_top = invert_transform(top_now) @ executor_goal(request) @ grip
    assert np.linalg.norm(plain_leg_in_top[:3, 3] - demo_leg_in_top[:3, 3]) > 0.004
    assert aim.offset_m == pytest.approx(np.linalg.norm(executor_goal(aimed)[:3, 3] - executor_goal(request)[:3, 3]))
    assert 1.9 < aim.angle_deg < 2.1 and aim.grip_age_ns == 0


def _grip(grip: np.ndarray, stamp_ns: int = 1_000_000_000):
    from services.planner.grip import Grip

    return Grip(tool_from_object=grip, stamp_ns=stamp_ns)


def test_no_aim_without_a_current_grip_beyond_the_limits_or_outside_an_object_frame():
    demo = carry_demo()
    request, seg = carry_request(demo, top_now=TOP)
    assert aim_request(request, demo, seg, {}, stamp_ns=0, config=CFG)[1:] == (None, "leg not seen in the left hand since its gripper last moved")
    far = DEMO_GRIP.copy()
    far[2, 3] += 0.03  # 3 cm along the leg: another grasp
    same, aim, why = aim_request(request, demo, seg, {("left", "leg"): _grip(far)}, stamp_ns=0, config=CFG)
    assert same is request and aim is None and "beyond the aim's limits" in why
    torso = request.model_copy(update={"frame": "torso", "frame_pose_at_demo_start": None, "frame_pose_now": None})
    assert aim_request(torso, demo, seg, {("left", "leg"): _grip(NOW_GRIP)}, stamp_ns=0, config=CFG)[1:] == (None, "not in an object's frame")


def test_a_carry_is_sent_in_two_parts_split_where_its_final_approach_begins():
    demo = carry_demo()
    request, _seg = carry_request(demo, top_now=TOP)
    first, approach = approach_split(request, config=CFG)
    # samples 3..17: the tool stays within 5 cm of the goal from sample 13 (3.3 cm) on
    assert first.request_id == "r1" and approach.request_id == "r1.approach"
    assert first.trajectory == demo.left[3:14] and approach.trajectory == demo.left[13:18]
    assert approach.times_s[0] == 0.0 and approach.times_s[-1] == pytest.approx(0.4) and first.times_s == request.times_s[:11]
    assert approach_split(request, config=HeldAimConfig(enabled=True, approach_m=0.0)) is None
    assert approach_split(request, config=HeldAimConfig(enabled=True, approach_m=0.5)) is None, "no part of it is farther"
    assert approach_split(request, config=HeldAimConfig(enabled=True, approach_m=0.02)) is None, "an approach of 4 samples is too short"


TOP_SEEN = m.ObjectPose(name="top", torso_from_object=pose_from_matrix(TOP), visible=True)


def carry_planner(demo: m.Demonstration, *, enabled: bool) -> tuple[PlannerCore, list]:
    """A planner that knows ``demo`` segmented into its carry (samples 3-18, framed in the top)
    and has seen :func:`stream`'s 2 s (the top in every frame); the outputs of a sequence replay."""
    seg = m.Segment(start=3, end=18, label=4, skill="left/4@top", frame="top")
    segmentation = m.Segmentation(
        stamp_ns=0, request_id="s1", demos=[m.DemoSegmentation(demo_id="d1", arm="left", labels=[], segments=[seg])], seed=0, chains=1,
        iterations=1, log_probability=0.0, chain_log_probabilities=[], object_poses_at_start={"d1": demo.first_seen_object_poses()},
    )  # fmt: skip
    core = PlannerCore(ReplayConfig(held_aim=HeldAimConfig(enabled=enabled)))
    core.handle(demo)
    core.handle(segmentation)
    states, frames = stream()
    for msg in sorted([*states, *frames], key=lambda x: x.stamp_ns):
        core.handle(msg.model_copy(update={"objects": [*msg.objects, TOP_SEEN]}) if isinstance(msg, m.ObjectPoses) else msg)
    return core, core.handle(m.TeleopEvent(stamp_ns=2_000_000_000, kind="replay_task", method="sequence"))


def test_the_planner_sends_the_aimed_carry_then_its_approach_aimed_again_and_says_so():
    """Algorithm 1 replaying the carry: with the aim on, the carry's first part is aimed with the
    grip perception saw since the gripper settled, and its final approach, once that part is
    done, with the grip seen then (the leg turned 3 degrees more in the fingers meanwhile); off,
    the whole carry goes as one request in perception's frame pose of the top."""
    demo = carry_demo()
    top = TOP_SEEN
    turned = NOW_GRIP @ make_transform(Rotation.from_euler("y", 3, degrees=True).as_matrix(), np.zeros(3))
    sent = {}
    for enabled in (False, True):
        core, out = carry_planner(demo, enabled=enabled)
        (request,) = [msg for topic, msg in out if topic is T.SKILL_REQUEST]
        status = [msg for topic, msg in out if isinstance(msg, m.PlannerStatus)][-1]
        sent[enabled] = [(request, status.detail)]
        # the part is done with the tool at its goal, the leg now turned in the fingers
        tool = executor_goal(request)
        out = []
        for k in range(6):
            t = 2_100_000_000 + k * 100_000_000
            out += core.handle(state(t, tool))
            leg = m.ObjectPose(name="leg", torso_from_object=pose_from_matrix(tool @ turned), visible=True)
            out += core.handle(m.ObjectPoses(stamp_ns=t + 3_000_000, objects=[leg, top]))
        out += core.handle(m.ExecutorStatus(stamp_ns=2_700_000_000, state="done", request_id=request.request_id, arm="left"))
        out += core.handle(state(2_710_000_000, tool))
        out += core.handle(m.ObjectPoses(stamp_ns=2_713_000_000, objects=[m.ObjectPose(name="leg", torso_from_object=pose_from_matrix(tool @ turned), visible=True), top]))
        requests = [msg for topic, msg in out if topic is T.SKILL_REQUEST]
        status = [msg for topic, msg in out if isinstance(msg, m.PlannerStatus)]
        sent[enabled].append((requests, status[-1].detail if status else ""))
    (plain, plain_note), (after_plain, _n) = sent[False]
    (first, note), (after, approach_note) = sent[True]
    assert matrix_from_pose(plain.frame_pose_now) == pytest.approx(TOP) and "aimed" not in plain_note
    assert plain.trajectory == demo.left[3:18] and after_plain == [], "one request; the replay is done after it"
    assert "aimed leg" in note and "its final approach follows as replay1-0.approach" in note
    # the first part brings the leg where the demonstration's was when its approach began
    np.testing.assert_allclose(executor_goal(first) @ NOW_GRIP, xyz_quat_to_matrix(demo.left[13][:7]) @ DEMO_GRIP, atol=6e-4)
    (approach,) = after
    assert approach.request_id == "replay1-0.approach" and "the final approach (replay1-0.approach); aimed leg" in approach_note
    # the approach leaves the turned leg where the demonstration left its leg
    np.testing.assert_allclose(executor_goal(approach) @ turned, executor_goal(plain) @ DEMO_GRIP, atol=6e-4)


def test_an_approach_without_a_new_sighting_is_aimed_with_the_first_parts_grip():
    """The leg goes out of view during the carry and the gripper's reading moves by 4 mm (a
    grip seen before that no longer counts): the approach keeps the first part's aim rather than
    being sent unaimed, which would undo it."""
    demo = carry_demo()
    top = TOP_SEEN
    core, out = carry_planner(demo, enabled=True)
    (first,) = [msg for topic, msg in out if topic is T.SKILL_REQUEST]
    tool = executor_goal(first)
    out = core.handle(state(2_100_000_000, tool, opening=0.045))  # the reading moved: earlier sightings no longer count
    out += core.handle(state(2_710_000_000, tool, opening=0.045))
    out += core.handle(m.ObjectPoses(stamp_ns=2_713_000_000, objects=[top]))  # the leg out of view
    assert ("left", "leg") not in core.grips.grips(2_710_000_000)
    out += core.handle(m.ExecutorStatus(stamp_ns=2_720_000_000, state="done", request_id=first.request_id, arm="left"))
    (approach,) = [msg for topic, msg in out if topic is T.SKILL_REQUEST]
    status = [msg for topic, msg in out if isinstance(msg, m.PlannerStatus)][-1]
    assert "the final approach (replay1-0.approach); aimed leg" in status.detail
    request, _seg = carry_request(demo, top_now=TOP)  # the whole carry, unaimed
    np.testing.assert_allclose(executor_goal(approach) @ NOW_GRIP, executor_goal(request) @ DEMO_GRIP, atol=6e-4)
