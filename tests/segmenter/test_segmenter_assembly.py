from schemas import messages as m
from schemas.geometry import Pose
from services.segmenter.assembly import DemoAssembler


def _state(t_ns, x):
    arm = m.ArmState(torso_from_tool=Pose.from_list([x, 0, 0, 0, 0, 0, 1]), gripper_opening_m=0.01)
    return m.RobotState(stamp_ns=t_ns, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=arm, right=arm)


def test_samples_at_10hz_with_arm_switches_and_objects():
    a = DemoAssembler()
    a.on_state(_state(0, 0.0))  # before the demo: ignored
    a.on_event(m.TeleopEvent(stamp_ns=5_000_000, kind="demo_start", arm="left", task="pick-place"))
    for tick in range(1, 120):  # 100 Hz states
        t = 5_000_000 + tick * 10_000_000
        if tick == 30:
            a.on_objects(m.ObjectPoses(stamp_ns=t, objects=[m.ObjectPose(name="red", torso_from_object=Pose(), visible=True)]))
        if tick == 60:
            a.on_event(m.TeleopEvent(stamp_ns=t, kind="arm_switch", arm="right"))
        a.on_state(_state(t, tick * 0.001))
    demo = a.on_event(m.TeleopEvent(stamp_ns=1_200_000_000, kind="demo_end"))
    assert demo is not None and demo.demo_id == "demo-001" and demo.task == "pick-place"
    # Samples are the first states at or after each 100 ms grid point from the start (5 ms):
    # the first state came 10 ms after the start, every later one sits on the grid.
    assert demo.times_ns[0] == 15_000_000
    assert all(t == 5_000_000 + k * 100_000_000 for k, t in enumerate(demo.times_ns[1:], start=1))
    assert len(demo.times_ns) == len(demo.left) == len(demo.active_arm) == len(demo.object_poses["red"])
    assert demo.active_arm[0] == "left" and demo.active_arm[-1] == "right"
    assert demo.object_poses["red"][0] is None and demo.object_poses["red"][-1] is not None
    assert len(demo.left[0]) == 8


def test_too_short_or_unfinished_demos_are_discarded():
    a = DemoAssembler()
    a.on_event(m.TeleopEvent(stamp_ns=0, kind="demo_start"))
    a.on_state(_state(0, 0))
    assert a.on_event(m.TeleopEvent(stamp_ns=1, kind="demo_end")) is None
    assert a.rejected and "only 1 samples" in a.rejected[0]
    assert a.on_event(m.TeleopEvent(stamp_ns=2, kind="demo_end")) is None  # nothing open


def test_correction_flag_is_carried():
    a = DemoAssembler()
    a.on_event(m.TeleopEvent(stamp_ns=0, kind="demo_start", is_correction=True))
    for i in range(5):
        a.on_state(_state(i * 100_000_000, 0))
    demo = a.on_event(m.TeleopEvent(stamp_ns=500_000_000, kind="demo_end"))
    assert demo.is_correction
