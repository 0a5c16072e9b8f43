"""Shared, expensive fixtures of the sim tests: one kinematics model, one world with a camera
(the first render compiles shaders for several seconds), one world without.

The two World objects live for the session, but no test sees what another left in them:
``physics_world`` and ``camera_world`` hand each test its world freshly reset to
:data:`START` (``World.reset`` rebuilds the whole scene: robot at home, time 0, the task's
objects and state anew). Module-scoped fixtures that need a world take
``shared_physics_world`` / ``shared_camera_world``, reset it themselves and keep only data
(a run's outcome, a rendered frame with the poses it was rendered at), never the world.
"""

from __future__ import annotations

import pytest

from robot.kinematics import Pr2Kinematics
from sim.world import World

#: what every test's world is reset to: (task, configuration)
START = ("pick-place", "demo-1")


@pytest.fixture(scope="session")
def kinematics() -> Pr2Kinematics:
    return Pr2Kinematics()


@pytest.fixture(scope="session")
def shared_camera_world() -> World:
    return World()


@pytest.fixture(scope="session")
def shared_physics_world() -> World:
    return World(camera=None)


@pytest.fixture
def camera_world(shared_camera_world: World) -> World:
    shared_camera_world.reset(START[0], config=START[1])
    return shared_camera_world


@pytest.fixture
def physics_world(shared_physics_world: World) -> World:
    shared_physics_world.reset(START[0], config=START[1])
    return shared_physics_world
