"""The segmenter's logic on its ordered input stream (no bus: outputs go to ``emit``).

Robot state, object poses and teleop events build demonstrations (emitted when they end);
a segment request segments every demonstration so far from scratch (as the paper does after
corrections) and emits progress and the segmentation with frames. A request waits for
demonstrations still waiting on perception, so it always covers every demonstration that
ended before it. Outputs depend only on the ordered inputs, the config and the seed.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from schemas import messages as m
from schemas import topics as T
from services.segmenter.assembly import DemoAssembler
from services.segmenter.config import SegmenterConfig
from services.segmenter.errors import SegmentationCancelled, SegmenterError
from services.segmenter.pipeline import segment_demonstrations
from services.segmenter.progress import ProgressGate

log = logging.getLogger("segmenter")

Emit = Callable[[T.Topic, m.Message], None]


class SegmenterCore:
    """Feed :meth:`handle` the segmenter's inputs in bus order; outputs go to ``emit``.

    ``stop`` (set on SIGINT / SIGTERM) cancels a running segmentation at its next progress
    report (its chain workers are stopped); it is reported failed.
    """

    def __init__(self, cfg: SegmenterConfig, emit: Emit, stop: threading.Event | None = None) -> None:
        self.cfg = cfg
        self.emit = emit
        self.stop = stop or threading.Event()
        self.assembler = DemoAssembler()
        self.demos: list[m.Demonstration] = []
        self.deferred: list[m.SegmentRequest] = []

    def handle(self, msg: m.Message) -> None:
        finished: list[m.Demonstration] = []
        if isinstance(msg, m.RobotState):
            finished = self.assembler.on_state(msg)
        elif isinstance(msg, m.ObjectPoses):
            finished = self.assembler.on_objects(msg)
        elif isinstance(msg, m.TeleopEvent):
            before = len(self.assembler.rejected)
            finished = self.assembler.on_event(msg)
            for reason in self.assembler.rejected[before:]:
                log.warning(reason)
        elif isinstance(msg, m.SegmentRequest):
            self.deferred.append(msg)
        for demo in finished:
            self.demos.append(demo)
            self.emit(T.DEMONSTRATION, demo)
            log.info("demonstration %s: %d samples%s", demo.demo_id, len(demo.times_ns), " (correction)" if demo.is_correction else "")
        while self.deferred and not self.assembler.pending:
            self.segment(self.deferred.pop(0))

    def segment(self, req: m.SegmentRequest) -> None:
        """Segment the request's demonstrations and emit progress and the result."""
        cfg = self.cfg
        chosen = [d for d in self.demos if not req.demo_ids or d.demo_id in req.demo_ids]
        sampler = cfg.sampler.model_copy(
            update={k: v for k, v in (("chains", req.chains), ("iterations", req.iterations)) if v is not None}
        )
        seed = cfg.seed if req.seed is None else req.seed

        def report(phase: str, iteration: int = 0, total: int = 0, detail: str = "") -> None:
            self.emit(
                T.SEGMENTER_PROGRESS,
                m.SegmenterProgress(
                    stamp_ns=req.stamp_ns, request_id=req.request_id, phase=phase,  # type: ignore[arg-type]
                    iteration=iteration, total_iterations=total, detail=detail,
                ),
            )

        gate = ProgressGate(chains=sampler.chains, steps=cfg.progress_steps)

        def on_progress(arm: str, chain: int, done: int, total: int) -> None:
            if self.stop.is_set():
                raise SegmentationCancelled("cancelled: the segmenter is stopping")
            for arm_, sweeps, total_ in gate.update(arm, chain, done, total):
                report("sampling", sweeps, total_, detail=arm_)

        # Sampling follows at once; its first report comes after the chains' first tenth. Before
        # that, a machine's first run compiles the sampler (python -m services.segmenter.warmup
        # does it at set-up): say so, or the wait looks like a hang.
        report(
            "preprocessing",
            detail=f"{len(chosen)} demonstrations, seed {seed}; then {sampler.chains} chains x {sampler.iterations} sweeps per arm "
            "(a machine's first run compiles the sampler first: 1-2 min)",
        )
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
        self.emit(T.SEGMENTATION, seg)
        report("done", detail=f"log p {seg.log_probability:.1f}")
        log.info("segmentation %s: %d demo-arm streams, log p %.1f (seed %d)", req.request_id, len(seg.demos), seg.log_probability, seed)
