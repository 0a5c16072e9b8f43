"""One Rerun recording per session: the recording stream, its blueprint, the robot model, and
the messages drawn into it on the ``sim_time`` timeline.

The recording's application id is ``lfd`` and its recording id the session id, so every
process that draws a session (the live viewer, ``lfd view`` over the session's MCAP file, a
replay) lands in the same recording and Rerun merges them into one view.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from pathlib import Path

import rerun as rr

from schemas import messages as m
from services.viewer.blueprint import blueprint
from services.viewer.draw import TIMELINE, Drawer, at_time
from services.viewer.robot import RobotModel
from services.viewer.scene import MarkerMap, ObjectShapes

log = logging.getLogger(__name__)

APPLICATION_ID = "lfd"


def make_drawer(
    *,
    object_shapes: Path | None,
    marker_map: Path | None,
    images: bool = True,
    robot: bool = True,
    robot_rate_hz: float = 25.0,
) -> Drawer:
    """A :class:`Drawer` with the PR2 model (unless ``robot`` is False) and the scene files."""
    return Drawer(
        robot=RobotModel() if robot else None,
        shapes=ObjectShapes.load(object_shapes),
        markers=MarkerMap.load(marker_map),
        images=images,
        robot_rate_hz=robot_rate_hz,
    )


class SessionView:
    """Draws messages into ``rec`` (a recording stream whose sink is already set)."""

    def __init__(self, rec: rr.RecordingStream, drawer: Drawer) -> None:
        self.rec = rec
        self.drawer = drawer
        self.logged = 0
        self._started = False

    def start(self) -> None:
        """The static part: view coordinates and, with a robot model, the PR2's URDF."""
        if self._started:
            return
        self._started = True
        for path, archetype in self.drawer.static():
            self.rec.log(path, archetype, static=True)
        if self.drawer.poser is not None:
            # Rerun's URDF importer: meshes under /pr2, link frames, joint origins on /tf_static
            self.rec.log_file_from_path(self.drawer.poser.model.urdf_path, static=True)

    def feed(self, msg: m.Message) -> None:
        """Draw one message at its sim time."""
        self.start()
        stamp = msg.stamp_ns
        self.rec.set_time(TIMELINE, duration=stamp * 1e-9)
        for item in self.drawer.draw(msg):
            when = at_time(item)
            if when is not None:
                self.rec.set_time(TIMELINE, duration=when * 1e-9)
            path, archetype = item
            self.rec.log(path, archetype)
            if when is not None:
                self.rec.set_time(TIMELINE, duration=stamp * 1e-9)
            self.logged += 1

    def feed_all(self, messages: Iterable[m.Message]) -> None:
        for msg in messages:
            self.feed(msg)

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()


def saving_recording(session_id: str, path: Path) -> rr.RecordingStream:
    """A recording of ``session_id`` written to ``path`` (.rrd), with the blueprint."""
    path.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=session_id)
    rec.save(path, default_blueprint=blueprint())
    return rec
