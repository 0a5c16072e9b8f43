"""``whiteboard``: take the marker pen from its holder and draw an X in the box labelled "robot"
(the paper's whiteboard survey, section 3.3.3).

Objects: a whiteboard lying on the table (pose varies); three labelled checkboxes printed on it
in a column (label order varies), each a print of its own (``checkbox_<label>``: the box
outline, its label and an ArUco marker left of the box as the robot sees it, as the paper
glued a fiducial beside each box), so the marker follows the label and perception sees where
the "robot" box is; a pen (1.6 x 1.6 x 12 cm, 30 g) standing in a holder, with a marker on the
table in front of it.

The pen has a spring-loaded tip, as pens in robot drawing rigs do: it stands ``TIP_TRAVEL_M``
out of the pen's rigid body and is pushed in by the board, so a tip anywhere in that travel
draws, and the pen only bears on the board with its body once the tip is all the way in. The
tip's spring (about a newton on a real rig) is not simulated: the arm's drives and the grip are
far stiffer. Without the travel a position-controlled arm draws only where the board is within
a fraction of a millimetre of where perception put it and the pen sits in the fingers where it
sat in the demonstration, and a fiducial's height is 1-2 mm off between sessions and a grasp
about 1 mm (measured in the whiteboard experiment).

Ink: after every control tick, while the tip is pushed in over the board, the tip's position
in the board frame is recorded (``state["ink"]``). Success: inside the "robot" box the ink
covers both diagonals (points within 8 mm of each diagonal spanning at least 60 % of it),
and no ink lies in the other two boxes.

Configurations: ``demo-1`` .. ``demo-3``, ``overhead-1`` (the paper's seventh demonstration,
a different task: pick the pen up and lift it above the robot's head; success: the pen is held
above ``OVERHEAD_MIN_Z_M`` and nothing is drawn), ``seed-<n>``. The set ``paper-demos`` is the
paper's seven demonstrations: two in each of the three configurations (the three in turn, twice),
then the overhead one.
"""

from __future__ import annotations

import logging

import numpy as np

from sim.fiducials import face_marker
from sim.objects import BoxPart, Decal, ObjectSpec
from sim.tasks.base import (
    TABLE_TOP_Z_TORSO_M,
    Task,
    TaskConfig,
    WorldView,
    pose_xyz_yaw,
    register_task,
    table_spec,
)

logger = logging.getLogger(__name__)

BOARD_HALF_M = (0.15, 0.20, 0.005)
LABELS = ("robot", "human", "nobody")
#: Row centres of the three boxes along the board's x axis (m), box half side (m).
ROW_X_M = (-0.085, 0.0, 0.085)
BOX_HALF_M = 0.03
#: Box centre and marker centre along the board's y axis (m).
BOX_Y_M = 0.0
MARKER_Y_M = 0.085
LABEL_Y_M = -0.10
MARKER_SIZE_M = 0.035
#: marker id of each checkbox: it follows the label, wherever the label is printed
CHECKBOX_MARKER_IDS: dict[str, int] = {"robot": 30, "human": 31, "nobody": 32}
#: the overhead configuration's goal: the pen's centre above this height (torso frame, m;
#: the head camera is at about 0.48 m)
OVERHEAD_MIN_Z_M = 0.5
HOLDER_MARKER_ID = 33
PEN_HALF_M = (0.008, 0.008, 0.06)
PEN_MASS_KG = 0.03
HOLDER_INNER_HALF_M = 0.02
HOLDER_WALL_M = 0.006
HOLDER_HEIGHT_M = 0.04
#: How far the spring-loaded tip stands out of the pen's body, and can be pushed in (m).
TIP_TRAVEL_M = 0.008
#: the tip's visual (half extents, m): TIP_TRAVEL_M out of the body's end, the rest inside it
TIP_HALF_M = (0.003, 0.003, 0.006)
#: Ink also while the pen's body presses this far into the board's surface (m; the contact's
#: penetration under a press).
INK_CONTACT_M = 0.002
DIAGONAL_TOLERANCE_M = 0.008
#: A whiteboard is slippery: the pen tip drags (and tilts the pen in the grasp) much less.
BOARD_FRICTION = 0.1
DIAGONAL_COVERAGE = 0.6


def _label_image(text: str) -> np.ndarray:
    import cv2

    img = np.full((48, 160, 4), 255, dtype=np.uint8)
    cv2.putText(img, text, (6, 34), cv2.FONT_HERSHEY_SIMPLEX, 1.1, (20, 20, 20, 255), 2, cv2.LINE_AA)
    return img


def _outline_image(pixels: int = 64, line: int = 4) -> np.ndarray:
    img = np.full((pixels, pixels, 4), 255, dtype=np.uint8)
    img[:line, :, :3] = img[-line:, :, :3] = img[:, :line, :3] = img[:, -line:, :3] = 30
    return img


def _on_board(x: float, y: float) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, 3] = (x, y, BOARD_HALF_M[2])
    return pose


