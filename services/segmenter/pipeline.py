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
from typing import Literal

import numpy as np

from schemas import messages as m
from schemas.conversions import matrix_from_pose
from services.segmenter.bparhmm import SamplerConfig, SegmentationResult, fit, segments_from_labels
from services.segmenter.config import FrameConfig, PreprocessConfig, SegmenterConfig
from services.segmenter.errors import InputDataError
from services.segmenter.frames import NO_FRAME, assign_frames, nearest_object_frame
from services.segmenter.library import SkillLibrary, library_from_result, segment_with_library
from services.segmenter.preprocess import Normaliser, preprocess_demonstrations

log = logging.getLogger(__name__)

#: progress(arm, chain, sweeps_done, sweeps_per_chain)
ArmProgress = Callable[[str, int, int, int], None]
#: which of the chains is kept (SegmenterConfig.chain_choice)
ChainChoice = Literal["framed", "log_prob"]
#: the service's default, so a caller of the pipeline gets what the segmenter does
DEFAULT_CHAIN_CHOICE: ChainChoice = SegmenterConfig.model_fields["chain_choice"].default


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


def _arm_labels(demos, data, arm: str, stream_labels: list[np.ndarray], min_segment_samples: int):
    """Every demonstration's labels (T,) on its 10 Hz samples for one arm, and their runs."""
    out = {}
    for d, demo in enumerate(demos):
        idx = [i for i, s in enumerate(data.streams) if s.demo == d]
        times = np.asarray(demo.times_ns, np.int64)
        mask = np.asarray(demo.active_arm) == arm
        labels = _labels_on_samples(times, mask, [data.streams[i].stamps_ns for i in idx], [stream_labels[i] for i in idx])
        labels = absorb_short_runs(labels, min_segment_samples)
        out[(d, arm)] = (labels, _runs(labels))
    return out


#: a grasp (:func:`gripper_closings`): the gripper's opening shrinks faster than this (m/s; the
#: teachers close at about 0.1 m/s, a held object's jitter is under 0.005 m/s) ...
GRIPPER_CLOSING_M_S = 0.02
#: ... while the tool is at rest, slower than this (m/s): an empty hand may close on the move
GRASP_TOOL_SPEED_M_S = 0.01


def gripper_closings(demo: m.Demonstration, arm: str) -> list[tuple[int, int]]:
    """The grasps of ``arm`` in ``demo``: sample ranges ``(first, last)`` over which its gripper
    closes (faster than :data:`GRIPPER_CLOSING_M_S`) with the tool at rest (slower than
    :data:`GRASP_TOOL_SPEED_M_S`) while the arm is demonstrated."""
    samples = np.asarray(getattr(demo, arm), float)
    if samples.shape[0] < 2:
        return []
    dt_s = np.maximum(np.diff(np.asarray(demo.times_ns, np.int64)) / 1e9, 1e-9)
    active = np.asarray(demo.active_arm) == arm
    tool_speed = np.linalg.norm(np.diff(samples[:, :3], axis=0), axis=1) / dt_s
    closing = (-np.diff(samples[:, 7]) / dt_s > GRIPPER_CLOSING_M_S) & (tool_speed < GRASP_TOOL_SPEED_M_S) & active[1:] & active[:-1]
    out, k = [], 0
    while k < closing.shape[0]:  # step k goes from sample k to k + 1
        if not closing[k]:
            k += 1
            continue
        j = k
        while j < closing.shape[0] and closing[j]:
            j += 1
        out.append((k, j))  # the closing spans samples k .. j
        k = j
    return out


