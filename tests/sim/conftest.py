"""Shared, expensive fixtures of the sim tests: one kinematics model, one world with a camera
(the first render compiles shaders for several seconds), one world without."""

from __future__ import annotations

import pytest

from robot.kinematics import Pr2Kinematics
from sim.world import World


@pytest.fixture(scope="session")
def kinematics() -> Pr2Kinematics:
    return Pr2Kinematics()


@pytest.fixture(scope="session")
def camera_world() -> World:
    world = World()
    world.reset("pick-place", config="demo-1")
    return world


@pytest.fixture(scope="session")
def physics_world() -> World:
    world = World(camera=None)
    world.reset("pick-place", config="demo-1")
    return world
