"""What each topic looks like in Rerun: a mapping from messages to Rerun archetypes.

:class:`Drawer` is fed the messages of a session in bus order (live from the bus, or from an
MCAP file: ``lfd view``) and yields ``(entity_path, archetype)`` pairs; it keeps what a
drawing needs from earlier messages (demonstrations for the segmentation's times, the camera
for marker outlines, the automaton for its running node). It never logs itself, so the same
code serves the live viewer and ``lfd view``. Another message (the planner's decisions, when
they come) is drawn by a method here, a line in ``_HANDLERS`` and its topic in
:data:`DRAWN_TOPICS`.

Entity paths (``world`` is the torso frame, ``torso_lift_link``; the timeline is ``sim_time``,
never ``log_time``, which Rerun fills with wall time):

- ``pr2/**``: the robot from its URDF, posed on ``pr2/joint_transforms`` (:mod:`services.viewer.robot`);
- ``world/{left,right}_tool``: tool frames; ``world/trace/<arm>``: the tool position at 10 Hz
  (the blueprint shows the last 10 s of it as a trace);
- ``world/scene/<object>``: objects that never move (the table), per task, as boxes;
- ``world/objects/<object>``: perceived poses (solid boxes); ``world/ground_truth/<object>``:
  the simulator's (wireframe), side by side;
- ``world/camera/head``: the head camera (pinhole), its ``color`` image and the detected
  markers' outlines (``markers``: the marker squares of perception's objects, projected);
- ``world/demonstration/<arm>``: the last assembled demonstration's tool path;
  ``world/plan/<arm>``: the executor's planned path;
- ``segmentation/lanes/<demo>/<arm>``: the segmentation as coloured lanes over the
  demonstration's own sim time (StateChange); ``segmentation/figure/{bars,rows}``: the paper's
  Figure 5 (one row of coloured bars per demonstration, seconds from its start);
- ``fsa``: the task automaton (GraphNodes, GraphEdges), its running node highlighted;
- ``status/services``: a Markdown summary of every service's state; ``status/fsa``: the
  automaton as tables (edges with their counts); ``events/*``, ``logs/*``: text logs;
  ``plots/*``: scalars.
"""

from __future__ import annotations

import colorsys
from collections import OrderedDict
from collections.abc import Iterator
from typing import Any

import numpy as np
import rerun as rr

from robot.transforms import invert_transform
from schemas import messages as m
from schemas import topics as T
from schemas.conversions import matrix_from_pose
from schemas.geometry import Pose
from schemas.topics import Topic
from services.viewer.robot import JOINT_TRANSFORMS, RobotModel, RobotPoser
from services.viewer.scene import MarkerMap, ObjectShape, ObjectShapes

TIMELINE = "sim_time"
_UNSET = object()
Item = tuple[str, Any]

#: topics the drawer draws (others are not decoded: the clock, joint commands, teleop targets)
DRAWN_TOPICS: tuple[Topic, ...] = (
    T.ROBOT_STATE,
    T.OBJECT_POSES,
    T.GROUND_TRUTH,
    T.HEAD_IMAGE,
    T.TELEOP_EVENT,
    T.SIM_CONTROL,
    T.DEMONSTRATION,
    T.SEGMENT_REQUEST,
    T.SEGMENTER_PROGRESS,
    T.SEGMENTATION,
    T.TASK_FSA,
    T.SKILL_REQUEST,
    T.PLANNER_STATUS,
    T.DMP_PLAN,
    T.EXECUTOR_STATUS,
    T.LOG,
)

ARM_COLOURS = {"left": (30, 120, 255), "right": (255, 120, 30)}
GROUND_TRUTH_COLOUR = (255, 200, 0)
MARKER_COLOUR = (0, 255, 0)
NODE_COLOUR = (150, 150, 150)
RUNNING_COLOUR = (255, 80, 0)
TERMINAL_COLOUR = (60, 60, 60)


def label_colour(label: int) -> tuple[int, int, int]:
    """The colour of skill label ``label`` (golden-angle hues: neighbours differ, stable per label)."""
    r, g, b = colorsys.hsv_to_rgb((0.58 + label * 0.381966) % 1.0, 0.65, 0.95)
    return int(255 * r), int(255 * g), int(255 * b)


