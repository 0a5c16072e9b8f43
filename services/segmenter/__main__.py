"""The segmenter service: wires :class:`services.segmenter.service.SegmenterCore` to the bus.

One thread takes the inbox in bus order (robot state, object poses, teleop events, segment
requests) and publishes what the core emits; a stop (SIGINT / SIGTERM) cancels a running
segmentation, which is reported failed.
"""

from __future__ import annotations

import argparse
import logging

from schemas import topics as T
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.node import Node
from services.bus.signals import stop_on_signals
from services.segmenter.config import SegmenterConfig
from services.segmenter.service import SegmenterCore

log = logging.getLogger("segmenter")


def main(cfg: SegmenterConfig) -> None:
    stop = stop_on_signals()
    with Node("segmenter", cfg.bus) as node:
        publishers = {t.key: node.publisher(t) for t in (T.DEMONSTRATION, T.SEGMENTER_PROGRESS, T.SEGMENTATION)}
        core = SegmenterCore(cfg, emit=lambda topic, msg: publishers[topic.key].publish(msg), stop=stop)
        inbox = node.inbox(T.consumed_by("segmenter"))
        log.info("segmenter ready")
        for _topic, msg in inbox.messages(stop):
            core.handle(msg)
    log.info("segmenter stopped")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.segmenter", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    parser.add_argument("--seed", type=int, default=0, help="run seed when a request gives none")
    cfg = SegmenterConfig()
    parser.add_argument("--chains", type=int, default=cfg.sampler.chains, help="chains when a request gives none")
    parser.add_argument("--iters", type=int, default=cfg.sampler.iterations, help="sweeps per chain when a request gives none")
    args = parser.parse_args()
    setup_logging(args)
    cfg.bus = bus_config_from_args(args)
    cfg.seed = args.seed
    cfg.sampler = cfg.sampler.model_copy(update={"chains": args.chains, "iterations": args.iters})
    try:
        main(cfg)
    except BusError as exc:
        raise SystemExit(f"segmenter: {exc}") from None