def split_at_grasps(demos, per_demo_arm, arm: str, travel_m: float, min_segment_samples: int):
    """``per_demo_arm`` ({(demo, arm): (labels, runs)}, :func:`_arm_labels`) with every segment in
    which a grasp ends and the tool then travels farther than ``travel_m`` to the segment's end cut
    where the grasp ends (docs/algorithms.md 4). The part after the cut gets label ``base + label``
    (``base`` one past the arm's largest label), the same in every demonstration, so the carries
    after the grasps of one skill are one skill again. Each part keeps at least
    ``min_segment_samples``; a segment is cut at its first such grasp only."""
    if travel_m <= 0:
        return per_demo_arm
    base = 1 + max((label for (_d, a), (_l, runs) in per_demo_arm.items() if a == arm for _s, _e, label in runs), default=-1)
    out = {}
    for (d, a), (labels, runs) in per_demo_arm.items():
        if a != arm:
            out[(d, a)] = (labels, runs)
            continue
        tool = np.asarray(getattr(demos[d], arm), float)[:, :3]
        cut_at: dict[int, int] = {}
        for _first, last in gripper_closings(demos[d], arm):
            cut = last + 1  # the first sample after the closing: the grasp is the part before it
            for k, (start, end, _label) in enumerate(runs):
                if (k not in cut_at and start + min_segment_samples <= cut <= end - min_segment_samples
                        and np.linalg.norm(tool[end - 1] - tool[cut - 1]) > travel_m):
                    cut_at[k] = cut
        if not cut_at:
            out[(d, a)] = (labels, runs)
            continue
        labels = np.array(labels, copy=True)
        new_runs = []
        for k, (start, end, label) in enumerate(runs):
            if k in cut_at:
                labels[cut_at[k]:end] = base + label
                new_runs += [(start, cut_at[k], label), (cut_at[k], end, base + label)]
            else:
                new_runs.append((start, end, label))
        out[(d, a)] = (labels, new_runs)
    return out


def _arm_frames(demos, arm: str, per_demo_arm, object_frames, common: list[str], frames: FrameConfig,
                library: SkillLibrary | None):
    """Frame detection over every segment of one arm across demonstrations (and the library's
    exemplars): {(demo, arm, start): frame}, the segments' keys and end points (S, F, 3)."""
    keys = [(d, run) for (d, _a), (_l, runs) in sorted(per_demo_arm.items()) for run in runs]
    frame_names = [m.TORSO_FRAME, *common]
    if not keys:
        return {}, keys, np.zeros((0, len(frame_names), 3))
    endpoints = _endpoints(demos, keys, object_frames, common, arm)
    labels = np.array([run[2] for _, run in keys])
    votes = np.array([not getattr(demos[d], "is_correction", False) for d, _run in keys])  # a correction's segments do not vote
    names, all_labels, all_endpoints, all_votes = frame_names, labels, endpoints, votes
    exemplars = library.meta.get("exemplars") if library is not None else None
    if exemplars:
        # the library's segments are more examples of its skills: cluster with them
        names = [n for n in exemplars["frame_names"] if n in frame_names]
        lib_cols = [exemplars["frame_names"].index(n) for n in names]
        new_cols = [frame_names.index(n) for n in names]
        lib_ep = np.asarray(exemplars["endpoints"], float).reshape(-1, len(exemplars["frame_names"]), 3)[:, lib_cols]
        all_labels = np.concatenate([np.asarray(exemplars["labels"], np.int64), labels])
        all_endpoints = np.concatenate([lib_ep, endpoints[:, new_cols]])
        all_votes = np.concatenate([np.ones(lib_ep.shape[0], bool), votes])
    # a correction's segments are framed by the demonstrations' clusters but do not change them (docs/algorithms.md 4)
    fa = assign_frames(all_labels, all_endpoints, names, frames, votes=all_votes)
    assignments = {(d, arm, run[0]): frame for (d, run), frame in zip(keys, fa.frames[len(fa.frames) - len(keys):])}
    # labels from len(library.skills) up were born in these demonstrations, not recognised in the library
    born_from = len(library.skills) if exemplars else None
    for k, (d, run) in enumerate(keys):
        # a correction shows its new motions once, and so does a demonstration segmented against a
        # library for a skill the library lacks: no cluster can frame them (docs/algorithms.md 4)
        shown_once = not votes[k] or (born_from is not None and labels[k] >= born_from)
        if shown_once and assignments[(d, arm, run[0])] == NO_FRAME:
            assignments[(d, arm, run[0])] = nearest_object_frame(endpoints[k], frame_names, frames.correction_nearest_m)
    return assignments, keys, endpoints


