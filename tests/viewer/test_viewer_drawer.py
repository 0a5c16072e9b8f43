"""The drawing's memory across messages: the automaton's running node, segmentations on the
demonstrations' own times, marker outlines projected into the camera image, a task change."""

from __future__ import annotations

import numpy as np
import rerun as rr

from robot.transforms import matrix_to_xyz_quat
from schemas import messages as m
from schemas.geometry import Pose
from services.viewer.draw import RUNNING_COLOUR, Drawer, at_time, fsa_layout, label_colour
from services.viewer.scene import MarkerMap, ObjectShapes

RUNNING_RGBA = int.from_bytes(bytes([*RUNNING_COLOUR, 255]), "big")


def _fsa(n: int = 6) -> m.TaskFSA:
    nodes = [m.FsaNode(node_id="start"), *(m.FsaNode(node_id=f"s{i}", skill=f"left/{i % 2}@torso", frame="torso") for i in range(n)), m.FsaNode(node_id="end")]
    ids = [x.node_id for x in nodes]
    edges = [m.FsaEdge(source=a, target=b, count=1 + i) for i, (a, b) in enumerate(zip(ids, ids[1:]))]
    return m.TaskFSA(stamp_ns=5, fsa_id="f1", variant="sequence", nodes=nodes, edges=edges, start="start", end="end")


def _colours(items, path="fsa"):
    nodes = [a for p, a in items if p == path and isinstance(a, rr.GraphNodes)]
    assert nodes, items
    ids = [str(x) for x in nodes[-1].node_ids.as_arrow_array().to_pylist()]
    return dict(zip(ids, nodes[-1].colors.as_arrow_array().to_pylist(), strict=True))


def test_the_running_node_is_highlighted_and_follows_the_planner():
    drawer = Drawer()
    fsa = _fsa()
    items = list(drawer.draw(fsa))
    edges = [a for p, a in items if isinstance(a, rr.GraphEdges)]
    assert len(edges) == 1 and len(edges[0].edges.as_arrow_array()) == len(fsa.edges)
    assert RUNNING_RGBA not in _colours(items).values()
    colours = _colours(list(drawer.draw(m.PlannerStatus(stamp_ns=6, state="running", fsa_id="f1", node_id="s2"))))
    assert [k for k, c in colours.items() if c == RUNNING_RGBA] == ["s2"]
    colours = _colours(list(drawer.draw(m.PlannerStatus(stamp_ns=7, state="running", fsa_id="f1", node_id="s3"))))
    assert [k for k, c in colours.items() if c == RUNNING_RGBA] == ["s3"]
    colours = _colours(list(drawer.draw(m.PlannerStatus(stamp_ns=8, state="done", fsa_id="f1"))))
    assert [k for k, c in colours.items() if c == RUNNING_RGBA] == ["end"]
    # a status of another automaton does not move this one's highlight
    assert not [a for _p, a in drawer.draw(m.PlannerStatus(stamp_ns=9, state="running", fsa_id="other", node_id="s1")) if isinstance(a, rr.GraphNodes)]


def test_a_long_sequence_is_laid_out_as_a_snake():
    positions = fsa_layout(_fsa(10), dx=100, dy=10, wrap=4)
    xs = sorted({x for x, _ in positions.values()})
    assert xs == [0, 100, 200, 300], "four columns"
    order = ["start", *(f"s{i}" for i in range(10)), "end"]
    assert len(set(positions.values())) == len(order), "no two nodes in one place"
    # consecutive nodes are neighbours: along a band or straight down at its turn
    for a, b in zip(order, order[1:]):
        (xa, ya), (xb, yb) = positions[a], positions[b]
        assert (ya == yb and abs(xa - xb) == 100) or (xa == xb and yb > ya), (a, b)


def _demo(demo_id: str, start_ns: int, n: int) -> m.Demonstration:
    times = [start_ns + 100_000_000 * i for i in range(n)]
    sample = [0.5, 0.0, 0.0, 0, 0, 0, 1, 0.05]
    return m.Demonstration(stamp_ns=times[-1], demo_id=demo_id, start_ns=start_ns, end_ns=times[-1], times_ns=times,
                           left=[sample] * n, right=[sample] * n, active_arm=["left"] * n)


def _segmentation(demo_id: str, cuts: list[int], n: int, stamp_ns: int) -> m.Segmentation:
    bounds = [0, *cuts, n]
    segments = [m.Segment(start=a, end=b, label=i % 2, skill=f"left/{i % 2}@torso", frame="torso") for i, (a, b) in enumerate(zip(bounds, bounds[1:]))]
    labels = [s.label for s in segments for _ in range(s.start, s.end)]
    return m.Segmentation(stamp_ns=stamp_ns, request_id="r", demos=[m.DemoSegmentation(demo_id=demo_id, arm="left", labels=labels, segments=segments)],
                          seed=0, chains=1, iterations=1, log_probability=-1.0, chain_log_probabilities=[-1.0])


