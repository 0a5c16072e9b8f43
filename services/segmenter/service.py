"""The segmenter's logic on its ordered input stream (no bus: outputs go to ``emit``).

Robot state, object poses and teleop events build demonstrations (emitted when they end);
a segment request segments every demonstration so far from scratch (as the paper does after
corrections) and emits progress and the segmentation with frames. A request waits for
demonstrations still waiting on perception, so it always covers every demonstration that
ended before it. Outputs depend only on the ordered inputs, the config and the seed.

A request with ``library_demo_ids`` segments its demonstrations (``demo_ids``; empty: every
one not in the library) against a skill library (paper 3.3.2): the segmentation of the
library's demonstrations with the request's seed and settings, frozen
(:func:`services.segmenter.pipeline.segment_and_build_library`). Every segmentation keeps its
library for a few requests, so a library request after a plain one of the same demonstrations,
seed and settings reuses it instead of segmenting them again (the result is the same either way).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

from schemas import messages as m
from schemas import topics as T
from services.segmenter.assembly import DemoAssembler
from services.segmenter.config import SegmenterConfig
from services.segmenter.errors import InputDataError, SegmentationCancelled, SegmenterError
from services.segmenter.library import SkillLibrary
from services.segmenter.pipeline import segment_and_build_library, segment_demonstrations
from services.segmenter.progress import ProgressGate

log = logging.getLogger("segmenter")

Emit = Callable[[T.Topic, m.Message], None]
#: libraries kept for later library requests (the most recent segmentations)
LIBRARY_CACHE_SIZE = 4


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
        self.libraries: dict[tuple, dict[str, SkillLibrary]] = {}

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
        elif isinstance(msg, m.SkillRequest):
            finished = self.assembler.on_skill_request(msg)
        elif isinstance(msg, m.PlannerStatus):
            finished = self.assembler.on_planner_status(msg)
        elif isinstance(msg, m.SegmentRequest):
            self.deferred.append(msg)
        for demo in finished:
            self.demos.append(demo)
            self.emit(T.DEMONSTRATION, demo)
            log.info("demonstration %s: %d samples%s", demo.demo_id, len(demo.times_ns), " (correction)" if demo.is_correction else "")
        while self.deferred and not self.assembler.pending:
            self.segment(self.deferred.pop(0))

    def _library_key(self, demos: list[m.Demonstration], seed: int, sampler) -> tuple:
        return (tuple(d.demo_id for d in demos), seed, sampler.model_dump_json(), self.cfg.preprocess.model_dump_json(),
                self.cfg.frames.model_dump_json(), self.cfg.min_segment_samples, self.cfg.chain_choice)

    def _keep_library(self, key: tuple, libraries: dict[str, SkillLibrary]) -> None:
        self.libraries.pop(key, None)
        self.libraries[key] = libraries
        while len(self.libraries) > LIBRARY_CACHE_SIZE:
            self.libraries.pop(next(iter(self.libraries)))

    def segment(self, req: m.SegmentRequest) -> None:
        """Segment the request's demonstrations and emit progress and the result."""
        cfg = self.cfg
        library_demos = [d for d in self.demos if d.demo_id in req.library_demo_ids]
        if req.library_demo_ids:
            chosen = [d for d in self.demos if (d.demo_id in req.demo_ids if req.demo_ids else d.demo_id not in req.library_demo_ids)]
        else:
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

        settings = dict(sampler=sampler, preprocess=cfg.preprocess, frames=cfg.frames, min_segment_samples=cfg.min_segment_samples,
                        chain_choice=cfg.chain_choice, seed=seed, request_id=req.request_id, stamp_ns=req.stamp_ns)
        try:
            if req.library_demo_ids:
                missing = sorted(set(req.library_demo_ids) - {d.demo_id for d in library_demos})
                if missing:
                    raise InputDataError(f"library demonstrations not received: {', '.join(missing)}")
                if not chosen:
                    raise InputDataError("no demonstrations to segment against the library")
                key = self._library_key(library_demos, seed, sampler)
                libraries = self.libraries.get(key)
                if libraries is None:
                    report("preprocessing", detail=f"library: {len(library_demos)} demonstrations, seed {seed}")
                    library_gate = ProgressGate(chains=sampler.chains, steps=cfg.progress_steps)

                    def on_library_progress(arm: str, chain: int, done: int, total: int) -> None:
                        if self.stop.is_set():
                            raise SegmentationCancelled("cancelled: the segmenter is stopping")
                        for arm_, sweeps, total_ in library_gate.update(arm, chain, done, total):
                            report("sampling", sweeps, total_, detail=f"library {arm_}")

                    _seg, libraries = segment_and_build_library(library_demos, **settings, progress=on_library_progress)
                    self._keep_library(key, libraries)
                report("preprocessing", detail=f"{len(chosen)} demonstrations against the library of "
                                               f"{len(library_demos)}, seed {seed}")
                seg = segment_demonstrations(chosen, **settings, progress=on_progress, libraries=libraries)
            else:
                # Sampling follows at once; its first report comes after the chains' first tenth.
                # Before that, a machine's first run compiles the sampler (python -m
                # services.segmenter.warmup does it at set-up): say so, or the wait looks like a hang.
                report(
                    "preprocessing",
                    detail=f"{len(chosen)} demonstrations, seed {seed}; then {sampler.chains} chains x {sampler.iterations} sweeps per arm "
                    "(a machine's first run compiles the sampler first: 1-2 min)",
                )
                if cfg.frames.grasp_split_m > 0:  # its labels are not the sampler's skills: no library (docs/algorithms.md 4)
                    seg = segment_demonstrations(chosen, **settings, progress=on_progress)
                else:
                    seg, libraries = segment_and_build_library(chosen, **settings, progress=on_progress)
                    self._keep_library(self._library_key(chosen, seed, sampler), libraries)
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