def checkbox_name(label: str) -> str:
    """Object name of the checkbox labelled ``label`` (``checkbox_robot`` ...)."""
    return f"checkbox_{label}"


@register_task("whiteboard")
class WhiteboardTask(Task):
    """See the module docstring."""

    version = 1

    def _config(self, name: str, board: tuple[float, float, float], order: tuple[int, int, int],
                holder_xy: tuple[float, float], *, seed: int | None, goal: str = "draw") -> TaskConfig:
        return TaskConfig(
            task=self.name,
            name=name,
            seed=seed,
            object_poses={
                "board": pose_xyz_yaw(board[0], board[1], TABLE_TOP_Z_TORSO_M + BOARD_HALF_M[2], board[2]),
                "holder": pose_xyz_yaw(holder_xy[0], holder_xy[1], TABLE_TOP_Z_TORSO_M),
                "pen": pose_xyz_yaw(holder_xy[0], holder_xy[1], TABLE_TOP_Z_TORSO_M + PEN_HALF_M[2] + 0.0005),
            },
            params={"row_of_robot": float(order.index(0)), "order": ",".join(LABELS[i] for i in order), "goal": goal},
        )

    def named_configurations(self) -> dict[str, TaskConfig]:
        return {
            # the marker box more than the frame threshold (5 cm) apart between configurations, as
            # the robot box is: otherwise the torso frame explains the reach as well as the box does
            "demo-1": self._config("demo-1", (0.56, -0.05, 0.0), (1, 0, 2), (0.47, 0.23), seed=None),
            "demo-2": self._config("demo-2", (0.54, -0.08, 0.2), (0, 2, 1), (0.53, 0.29), seed=None),
            "demo-3": self._config("demo-3", (0.57, -0.02, -0.2), (2, 1, 0), (0.47, 0.29), seed=None),
            "overhead-1": self._config("overhead-1", (0.55, -0.06, 0.1), (1, 2, 0), (0.51, 0.25), seed=None, goal="overhead"),
        }

    def configuration_sets(self) -> dict[str, tuple[str, ...]]:
        sets = super().configuration_sets()
        sets["demo"] = ("demo-1", "demo-2", "demo-3")
        # the paper's seven, the three configurations in turn: any three of the first four show every
        # configuration's box layout. In demo-1 and demo-2 alike the "nobody" box is printed one row
        # after the "robot" box, so from those two alone the X is as well explained by the "nobody"
        # box's frame as by the "robot" box's, and the earlier frame (checkbox_nobody) took it
        sets["paper-demos"] = ("demo-1", "demo-2", "demo-3", "demo-1", "demo-2", "demo-3", "overhead-1")
        return sets

    def sample(self, seed: int) -> TaskConfig:
        rng = np.random.default_rng(seed)
        board = (float(rng.uniform(0.53, 0.58)), float(rng.uniform(-0.10, -0.02)), float(rng.uniform(-0.25, 0.25)))
        order = tuple(int(i) for i in rng.permutation(3))
        holder = (float(rng.uniform(0.47, 0.53)), float(rng.uniform(0.23, 0.29)))
        return self._config(f"seed-{seed}", board, order, holder, seed=seed)  # type: ignore[arg-type]

    def row_of(self, config: TaskConfig, label: str) -> int:
        order = str(config.params["order"]).split(",")
        return order.index(label)

    def box_centre_on_board(self, config: TaskConfig, label: str) -> np.ndarray:
        """(2,) centre of the labelled box in the board frame (m)."""
        return np.array([ROW_X_M[self.row_of(config, label)], BOX_Y_M])

    def checkbox_pose(self, config: TaskConfig, label: str) -> np.ndarray:
        """(4, 4) torso_from_checkbox: the labelled box's centre on the board's surface, axes the board's."""
        centre = self.box_centre_on_board(config, label)
        return config.pose("board") @ _on_board(float(centre[0]), float(centre[1]))

    def _checkbox(self, config: TaskConfig, label: str) -> ObjectSpec:
        """The print of one checkbox: outline, label and marker, in the checkbox's frame."""
        # the label reads left to right as seen by the robot: image columns along -y
        label_pose = _on_board(0.0, LABEL_Y_M - BOX_Y_M)
        label_pose[:3, :3] = np.column_stack([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
        label_pose[2, 3] = 0.0
        return ObjectSpec(
            name=checkbox_name(label),
            boxes=(),
            color_rgba=(1.0, 1.0, 1.0, 1.0),
            torso_from_object=self.checkbox_pose(config, label),
            fiducials=(face_marker(marker_id=CHECKBOX_MARKER_IDS[label], size_m=MARKER_SIZE_M, face="+z",
                                   half_extents_m=(0.0, 0.0, 0.0), offset_m=(0.0, MARKER_Y_M - BOX_Y_M)),),
            decals=(Decal(_outline_image(), np.eye(4), (2 * BOX_HALF_M, 2 * BOX_HALF_M)),
                    Decal(_label_image(label), label_pose, (0.075, 0.0225))),
        )

    def objects(self, config: TaskConfig) -> list[ObjectSpec]:
        h, w, t = HOLDER_INNER_HALF_M, HOLDER_WALL_M, HOLDER_HEIGHT_M

        def wall(dx: float, dy: float, hx: float, hy: float) -> BoxPart:
            pose = np.eye(4)
            pose[:3, 3] = (dx, dy, 0.5 * t)
            return BoxPart((hx, hy, 0.5 * t), object_from_box=pose)

        # flat on the table in front of the holder (a side-face marker is seen too obliquely)
        holder_marker = face_marker(marker_id=HOLDER_MARKER_ID, size_m=0.035, face="+z", half_extents_m=(0.0, 0.0, 0.0),
                                    offset_m=(-(h + w + 0.035), 0.0))
        return [
            table_spec(),
            ObjectSpec(
                name="board",
                boxes=(BoxPart(BOARD_HALF_M),),
                color_rgba=(0.97, 0.97, 0.97, 1.0),
                torso_from_object=config.pose("board"),
                friction=BOARD_FRICTION,
            ),
            *(self._checkbox(config, label) for label in LABELS),
            ObjectSpec(
                name="holder",
                boxes=(
                    wall(-(h + 0.5 * w), 0.0, 0.5 * w, h + w),
                    wall(h + 0.5 * w, 0.0, 0.5 * w, h + w),
                    wall(0.0, -(h + 0.5 * w), h, 0.5 * w),
                    wall(0.0, h + 0.5 * w, h, 0.5 * w),
                ),
                color_rgba=(0.35, 0.35, 0.4, 1.0),
                torso_from_object=config.pose("holder"),
                fiducials=(holder_marker,),
            ),
            ObjectSpec(
                name="pen",
                boxes=(
                    BoxPart(PEN_HALF_M),
                    BoxPart(TIP_HALF_M, object_from_box=_tip_pose(), color_rgba=(0.05, 0.05, 0.6, 1.0),
                            collision=False),
                ),
                color_rgba=(0.1, 0.2, 0.8, 1.0),
                torso_from_object=config.pose("pen"),
                mass_kg=PEN_MASS_KG,
            ),
        ]

    def ground_truth_objects(self, config: TaskConfig) -> tuple[str, ...]:
        return ("pen", "board", "holder")

    def initial_state(self, config: TaskConfig) -> dict:
        return {"ink": []}

    def on_tick(self, world: WorldView, config: TaskConfig, state: dict) -> None:
        point = tip_on_board(world.object_pose("pen"), config.pose("board"))
        if point is not None:
            state["ink"].append(point)

    def success(self, world: WorldView, config: TaskConfig) -> bool:
        ink = np.asarray(world.task_state.get("ink", []), dtype=float).reshape(-1, 2)
        if config.params.get("goal") == "overhead":
            held = world.in_contact("pen", f"gripper:{config.arm}")
            return bool(ink.shape[0] == 0 and held and world.object_pose("pen")[2, 3] >= OVERHEAD_MIN_Z_M)
        if ink.shape[0] == 0:
            return False
        for label in LABELS:
            local = ink - self.box_centre_on_board(config, label)
            inside = np.all(np.abs(local) <= BOX_HALF_M, axis=1)
            if label != "robot":
                if np.any(inside):
                    return False
                continue
            pts = local[inside]
            if pts.shape[0] == 0:
                return False
            for sign in (1.0, -1.0):
                near = np.abs(pts[:, 0] - sign * pts[:, 1]) / np.sqrt(2.0) <= DIAGONAL_TOLERANCE_M
                along = pts[near, 0]
                if along.size == 0 or (along.max() - along.min()) < DIAGONAL_COVERAGE * 2 * BOX_HALF_M:
                    return False
        return True


def tip_on_board(torso_from_pen: np.ndarray, torso_from_board: np.ndarray) -> tuple[float, float] | None:
    """Where the pen draws on the board now: (x, y) in the board frame (m) while the tip is
    pushed in over the board (its end at or below the surface, the pen's body not pressed
    further into the board than a contact's penetration), else None."""
    end = torso_from_pen @ np.array([0.0, 0.0, -PEN_HALF_M[2] - TIP_TRAVEL_M, 1.0])
    x, y, z = (np.linalg.inv(torso_from_board) @ end)[:3]
    pushed_in_m = BOARD_HALF_M[2] - z
    if not 0.0 <= pushed_in_m <= TIP_TRAVEL_M + INK_CONTACT_M:
        return None
    if abs(x) > BOARD_HALF_M[0] or abs(y) > BOARD_HALF_M[1]:
        return None
    return float(x), float(y)



def _tip_pose() -> np.ndarray:
    pose = np.eye(4)
    pose[2, 3] = -PEN_HALF_M[2] - TIP_TRAVEL_M + TIP_HALF_M[2]
    return pose
