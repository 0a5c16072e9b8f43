"""`lfd bench integration SESSION.mcap [PART.mcap ...]`: the wall time of Algorithm 2's integration
(paper 4.2.4; issue 15's target: under 60 s on this machine, a person waits for it after every
correction).

Reads every demonstration and correction recorded in the session (an `lfd experiment assembly`
recording and its rotated parts), segments them all from scratch with the segmenter's settings
(both arms, ``--chains`` x ``--iters``, seed ``--seed``, the grasp split ``--grasp-split``) and
builds the ``fsa-ic`` automaton (node splitting, transition classifiers, the corrections'
attachments), as the segmenter and the planner do after a correction. The median of
``--repeats`` runs. Prints one JSON document: the inputs, each phase's seconds, the automaton's
size, the target and whether it is met. Nothing else runs: on the stack the simulator and
perception share the cores, and the experiment's own ``integration_s`` is measured there.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

TARGET_S = 60.0


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="SESSION.mcap", help="a recorded session and its rotated parts")
    parser.add_argument("--seed", type=int, default=0, help="segmentation seed (default 0)")
    parser.add_argument("--chains", type=int, default=None, help="chains (default the segmenter's, 10)")
    parser.add_argument("--iters", type=int, default=None, help="sweeps per chain (default the segmenter's, 1000)")
    parser.add_argument("--grasp-split", type=float, default=0.05, metavar="M",
                        help="the segmenter's grasp split, as the assembly experiment sets it (default 0.05; 0: off)")
    parser.add_argument("--repeats", type=int, default=1, help="runs; the median is reported (default 1)")


def _demonstrations(files: list[str]) -> list:
    from services.segmenter.errors import InputDataError
    from tools.segment_cmd import load_demonstrations

    seen: dict[str, object] = {}
    empty = []
    for f in files:
        try:
            demos = load_demonstrations(f)
        except InputDataError as exc:  # a rotated part may hold none: the session's others do
            empty.append(str(exc))
            continue
        for demo in demos:
            seen.setdefault(demo.demo_id, demo)
    if not seen:
        raise InputDataError("; ".join(empty))
    return list(seen.values())


def run(args: argparse.Namespace) -> int:
    from services.planner.fsa.learned import learn_fsa
    from services.segmenter.config import SegmenterConfig
    from services.segmenter.errors import SegmenterError
    from services.segmenter.pipeline import segment_demonstrations

    if args.repeats < 1 or args.grasp_split < 0:
        print("lfd bench integration: --repeats must be at least 1 and --grasp-split at least 0", file=sys.stderr)
        return 2
    try:
        demos = _demonstrations(args.files)
    except SegmenterError as exc:
        print(f"lfd bench integration: {exc}", file=sys.stderr)
        return 2
    corrections = [d.demo_id for d in demos if d.is_correction]
    if not corrections:
        print("lfd bench integration: the session has no correction to integrate", file=sys.stderr)
        return 2
    svc = SegmenterConfig()
    sampler = svc.sampler.model_copy(update={k: v for k, v in (("chains", args.chains), ("iterations", args.iters)) if v is not None})
    frames = svc.frames.model_copy(update={"grasp_split_m": args.grasp_split})
    by_id = {d.demo_id: d for d in demos}
    runs = []
    for _ in range(args.repeats):
        started = time.perf_counter()
        seg = segment_demonstrations(demos, sampler=sampler, preprocess=svc.preprocess, frames=frames,
                                     min_segment_samples=svc.min_segment_samples, seed=args.seed, chain_choice=svc.chain_choice)
        segmented = time.perf_counter()
        learned = learn_fsa(seg, by_id, split=True, min_segment_samples=svc.min_segment_samples)
        built = time.perf_counter()
        runs.append((segmented - started, built - segmented, built - started, seg, learned))
    segment_s = statistics.median(r[0] for r in runs)
    fsa_s = statistics.median(r[1] for r in runs)
    total_s = statistics.median(r[2] for r in runs)
    seg, learned = runs[-1][3], runs[-1][4]
    doc = {
        "benchmark": "integration",
        "files": args.files,
        "demonstrations": len(demos) - len(corrections),
        "corrections": corrections,
        "chains": sampler.chains,
        "iterations": sampler.iterations,
        "seed": args.seed,
        "grasp_split_m": args.grasp_split,
        "cpu_count": os.cpu_count(),
        "load_average_1min_at_end": round(os.getloadavg()[0], 2),
        "repeats": args.repeats,
        "segment_s": round(segment_s, 2),
        "fsa_build_s": round(fsa_s, 2),
        "total_s": round(total_s, 2),
        "target_s": TARGET_S,
        "within_target": total_s < TARGET_S,
        "log_probability": round(seg.log_probability, 1),
        "nodes": len(learned.graph.node_order),
        "splits": len(learned.splits),
        "corrections_attached": [a.describe(learned.graph) for a in learned.corrections],
    }
    print(json.dumps(doc, indent=1))
    return 0