def framed_share(per_demo_arm, assignments) -> float:
    """Share of an arm's demonstrated samples that lie in segments with a frame (0..1)."""
    total = framed = 0
    for (d, arm), (_labels, runs) in per_demo_arm.items():
        for start, end, _label in runs:
            total += end - start
            framed += (end - start) * (assignments.get((d, arm, start), NO_FRAME) != NO_FRAME)
    return framed / total if total else 1.0


def _fit_arms(demos, prepared, *, sampler: SamplerConfig, seed: int, min_segment_samples: int,
              progress: ArmProgress | None, libraries: dict[str, SkillLibrary] | None,
              object_frames, common: list[str], frames: FrameConfig, chain_choice: str):
    """Per arm: the BP-AR-HMM fit (against the arm's frozen library skills when ``libraries`` has
    one), every demonstration's labels on its 10 Hz samples and every segment's frame. Library
    skills keep their label in the library (its position there), new skills are numbered after
    them. ``chain_choice`` "framed": the chain kept is the one whose segments have frames for the
    largest share of the samples, the highest joint log probability among those; "log_prob": the
    highest joint log probability (the paper's)."""
    per_demo: dict[tuple[int, str], tuple[np.ndarray, list[tuple[int, int, int]]]] = {}
    fits: dict[str, tuple[SegmentationResult, ArmResult]] = {}
    arm_frames: dict[str, tuple[dict, list, np.ndarray]] = {}
    for arm in m.ARMS:
        if arm not in prepared:
            continue
        data = prepared[arm]
        arm_progress = (lambda c, done, total, arm=arm: progress(arm, c, done, total)) if progress else None
        library = (libraries or {}).get(arm)

        def in_library_numbering(labels: list[np.ndarray], ids: list[str | None], library=library) -> list[np.ndarray]:
            if library is None:
                return labels
            position = {sk.skill_id: i for i, sk in enumerate(library.skills)}
            new = iter(range(len(library.skills), len(library.skills) + len(ids)))
            mapping = np.array([position[i] if i is not None else next(new) for i in ids], np.int64)
            return [mapping[lab] for lab in labels]

        def arm_segments(labels: list[np.ndarray], ids: list[str | None], arm=arm, data=data, library=library):
            """A chain's labels as segments of every demonstration, cut at grasps (the chooser and the kept chain alike)."""
            arm_demo = _arm_labels(demos, data, arm, in_library_numbering(labels, ids, library), min_segment_samples)
            return split_at_grasps(demos, arm_demo, arm, frames.grasp_split_m, min_segment_samples)

        def choose(candidates, arm=arm, library=library):
            scored = []
            for index, log_prob, labels, ids in candidates:
                arm_demo = arm_segments(labels, ids)
                assignments, _k, _e = _arm_frames(demos, arm, arm_demo, object_frames, common, frames, library)
                scored.append((round(framed_share(arm_demo, assignments), 9), log_prob, -index, index))
            return max(scored)[3]

        chooser = choose if chain_choice == "framed" else None
        if library is None:
            result = fit(data.sequences, sampler, seed=_arm_seed(seed, arm), progress=arm_progress, choose=chooser)
        else:
            # the library's transition and feature-count hyperparameters are where its chains start
            start = {k: float(v) for k, v in (library.meta.get("hyperparameters") or {}).items() if k in ("alpha", "kappa", "gamma", "c")}
            result = segment_with_library(data.sequences, library, sampler.model_copy(update={"order": library.order, **start}),
                                          seed=_arm_seed(seed, arm), progress=arm_progress, choose=chooser)
        ids = [f.library_id for f in sorted(result.features, key=lambda f: f.label)]
        fits[arm] = (result, ArmResult(arm, float(result.log_prob), [float(t.log_prob) for t in result.traces]))  # type: ignore[arg-type]
        arm_demo = arm_segments(result.labels, ids)
        per_demo.update(arm_demo)
        arm_frames[arm] = _arm_frames(demos, arm, arm_demo, object_frames, common, frames, library)
    return per_demo, fits, arm_frames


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


