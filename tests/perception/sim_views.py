"""What the perception pipeline reports of a simulated scene, for the injected-error tests."""

from __future__ import annotations

import numpy as np

from services.perception.pipeline import PerceptionPipeline
from services.simulator.core import SimulatorCore


def seen_positions(core: SimulatorCore, pipeline: PerceptionPipeline, frames: int = 2) -> dict[str, np.ndarray]:
    """The visible objects' positions (torso frame, m) after ``frames`` head-camera frames, 5
    ticks apart: a first sighting is confirmed by the next frame, a jump followed within a frame
    or two."""
    out = {}
    for _ in range(frames):
        out = {o.name: np.array(o.torso_from_object.position.as_list()) for o in pipeline.process(core.camera_message()).objects if o.visible}
        core.world.step(ticks=5)
    return out
