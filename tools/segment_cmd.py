"""`lfd segment FILE...`: offline BP-AR-HMM segmentation of numeric matrix files.

Each FILE is a whitespace-separated numeric matrix, one time step per line, or a recorded
session (.mcap). Writes result.json with, per input, the label of every step and the
segments [start, end) (end exclusive), plus the chosen chain's joint log probability, the
seed and the full sampler config.

A session is segmented exactly as the segmenter service does it: its demonstrations (the
recorded ``Demonstration`` messages, or, if the segmenter was not running, demonstrations
assembled from the recorded robot state, object poses and teleop events), preprocessed and
segmented per arm, with coordinate frames; one result entry per demonstration and arm. A
session uses the segmenter service's sampler settings (SegmenterConfig); matrix files use the
reference defaults (SamplerConfig). ``--set KEY=VALUE`` changes any SamplerConfig field on
top of either, e.g. ``--set k0=2 --set sigma_prior=hughes``; ``--preprocess KEY=VALUE`` (sessions
only) any PreprocessConfig field, e.g. ``--preprocess orientation=quaternion``. ``--phases RESULT.json`` (sessions
only) scores the result against the teacher's phases that ``lfd experiment`` stored, as the
experiment scored it (``paper_skills`` in the output).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

import numpy as np

from tools.skill_recognition import PAPER_SKILL_FRAMES, phases_from_json, score_segmentation

logger = logging.getLogger(__name__)


def load_sequences(path: str | Path) -> list[np.ndarray]:
    """The (T, D) sequence of one numeric matrix file (whitespace-separated, a step per line)."""
    from services.segmenter.matrix_io import load_matrix

    return [load_matrix(Path(path))]


def load_demonstrations(path: str | Path) -> list:
    """Demonstrations of a recorded session: the recorded ones, else assembled from its inputs."""
    from schemas import messages as m
    from schemas import topics as T
    from services.recording import RecordingError, read_recording
    from services.segmenter.assembly import DemoAssembler
    from services.segmenter.errors import InputDataError

    try:
        recording = read_recording(Path(path))
    except (RecordingError, OSError) as exc:
        raise InputDataError(f"{path}: {exc}") from None
    wanted = {T.DEMONSTRATION.key} | {t.key for t in T.consumed_by("segmenter")}
    decoded = []
    for msg in recording.messages:
        if msg.topic in wanted:
            decoded.append(T.topic(msg.topic).model.model_validate_json(msg.data))
    demos = [d for d in decoded if isinstance(d, m.Demonstration)]
    if not demos:
        assembler = DemoAssembler()
        for d in decoded:
            if isinstance(d, m.RobotState):
                demos += assembler.on_state(d)
            elif isinstance(d, m.ObjectPoses):
                demos += assembler.on_objects(d)
            elif isinstance(d, m.TeleopEvent):
                demos += assembler.on_event(d)
        demos += assembler.flush()  # the recording is all there is
    if not demos:
        raise InputDataError(f"{path}: no demonstrations in this recording (no demo_start/demo_end events)")
    return demos


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE", help="numeric matrix files (one step per line), or session .mcap files")
    parser.add_argument("--chains", type=int, default=None, help="independent chains (default 10)")
    parser.add_argument("--iters", type=int, default=None, help="sweeps per chain (default 1000)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    parser.add_argument("--order", type=int, default=None, help="AR order r (default 1)")
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: CPU count)")
    parser.add_argument("--out", default="result.json", help="output JSON path (default result.json)")
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                        help="any sampler setting (a SamplerConfig field; VALUE is JSON or a plain string), repeatable")
    parser.add_argument("--preprocess", dest="preprocess", action="append", default=[], metavar="KEY=VALUE",
                        help="sessions only: a preprocessing setting (a PreprocessConfig field, e.g. orientation=quaternion), repeatable")
    parser.add_argument("--grasp-split", type=float, default=None, metavar="M",
                        help="sessions only: cut a segment where a grasp ends when the tool then travels farther than M metres "
                             "(FrameConfig.grasp_split_m, docs/algorithms.md 4; default the segmenter's, 0: off)")
    parser.add_argument("--phases", metavar="RESULT.json", default=None,
                        help="sessions only: score the paper's skills against the teacher's phases "
                             "stored in this lfd experiment result (adds paper_skills to the output)")


def _settings(base: dict, settings: list[str], flag: str) -> dict:
    """``base`` updated by ``KEY=VALUE`` items (VALUE as JSON, else the plain string);
    InputDataError on a malformed item."""
    from services.segmenter.errors import InputDataError

    fields = dict(base)
    for item in settings:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise InputDataError(f"{flag} needs KEY=VALUE, got {item!r}")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        fields[key.strip()] = value
    return fields


def sampler_config(base: dict, settings: list[str], **flags):
    """A validated SamplerConfig: ``base`` fields, then the ``KEY=VALUE`` settings, then the
    explicit flags (chains, iterations, order, workers). Raises InputDataError on a malformed
    setting and pydantic's ValidationError (a ValueError) on an unknown key or a bad value."""
    from services.segmenter.bparhmm import SamplerConfig

    fields = _settings(base, settings, "--set")
    fields.update({k: v for k, v in flags.items() if v is not None})
    return SamplerConfig.model_validate(fields)


