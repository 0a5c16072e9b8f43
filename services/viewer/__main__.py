"""The viewer: draws everything it can from the bus into a Rerun recording.

Rerun is a display, never in the control path: an explicit recording stream whose recording
id is the session id, so several processes (or a replay, or ``lfd view`` over the session's
MCAP file) merge into one view. The layout is :func:`services.viewer.blueprint.blueprint`.
"""

from __future__ import annotations

import argparse
import logging
import os
from pathlib import Path

import rerun as rr

from schemas.topics import consumed_by
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.node import Node
from services.bus.signals import stop_on_signals
from services.viewer.blueprint import blueprint
from services.viewer.config import ViewerConfig
from services.viewer.draw import DRAWN_TOPICS
from services.viewer.session import APPLICATION_ID, SessionView, make_drawer

log = logging.getLogger("viewer")


def open_recording(cfg: ViewerConfig) -> rr.RecordingStream:
    """The session's recording stream with its sink: a native viewer, the web viewer, or a file."""
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=cfg.bus.session_id)
    if cfg.connect_url:
        rec.connect_grpc(cfg.connect_url, default_blueprint=blueprint())
    elif cfg.serve_web:
        url = rec.serve_grpc(default_blueprint=blueprint())
        rr.serve_web_viewer(web_port=cfg.web_port, open_browser=False, connect_to=url)
        log.info("web viewer on http://127.0.0.1:%d (data %s)", cfg.web_port, url)
    else:
        path = cfg.save_path or Path(os.environ.get("LFD_LOG_DIR", "logs")) / f"{cfg.bus.session_id}.rrd"
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(path, default_blueprint=blueprint())
        log.info("writing %s (open it with: rerun %s)", path, path)
    return rec


def main(cfg: ViewerConfig) -> None:
    stop = stop_on_signals()
    drawer = make_drawer(
        object_shapes=cfg.object_shapes, marker_map=cfg.marker_map, images=cfg.images, robot=cfg.robot, robot_rate_hz=cfg.robot_rate_hz
    )
    view = SessionView(open_recording(cfg), drawer)
    view.start()
    try:
        with Node("viewer", cfg.bus) as node:
            # what it draws (of everything the topic table gives the viewer): the clock, joint
            # commands and teleop targets at 100 Hz would only be decoded to be dropped
            inbox = node.inbox([t for t in consumed_by("viewer") if t in DRAWN_TOPICS])
            for _topic, msg in inbox.messages(stop):
                view.feed(msg)
    finally:
        view.close()
        log.info("viewer stopped after %d entities logged", view.logged)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.viewer", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    parser.add_argument("--save", type=Path, help="write the recording to this .rrd file (default logs/<session>.rrd)")
    parser.add_argument("--serve", action="store_true", help="serve the web viewer")
    parser.add_argument("--web-port", type=int, default=9090)
    parser.add_argument("--viewer-url", help="stream to a native viewer at this URL (rerun+http://127.0.0.1:9876/proxy)")
    parser.add_argument("--no-images", action="store_true", help="leave the camera frames out")
    parser.add_argument("--no-robot", action="store_true", help="tool frames only, no PR2 model")
    parser.add_argument("--robot-rate", type=float, default=25.0, help="re-pose the robot at most this often (Hz of sim time)")
    parser.add_argument("--object-shapes", type=Path, default=ViewerConfig().object_shapes, help="object boxes (lfd markers --shapes)")
    parser.add_argument("--marker-map", type=Path, default=ViewerConfig().marker_map, help="marker map, for marker outlines (lfd markers)")
    args = parser.parse_args()
    setup_logging(args)
    try:
        main(
            ViewerConfig(
                bus=bus_config_from_args(args),
                save_path=args.save,
                serve_web=args.serve,
                web_port=args.web_port,
                connect_url=args.viewer_url,
                images=not args.no_images,
                robot=not args.no_robot,
                robot_rate_hz=args.robot_rate,
                object_shapes=args.object_shapes,
                marker_map=args.marker_map,
            )
        )
    except BusError as exc:
        raise SystemExit(f"viewer: {exc}") from None
