"""Occlusion by the robot's own arm in a SAPIEN render: the hidden object keeps its last pose,
flagged not visible, with a decaying confidence; the other object stays tracked."""

import numpy as np

from robot.kinematics import TOP_DOWN_SEED, Pr2Kinematics
from services.perception.config import PerceptionConfig, parse_marker_map
from services.perception.pipeline import PerceptionPipeline
from services.simulator.core import SimulatorCore
from sim.marker_map import marker_map_document
from sim.world import JointTargets, World


def test_arm_over_the_block_occludes_it():
    world = World()
    try:
        core = SimulatorCore(world)
        core.reset("pick-place", config="demo-1")
        pipeline = PerceptionPipeline(PerceptionConfig(marker_map=parse_marker_map(marker_map_document("pick-place"))))
        for _ in range(2):  # a first sighting is confirmed by the next frame
            seen = {o.name: o for o in pipeline.process(core.camera_message()).objects}
            world.step(ticks=5)
        assert seen["red_block"].visible and seen["green_block"].visible
        before = seen["red_block"]

        kin = Pr2Kinematics()
        hover = kin.torso_from_tool("left", TOP_DOWN_SEED["left"]).copy()
        hover[:3, 3] = world.object_pose("red_block")[:3, 3] + [0.0, 0.0, 0.10]
        ik = kin.solve_ik("left", hover, seed_rad=TOP_DOWN_SEED["left"])
        assert ik.position_error_m < 0.02
        world.step(JointTargets.for_arm("left", ik.joint_positions_rad), ticks=300)

        after = {o.name: o for o in pipeline.process(core.camera_message()).objects}
        red, green = after["red_block"], after["green_block"]
        assert not red.visible
        assert red.torso_from_object == before.torso_from_object, "the last pose is kept, not invented"
        assert red.last_seen_ns == before.last_seen_ns
        assert red.confidence < before.confidence
        assert green.visible and green.last_seen_ns > before.last_seen_ns
        assert np.isfinite(green.confidence)
    finally:
        world.close()
