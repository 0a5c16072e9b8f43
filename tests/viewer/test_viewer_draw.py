import rerun as rr

from schemas import messages as m
from schemas.geometry import Pose
from services.viewer.draw import draw


def _state():
    arm = m.ArmState(torso_from_tool=Pose.from_list([0.5, 0.2, 0.1, 0, 0, 0, 1]), gripper_opening_m=0.05)
    return m.RobotState(stamp_ns=1, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=arm, right=arm)


def test_robot_state_draws_both_tools_and_grippers():
    paths = [p for p, _ in draw(_state())]
    assert "world/left_tool" in paths and "world/right_tool" in paths
    assert "plots/gripper/left" in paths


def test_never_seen_objects_are_not_drawn():
    msg = m.ObjectPoses(stamp_ns=1, objects=[m.ObjectPose(name="red"), m.ObjectPose(name="green", torso_from_object=Pose(), visible=True)])
    paths = [p for p, _ in draw(msg)]
    assert "world/objects/green" in paths
    assert not any("red" in p for p in paths)


def test_recording_file_is_written(tmp_path):
    rec = rr.RecordingStream("lfd-test", recording_id="s1")
    path = tmp_path / "x.rrd"
    rec.save(path)
    rec.set_time("sim_time", duration=0.5)
    for entity, archetype in draw(_state()):
        rec.log(entity, archetype)
    rec.flush()
    rec.disconnect()
    assert path.stat().st_size > 0
