"""``peg-in-hole``: insert a rectangular peg into a rectangular hole in the table.

Objects: the table, whose top has a rectangular hole (a pocket: a plate closes it
``HOLE_DEPTH_M`` below the surface) with an ArUco marker on the table top beside it, and an
upright 4 x 4 x 10 cm peg (0.1 kg) with markers on its top and on its face towards the robot. The hole is
3 mm wider than the peg on each side, so an insertion a centimetre off lands on the table
top and misses. Success: the peg stands in the hole (its bottom below the table surface by
more than half the hole depth, its axis within 10 degrees of vertical), still and released.

Configurations: ``demo-1`` .. ``demo-3``, ``paper-1`` .. ``paper-11``, ``seed-<n>``. The set
``paper-demos`` is the paper's demonstration set of section 4.3.3: eleven configurations, three
whose teacher inserts at the first try and eight with one to three missed insertions first
(the ``missed_insertions`` parameter), in an order where any first four hold both kinds.
"""

from __future__ import annotations

import logging

import numpy as np

from sim.fiducials import face_marker
from sim.objects import BoxPart, ObjectSpec, marked_box
from sim.tasks.base import (
    TABLE_COLOR,
    TABLE_TOP_Z_TORSO_M,
    Task,
    TaskConfig,
    WorldView,
    pose_xyz_yaw,
    register_task,
)

logger = logging.getLogger(__name__)

#: Peg half extents (m): 4 x 4 cm cross-section, 10 cm tall.
PEG_HALF_M = (0.020, 0.020, 0.05)
PEG_MASS_KG = 0.1
#: Clearance between peg and hole wall on each side (m).
HOLE_CLEARANCE_M = 0.003
HOLE_DEPTH_M = 0.05
TABLE_THICKNESS_M = 0.04
PEG_MARKER_IDS = (20, 22)
HOLE_MARKER_ID = 21
#: Table extent in the torso frame (m).
TABLE_X_M = (0.40, 1.00)
TABLE_HALF_WIDTH_M = 0.60
#: Sampler ranges (torso frame).
PEG_X_M = (0.48, 0.60)
PEG_Y_M = (0.10, 0.28)
HOLE_X_M = (0.50, 0.62)
HOLE_Y_M = (-0.14, 0.02)
MAX_RESTING_SPEED_M_S = 0.02
MAX_TILT_RAD = np.radians(10.0)

#: Missed insertions of the teacher in ``paper-1`` .. ``paper-11`` (the paper: 3 clean, 8 retrying).
PAPER_DEMO_MISSES = (1, 0, 2, 3, 1, 0, 2, 3, 1, 0, 2)
#: Seed of the positions of ``paper-1`` .. ``paper-11`` (each drawn within the sampler's ranges).
PAPER_DEMO_SEED = 2014

#: Hole marker placement: centred this far in front of the hole centre (towards the robot, m).
HOLE_MARKER_OFFSET_X_M = -0.06
HOLE_MARKER_SIZE_M = 0.04


def hole_half_extents_m() -> tuple[float, float]:
    return PEG_HALF_M[0] + HOLE_CLEARANCE_M, PEG_HALF_M[1] + HOLE_CLEARANCE_M


def _table_with_hole(hole: np.ndarray) -> ObjectSpec:
    """The table top as four slabs around the hole, a plate under it, and a marker.

    The object frame is the hole frame: at the hole centre on the table surface, z up."""
    hx, hy = hole_half_extents_m()
    yaw = float(np.arctan2(hole[1, 0], hole[0, 0]))
    if abs(yaw) > 1e-9:
        raise ValueError("the hole is axis-aligned with the table")
    cx, cy = hole[0, 3], hole[1, 3]
    x0, x1 = TABLE_X_M
    y0, y1 = -TABLE_HALF_WIDTH_M, TABLE_HALF_WIDTH_M
    z_mid = -0.5 * TABLE_THICKNESS_M

    def slab(xa: float, xb: float, ya: float, yb: float) -> BoxPart:
        pose = np.eye(4)
        pose[:3, 3] = (0.5 * (xa + xb) - cx, 0.5 * (ya + yb) - cy, z_mid)
        return BoxPart((0.5 * (xb - xa), 0.5 * (yb - ya), 0.5 * TABLE_THICKNESS_M), object_from_box=pose)

    plate = np.eye(4)
    plate[2, 3] = -HOLE_DEPTH_M - 0.005
    boxes = (
        slab(x0, cx - hx, y0, y1),  # in front of the hole (robot side)
        slab(cx + hx, x1, y0, y1),  # behind
        slab(cx - hx, cx + hx, y0, cy - hy),  # right of it
        slab(cx - hx, cx + hx, cy + hy, y1),  # left of it
        BoxPart((hx + 0.02, hy + 0.02, 0.005), object_from_box=plate, color_rgba=(0.3, 0.3, 0.3, 1.0)),
    )
    marker = face_marker(
        marker_id=HOLE_MARKER_ID, size_m=HOLE_MARKER_SIZE_M, face="+z", half_extents_m=(0.0, 0.0, 0.0),
        offset_m=(HOLE_MARKER_OFFSET_X_M, 0.0),
    )
    return ObjectSpec(name="table", boxes=boxes, color_rgba=TABLE_COLOR, torso_from_object=hole, fiducials=(marker,))


