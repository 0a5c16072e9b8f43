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
from services.segmenter.bparhmm import SamplerConfig, SegmentationResult, fit, segments_from_labels
from services.segmenter.config import FrameConfig, PreprocessConfig
from services.segmenter.errors import InputDataError
from services.segmenter.frames import NO_FRAME, assign_frames
from services.segmenter.library import SkillLibrary, library_from_result, segment_with_library
from services.segmenter.preprocess import Normaliser, preprocess_demonstrations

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


def _fit_arms(demos, prepared, *, sampler: SamplerConfig, seed: int, min_segment_samples: int,
              progress: ArmProgress | None, libraries: dict[str, SkillLibrary] | None):
    """Per arm: the BP-AR-HMM fit (against the arm's frozen library skills when ``libraries`` has
    one) and every demonstration's labels on its 10 Hz samples. Library skills keep their label in
    the library (its position there), new skills are numbered after them."""
    per_demo: dict[tuple[int, str], tuple[np.ndarray, list[tuple[int, int, int]]]] = {}
    fits: dict[str, tuple[SegmentationResult, ArmResult]] = {}
    for arm in m.ARMS:
        if arm not in prepared:
            continue
        data = prepared[arm]
        arm_progress = (lambda c, done, total, arm=arm: progress(arm, c, done, total)) if progress else None
        library = (libraries or {}).get(arm)
        if library is None:
            result = fit(data.sequences, sampler, seed=_arm_seed(seed, arm), progress=arm_progress)
            stream_labels = result.labels
        else:
            result = segment_with_library(data.sequences, library, sampler.model_copy(update={"order": library.order}),
                                          seed=_arm_seed(seed, arm), progress=arm_progress)
            stream_labels = [library_labels(result, library)[lab] for lab in result.labels]
        fits[arm] = (result, ArmResult(arm, float(result.log_prob), [float(t.log_prob) for t in result.traces]))  # type: ignore[arg-type]
        for d, demo in enumerate(demos):
            idx = [i for i, s in enumerate(data.streams) if s.demo == d]
            times = np.asarray(demo.times_ns, np.int64)
            mask = np.asarray(demo.active_arm) == arm
            labels = _labels_on_samples(times, mask, [data.streams[i].stamps_ns for i in idx], [stream_labels[i] for i in idx])
            labels = absorb_short_runs(labels, min_segment_samples)
            per_demo[(d, arm)] = (labels, _runs(labels))
    return per_demo, fits


def library_labels(result: SegmentationResult, library: SkillLibrary) -> np.ndarray:
    """(K,) the label, in ``library``'s numbering, of each of ``result``'s labels: a recognised
    library skill its position in the library, a new skill len(library.skills) + its rank."""
    position = {s.skill_id: i for i, s in enumerate(library.skills)}
    out, new = [], len(library.skills)
    for f in sorted(result.features, key=lambda f: f.label):
        if f.library_id is not None:
            out.append(position[f.library_id])
        else:
            out.append(new)
            new += 1
    return np.asarray(out, np.int64)


def _endpoints(demos, keys, object_frames, frame_objects: list[str], arm: str) -> np.ndarray:
    """(S, F, 3) each segment's final tool position (m) in the torso frame and in each object's
    frame at its demonstration's start; keys: (demo index, (start, end, label))."""
    out = np.zeros((len(keys), 1 + len(frame_objects), 3))
    for s, (d, (_start, end, _label)) in enumerate(keys):
        tool = np.asarray(getattr(demos[d], arm)[end - 1][:3])
        out[s, 0] = tool
        for f, name in enumerate(frame_objects, start=1):
            frame = object_frames[d][name]
            out[s, f] = frame[:3, :3].T @ (tool - frame[:3, 3])
    return out


