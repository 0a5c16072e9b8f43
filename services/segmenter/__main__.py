"""The segmenter service: wires :class:`services.segmenter.service.SegmenterCore` to the bus.

One thread takes the inbox in bus order (robot state, object poses, teleop events, segment
requests) and publishes what the core emits; a stop (SIGINT / SIGTERM) cancels a running
segmentation, which is reported failed. ``--executor dask --dask-scheduler tcp://HOST:8786``
(or ``$LFD_SEGMENTER_EXECUTOR`` / ``$LFD_DASK_SCHEDULER``) runs the chains on a Dask cluster
instead of local processes, with the same results (docs/cluster.md).
"""

from __future__ import annotations

import argparse
import logging
import os

from pydantic import ValidationError

from schemas import messages as m
from schemas import topics as T
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.journal import Journal
from services.bus.node import Node
from services.bus.signals import stop_on_signals
from services.segmenter.acks import Recording, acknowledge
from services.segmenter.bparhmm.config import SamplerConfig
from services.segmenter.config import SegmenterConfig
from services.segmenter.service import SegmenterCore

log = logging.getLogger("segmenter")


class Journalled:
    """Keeps, in the service's journal (``$LFD_STATE_DIR``, set by `lfd up`), the
    demonstrations assembled so far and the request being segmented, by watching what the core
    emits; a segmenter restarted mid-session loads them and re-runs that request."""

    def __init__(self, journal: Journal) -> None:
        self.journal = journal
        doc = journal.load()
        self.demos: list[dict] = list(doc.get("demos", []))
        self.request: dict | None = doc.get("request")
        self.requests: dict[str, m.SegmentRequest] = {}

    def _save(self) -> None:
        self.journal.save({"demos": self.demos, "request": self.request})

    def saw(self, msg: m.Message) -> None:
        if isinstance(msg, m.SegmentRequest):
            self.requests[msg.request_id] = msg

    def emitted(self, topic: T.Topic, msg: m.Message) -> None:
        if isinstance(msg, m.Demonstration):
            self.demos.append(msg.model_dump(mode="json"))
            self._save()
        elif isinstance(msg, m.SegmenterProgress):
            if msg.phase == "preprocessing" and msg.request_id in self.requests:
                self.request = self.requests.pop(msg.request_id).model_dump(mode="json")
                self._save()
            elif msg.phase in ("done", "failed") and self.request and self.request.get("request_id") == msg.request_id:
                self.request = None
                self._save()


def main(cfg: SegmenterConfig) -> None:
    stop = stop_on_signals()
    journal = Journal("segmenter")
    kept = Journalled(journal) if journal.enabled else None
    with Node("segmenter", cfg.bus) as node:
        publishers = {t.key: node.publisher(t) for t in (T.DEMONSTRATION, T.SEGMENTER_PROGRESS, T.SEGMENTATION, T.TELEOP_ACK)}

        def emit(topic: T.Topic, msg: m.Message) -> None:
            publishers[topic.key].publish(msg)
            if kept is not None:
                kept.emitted(topic, msg)

        core = SegmenterCore(cfg, emit=emit, stop=stop)
        inbox = node.inbox(T.consumed_by("segmenter"))
        if kept is not None and (kept.demos or kept.request):
            core.demos = [m.Demonstration.model_validate(d) for d in kept.demos]
            log.info("restarted: %d demonstrations from the journal", len(core.demos))
            if kept.request:
                request = m.SegmentRequest.model_validate(kept.request)
                log.warning("restarted mid-segmentation: re-running request %s", request.request_id)
                for pub in publishers.values():
                    pub.wait_for_subscribers(5.0)
                kept.requests[request.request_id] = request
                core.segment(request)
        log.info("segmenter ready: %d chains x %d sweeps, chain choice %s, grasp split %s", cfg.sampler.chains, cfg.sampler.iterations,
                 cfg.chain_choice, f"{cfg.frames.grasp_split_m:g} m" if cfg.frames.grasp_split_m > 0 else "off")
        for _topic, msg in inbox.messages(stop):
            if kept is not None:
                kept.saw(msg)
            before = Recording.of(core.assembler) if isinstance(msg, m.TeleopEvent) else None
            core.handle(msg)
            if before is not None and (ack := acknowledge(msg, before, core.assembler)) is not None:  # type: ignore[arg-type]
                emit(T.TELEOP_ACK, ack)
    log.info("segmenter stopped")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(prog="python -m services.segmenter", description=__doc__.splitlines()[0])
    add_bus_args(parser)
    parser.add_argument("--seed", type=int, default=0, help="run seed when a request gives none")
    cfg = SegmenterConfig()
    parser.add_argument("--chains", type=int, default=cfg.sampler.chains, help="chains when a request gives none")
    parser.add_argument("--iters", type=int, default=cfg.sampler.iterations, help="sweeps per chain when a request gives none")
    parser.add_argument("--executor", choices=("local", "dask"), default=os.environ.get("LFD_SEGMENTER_EXECUTOR") or "local",
                        help="where the chains run: local processes, or a Dask cluster (docs/cluster.md); "
                             "default $LFD_SEGMENTER_EXECUTOR or local")
    parser.add_argument("--dask-scheduler", metavar="ADDRESS", default=os.environ.get("LFD_DASK_SCHEDULER") or None,
                        help="the Dask scheduler, e.g. tcp://host-c:8786 (default $LFD_DASK_SCHEDULER)")
    parser.add_argument("--grasp-split", type=float, metavar="M", default=float(os.environ.get("LFD_SEGMENTER_GRASP_SPLIT_M") or 0.0),
                        help="cut a segment where a grasp ends when the tool then travels farther than M metres "
                             "(FrameConfig.grasp_split_m, docs/algorithms.md 4; default $LFD_SEGMENTER_GRASP_SPLIT_M or 0: off)")
    args = parser.parse_args()
    setup_logging(args)
    if args.grasp_split < 0:
        parser.error("--grasp-split must be at least 0")
    cfg.frames = cfg.frames.model_copy(update={"grasp_split_m": args.grasp_split})
    cfg.bus = bus_config_from_args(args)
    cfg.seed = args.seed
    try:
        cfg.sampler = SamplerConfig.model_validate(
            cfg.sampler.model_dump() | {"chains": args.chains, "iterations": args.iters, "executor": args.executor,
                                        "dask_scheduler": args.dask_scheduler})
    except ValidationError as exc:
        parser.error("; ".join(e["msg"] for e in exc.errors()))
    if cfg.sampler.executor == "dask":
        log.info("chains run on the Dask cluster at %s (docs/cluster.md)", cfg.sampler.dask_scheduler)
    try:
        main(cfg)
    except BusError as exc:
        raise SystemExit(f"segmenter: {exc}") from None
