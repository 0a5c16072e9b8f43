"""From assembled demonstrations to a segmentation with coordinate frames (pure logic).

Per arm (a separate skill library each): preprocess every demonstration's stretches of that
arm (forced breaks at arm switches), segment them together with the BP-AR-HMM, map the
labels back onto the demonstrations' 10 Hz samples (idle samples removed before sampling
take the label of the nearest kept sample before them), absorb runs shorter than a skill
can be (a few samples) into their neighbours, then detect each segment's frame
from its final tool position expressed in the torso frame and in every object's frame (the
object's pose at the start of that demonstration, as the DMP goal shift uses it).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from schemas import messages as m
from schemas.conversions import matrix_from_pose
from services.segmenter.bparhmm import SamplerConfig, fit, segments_from_labels
from services.segmenter.config import FrameConfig, PreprocessConfig
from services.segmenter.errors import InputDataError
from services.segmenter.frames import NO_FRAME, assign_frames
from services.segmenter.preprocess import preprocess_demonstrations

log = logging.getLogger(__name__)

#: progress(arm, chain, sweeps_done, sweeps_per_chain)
ArmProgress = Callable[[str, int, int, int], None]


@dataclass(frozen=True)
class ArmResult:
    arm: m.Arm
    log_prob: float
    chain_log_probs: list[float]


def _arm_seed(seed: int, arm: str) -> int:
    return int(np.random.SeedSequence([int(seed), m.ARMS.index(arm)]).generate_state(1)[0])  # type: ignore[arg-type]


def initial_object_frames(demo: m.Demonstration) -> dict[str, np.ndarray]:
    """Object name -> (4, 4) torso_from_object at the start of ``demo``
    (:meth:`~schemas.messages.Demonstration.first_seen_object_poses`)."""
    return {name: matrix_from_pose(pose) for name, pose in demo.first_seen_object_poses().items()}


def _labels_on_samples(times_ns: np.ndarray, mask: np.ndarray, stream_stamps: list[np.ndarray], stream_labels: list[np.ndarray]) -> np.ndarray:
    """(T,) label per demonstration sample of one arm; -1 where that arm is not active."""
    out = np.full(times_ns.shape[0], -1, dtype=np.int64)
    if not stream_stamps:
        return out
    stamps = np.concatenate(stream_stamps)
    labels = np.concatenate(stream_labels)
    order = np.argsort(stamps, kind="stable")
    stamps, labels = stamps[order], labels[order]
    idx = np.searchsorted(stamps, times_ns[mask], side="right") - 1
    out[mask] = labels[np.clip(idx, 0, len(labels) - 1)]
    return out


def _runs(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """Maximal runs (start, end, label) of labels >= 0 (-1: the other arm)."""
    return [(s.start, s.end, s.label) for s in segments_from_labels(labels) if s.label >= 0]


def absorb_short_runs(labels: np.ndarray, min_samples: int) -> np.ndarray:
    """Relabel runs shorter than ``min_samples`` (labels >= 0) with the label of their longer
    neighbouring run (the earlier one on a tie), shortest first, until none is left; runs of
    -1 (the other arm) are boundaries, never merged into. A skill needs a few samples for a
    DMP; one- and two-sample flickers between two long skills are not skills."""
    out = np.asarray(labels, np.int64).copy()
    if min_samples <= 1:
        return out
    while True:
        runs = _runs(out)
        short = [(end - start, i) for i, (start, end, _) in enumerate(runs) if end - start < min_samples]
        if not short:
            return out
        changed = False
        for _length, i in sorted(short):
            start, end, _label = runs[i]
            neighbours = []
            if i > 0 and runs[i - 1][1] == start:
                neighbours.append((runs[i - 1][1] - runs[i - 1][0], 1, runs[i - 1][2]))
            if i + 1 < len(runs) and runs[i + 1][0] == end:
                neighbours.append((runs[i + 1][1] - runs[i + 1][0], 0, runs[i + 1][2]))
            if not neighbours:
                continue
            out[start:end] = max(neighbours)[2]
            changed = True
            break  # runs changed: recompute
        if not changed:
            return out


def segment_demonstrations(
    demos: list[m.Demonstration],
    *,
    sampler: SamplerConfig,
    preprocess: PreprocessConfig = PreprocessConfig(),
    frames: FrameConfig = FrameConfig(),
    min_segment_samples: int = 3,
    seed: int = 0,
    request_id: str = "",
    stamp_ns: int = 0,
    progress: ArmProgress | None = None,
) -> m.Segmentation:
    """Segment ``demos`` (every one, from scratch) and detect frames; see the module docstring."""
    if not demos:
        raise InputDataError("no demonstrations to segment")
    raw = [
        (np.asarray(d.times_ns, np.int64), np.asarray(d.left, float), np.asarray(d.right, float), np.asarray(d.active_arm))
        for d in demos
    ]
    prepared = preprocess_demonstrations(raw, preprocess)
    # Frames common to every demonstration (an object never seen in one cannot ground a skill).
    object_frames = [initial_object_frames(d) for d in demos]
    common = sorted(set.intersection(*(set(f) for f in object_frames))) if object_frames else []
    frame_names = [m.TORSO_FRAME, *common]

    per_demo: dict[tuple[int, str], tuple[np.ndarray, list[tuple[int, int, int]]]] = {}
    results: list[ArmResult] = []
    for arm in m.ARMS:
        if arm not in prepared:
            continue
        data = prepared[arm]
        result = fit(
            data.sequences,
            sampler,
            seed=_arm_seed(seed, arm),
            progress=(lambda c, done, total, arm=arm: progress(arm, c, done, total)) if progress else None,
        )
        results.append(ArmResult(arm, float(result.log_prob), [float(t.log_prob) for t in result.traces]))
        for d, demo in enumerate(demos):
            idx = [i for i, s in enumerate(data.streams) if s.demo == d]
            times = np.asarray(demo.times_ns, np.int64)
            mask = np.asarray(demo.active_arm) == arm
            labels = _labels_on_samples(times, mask, [data.streams[i].stamps_ns for i in idx], [result.labels[i] for i in idx])
            labels = absorb_short_runs(labels, min_segment_samples)
            per_demo[(d, arm)] = (labels, _runs(labels))

    # Frame detection over every segment of one arm, across demonstrations.
    assignments: dict[tuple[int, str, int], str] = {}
    for arm in m.ARMS:
        keys = [(d, run) for (d, a), (_l, runs) in sorted(per_demo.items()) if a == arm for run in runs]
        if not keys:
            continue
        endpoints = np.zeros((len(keys), len(frame_names), 3))
        for s, (d, (start, end, _label)) in enumerate(keys):
            tool = np.asarray(getattr(demos[d], arm)[end - 1][:3])
            endpoints[s, 0] = tool
            for f, name in enumerate(common, start=1):
                frame = object_frames[d][name]
                endpoints[s, f] = frame[:3, :3].T @ (tool - frame[:3, 3])
        fa = assign_frames(np.array([run[2] for _, run in keys]), endpoints, frame_names, frames)
        for (d, run), frame in zip(keys, fa.frames):
            assignments[(d, arm, run[0])] = frame

    out = []
    for (d, arm), (labels, runs) in sorted(per_demo.items()):
        segments = []
        for start, end, label in runs:
            frame = assignments.get((d, arm, start), NO_FRAME)
            segments.append(
                m.Segment(
                    start=start,
                    end=end,
                    label=label,
                    skill=f"{arm}/{label}" + (f"@{frame}" if frame != NO_FRAME else ""),
                    frame=None if frame == NO_FRAME else frame,
                )
            )
        if segments:
            out.append(m.DemoSegmentation(demo_id=demos[d].demo_id, arm=arm, labels=labels.tolist(), segments=segments))  # type: ignore[arg-type]
    return m.Segmentation(
        stamp_ns=stamp_ns,
        request_id=request_id,
        demos=out,
        seed=seed,
        chains=sampler.chains,
        iterations=sampler.iterations,
        log_probability=sum(r.log_prob for r in results),
        chain_log_probabilities=[lp for r in results for lp in r.chain_log_probs],
        object_poses_at_start={d.demo_id: d.first_seen_object_poses() for d in demos},
    )
