"""``pick-place``: put the small red block on top of the larger green block.

Objects: a 4.5 cm red cube (0.1 kg) and a 7 cm green cube (0.3 kg) on the table, each with
an ArUco marker on its top face and on its face towards the robot (-x). Success: the red
block rests on the green block's top face, still, and no gripper touches it.

Configurations: ``demo-1`` .. ``demo-5`` as in the paper's Figure 4 (the 1st and 5th share
a layout; the 5th is demonstrated faster) and ``seed-<n>`` from the sampler.
"""

from __future__ import annotations

import logging

import numpy as np

from sim.objects import ObjectSpec, marked_box
from sim.tasks.base import (
    TABLE_TOP_Z_TORSO_M,
    Task,
    TaskConfig,
    WorldView,
    pose_xyz_yaw,
    register_task,
    sample_separated_xy,
    table_spec,
)

logger = logging.getLogger(__name__)

RED_HALF_M = 0.0225
GREEN_HALF_M = 0.035
RED_MASS_KG = 0.1
GREEN_MASS_KG = 0.3
RED_MARKER_IDS = (0, 1)
GREEN_MARKER_IDS = (10, 11)

#: Sampler region (torso frame, m) and limits.
X_RANGE_M = (0.48, 0.64)
Y_RANGE_M = (-0.15, 0.25)
YAW_RANGE_RAD = (-0.5, 0.5)
MIN_SEPARATION_M = 0.15
#: Predicate tolerances.
STACK_HEIGHT_TOLERANCE_M = 0.008
MAX_RESTING_SPEED_M_S = 0.02

#: (red x, y, yaw), (green x, y, yaw), teacher speed: the Figure 4 demonstration set.
_DEMOS: dict[str, tuple[tuple[float, float, float], tuple[float, float, float], float]] = {
    "demo-1": ((0.55, 0.18, 0.0), (0.60, -0.08, 0.0), 1.0),
    "demo-2": ((0.50, -0.06, 0.3), (0.61, 0.20, -0.2), 1.0),
    "demo-3": ((0.62, 0.22, -0.25), (0.50, 0.02, 0.15), 1.0),
    "demo-4": ((0.60, -0.12, 0.1), (0.52, 0.14, 0.35), 1.0),
    "demo-5": ((0.55, 0.18, 0.0), (0.60, -0.08, 0.0), 1.6),
}


def _block_pose(x: float, y: float, yaw: float, half: float) -> np.ndarray:
    return pose_xyz_yaw(x, y, TABLE_TOP_Z_TORSO_M + half, yaw)


@register_task("pick-place")
class PickPlaceTask(Task):
    """See the module docstring."""

    version = 1

    def _config(self, name: str, red: tuple[float, float, float], green: tuple[float, float, float],
                *, seed: int | None, speed: float) -> TaskConfig:
        return TaskConfig(
            task=self.name,
            name=name,
            seed=seed,
            object_poses={
                "red_block": _block_pose(*red, RED_HALF_M),
                "green_block": _block_pose(*green, GREEN_HALF_M),
            },
            teacher_speed=speed,
            arm="left",
        )

    def named_configurations(self) -> dict[str, TaskConfig]:
        return {name: self._config(name, red, green, seed=None, speed=speed) for name, (red, green, speed) in _DEMOS.items()}

    def configuration_sets(self) -> dict[str, tuple[str, ...]]:
        sets = super().configuration_sets()
        sets["demo"] = tuple(_DEMOS)
        return sets

    def sample(self, seed: int) -> TaskConfig:
        rng = np.random.default_rng(seed)
        xy = sample_separated_xy(rng, n=2, x_range=X_RANGE_M, y_range=Y_RANGE_M, min_separation_m=MIN_SEPARATION_M)
        yaw = rng.uniform(*YAW_RANGE_RAD, size=2)
        return self._config(
            f"seed-{seed}", (xy[0, 0], xy[0, 1], yaw[0]), (xy[1, 0], xy[1, 1], yaw[1]), seed=seed, speed=1.0
        )

    def objects(self, config: TaskConfig) -> list[ObjectSpec]:
        return [
            table_spec(),
            marked_box(
                name="red_block",
                half_extents_m=(RED_HALF_M,) * 3,
                color_rgba=(0.85, 0.1, 0.1, 1.0),
                torso_from_object=config.pose("red_block"),
                mass_kg=RED_MASS_KG,
                marker_ids=RED_MARKER_IDS,
                marker_size_m=0.033,
            ),
            marked_box(
                name="green_block",
                half_extents_m=(GREEN_HALF_M,) * 3,
                color_rgba=(0.1, 0.7, 0.15, 1.0),
                torso_from_object=config.pose("green_block"),
                mass_kg=GREEN_MASS_KG,
                marker_ids=GREEN_MARKER_IDS,
                marker_size_m=0.05,
            ),
        ]

    def success(self, world: WorldView, config: TaskConfig) -> bool:
        red = world.object_pose("red_block")
        green = world.object_pose("green_block")
        offset_in_green = np.linalg.inv(green) @ red[:, 3]
        on_top = abs(offset_in_green[2] - (GREEN_HALF_M + RED_HALF_M)) <= STACK_HEIGHT_TOLERANCE_M
        centred = bool(np.all(np.abs(offset_in_green[:2]) <= GREEN_HALF_M))
        speed = float(np.linalg.norm(world.object_velocity("red_block")[0]))
        held = world.in_contact("red_block", "gripper:left") or world.in_contact("red_block", "gripper:right")
        touching = world.in_contact("red_block", "green_block")
        return bool(on_top and centred and touching and speed <= MAX_RESTING_SPEED_M_S and not held)
