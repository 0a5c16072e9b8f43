import itertools

from schemas import messages as m
from schemas.geometry import Pose
from services.segmenter.assembly import DemoAssembler


def _state(t_ns, x):
    arm = m.ArmState(torso_from_tool=Pose.from_list([x, 0, 0, 0, 0, 0, 1]), gripper_opening_m=0.01)
    return m.RobotState(stamp_ns=t_ns, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=arm, right=arm)


def _objects(t_ns, x):
    return m.ObjectPoses(stamp_ns=t_ns, objects=[m.ObjectPose(name="red", torso_from_object=Pose.from_list([x, 0, 0, 0, 0, 0, 1]), visible=True)])


def _feed(assembler, stream):
    out = []
    for msg in stream:
        if isinstance(msg, m.RobotState):
            out += assembler.on_state(msg)
        elif isinstance(msg, m.ObjectPoses):
            out += assembler.on_objects(msg)
        else:
            out += assembler.on_event(msg)
    return out


def _streams():
    """(states, perception, events) of one demonstration, each in its own publisher's order."""
    states = [_state(5_000_000 + i * 10_000_000, i * 0.001) for i in range(0, 130)]
    perception = [_objects(5_000_000 + i * 200_000_000, 0.5 + i * 0.01) for i in range(0, 7)]
    events = [
        m.TeleopEvent(stamp_ns=5_000_000, kind="demo_start", arm="left", task="pick-place"),
        m.TeleopEvent(stamp_ns=605_000_000, kind="arm_switch", arm="right"),
        m.TeleopEvent(stamp_ns=1_205_000_000, kind="demo_end"),
    ]
    return states, perception, events


def _interleave(states, perception, events, *, perception_lag, event_lag):
    """One arrival order: each stream keeps its order; perception and events arrive late."""
    timed = [(s.stamp_ns, 0, s) for s in states]
    timed += [(p.stamp_ns + perception_lag, 1, p) for p in perception]
    timed += [(e.stamp_ns + event_lag, 2, e) for e in events]
    return [msg for _, _, msg in sorted(timed, key=lambda x: (x[0], x[1]))]


def test_samples_at_10hz_with_arm_switches_and_objects():
    states, perception, events = _streams()
    done = _feed(DemoAssembler(), _interleave(states, perception, events, perception_lag=0, event_lag=0))
    assert len(done) == 1
    demo = done[0]
    assert demo.demo_id == "demo-001" and demo.task == "pick-place"
    assert demo.times_ns == [5_000_000 + k * 100_000_000 for k in range(13)]
    assert len(demo.left) == len(demo.active_arm) == len(demo.object_poses["red"]) == 13
    assert demo.active_arm[:6] == ["left"] * 6 and demo.active_arm[6:] == ["right"] * 7
    assert demo.object_poses["red"][0][0] == 0.5 and demo.object_poses["red"][-1][0] == 0.56
    assert len(demo.left[0]) == 8


def test_the_same_demonstration_whatever_the_interleaving():
    states, perception, events = _streams()
    results = []
    for perception_lag, event_lag in itertools.product([0, 35_000_000, 700_000_000], [0, 15_000_000, 45_000_000]):
        stream = _interleave(states, perception, events, perception_lag=perception_lag, event_lag=event_lag)
        done = _feed(DemoAssembler(), stream)
        assert len(done) == 1, (perception_lag, event_lag)
        results.append(done[0].model_dump())
    assert all(r == results[0] for r in results)


def test_waits_for_perception_then_gives_up():
    a = DemoAssembler(perception_wait_ns=1_000_000_000)
    a.on_objects(_objects(0, 0.5))
    a.on_event(m.TeleopEvent(stamp_ns=0, kind="demo_start"))
    for i in range(10):
        assert a.on_state(_state(i * 100_000_000, 0)) == []
    assert a.on_event(m.TeleopEvent(stamp_ns=900_000_000, kind="demo_end")) == []
    assert a.pending
    out = []
    for i in range(10, 21):
        out += a.on_state(_state(i * 100_000_000, 0))
    assert len(out) == 1 and not a.pending
    assert len(out[0].times_ns) == 10


def test_too_short_or_unfinished_demos_are_discarded():
    a = DemoAssembler()
    a.on_event(m.TeleopEvent(stamp_ns=0, kind="demo_start"))
    a.on_state(_state(0, 0))
    assert a.on_event(m.TeleopEvent(stamp_ns=1, kind="demo_end")) == []
    assert a.rejected and "only 1 samples" in a.rejected[0]
    assert a.on_event(m.TeleopEvent(stamp_ns=2, kind="demo_end")) == []  # nothing open


def test_correction_flag_is_carried():
    a = DemoAssembler()
    a.on_event(m.TeleopEvent(stamp_ns=0, kind="demo_start", is_correction=True))
    for i in range(5):
        a.on_state(_state(i * 100_000_000, 0))
    (demo,) = a.on_event(m.TeleopEvent(stamp_ns=500_000_000, kind="demo_end"))
    assert demo.is_correction


def test_flush_finishes_what_waits_for_perception():
    a = DemoAssembler()
    a.on_objects(_objects(0, 0.5))
    a.on_event(m.TeleopEvent(stamp_ns=0, kind="demo_start"))
    for i in range(5):
        a.on_state(_state(i * 100_000_000, 0))
    assert a.on_event(m.TeleopEvent(stamp_ns=400_000_000, kind="demo_end")) == []
    (demo,) = a.flush()
    assert demo.object_poses["red"] == [[0.5, 0, 0, 0, 0, 0, 1]] * 5
    assert not a.pending


