"""The segmenter: assembles demonstrations from the bus and segments them on request.

Inputs in bus order on one thread: robot state, object poses and teleop events build
demonstrations (published when they end); a segment request segments every demonstration
so far from scratch (as the paper does after corrections) and publishes progress and the
segmentation with frames. Outputs depend only on the ordered inputs, the config and the seed.
"""

from __future__ import annotations

import argparse
import logging
import threading

from schemas import messages as m
from schemas import topics as T
from services.bus.cli import add_bus_args, bus_config_from_args, setup_logging
from services.bus.errors import BusError
from services.bus.node import Node
from services.bus.signals import stop_on_signals
from services.segmenter.assembly import DemoAssembler
from services.segmenter.config import SegmenterConfig
from services.segmenter.errors import SegmentationCancelled, SegmenterError
from services.segmenter.pipeline import segment_demonstrations
from services.segmenter.progress import ProgressGate

log = logging.getLogger("segmenter")


def main(cfg: SegmenterConfig) -> None:
    stop = stop_on_signals()
    assembler = DemoAssembler()
    demos: list[m.Demonstration] = []
    with Node("segmenter", cfg.bus) as node:
        pub_demo = node.publisher(T.DEMONSTRATION)
        pub_progress = node.publisher(T.SEGMENTER_PROGRESS)
        pub_seg = node.publisher(T.SEGMENTATION)
        inbox = node.inbox(T.consumed_by("segmenter"))
        log.info("segmenter ready")
        deferred: list[m.SegmentRequest] = []
        for _topic, msg in inbox.messages(stop):
            finished: list[m.Demonstration] = []
            if isinstance(msg, m.RobotState):
                finished = assembler.on_state(msg)
            elif isinstance(msg, m.ObjectPoses):
                finished = assembler.on_objects(msg)
            elif isinstance(msg, m.TeleopEvent):
                before = len(assembler.rejected)
                finished = assembler.on_event(msg)
                for reason in assembler.rejected[before:]:
                    log.warning(reason)
            elif isinstance(msg, m.SegmentRequest):
                deferred.append(msg)
            for demo in finished:
                demos.append(demo)
                pub_demo.publish(demo)
                log.info("demonstration %s: %d samples%s", demo.demo_id, len(demo.times_ns), " (correction)" if demo.is_correction else "")
            # A request waits for demonstrations still waiting on perception, so it always
            # covers every demonstration that ended before it.
            while deferred and not assembler.pending:
                _segment(cfg, deferred.pop(0), demos, pub_progress, pub_seg, stop)
    log.info("segmenter stopped")


def _segment(cfg: SegmenterConfig, req: m.SegmentRequest, demos: list[m.Demonstration], pub_progress, pub_seg,
             stop: threading.Event) -> None:
    """Segment and publish; a stop (SIGINT / SIGTERM) cancels a running segmentation at its next
    progress report (its chain workers are stopped) and reports it failed."""
    chosen = [d for d in demos if not req.demo_ids or d.demo_id in req.demo_ids]
    sampler = cfg.sampler.model_copy(
        update={k: v for k, v in (("chains", req.chains), ("iterations", req.iterations)) if v is not None}
    )
    seed = cfg.seed if req.seed is None else req.seed

    def report(phase: str, iteration: int = 0, total: int = 0, detail: str = "") -> None:
        pub_progress.publish(
            m.SegmenterProgress(stamp_ns=req.stamp_ns, request_id=req.request_id, phase=phase, iteration=iteration, total_iterations=total, detail=detail)  # type: ignore[arg-type]
        )

    gate = ProgressGate(chains=sampler.chains, steps=cfg.progress_steps)

    def on_progress(arm: str, chain: int, done: int, total: int) -> None:
        if stop.is_set():
            raise SegmentationCancelled("cancelled: the segmenter is stopping")
        for arm_, sweeps, total_ in gate.update(arm, chain, done, total):
            report("sampling", sweeps, total_, detail=arm_)

    report("preprocessing", detail=f"{len(chosen)} demonstrations, seed {seed}")
    try:
        seg = segment_demonstrations(
            chosen,
            sampler=sampler,
            preprocess=cfg.preprocess,
            frames=cfg.frames,
            min_segment_samples=cfg.min_segment_samples,
            seed=seed,
            request_id=req.request_id,
            stamp_ns=req.stamp_ns,
            progress=on_progress,
        )
    except SegmentationCancelled as exc:
        log.info("segmentation %s %s", req.request_id, exc)
        report("failed", detail=str(exc))
        return
    except SegmenterError as exc:
        log.error("segmentation %s failed: %s", req.request_id, exc)
        report("failed", detail=str(exc))
        return
    except Exception as exc:  # a bug must not take the service (and its demonstrations) down
        log.exception("segmentation %s failed unexpectedly", req.request_id)
        report("failed", detail=f"internal error: {type(exc).__name__}: {exc}")
        return
    pub_seg.publish(seg)
    report("done", detail=f"log p {seg.log_probability:.1f}")
    log.info("segmentation %s: %d demo-arm streams, log p %.1f (seed %d)", req.request_id, len(seg.demos), seg.log_probability, seed)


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
