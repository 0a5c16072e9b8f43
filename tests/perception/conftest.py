"""Shared fixtures of the perception tests: a marker map, a PR2-like camera pose, pipelines.

Test modules cannot import this file (pytest's importlib mode), so constants travel as fixtures.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from robot.transforms import make_transform
from services.perception.config import PerceptionConfig, parse_marker_map
from services.perception.pipeline import PerceptionPipeline

#: "box" carries marker 3 at its origin and marker 4 offset 9 cm along its x axis; "cup" marker 7.
MARKER_MAP = {
    "box": [
        {"id": 3, "side_m": 0.05},
        {"id": 4, "side_m": 0.05, "object_from_marker": [0.09, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]},
    ],
    "cup": [{"id": 7, "side_m": 0.04}],
}


@pytest.fixture
def scene() -> SimpleNamespace:
    """Constants of the synthetic scenes."""
    # a PR2-like head camera: 0.42 m above the torso origin, looking forward and 51 degrees down
    camera_rotation = Rotation.from_euler("ZX", [-90.0, -141.0], degrees=True).as_matrix()
    return SimpleNamespace(
        marker_map=MARKER_MAP,
        torso_from_camera=make_transform(camera_rotation, np.array([0.14, 0.03, 0.42])),
        box_from_marker4=make_transform(np.eye(3), np.array([0.09, 0.0, 0.0])),
        frame_period_ns=200_000_000,  # 5 Hz
    )


@pytest.fixture
def perception_config() -> PerceptionConfig:
    return PerceptionConfig(marker_map=parse_marker_map(MARKER_MAP))


@pytest.fixture
def pipeline(perception_config: PerceptionConfig) -> PerceptionPipeline:
    return PerceptionPipeline(perception_config)