def preprocess_config(base: dict, settings: list[str]):
    """A validated PreprocessConfig: ``base`` fields, then the ``KEY=VALUE`` settings (errors as
    :func:`sampler_config`'s)."""
    from services.segmenter.config import PreprocessConfig

    return PreprocessConfig.model_validate(_settings(base, settings, "--preprocess"))


def run(args: argparse.Namespace) -> int:
    from services.segmenter.bparhmm import fit
    from services.segmenter.errors import SegmenterError

    mcaps = [f for f in args.files if Path(f).suffix.lower() == ".mcap"]
    if mcaps:
        if len(mcaps) != len(args.files):
            print("lfd segment: give either numeric matrix files or session .mcap files, not both", file=sys.stderr)
            return 2
        return _run_sessions(args)
    if args.phases or args.preprocess or args.grasp_split is not None:
        print("lfd segment: --phases, --preprocess and --grasp-split are for recorded sessions (.mcap), not matrix files", file=sys.stderr)
        return 2
    try:
        sequences, names = [], []
        for f in args.files:
            for j, seq in enumerate(load_sequences(f)):
                sequences.append(seq)
                names.append(f if j == 0 else f"{f}#{j}")
        config = sampler_config({}, args.settings, order=args.order, iterations=args.iters,
                                chains=args.chains, workers=args.workers)
    except SegmenterError as exc:
        print(f"lfd segment: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:  # pydantic validation of the flags
        print(f"lfd segment: invalid setting: {exc}", file=sys.stderr)
        return 2
    bar = None
    progress = None
    if sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=config.chains * config.iterations, unit="sweep", file=sys.stderr, desc="segment")
        done = [0] * config.chains

        def progress(chain: int, sweeps: int, _total: int) -> None:
            bar.update(sweeps - done[chain])
            done[chain] = sweeps
    try:
        result = fit(sequences, config, args.seed, progress=progress)
    except SegmenterError as exc:
        print(f"lfd segment: {exc}", file=sys.stderr)
        return 2
    finally:
        if bar is not None:
            bar.close()
    doc = {
        "seed": result.seed,
        "log_prob": result.log_prob,
        "chosen_chain": result.chosen_chain,
        "chain_log_probs": [t.log_prob for t in result.traces],
        "n_labels": len(result.features),
        "dropped_dims": list(result.dropped_dims),
        "hyperparameters": result.hyperparameters,
        "config": result.config.model_dump(mode="json"),
        "inputs": [
            {"file": name, "labels": lab.tolist(),
             "segments": [{"start": s.start, "end": s.end, "label": s.label} for s in segs]}
            for name, lab, segs in zip(names, result.labels, result.segments)
        ],
    }
    try:
        Path(args.out).write_text(json.dumps(doc, indent=1))
    except OSError as exc:
        print(f"lfd segment: cannot write {args.out}: {exc}", file=sys.stderr)
        return 2
    logger.info("wrote %s: %d labels, log prob %.1f (chain %d)", args.out, len(result.features),
                result.log_prob, result.chosen_chain)
    return 0


