"""The viewer: draws everything it can from the bus into a Rerun recording.

Rerun is a display, never in the control path: an explicit recording stream whose recording
id is the session id, so several processes (or a replay) merge into one view.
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
from services.viewer.config import ViewerConfig
from services.viewer.draw import TIMELINE, draw

log = logging.getLogger("viewer")


def main(cfg: ViewerConfig) -> None:
    stop = stop_on_signals()
    rec = rr.RecordingStream("lfd", recording_id=cfg.bus.session_id)
    if cfg.connect_url:
        rec.connect_grpc(cfg.connect_url)
    elif cfg.serve_web:
        url = rec.serve_grpc()
        rr.serve_web_viewer(web_port=cfg.web_port, open_browser=False, connect_to=url)
        log.info("web viewer on http://127.0.0.1:%d (data %s)", cfg.web_port, url)
    else:
        path = cfg.save_path or Path(os.environ.get("LFD_LOG_DIR", "logs")) / f"{cfg.bus.session_id}.rrd"
        path.parent.mkdir(parents=True, exist_ok=True)
        rec.save(path)
        log.info("writing %s", path)
    drawn = 0
    try:
        with Node("viewer", cfg.bus) as node:
            inbox = node.inbox(consumed_by("viewer"))
            for _topic, msg in inbox.messages(stop):
                rec.set_time(TIMELINE, duration=msg.stamp_ns * 1e-9)
                for path, archetype in draw(msg, images=cfg.images):
                    rec.log(path, archetype)
                    drawn += 1
    finally:
        rec.flush()
        rec.disconnect()
        log.info("viewer stopped after %d entities logged", drawn)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.viewer", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    parser.add_argument("--save", type=Path, help="write the recording to this .rrd file")
    parser.add_argument("--serve", action="store_true", help="serve the web viewer")
    parser.add_argument("--web-port", type=int, default=9090)
    parser.add_argument("--viewer-url", help="stream to a native viewer at this URL")
    parser.add_argument("--no-images", action="store_true")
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
            )
        )
    except BusError as exc:
        raise SystemExit(f"viewer: {exc}") from None