def test_segmentation_lanes_sit_on_the_demonstration_times_and_a_new_one_replaces_them():
    drawer = Drawer()
    demo = _demo("pick-place/demo-1/t", 3_000_000_000, 20)
    list(drawer.draw(demo))
    first = [i for i in drawer.draw(_segmentation(demo.demo_id, [5, 12], 20, 9_000_000_000))]
    lanes = [(at_time(i), i[1]) for i in first if i[0].startswith("segmentation/lanes/") and at_time(i) is not None]
    assert [t for t, _ in lanes[:-1]] == demo.times_ns, "one state per sample, at the sample's sim time"
    states = [a.state.as_arrow_array().to_pylist()[0] for _, a in lanes]
    assert states[:5] == ["left/0@torso"] * 5 and states[5:12] == ["left/1@torso"] * 7 and states[-1] in ("", None)
    assert lanes[-1][0] > demo.times_ns[-1], "the lane ends after the demonstration"
    bars = [a for p, a in first if p == "segmentation/figure/bars"]
    assert len(bars) == 1 and len(bars[0].strips.as_arrow_array()) == 3
    second = [i for i in drawer.draw(_segmentation(demo.demo_id, [8], 20, 10_000_000_000))]
    relogged = [at_time(i) for i in second if i[0].startswith("segmentation/lanes/") and at_time(i) is not None]
    assert relogged[:-1] == demo.times_ns, "every sample is overwritten, so no boundary of the first remains"
    assert label_colour(0) != label_colour(1)


def test_marker_outlines_are_the_marker_squares_projected_into_the_image():
    # camera 1 m behind the object along the optical axis (z forward), looking at it
    camera_pose = np.eye(4)
    camera_pose[:3, :3] = np.array([[0, 0, 1], [-1, 0, 0], [0, -1, 0]])  # torso_from_optical: z forward = +x torso
    camera_pose[:3, 3] = [-1.0, 0.0, 0.0]
    k = m.CameraIntrinsics(width=640, height=480, fx=500.0, fy=500.0, cx=320.0, cy=240.0)
    image = m.CameraImage(stamp_ns=1, intrinsics=k, torso_from_camera=Pose.from_list(list(matrix_to_xyz_quat(camera_pose))),
                          color_encoding="png", color=b"")
    # a 0.1 m marker facing the camera (its normal along -x torso), centred on the object
    marker_pose = np.eye(4)
    marker_pose[:3, :3] = np.array([[0, 0, -1], [-1, 0, 0], [0, 1, 0]])
    markers = MarkerMap({"box": [{"id": 7, "side_m": 0.1, "object_from_marker": list(matrix_to_xyz_quat(marker_pose))}]})
    drawer = Drawer(markers=markers, images=False)
    assert not [p for p, _ in drawer.draw(image) if p.endswith("/color")], "images off: no frame"
    poses = m.ObjectPoses(stamp_ns=1, objects=[m.ObjectPose(name="box", torso_from_object=Pose(), visible=True, marker_ids=[7], confidence=1.0)])
    outlines = [a for p, a in drawer.draw(poses) if p == "world/camera/head/markers"]
    assert len(outlines) == 1
    strip = np.asarray(outlines[0].strips.as_arrow_array().to_pylist()[0])
    assert strip.shape == (5, 2) and np.allclose(strip[0], strip[-1]), "a closed square"
    np.testing.assert_allclose(strip[:4].mean(axis=0), [320.0, 240.0], atol=1e-6)  # on the optical axis
    np.testing.assert_allclose(np.ptp(strip[:, 0]), 500.0 * 0.1 / 1.0, atol=1e-6)  # f * side / distance
    # an object that is not visible draws no outline, and the outline is cleared
    hidden = m.ObjectPoses(stamp_ns=2, objects=[m.ObjectPose(name="box", torso_from_object=Pose(), visible=False, marker_ids=[7])])
    cleared = [a for p, a in drawer.draw(hidden) if p == "world/camera/head/markers"]
    assert len(cleared) == 1 and len(cleared[0].strips.as_arrow_array()) == 0


def test_scene_boxes_come_from_the_shapes_of_the_task_and_go_with_it():
    shapes = ObjectShapes({
        "a": {"table": {"color_rgba": [1, 1, 1, 1], "boxes": [{"half_extents_m": [0.3, 0.6, 0.02], "object_from_box": [0, 0, 0, 0, 0, 0, 1]}],
                        "torso_from_object": [0.7, 0, -0.2, 0, 0, 0, 1]},
              "cube": {"color_rgba": [1, 0, 0, 1], "boxes": [{"half_extents_m": [0.02, 0.02, 0.02], "object_from_box": [0, 0, 0, 0, 0, 0, 1]}],
                       "torso_from_object": None}},
        "b": {"peg": {"color_rgba": [0, 0, 1, 1], "boxes": [{"half_extents_m": [0.02, 0.02, 0.05], "object_from_box": [0, 0, 0, 0, 0, 0, 1]}],
                      "torso_from_object": None}},
    })
    drawer = Drawer(shapes=shapes)
    truth = m.GroundTruthPoses(stamp_ns=1, task="a", objects=[m.GroundTruthObject(name="cube", torso_from_object=Pose())])
    paths = [p for p, _ in drawer.draw(truth)]
    assert {"world/scene/table", "world/scene/table/box", "world/ground_truth/cube/box"} <= set(paths)
    again = [p for p, _ in drawer.draw(truth.model_copy(update={"stamp_ns": 2}))]
    assert "world/ground_truth/cube/box" not in again and "world/ground_truth/cube" in again, "shapes once, poses always"
    other = list(drawer.draw(m.GroundTruthPoses(stamp_ns=3, task="b", objects=[m.GroundTruthObject(name="peg", torso_from_object=Pose())])))
    cleared = {p for p, a in other if isinstance(a, rr.Clear)}
    assert {"world/scene/table", "world/ground_truth"} <= cleared
    assert "world/ground_truth/peg/box" in [p for p, _ in other]