def _segment(demos, *, sampler, preprocess, frames, min_segment_samples, seed, progress, libraries, chain_choice: ChainChoice):
    """Everything of :func:`segment_demonstrations`; also returns, per arm, the fit, the
    segments' keys (demo index, run), their end points in every frame and the frame names."""
    if not demos:
        raise InputDataError("no demonstrations to segment")
    if libraries and frames.grasp_split_m > 0:
        raise InputDataError("segmenting against a skill library keeps its skills: the grasp split (FrameConfig.grasp_split_m) must be 0")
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
    per_demo, fits, arm_frames = _fit_arms(
        demos, prepared, sampler=sampler, seed=seed, min_segment_samples=min_segment_samples, progress=progress,
        libraries=libraries, object_frames=object_frames, common=common, frames=frames, chain_choice=chain_choice)
    assignments: dict[tuple[int, str, int], str] = {}
    arm_segments: dict[str, tuple[list, np.ndarray]] = {}
    for arm, (arm_assignments, keys, endpoints) in arm_frames.items():
        assignments.update(arm_assignments)
        if keys:
            arm_segments[arm] = (keys, endpoints)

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
    chain_choice: ChainChoice = DEFAULT_CHAIN_CHOICE,
) -> m.Segmentation:
    """Segment ``demos`` (every one, from scratch) and detect frames; see the module docstring.

    ``libraries`` (per arm, from :func:`segment_and_build_library`): segment against those frozen
    skills instead (paper 3.3.2): the library's normalisation, its skills recognised by their
    labels in the library (``Segmentation.library_skills`` says how many there are per arm; higher
    labels are new skills), and frames detected with the library's segments as further examples.
    ``chain_choice``: which chain is kept, see :class:`~services.segmenter.config.SegmenterConfig`.
    """
    seg, *_ = _segment(demos, sampler=sampler, preprocess=preprocess, frames=frames, min_segment_samples=min_segment_samples,
                       seed=seed, progress=progress, libraries=libraries, chain_choice=chain_choice)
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
    chain_choice: ChainChoice = DEFAULT_CHAIN_CHOICE,
) -> tuple[m.Segmentation, dict[str, SkillLibrary]]:
    """:func:`segment_demonstrations`, and the result frozen as a skill library per arm
    (docs/algorithms.md section 3): the fitted skills in label order (skill ``i`` is label ``i``),
    the arm's normaliser, and as exemplars every segment's label and end point in each frame."""
    if frames.grasp_split_m > 0:
        raise InputDataError("a skill library keeps the sampler's skills: build it without the grasp split (FrameConfig.grasp_split_m 0)")
    seg, prepared, fits, arm_segments, frame_names = _segment(
        demos, sampler=sampler, preprocess=preprocess, frames=frames, min_segment_samples=min_segment_samples,
        seed=seed, progress=progress, libraries=None, chain_choice=chain_choice)
    libraries = {}
    for arm, (result, _summary) in fits.items():
        keys, endpoints = arm_segments.get(arm, ([], np.zeros((0, len(frame_names), 3))))
        library = library_from_result(result, normaliser=prepared[arm].normaliser.to_dict())
        exemplars = {"frame_names": frame_names, "labels": [int(run[2]) for _, run in keys],
                     "endpoints": np.round(endpoints, 6).tolist(),
                     "demo_ids": [demos[d].demo_id for d, _ in keys]}
        libraries[arm] = SkillLibrary(skills=library.skills, order=library.order, dim=library.dim, intercept=library.intercept,
                                      n_sequences=library.n_sequences, normaliser=library.normaliser, kept_dims=library.kept_dims,
                                      meta={"arm": arm, "exemplars": exemplars, "hyperparameters": dict(result.hyperparameters),
                                            "preprocess": preprocess.model_dump(mode="json")})
    return seg.model_copy(update={"request_id": request_id, "stamp_ns": stamp_ns}), libraries