def _run_sessions(args: argparse.Namespace) -> int:
    from services.segmenter.config import SegmenterConfig
    from services.segmenter.errors import InputDataError, SegmenterError
    from services.segmenter.pipeline import segment_demonstrations

    try:
        scoring = _load_phases(args.phases) if args.phases else None
        demos, sources = [], []
        for f in args.files:
            for demo in load_demonstrations(f):
                demos.append(demo)
                sources.append(f)
        if scoring is not None and not set(scoring[0]) & {d.demo_id for d in demos}:
            raise InputDataError(f"{args.phases} has phases of none of these demonstrations")
        service = SegmenterConfig()
        config = sampler_config(service.sampler.model_dump(), args.settings, order=args.order,
                                iterations=args.iters, chains=args.chains, workers=args.workers)
        preprocess = preprocess_config(service.preprocess.model_dump(), args.preprocess)
        frames = service.frames
        if args.grasp_split is not None:
            if args.grasp_split < 0:
                raise InputDataError("--grasp-split must be at least 0")
            frames = frames.model_copy(update={"grasp_split_m": args.grasp_split})
        seg = segment_demonstrations(demos, sampler=config, preprocess=preprocess, frames=frames,
                                     min_segment_samples=service.min_segment_samples, seed=args.seed,
                                     chain_choice=service.chain_choice)
    except SegmenterError as exc:
        print(f"lfd segment: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"lfd segment: invalid setting: {exc}", file=sys.stderr)
        return 2
    source_of = {d.demo_id: s for d, s in zip(demos, sources)}
    doc = {
        "seed": seg.seed,
        "log_prob": seg.log_probability,
        "chain_log_probs": seg.chain_log_probabilities,
        "config": config.model_dump(mode="json"),
        "preprocess": preprocess.model_dump(mode="json"),
        "frames": frames.model_dump(mode="json"),
        "inputs": [
            {
                "file": f"{source_of[ds.demo_id]}#{ds.demo_id}/{ds.arm}",
                "labels": ds.labels,
                "segments": [s.model_dump() for s in ds.segments],
            }
            for ds in seg.demos
        ],
    }
    if scoring is not None:
        phases, expected_frames = scoring
        segmentation = [{"demo_id": ds.demo_id, "segments": [s.model_dump() for s in ds.segments]} for ds in seg.demos]
        times = {d.demo_id: np.asarray(d.times_ns) for d in demos}
        doc["paper_skills"] = score_segmentation(segmentation, phases, times, expected_frames)
        logger.info("paper skills recognised: %d/%d phases (%d demonstrations scored)",
                    doc["paper_skills"]["recognised"], doc["paper_skills"]["phases"], len(doc["paper_skills"]["demos"]))
    try:
        Path(args.out).write_text(json.dumps(doc, indent=1))
    except OSError as exc:
        print(f"lfd segment: cannot write {args.out}: {exc}", file=sys.stderr)
        return 2
    logger.info("wrote %s: %d demonstration streams, log prob %.1f", args.out, len(seg.demos), seg.log_probability)
    return 0


def _load_phases(path: str) -> tuple[dict, dict[str, str]]:
    """The teacher's phases and the task's skill frames from an lfd experiment result.json."""
    from services.segmenter.errors import InputDataError

    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputDataError(f"{path}: cannot read the experiment result ({exc})") from None
    if not isinstance(doc, dict) or "phases" not in doc:
        raise InputDataError(f"{path}: no 'phases' (written by lfd experiment since the skills were scored offline)")
    frames = PAPER_SKILL_FRAMES.get(str(doc.get("task")))
    if frames is None:
        raise InputDataError(f"{path}: no paper skills are defined for task {doc.get('task')!r}")
    try:
        return phases_from_json(doc["phases"]), frames
    except ValueError as exc:
        raise InputDataError(f"{path}: {exc}") from None