def _rgba(colour: tuple[float, ...], alpha: float | None = None) -> tuple[int, int, int, int]:
    r, g, b, a = (list(colour) + [1.0])[:4]
    return int(255 * r), int(255 * g), int(255 * b), int(255 * (a if alpha is None else alpha))


def _transform(pose: Pose) -> rr.Transform3D:
    return rr.Transform3D(translation=pose.position.as_list(), quaternion=pose.orientation.as_list())


def _boxes(shape: ObjectShape, *, wireframe: bool, colour: tuple[int, ...] | None = None) -> rr.Boxes3D:
    return rr.Boxes3D(
        centers=[b.object_from_box[:3] for b in shape.boxes],
        quaternions=[b.object_from_box[3:] for b in shape.boxes],
        half_sizes=[b.half_extents_m for b in shape.boxes],
        colors=[colour or _rgba(b.color_rgba, 0.85) for b in shape.boxes],
        fill_mode="majorwireframe" if wireframe else "solid",
    )


def entity_part(text: str) -> str:
    """``text`` as one entity path part (a demonstration id holds slashes)."""
    return rr.escape_entity_path_part(text)


def short_demo(demo_id: str) -> str:
    """``pick-place/demo-1/teacher-seed-100`` -> ``demo-1/teacher-seed-100`` (the task is the session's)."""
    return demo_id.split("/", 1)[-1]


def demo_label(demo_id: str) -> str:
    """A short name for a row: the configuration of ``task/configuration/teacher`` ids, else the id
    without its task."""
    parts = demo_id.split("/")
    return parts[1] if len(parts) == 3 else short_demo(demo_id)


def fsa_layout(fsa: m.TaskFSA, dx: float = 220.0, dy: float = 90.0, wrap: int = 4) -> dict[str, tuple[float, float]]:
    """Node positions: columns by the longest path from the start, rows by order within a
    column; every ``wrap`` columns the layout turns (a snake), so a long sequence stays legible."""
    succ: dict[str, list[str]] = {n.node_id: [] for n in fsa.nodes}
    for e in fsa.edges:
        succ.setdefault(e.source, []).append(e.target)
    depth = {fsa.start: 0}
    frontier = [fsa.start]
    for _ in range(len(fsa.nodes)):  # longest path in at most |V| relaxations (cycles stop there)
        nxt = []
        for node in frontier:
            for target in succ.get(node, []):
                if target != fsa.start and depth.get(target, -1) < depth[node] + 1 and depth[node] + 1 <= len(fsa.nodes):
                    depth[target] = depth[node] + 1
                    nxt.append(target)
        frontier = nxt
        if not frontier:
            break
    last = max(depth.values(), default=0)
    for n in fsa.nodes:  # unreachable nodes go in a column after the rest
        depth.setdefault(n.node_id, last + 1)
    if fsa.end in depth:
        depth[fsa.end] = max(depth.values())
    rows: dict[int, int] = {}
    for n in fsa.nodes:
        rows[depth[n.node_id]] = rows.get(depth[n.node_id], 0) + 1
    band = (max(rows.values(), default=1) + 1) * dy  # height of one band of `wrap` columns
    placed: dict[int, int] = {}
    out = {}
    for n in fsa.nodes:
        col = depth[n.node_id]
        row = placed.get(col, 0)
        placed[col] = row + 1
        band_index, column = divmod(col, wrap)
        if band_index % 2:  # snake: odd bands run right to left, so consecutive columns stay adjacent
            column = wrap - 1 - column
        out[n.node_id] = (column * dx, band_index * band + row * dy)
    return out


def node_label(node: m.FsaNode) -> str:
    return node.node_id if node.skill is None else f"{node.node_id}: {node.skill}"