@register_task("peg-in-hole")
class PegInHoleTask(Task):
    """See the module docstring."""

    version = 1

    def _config(self, name: str, peg_xy: tuple[float, float], hole_xy: tuple[float, float], *,
                seed: int | None, speed: float = 1.0, params: dict | None = None) -> TaskConfig:
        return TaskConfig(
            task=self.name,
            name=name,
            seed=seed,
            object_poses={
                "peg": pose_xyz_yaw(peg_xy[0], peg_xy[1], TABLE_TOP_Z_TORSO_M + PEG_HALF_M[2]),
                "hole": pose_xyz_yaw(hole_xy[0], hole_xy[1], TABLE_TOP_Z_TORSO_M),
            },
            teacher_speed=speed,
            arm="left",
            params=params or {},
        )

    def named_configurations(self) -> dict[str, TaskConfig]:
        named = {
            "demo-1": self._config("demo-1", (0.52, 0.20), (0.56, -0.06), seed=None),
            "demo-2": self._config("demo-2", (0.56, 0.14), (0.52, -0.10), seed=None),
            "demo-3": self._config("demo-3", (0.50, 0.24), (0.60, -0.02), seed=None),
        }
        for k, misses in enumerate(PAPER_DEMO_MISSES, start=1):
            rng = np.random.default_rng([PAPER_DEMO_SEED, k])
            peg = (float(rng.uniform(*PEG_X_M)), float(rng.uniform(*PEG_Y_M)))
            hole = (float(rng.uniform(*HOLE_X_M)), float(rng.uniform(*HOLE_Y_M)))
            named[f"paper-{k}"] = self._config(f"paper-{k}", peg, hole, seed=None, params={"missed_insertions": misses})
        return named

    def configuration_sets(self) -> dict[str, tuple[str, ...]]:
        sets = super().configuration_sets()
        sets["demo"] = ("demo-1", "demo-2", "demo-3")
        sets["paper-demos"] = tuple(f"paper-{k}" for k in range(1, len(PAPER_DEMO_MISSES) + 1))
        return sets

    def sample(self, seed: int) -> TaskConfig:
        rng = np.random.default_rng(seed)
        peg = (float(rng.uniform(*PEG_X_M)), float(rng.uniform(*PEG_Y_M)))
        hole = (float(rng.uniform(*HOLE_X_M)), float(rng.uniform(*HOLE_Y_M)))
        return self._config(f"seed-{seed}", peg, hole, seed=seed)

    def objects(self, config: TaskConfig) -> list[ObjectSpec]:
        return [
            _table_with_hole(config.pose("hole")),
            marked_box(
                name="peg",
                half_extents_m=PEG_HALF_M,
                color_rgba=(0.2, 0.35, 0.85, 1.0),
                torso_from_object=config.pose("peg"),
                mass_kg=PEG_MASS_KG,
                marker_ids=PEG_MARKER_IDS,
                marker_size_m=0.03,
                marker_offsets_m=((0.0, 0.0), (0.0, 0.025)),
            ),
        ]

    def ground_truth_objects(self, config: TaskConfig) -> tuple[str, ...]:
        return ("peg", "table")

    def success(self, world: WorldView, config: TaskConfig) -> bool:
        peg = world.object_pose("peg")
        hole = config.pose("hole")
        offset = np.linalg.inv(hole) @ peg[:, 3]
        hx, hy = hole_half_extents_m()
        inside_xy = abs(offset[0]) <= hx and abs(offset[1]) <= hy
        bottom_depth = -(offset[2] - PEG_HALF_M[2])
        inserted = bottom_depth >= 0.5 * HOLE_DEPTH_M
        tilt = float(np.arccos(np.clip(peg[2, 2], -1.0, 1.0)))
        speed = float(np.linalg.norm(world.object_velocity("peg")[0]))
        held = world.in_contact("peg", "gripper:left") or world.in_contact("peg", "gripper:right")
        return bool(inside_xy and inserted and tilt <= MAX_TILT_RAD and speed <= MAX_RESTING_SPEED_M_S and not held)
