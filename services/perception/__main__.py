"""The perception service: head-camera images in, object poses out.

``python -m services.perception [--marker-map FILE] [--config FILE] [--connect ENDPOINT]``

Images (and an experiment's :class:`~schemas.messages.PerceptionControl`) are taken from one
ordered inbox and processed on this thread, one :class:`~schemas.messages.ObjectPoses` per
image, stamped with the image's stamp: the output is a function of the ordered input stream,
so replaying a recording's images and controls reproduces it.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from schemas import topics
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.node import Node
from services.bus.signals import stop_on_signals
from services.perception.config import PerceptionConfig, load_config, parse_marker_map
from services.perception.errors import PerceptionConfigError, PerceptionError
from services.perception.pipeline import PerceptionPipeline

log = logging.getLogger("perception")


def main(cfg: PerceptionConfig) -> None:
    """Run until SIGINT or SIGTERM. Teardown: the inbox stops, then the node closes its
    subscribers, publishers and session (in :meth:`Node.close`)."""
    stop = stop_on_signals()
    pipeline = PerceptionPipeline(cfg)
    log.info(
        "%d objects, %d markers (%s)",
        len(cfg.marker_map),
        len(pipeline.marker_owner),
        ", ".join(f"{name}: {[m.id for m in markers]}" for name, markers in sorted(cfg.marker_map.items())) or "none",
    )
    with Node("perception", cfg.bus) as node:
        publisher = node.publisher(topics.OBJECT_POSES)
        inbox = node.inbox(topics.consumed_by("perception"))
        for topic, message in inbox.messages(stop):
            if topic is topics.HEAD_IMAGE:
                publisher.publish(pipeline.process(message))
            elif topic is topics.PERCEPTION_CONTROL:
                pipeline.control(message)
                log.info("object error: %s %s m", message.object, list(message.offset_m))
    problems = dict(pipeline.problems.counts)
    log.info("stopped after %d images; bad input: %s", pipeline.frames, problems or "none")


def _marker_map_file(path: Path) -> dict:
    try:
        text = path.read_text()
    except OSError as exc:
        raise PerceptionConfigError(f"cannot read marker map {path}: {exc.strerror}") from None
    try:
        if path.suffix in {".yaml", ".yml"}:
            import yaml

            raw = yaml.safe_load(text)
        else:
            raw = json.loads(text)
    except Exception as exc:  # json and yaml raise different families
        raise PerceptionConfigError(f"cannot parse marker map {path}: {str(exc).splitlines()[0]}") from None
    if not isinstance(raw, dict):
        raise PerceptionConfigError(f"marker map {path} must map object names to marker lists")
    return parse_marker_map(raw)


def config_from_args(args: argparse.Namespace) -> PerceptionConfig:
    """The config file (or defaults), the bus flags, and the marker map from ``--marker-map``
    (else the config file's). Without one, every detected marker counts as unknown."""
    overrides: dict = {"bus": bus_config_from_args(args)}
    if args.marker_map is not None:
        overrides["marker_map"] = _marker_map_file(args.marker_map)
    cfg = load_config(args.config, **overrides)
    if not cfg.marker_map:
        log.warning("no marker map (give --marker-map FILE, e.g. deploy/marker-map.json): every detected marker will count as unknown")
    return cfg


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m services.perception", description=__doc__.splitlines()[0])
    parser.add_argument("--config", type=Path, metavar="FILE", help="PerceptionConfig as JSON or YAML")
    parser.add_argument(
        "--marker-map", type=Path, metavar="FILE", help="which object carries which marker, as JSON or YAML (lfd markers writes one)"
    )
    add_bus_args(parser)
    return parser


if __name__ == "__main__":
    arguments = _parser().parse_args()
    setup_logging(arguments)
    try:
        main(config_from_args(arguments))
    except (PerceptionError, BusError) as exc:
        print(f"perception: {exc}", file=sys.stderr)
        raise SystemExit(1) from None
