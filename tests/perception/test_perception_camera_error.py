"""The ``camera_error`` sim control in a SAPIEN render: perception places every object it sees
as far off as the head camera's reported position, the robot's own state stays true, and a
reset (or a zero error) clears it; the sim control and the teleop command refuse a large one."""

import argparse

import numpy as np
import pytest

from schemas.messages import SimControl
from services.perception.config import PerceptionConfig, parse_marker_map
from services.perception.pipeline import PerceptionPipeline
from services.simulator.core import SimulatorCore
from sim.errors import SimError
from sim.marker_map import marker_map_document
from sim.world import World
from tests.perception.sim_views import seen_positions

ERROR_M = (0.02, -0.01, 0.0)


def test_a_camera_error_moves_what_perception_sees_and_nothing_else():
    world = World()
    try:
        core = SimulatorCore(world)
        core.reset("peg-in-hole", config="demo-1")
        document = parse_marker_map(marker_map_document("peg-in-hole"))
        true = seen_positions(core, PerceptionPipeline(PerceptionConfig(marker_map=document)))
        assert {"peg", "table"} <= set(true)
        tool = core.robot_state_message().left.torso_from_tool
        core.set_camera_error(ERROR_M)
        off = seen_positions(core, PerceptionPipeline(PerceptionConfig(marker_map=document)))
        for name in ("peg", "table"):
            np.testing.assert_allclose(off[name] - true[name], ERROR_M, atol=0.004, err_msg=name)
        np.testing.assert_allclose(core.robot_state_message().left.torso_from_tool.position.as_list(), tool.position.as_list(), atol=1e-3)
        core.reset("peg-in-hole", config="demo-1")
        assert core.camera_error_m == (0.0, 0.0, 0.0), "a reset clears it"
        again = seen_positions(core, PerceptionPipeline(PerceptionConfig(marker_map=document)))
        np.testing.assert_allclose(again["table"], true["table"], atol=0.004)
        with pytest.raises(SimError, match="at most 5 cm"):
            core.set_camera_error((0.06, 0.0, 0.0))
    finally:
        world.close()


def test_the_sim_control_and_the_teleop_command_refuse_a_large_camera_error(capsys):
    from tools.teleop_cmd import _sim

    with pytest.raises(ValueError, match="at most 5 cm"):
        SimControl(stamp_ns=0, command="camera_error", offset_m=(0.0, 0.0, 0.051))
    with pytest.raises(ValueError, match="needs the offset_m"):
        SimControl(stamp_ns=0, command="camera_error")
    assert SimControl(stamp_ns=0, command="camera_error", offset_m=(0.0, 0.0, 0.0)).offset_m == (0.0, 0.0, 0.0), "zero clears"

    class _Client:
        sent: list = []

        def sim_control(self, msg):
            self.sent.append(msg)
            return msg

    client = _Client()
    ok = argparse.Namespace(command="camera-error", task=None, config=None, seed=None, steps=1, mode=None, object=None, offset=[0.02, 0.0, 0.0])
    assert _sim(client, ok) == 0 and client.sent[-1].command == "camera_error" and client.sent[-1].offset_m == (0.02, 0.0, 0.0)
    assert _sim(client, argparse.Namespace(**{**vars(ok), "offset": [0.0, 0.06, 0.0]})) == 2 and len(client.sent) == 1
    assert "at most 5 cm" in capsys.readouterr().err