def _request(t_ns, arm):
    return m.SkillRequest(
        stamp_ns=t_ns, request_id=f"r{t_ns}", arm=arm, skill=f"{arm}/0",
        exemplar=m.ExemplarRef(demo_id="d", arm=arm, segment_index=0), times_s=[0.0], trajectory=[[0.0] * 8],
    )


def _running(t_ns, node):
    return m.PlannerStatus(stamp_ns=t_ns, state="running", node_id=node)


def _feed_all(assembler, stream):
    out = []
    for msg in stream:
        if isinstance(msg, m.SkillRequest):
            out += assembler.on_skill_request(msg)
        elif isinstance(msg, m.PlannerStatus):
            out += assembler.on_planner_status(msg)
        else:
            out += _feed(assembler, [msg])
    return out


def _replay_then_correction():
    """A replay from 0.005 s (left skill, then a right skill at 0.405 s), stopped at 0.805 s while
    node right-2 runs; the person demonstrates the rest and ends at 1.205 s."""
    states = [_state(5_000_000 + i * 10_000_000, i * 0.001) for i in range(0, 130)]
    others = [
        m.TeleopEvent(stamp_ns=5_000_000, kind="replay_task", task="assembly"),
        _running(6_000_000, "left-1"),
        _request(6_000_000, "left"),
        _running(405_000_000, "right-2"),
        _request(405_000_000, "right"),
        m.TeleopEvent(stamp_ns=805_000_000, kind="stop", is_correction=True),
        m.PlannerStatus(stamp_ns=806_000_000, state="stopped", node_id="right-2"),
        m.TeleopEvent(stamp_ns=815_000_000, kind="demo_start", arm="left", is_correction=True, demo_id="fix-1", task="assembly"),
        m.TeleopEvent(stamp_ns=1_205_000_000, kind="demo_end"),
    ]
    return states, others


def test_a_correction_holds_the_replay_before_the_stop_and_the_persons_rest():
    states, others = _replay_then_correction()
    timed = sorted([(s.stamp_ns, 0, s) for s in states] + [(o.stamp_ns, 1, o) for o in others], key=lambda x: (x[0], x[1]))
    done = _feed_all(DemoAssembler(), [msg for *_k, msg in timed])
    assert len(done) == 1
    demo = done[0]
    assert demo.is_correction and demo.demo_id == "fix-1" and demo.task == "assembly"
    assert demo.times_ns[0] == 5_000_000, "the replay before the stop is part of the correction"
    assert demo.times_ns[-1] == 1_205_000_000
    assert demo.correction_start_ns == 805_000_000 and demo.correction_node == "right-2"
    # the robot's skills set the arm during the replay, the person's demo_start after the stop
    assert demo.active_arm[:4] == ["left"] * 4 and demo.active_arm[4:9] == ["right"] * 5 and demo.active_arm[9:] == ["left"] * 4


def test_the_correction_is_the_same_whatever_the_interleaving():
    states, others = _replay_then_correction()
    results = []
    for lag in (0, 30_000_000, 250_000_000):
        timed = sorted([(s.stamp_ns, 0, s) for s in states] + [(o.stamp_ns + lag, 1, o) for o in others], key=lambda x: (x[0], x[1]))
        done = _feed_all(DemoAssembler(), [msg for *_k, msg in timed])
        assert len(done) == 1, lag
        results.append(done[0].model_dump())
    assert all(r == results[0] for r in results)


def test_a_replay_nobody_corrects_is_not_a_demonstration():
    a = DemoAssembler()
    out = _feed_all(a, [m.TeleopEvent(stamp_ns=0, kind="replay_task"), *[_state(i * 10_000_000, 0) for i in range(50)],
                        m.PlannerStatus(stamp_ns=500_000_000, state="done")])
    out += _feed_all(a, [m.TeleopEvent(stamp_ns=600_000_000, kind="demo_start"), *[_state(600_000_000 + i * 10_000_000, 0) for i in range(50)],
                         m.TeleopEvent(stamp_ns=1_090_000_000, kind="demo_end")])
    assert [d.times_ns[0] for d in out] == [600_000_000] and not out[0].is_correction and not a.rejected


def test_a_person_who_stops_their_own_demonstration_keeps_what_preceded():
    """The teacher's far-leg script: a standard reach, then stop + correction inside one demonstration."""
    a = DemoAssembler()
    stream = [m.TeleopEvent(stamp_ns=0, kind="demo_start", arm="left", demo_id="far-1")]
    stream += [_state(i * 10_000_000, i * 0.001) for i in range(120)]
    stream.insert(60, m.TeleopEvent(stamp_ns=590_000_000, kind="stop", is_correction=True))
    stream.insert(61, m.TeleopEvent(stamp_ns=590_000_000, kind="demo_start", is_correction=True, demo_id="far-1"))
    stream.append(m.TeleopEvent(stamp_ns=1_190_000_000, kind="demo_end"))
    done = _feed_all(a, stream)
    assert len(done) == 1 and not a.rejected
    demo = done[0]
    assert demo.is_correction and demo.times_ns[0] == 0 and len(demo.times_ns) == 12
    assert demo.correction_start_ns == 590_000_000 and demo.correction_node is None
