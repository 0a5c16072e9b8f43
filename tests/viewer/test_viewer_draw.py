import subprocess
import sys
from pathlib import Path

import numpy as np
import rerun as rr

from schemas import messages as m
from schemas import topics as T
from schemas.geometry import Pose
from services.bus.config import BusConfig
from services.bus.node import Node
from services.viewer.draw import draw
from tests.conftest import interrupt, wait_processed
from tests.rrd import read_rrd

REPO_ROOT = Path(__file__).resolve().parents[2]


def _state(stamp_ns=1):
    left = m.ArmState(torso_from_tool=Pose.from_list([0.5, 0.2, 0.1, 0, 0, 0, 1]), gripper_opening_m=0.05)
    right = m.ArmState(torso_from_tool=Pose.from_list([0.4, -0.3, 0.2, 0, 0, 0, 1]), gripper_opening_m=0.01)
    return m.RobotState(stamp_ns=stamp_ns, joint_names=[], joint_positions_rad=[], joint_velocities_rad_s=[], left=left, right=right)


def test_robot_state_draws_both_tools_and_grippers():
    paths = [p for p, _ in draw(_state())]
    assert "world/left_tool" in paths and "world/right_tool" in paths
    assert "plots/gripper/left" in paths


def test_never_seen_objects_are_not_drawn():
    msg = m.ObjectPoses(stamp_ns=1, objects=[m.ObjectPose(name="red"), m.ObjectPose(name="green", torso_from_object=Pose(), visible=True)])
    paths = [p for p, _ in draw(msg)]
    assert "world/objects/green" in paths
    assert not any("red" in p for p in paths)


def _messages():
    """One message per drawable topic (no camera image: its drawing needs a real encoded frame)."""
    block = Pose.from_list([0.6, 0.05, -0.1, 0, 0, 0, 1])
    segment = m.Segment(start=0, end=12, label=3, skill="left/3@block", frame="block")
    return [
        (T.ROBOT_STATE, _state(stamp_ns=500_000_000)),
        (T.OBJECT_POSES, m.ObjectPoses(stamp_ns=600_000_000, objects=[
            m.ObjectPose(name="block", torso_from_object=block, visible=True, confidence=0.9),
            m.ObjectPose(name="never_seen"),
        ])),
        (T.DMP_PLAN, m.DmpPlan(stamp_ns=700_000_000, request_id="r", arm="left", dt_s=0.1, converged=True,
                               trajectory=[[0.1, 0.2, 0.3, 0, 0, 0, 1, 0.04], [0.2, 0.2, 0.3, 0, 0, 0, 1, 0.04]])),
        (T.TELEOP_EVENT, m.TeleopEvent(stamp_ns=800_000_000, kind="demo_start", arm="left", note="first")),
        (T.SEGMENTATION, m.Segmentation(stamp_ns=900_000_000, request_id="q", seed=0, chains=1, iterations=1, log_probability=0.0,
                                        chain_log_probabilities=[0.0],
                                        demos=[m.DemoSegmentation(demo_id="demo-001", arm="left", labels=[3] * 12, segments=[segment])])),
    ]


def test_viewer_service_records_what_it_draws(router_endpoint, tmp_path):
    """The viewer service on a real router writes an .rrd whose entities are those it draws,
    on the sim-time timeline, with the values it was sent (read back with Rerun's reader)."""
    path = tmp_path / "view.rrd"
    messages = _messages()
    stderr_path = tmp_path / "viewer.stderr"
    with Node("test-viewer", BusConfig(connect=[router_endpoint])) as node, stderr_path.open("wb") as stderr:
        proc = subprocess.Popen([sys.executable, "-m", "services.viewer", "--connect", router_endpoint, "--session", "view-s1",
                                 "--save", str(path)], cwd=REPO_ROOT, stdout=subprocess.DEVNULL, stderr=stderr)
        try:
            publishers = {topic: node.publisher(topic) for topic, _ in messages}
            for topic, pub in publishers.items():
                assert pub.wait_for_subscribers(60.0), f"the viewer never subscribed to {topic.key}"
            for topic, msg in messages:
                publishers[topic].publish(msg)
            wait_processed(node, "viewer", len(messages))
        finally:
            code = interrupt(proc)
    log = stderr_path.read_text()
    assert code == 0 and "Traceback" not in log, log

    rec = read_rrd(path)
    assert (rec.application_id, rec.recording_id) == ("lfd", "view-s1")
    expected = {p for _, msg in messages for p, _ in draw(msg)}
    # besides what it drew: the robot model (the URDF's links under pr2/, its static transforms)
    robot = {e for e in rec.entities if e in ("", "tf_static") or e == "pr2" or e.startswith("pr2/")}
    assert any(e.startswith("pr2/visual_geometries/") for e in robot), "the PR2 model is in the view"
    assert set(rec.entities) - robot == expected
    assert not any("never_seen" in p for p in rec.entities)
    e = rec.entities
    close = lambda got, want: np.testing.assert_allclose(np.asarray(got, float), want, atol=1e-6)  # noqa: E731 (float32 on disk)
    close(e["world/left_tool"].values("Transform3D:translation"), [[[0.5, 0.2, 0.1]]])
    close(e["world/right_tool"].values("Transform3D:translation"), [[[0.4, -0.3, 0.2]]])
    assert e["world/left_tool"].sim_time_ns == [500_000_000]
    close(e["plots/gripper/left"].values("Scalars:scalars"), [[0.05]])
    close(e["plots/gripper/right"].values("Scalars:scalars"), [[0.01]])
    close(e["world/objects/block"].values("Transform3D:translation"), [[[0.6, 0.05, -0.1]]])
    assert e["world/objects/block"].sim_time_ns == [600_000_000]
    close(e["plots/confidence/block"].values("Scalars:scalars"), [[0.9]])
    close(e["world/plan/left"].values("LineStrips3D:strips"), [[[[0.1, 0.2, 0.3], [0.2, 0.2, 0.3]]]])
    assert e["events/teleop"].values("TextLog:text") == [["demo_start arm=left correction=False first"]]
    assert e["events/teleop"].sim_time_ns == [800_000_000]
    # the segmentation's lanes and figure: tests/viewer/test_viewer_rrd.py (they need the demonstrations' times)


def test_an_rrd_written_in_process_reads_back(tmp_path):
    """The reader the viewer tests use sees what a RecordingStream wrote (a check of the helper)."""
    rec = rr.RecordingStream("lfd-test", recording_id="s1")
    path = tmp_path / "x.rrd"
    rec.save(path)
    rec.set_time("sim_time", duration=0.5)
    for entity, archetype in draw(_state()):
        rec.log(entity, archetype)
    rec.flush()
    rec.disconnect()
    back = read_rrd(path)
    assert (back.application_id, back.recording_id) == ("lfd-test", "s1")
    assert set(back.entities) == {p for p, _ in draw(_state())}
    assert back.entities["plots/gripper/left"].sim_time_ns == [500_000_000]