class Drawer:
    """Messages in, ``(entity_path, archetype)`` out; see the module docstring for the paths.

    ``robot``: the URDF model to pose (None: tool frames only); ``shapes`` / ``markers``: the
    scene's object shapes and marker map; ``images``: log camera frames (the heaviest part);
    ``robot_rate_hz``: the joints are re-posed at most this often (RobotState comes at 100 Hz).
    """

    def __init__(
        self,
        *,
        robot: RobotModel | None = None,
        shapes: ObjectShapes | None = None,
        markers: MarkerMap | None = None,
        images: bool = True,
        robot_rate_hz: float = 25.0,
        trace_rate_hz: float = 10.0,
    ) -> None:
        self.poser = RobotPoser(robot) if robot is not None else None
        self.shapes = shapes or ObjectShapes()
        self.markers = markers or MarkerMap()
        self.images = images
        self.robot_period_ns = int(1e9 / robot_rate_hz) if robot_rate_hz > 0 else 0
        self.trace_period_ns = int(1e9 / trace_rate_hz) if trace_rate_hz > 0 else 0
        self._last_robot_ns: int | None = None
        self._last_trace_ns: int | None = None
        self.task: str | None = None
        self._scene_drawn: list[str] = []
        self._cameras: OrderedDict[int, m.CameraImage] = OrderedDict()
        self._outlined = False
        self.demos: dict[str, m.Demonstration] = {}
        self.fsa: m.TaskFSA | None = None
        self.running_node: str | None = None
        self.status: dict[str, str] = {}
        self.current_demo: str | None = None
        self._shown: dict[str, object] = {}

    def _changed(self, path: str, key: object) -> bool:
        """Whether what ``path`` shows (``key``) differs from what was last logged there: constant
        parts (box shapes, axes) are logged once, not with every pose."""
        if self._shown.get(path, _UNSET) == key:
            return False
        self._shown[path] = key
        return True

    # ------------------------------------------------------------------ entry points

    @staticmethod
    def static() -> Iterator[Item]:
        """What is logged once, statically, before any message."""
        yield "/", rr.ViewCoordinates.RIGHT_HAND_Z_UP  # the torso frame: x forward, y left, z up

    def draw(self, msg: m.Message) -> Iterator[Item]:
        """The items for one message (nothing for a message it does not draw)."""
        handler = _HANDLERS.get(type(msg))
        if handler is not None:
            yield from handler(self, msg)

    # ------------------------------------------------------------------ robot

    def _robot_state(self, msg: m.RobotState) -> Iterator[Item]:
        if self._last_robot_ns is not None and msg.stamp_ns - self._last_robot_ns < self.robot_period_ns:
            return
        self._last_robot_ns = msg.stamp_ns
        if self.poser is not None:
            for transform in self.poser.transforms(msg):
                yield JOINT_TRANSFORMS, transform
        trace = self._last_trace_ns is None or msg.stamp_ns - self._last_trace_ns >= self.trace_period_ns
        if trace:
            self._last_trace_ns = msg.stamp_ns
        for arm in m.ARMS:
            state: m.ArmState = getattr(msg, arm)
            yield f"world/{arm}_tool", _transform(state.torso_from_tool)
            if self._changed(f"world/{arm}_tool/axes", True):
                yield f"world/{arm}_tool/axes", rr.Arrows3D(
                    vectors=[[0.05, 0, 0], [0, 0.05, 0], [0, 0, 0.05]], colors=[[255, 0, 0], [0, 255, 0], [0, 0, 255]]
                )
            yield f"plots/gripper/{arm}", rr.Scalars(state.gripper_opening_m)
            if trace:
                yield f"world/trace/{arm}", rr.Points3D([state.torso_from_tool.position.as_list()], radii=0.004, colors=[ARM_COLOURS[arm]])

    # ------------------------------------------------------------------ objects

    def _scene(self, task: str) -> Iterator[Item]:
        """The task's fixed objects (the table), once per task change."""
        if task == self.task:
            return
        for name in self._scene_drawn:
            yield f"world/scene/{name}", rr.Clear(recursive=True)
        if self.task is not None:  # another task: the last one's objects are gone
            for base in ("world/ground_truth", "world/objects"):
                yield base, rr.Clear(recursive=True)
                self._shown = {p: k for p, k in self._shown.items() if not p.startswith(base + "/")}
        self.task = task
        self._scene_drawn = []
        for shape in self.shapes.fixed_objects(task):
            pose = Pose.from_list(list(shape.torso_from_object or ()))
            yield f"world/scene/{shape.name}", _transform(pose)
            yield f"world/scene/{shape.name}/box", _boxes(shape, wireframe=False)
            self._scene_drawn.append(shape.name)

    def _object_poses(self, msg: m.ObjectPoses) -> Iterator[Item]:
        outlines: list[np.ndarray] = []
        ids: list[str] = []
        camera = self._cameras.get(msg.stamp_ns) or (next(reversed(self._cameras.values())) if self._cameras else None)
        for obj in msg.objects:
            if obj.torso_from_object is None:
                continue
            base = f"world/objects/{obj.name}"
            yield base, _transform(obj.torso_from_object)
            if self._changed(f"{base}/marker", obj.visible):
                yield f"{base}/marker", rr.Points3D([[0, 0, 0]], radii=0.01, colors=[[0, 200, 0] if obj.visible else [160, 160, 160]])
            shape = self.shapes.shape(obj.name, self.task)
            if shape is not None and self._changed(f"{base}/box", (shape, obj.visible)):
                yield f"{base}/box", _boxes(shape, wireframe=False, colour=None if obj.visible else (160, 160, 160, 120))
            yield f"plots/confidence/{obj.name}", rr.Scalars(obj.confidence)
            if obj.visible and camera is not None:
                for marker in self.markers.markers(obj.name, obj.marker_ids):
                    pixels = self._project(camera, matrix_from_pose(obj.torso_from_object), marker.corners_in_object())
                    if pixels is not None:
                        outlines.append(np.vstack([pixels, pixels[:1]]))
                        ids.append(f"{obj.name} #{marker.marker_id}")
        if camera is not None and (outlines or self._outlined):
            self._outlined = bool(outlines)
            yield f"world/camera/{camera.camera}/markers", rr.LineStrips2D(outlines, colors=[MARKER_COLOUR], radii=1.5, labels=ids)

    @staticmethod
    def _project(camera: m.CameraImage, torso_from_object: np.ndarray, points_object: np.ndarray) -> np.ndarray | None:
        """(N, 2) pixel coordinates of ``points_object`` (N, 3), or None when one is behind the camera."""
        camera_from_torso = invert_transform(matrix_from_pose(camera.torso_from_camera))
        homogeneous = np.column_stack([points_object, np.ones(len(points_object))])
        p = (camera_from_torso @ torso_from_object @ homogeneous.T).T[:, :3]
        if np.any(p[:, 2] <= 1e-3):
            return None
        k = camera.intrinsics
        return np.column_stack([k.fx * p[:, 0] / p[:, 2] + k.cx, k.fy * p[:, 1] / p[:, 2] + k.cy])

    def _ground_truth(self, msg: m.GroundTruthPoses) -> Iterator[Item]:
        yield from self._scene(msg.task)
        for obj in msg.objects:
            base = f"world/ground_truth/{obj.name}"
            yield base, _transform(obj.torso_from_object)
            if self._changed(f"{base}/point", True):
                yield f"{base}/point", rr.Points3D([[0, 0, 0]], radii=0.006, colors=[GROUND_TRUTH_COLOUR])
            shape = self.shapes.shape(obj.name, msg.task)
            if shape is not None and self._changed(f"{base}/box", shape):
                yield f"{base}/box", _boxes(shape, wireframe=True, colour=GROUND_TRUTH_COLOUR)
        if msg.success is not None:
            yield "plots/success", rr.Scalars(float(msg.success))
            self.status["task"] = f"{msg.task} ({msg.config or 'configuration unknown'}): success {'yes' if msg.success else 'no'}"

    def _camera(self, msg: m.CameraImage) -> Iterator[Item]:
        self._cameras[msg.stamp_ns] = msg.model_copy(update={"color": b"", "depth": None})
        while len(self._cameras) > 50:
            self._cameras.popitem(last=False)
        base = f"world/camera/{msg.camera}"
        k = msg.intrinsics
        yield base, _transform(msg.torso_from_camera)
        yield base, rr.Pinhole(
            focal_length=[k.fx, k.fy], principal_point=[k.cx, k.cy], width=k.width, height=k.height,
            camera_xyz=rr.ViewCoordinates.RDF, image_plane_distance=0.3,
        )
        if self.images:
            yield f"{base}/color", rr.EncodedImage(contents=msg.color, media_type=f"image/{msg.color_encoding}")

    # ------------------------------------------------------------------ teaching

    def _teleop(self, msg: m.TeleopEvent) -> Iterator[Item]:
        text = f"{msg.kind} arm={msg.arm} correction={msg.is_correction} {msg.note}".strip()
        if msg.demo_id:
            text += f" demo={msg.demo_id}"
        yield "events/teleop", rr.TextLog(text, level="INFO")
        if msg.kind == "demo_start":
            self.current_demo = msg.demo_id or "(unnamed)"
            kind = "correction" if msg.is_correction else "demonstration"
            self.status["demonstration"] = f"recording {kind} {self.current_demo} ({msg.arm} arm)"
        elif msg.kind == "demo_end":
            self.status["demonstration"] = f"ended {self.current_demo or ''}".strip()
            self.current_demo = None
        elif msg.kind == "arm_switch" and self.current_demo:
            self.status["demonstration"] = f"recording {self.current_demo} ({msg.arm} arm)"
        yield from self._status()

    def _sim_control(self, msg: m.SimControl) -> Iterator[Item]:
        detail = " ".join(f"{k}={v}" for k, v in (("task", msg.task), ("config", msg.config), ("seed", msg.seed), ("mode", msg.mode)) if v is not None)
        yield "events/sim", rr.TextLog(f"{msg.command} {detail}".strip(), level="INFO")

    def _demonstration(self, msg: m.Demonstration) -> Iterator[Item]:
        self.demos[msg.demo_id] = msg
        for arm in m.ARMS:
            samples = getattr(msg, arm)
            active = [i for i, a in enumerate(msg.active_arm) if a == arm]
            if not active:
                yield f"world/demonstration/{arm}", rr.Clear(recursive=False)
                continue
            path = [samples[i][:3] for i in active]
            yield f"world/demonstration/{arm}", rr.LineStrips3D(
                [path], colors=[ARM_COLOURS[arm]], radii=0.003, labels=[short_demo(msg.demo_id)]
            )
        seconds = (msg.end_ns - msg.start_ns) * 1e-9
        self.status["demonstration"] = f"assembled {msg.demo_id}: {len(msg.times_ns)} samples, {seconds:.1f} s"
        yield "events/segmenter", rr.TextLog(f"demonstration {msg.demo_id}: {len(msg.times_ns)} samples ({seconds:.1f} s)", level="INFO")
        yield from self._status()

    # ------------------------------------------------------------------ segmentation

    def _segment_request(self, msg: m.SegmentRequest) -> Iterator[Item]:
        demos = ", ".join(msg.demo_ids) if msg.demo_ids else "every demonstration"
        yield "events/segmenter", rr.TextLog(f"segment request {msg.request_id}: {demos}", level="INFO")

    def _progress(self, msg: m.SegmenterProgress) -> Iterator[Item]:
        if msg.total_iterations:
            yield "plots/segmenter_progress", rr.Scalars(msg.iteration / msg.total_iterations)
        counts = f" {msg.iteration}/{msg.total_iterations}" if msg.total_iterations else ""
        self.status["segmenter"] = f"{msg.phase}{counts} {msg.detail}".strip()
        level = "ERROR" if msg.phase == "failed" else "INFO"
        yield "events/segmenter", rr.TextLog(f"{msg.request_id}: {self.status['segmenter']}", level=level)
        yield from self._status()

    def _segmentation(self, msg: m.Segmentation) -> Iterator[Item]:
        rows = [d for d in msg.demos if d.segments]
        bars, colours, labels = [], [], []
        values: dict[str, int] = {}
        for row, d in enumerate(rows):
            demo = self.demos.get(d.demo_id)
            times = demo.times_ns if demo is not None else None
            start_ns = times[0] if times else 0
            y = row + 0.5
            for seg in d.segments:
                values.setdefault(seg.skill, seg.label)
                t0 = (times[seg.start] - start_ns) * 1e-9 if times and seg.start < len(times) else seg.start * 0.1
                t1 = (times[seg.end - 1] - start_ns) * 1e-9 + 0.1 if times and 0 < seg.end <= len(times) else seg.end * 0.1
                bars.append([[t0, y], [max(t1, t0 + 0.05), y]])
                colours.append(label_colour(seg.label))
                labels.append(f"{seg.label}@{seg.frame}" if seg.frame else str(seg.label))
            if times:
                yield from self._lane(d, times)
        # one bar per segment: a 2D line as thick as a row (radius in scene units), coloured by label
        yield "segmentation/figure/bars", rr.LineStrips2D(bars, colors=colours, labels=labels, radii=0.38, show_labels=True)
        yield "segmentation/figure/rows", rr.Points2D(
            [[-0.4, row + 0.5] for row in range(len(rows))],
            labels=[f"{demo_label(d.demo_id)} ({d.arm})" for d in rows],
            radii=0.05, colors=[(200, 200, 200)], show_labels=True,
        )
        yield "segmentation/lanes", rr.StateConfiguration(
            values=list(values), labels=[v.split("/", 1)[-1] for v in values], colors=[label_colour(v) for v in values.values()]
        )
        framed = sum(1 for d in rows for s in d.segments if s.frame)
        total = sum(len(d.segments) for d in rows)
        self.status["segmenter"] = (
            f"segmentation {msg.request_id}: {len(rows)} demonstration streams, {total} segments ({framed} framed), "
            f"log p {msg.log_probability:.1f}, seed {msg.seed}, {msg.chains} chains x {msg.iterations} sweeps"
        )
        yield from self._status()

    def _lane(self, d: m.DemoSegmentation, times: list[int]) -> Iterator[Item]:
        """One StateChange per sample of the demonstration (a later segmentation overwrites every
        sample of an earlier one), and a reset after its last sample."""
        path = f"segmentation/lanes/{entity_part(short_demo(d.demo_id))}/{d.arm}"
        skills = [""] * len(times)
        for seg in d.segments:
            for i in range(seg.start, min(seg.end, len(times))):
                skills[i] = seg.skill
        for t, skill in zip(times, skills, strict=True):
            yield _AtTime(t, path, rr.StateChange(state=skill))
        yield _AtTime(times[-1] + 100_000_000, path, rr.StateChange(state=""))

    # ------------------------------------------------------------------ planning and execution

    def _fsa(self, msg: m.TaskFSA) -> Iterator[Item]:
        self.fsa = msg
        self.running_node = None
        positions = fsa_layout(msg)
        yield "fsa", rr.GraphEdges([(e.source, e.target) for e in msg.edges], graph_type="directed")
        yield from self._fsa_nodes(positions)
        table = "\n".join(f"| {e.source} | {e.target} | {e.count} |" for e in msg.edges)
        nodes = "\n".join(
            f"| {n.node_id} | {n.skill or '-'} | {n.frame or '-'} | {', '.join(short_demo(x.demo_id) + f'[{x.segment_index}]' for x in n.exemplars) or '-'} |"
            for n in msg.nodes
        )
        yield "status/fsa", rr.TextDocument(
            f"### {msg.fsa_id} ({msg.variant})\n\n| node | skill | frame | exemplars |\n|---|---|---|---|\n{nodes}\n\n"
            f"| from | to | count |\n|---|---|---|\n{table}\n",
            media_type=rr.MediaType.MARKDOWN,
        )

    def _fsa_nodes(self, positions: dict[str, tuple[float, float]] | None = None) -> Iterator[Item]:
        fsa = self.fsa
        if fsa is None:
            return
        positions = positions or fsa_layout(fsa)
        colours = []
        for n in fsa.nodes:
            if n.node_id == self.running_node:
                colours.append(RUNNING_COLOUR)
            elif n.node_id in (fsa.start, fsa.end):
                colours.append(TERMINAL_COLOUR)
            else:
                colours.append(NODE_COLOUR)
        yield "fsa", rr.GraphNodes(
            [n.node_id for n in fsa.nodes],
            positions=[positions[n.node_id] for n in fsa.nodes],
            labels=[node_label(n) for n in fsa.nodes],
            colors=colours,
            radii=[14.0 if n.node_id == self.running_node else 9.0 for n in fsa.nodes],
            show_labels=True,
        )

    def _planner_status(self, msg: m.PlannerStatus) -> Iterator[Item]:
        yield "events/planner", rr.TextLog(f"{msg.state} node={msg.node_id} {msg.detail}", level="ERROR" if msg.state == "failed" else "INFO")
        node = msg.node_id
        if self.fsa is not None and msg.state == "done" and node is None:
            node = self.fsa.end
        if self.fsa is not None and (msg.fsa_id in (None, self.fsa.fsa_id)) and node != self.running_node:
            self.running_node = node
            yield from self._fsa_nodes()
        where = f" at {msg.node_id}" if msg.node_id else ""
        self.status["planner"] = f"{msg.state}{where}: {msg.detail}"
        yield from self._status()

    def _skill_request(self, msg: m.SkillRequest) -> Iterator[Item]:
        yield "events/planner", rr.TextLog(f"skill {msg.skill} ({msg.arm} arm, frame {msg.frame}) as {msg.request_id}", level="INFO")

    def _plan(self, msg: m.DmpPlan) -> Iterator[Item]:
        yield f"world/plan/{msg.arm}", rr.LineStrips3D(
            [[p[:3] for p in msg.trajectory]], colors=[[0, 200, 255]], radii=0.003, labels=[msg.request_id]
        )

    def _executor_status(self, msg: m.ExecutorStatus) -> Iterator[Item]:
        yield "plots/executor_progress", rr.Scalars(msg.progress)
        key = (msg.state, msg.request_id)
        if key != getattr(self, "_last_executor", None):  # the status repeats at 10 Hz: log changes
            self._last_executor = key
            level = "ERROR" if msg.state in ("failed", "refused") else "INFO"
            yield "events/executor", rr.TextLog(f"{msg.state} {msg.request_id or ''} {msg.arm or ''} {msg.detail}".strip(), level=level)
        self.status["executor"] = f"{msg.state} {msg.request_id or ''} ({msg.arm or '-'} arm) {100 * msg.progress:.0f} %: {msg.detail}"
        yield from self._status()

    def _log_line(self, msg: m.LogLine) -> Iterator[Item]:
        yield f"logs/{msg.service}", rr.TextLog(f"{msg.logger}: {msg.message}", level=msg.level)

    # ------------------------------------------------------------------ status

    def _status(self) -> Iterator[Item]:
        order = ("demonstration", "segmenter", "planner", "executor", "task")
        text = "\n".join(f"- **{k}**: {self.status[k]}" for k in order if k in self.status)
        if self._changed("status/services", text):
            yield "status/services", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN)


