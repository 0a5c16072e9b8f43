"""The ``object_error`` perception control in a SAPIEN render: perception places the one object
named that far off and everything else where it is (the peg-in-hole experiment's miss that
aiming the held peg cannot cancel); zero clears it; the message and the teleop command refuse
a large one."""

import argparse

import numpy as np
import pytest

from schemas.messages import PerceptionControl
from services.perception.config import PerceptionConfig, parse_marker_map
from services.perception.pipeline import PerceptionPipeline
from services.simulator.core import SimulatorCore
from sim.marker_map import marker_map_document
from sim.world import World
from tests.perception.sim_views import seen_positions

ERROR_M = (0.02, -0.01, 0.0)


def test_an_object_error_moves_that_object_and_nothing_else():
    world = World()
    try:
        core = SimulatorCore(world)
        core.reset("peg-in-hole", config="demo-1")
        pipeline = PerceptionPipeline(PerceptionConfig(marker_map=parse_marker_map(marker_map_document("peg-in-hole"))))
        true = seen_positions(core, pipeline, frames=3)
        assert {"peg", "table"} <= set(true)
        pipeline.control(PerceptionControl(stamp_ns=0, command="object_error", object="table", offset_m=ERROR_M))
        off = seen_positions(core, pipeline, frames=3)
        np.testing.assert_allclose(off["table"] - true["table"], ERROR_M, atol=0.004)
        np.testing.assert_allclose(off["peg"], true["peg"], atol=0.004, err_msg="the other objects are seen where they are")
        pipeline.control(PerceptionControl(stamp_ns=0, command="object_error", object="table", offset_m=(0.0, 0.0, 0.0)))
        assert not pipeline.object_error_m, "zero clears it"
        again = seen_positions(core, pipeline, frames=3)
        np.testing.assert_allclose(again["table"], true["table"], atol=0.004)
    finally:
        world.close()


def test_the_message_and_the_teleop_command_refuse_a_large_object_error(capsys):
    from tools.teleop_cmd import _perception

    with pytest.raises(ValueError, match="at most 5 cm"):
        PerceptionControl(stamp_ns=0, command="object_error", object="table", offset_m=(0.0, 0.0, 0.051))
    with pytest.raises(ValueError):
        PerceptionControl(stamp_ns=0, command="object_error", object="", offset_m=(0.0, 0.0, 0.0))

    class _Client:
        sent: list = []

        def perception_control(self, msg):
            self.sent.append(msg)
            return msg

    client = _Client()
    ok = argparse.Namespace(command="object-error", object="table", offset=[0.02, 0.0, 0.0])
    assert _perception(client, ok) == 0 and client.sent[-1].object == "table" and client.sent[-1].offset_m == (0.02, 0.0, 0.0)
    assert _perception(client, argparse.Namespace(**{**vars(ok), "offset": [0.0, 0.06, 0.0]})) == 2 and len(client.sent) == 1
    assert "at most 5 cm" in capsys.readouterr().err