def _segment(demos, *, sampler, preprocess, frames, min_segment_samples, seed, progress, libraries):
    """Everything of :func:`segment_demonstrations`; also returns, per arm, the fit, the
    segments' keys (demo index, run), their end points in every frame and the frame names."""
    if not demos:
        raise InputDataError("no demonstrations to segment")
    raw = [
        (np.asarray(d.times_ns, np.int64), np.asarray(d.left, float), np.asarray(d.right, float), np.asarray(d.active_arm))
        for d in demos
    ]
    normalisers = {arm: Normaliser.from_dict(lib.normaliser) for arm, lib in (libraries or {}).items() if lib.normaliser}
    prepared = preprocess_demonstrations(raw, preprocess, normalisers=normalisers)
    # Frames common to every demonstration (an object never seen in one cannot ground a skill).
    object_frames = [initial_object_frames(d) for d in demos]
    common = sorted(set.intersection(*(set(f) for f in object_frames))) if object_frames else []
    frame_names = [m.TORSO_FRAME, *common]
    per_demo, fits = _fit_arms(demos, prepared, sampler=sampler, seed=seed, min_segment_samples=min_segment_samples,
                               progress=progress, libraries=libraries)

    # Frame detection over every segment of one arm, across demonstrations (and the library's exemplars).
    assignments: dict[tuple[int, str, int], str] = {}
    arm_segments: dict[str, tuple[list, np.ndarray]] = {}
    for arm in m.ARMS:
        keys = [(d, run) for (d, a), (_l, runs) in sorted(per_demo.items()) if a == arm for run in runs]
        if not keys:
            continue
        endpoints = _endpoints(demos, keys, object_frames, common, arm)
        arm_segments[arm] = (keys, endpoints)
        labels = np.array([run[2] for _, run in keys])
        names = frame_names
        exemplars = ((libraries or {}).get(arm) or SkillLibrary((), 1, 0, 0)).meta.get("exemplars")
        if exemplars:
            # the library's segments are more examples of its skills: cluster with them
            names = [n for n in exemplars["frame_names"] if n in frame_names]
            lib_cols = [exemplars["frame_names"].index(n) for n in names]
            new_cols = [frame_names.index(n) for n in names]
            lib_ep = np.asarray(exemplars["endpoints"], float).reshape(-1, len(exemplars["frame_names"]), 3)[:, lib_cols]
            labels = np.concatenate([np.asarray(exemplars["labels"], np.int64), labels])
            endpoints = np.concatenate([lib_ep, endpoints[:, new_cols]])
        fa = assign_frames(labels, endpoints, names, frames)
        for (d, run), frame in zip(keys, fa.frames[len(fa.frames) - len(keys):]):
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
    results = [fits[arm][1] for arm in m.ARMS if arm in fits]
    seg = m.Segmentation(
        stamp_ns=0,
        request_id="",
        demos=out,
        seed=seed,
        chains=sampler.chains,
        iterations=sampler.iterations,
        log_probability=sum(r.log_prob for r in results),
        chain_log_probabilities=[lp for r in results for lp in r.chain_log_probs],
        object_poses_at_start={d.demo_id: d.first_seen_object_poses() for d in demos},
        library_skills={arm: len(lib.skills) for arm, lib in (libraries or {}).items()},
    )
    return seg, prepared, fits, arm_segments, frame_names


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
    libraries: dict[str, SkillLibrary] | None = None,
) -> m.Segmentation:
    """Segment ``demos`` (every one, from scratch) and detect frames; see the module docstring.

    ``libraries`` (per arm, from :func:`segment_and_build_library`): segment against those frozen
    skills instead (paper 3.3.2): the library's normalisation, its skills recognised by their
    labels in the library (``Segmentation.library_skills`` says how many there are per arm; higher
    labels are new skills), and frames detected with the library's segments as further examples.
    """
    seg, *_ = _segment(demos, sampler=sampler, preprocess=preprocess, frames=frames, min_segment_samples=min_segment_samples,
                       seed=seed, progress=progress, libraries=libraries)
    return seg.model_copy(update={"request_id": request_id, "stamp_ns": stamp_ns})


def segment_and_build_library(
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
) -> tuple[m.Segmentation, dict[str, SkillLibrary]]:
    """:func:`segment_demonstrations`, and the result frozen as a skill library per arm
    (docs/algorithms.md section 3): the fitted skills in label order (skill ``i`` is label ``i``),
    the arm's normaliser, and as exemplars every segment's label and end point in each frame."""
    seg, prepared, fits, arm_segments, frame_names = _segment(
        demos, sampler=sampler, preprocess=preprocess, frames=frames, min_segment_samples=min_segment_samples,
        seed=seed, progress=progress, libraries=None)
    libraries = {}
    for arm, (result, _summary) in fits.items():
        keys, endpoints = arm_segments.get(arm, ([], np.zeros((0, len(frame_names), 3))))
        library = library_from_result(result, normaliser=prepared[arm].normaliser.to_dict())
        exemplars = {"frame_names": frame_names, "labels": [int(run[2]) for _, run in keys],
                     "endpoints": np.round(endpoints, 6).tolist(),
                     "demo_ids": [demos[d].demo_id for d, _ in keys]}
        libraries[arm] = SkillLibrary(skills=library.skills, order=library.order, dim=library.dim, intercept=library.intercept,
                                      n_sequences=library.n_sequences, normaliser=library.normaliser, kept_dims=library.kept_dims,
                                      meta={"arm": arm, "exemplars": exemplars,
                                            "preprocess": preprocess.model_dump(mode="json")})
    return seg.model_copy(update={"request_id": request_id, "stamp_ns": stamp_ns}), libraries