class _AtTime(tuple):
    """An item to be logged at another sim time than its message's (``stamp_ns``): the
    segmentation's lanes sit on the demonstrations' own times."""

    def __new__(cls, stamp_ns: int, path: str, archetype: Any) -> "_AtTime":
        item = super().__new__(cls, (path, archetype))
        item.stamp_ns = int(stamp_ns)
        return item


def at_time(item: Item) -> int | None:
    """The sim time (ns) ``item`` is to be logged at, when not its message's."""
    return getattr(item, "stamp_ns", None)


_HANDLERS = {
    m.RobotState: Drawer._robot_state,
    m.ObjectPoses: Drawer._object_poses,
    m.GroundTruthPoses: Drawer._ground_truth,
    m.CameraImage: Drawer._camera,
    m.TeleopEvent: Drawer._teleop,
    m.SimControl: Drawer._sim_control,
    m.Demonstration: Drawer._demonstration,
    m.SegmentRequest: Drawer._segment_request,
    m.SegmenterProgress: Drawer._progress,
    m.Segmentation: Drawer._segmentation,
    m.TaskFSA: Drawer._fsa,
    m.SkillRequest: Drawer._skill_request,
    m.PlannerStatus: Drawer._planner_status,
    m.DmpPlan: Drawer._plan,
    m.ExecutorStatus: Drawer._executor_status,
    m.LogLine: Drawer._log_line,
}


def draw(msg: m.Message, *, images: bool = True) -> Iterator[Item]:
    """``(entity_path, archetype)`` pairs for one message on its own (no robot model, no scene,
    no memory of earlier messages); :class:`Drawer` is the full drawing."""
    yield from Drawer(images=images).draw(msg)
