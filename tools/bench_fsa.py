"""`lfd bench fsa`: time to build and split a task FSA (paper 4.2.2), and to train its classifiers.

A synthetic task of ``--segments`` steps (default 15) demonstrated ``--demos`` times (default
20): step ``k`` is motion category ``k mod --labels`` (5 by default, so each category recurs)
of the left arm, framed in one of three objects or the torso by its step, with a length drawn
around a step-specific mean; each demonstration skips one step with probability 0.2, so the
automaton has branches to classify. Demonstrations are random walks of the tool with three
static objects (their content only matters for the classifiers' cost). Phases timed, the
median of ``--repeats`` runs each: construction (segments ordered, nodes, transitions), node
splitting until no split applies, observation features and transition classifiers. Prints
one JSON document with the timings, node and split counts and the target (under 1 s for
building and splitting 20 x 15).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

from schemas import messages as m

OBJECTS = ("block_a", "block_b", "block_c")


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--demos", type=int, default=20, help="demonstrations (default 20)")
    parser.add_argument("--segments", type=int, default=15, help="steps of the task, segments per demonstration (default 15)")
    parser.add_argument("--labels", type=int, default=5, help="motion categories the steps cycle through (default 5)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per phase; the median is reported (default 5)")
    parser.add_argument("--seed", type=int, default=0)


def synthetic_task(demos: int, segments: int, labels: int, seed: int) -> tuple[m.Segmentation, list[m.Demonstration]]:
    """The segmentation and demonstrations of the module docstring."""
    rng = np.random.default_rng(seed)
    frames = [*OBJECTS, m.TORSO_FRAME]
    step_frame = [frames[rng.integers(len(frames))] for _ in range(segments)]
    step_mean = rng.integers(8, 40, segments)
    entries, demonstrations, starts = [], [], {}
    for i in range(demos):
        demo_id = f"synthetic/demo-{i + 1}"
        skip = int(rng.integers(segments)) if rng.random() < 0.2 else -1
        t, segs = 0, []
        for k in range(segments):
            if k == skip:
                continue
            length = max(3, int(rng.normal(step_mean[k], 3)))
            label = k % labels
            segs.append(m.Segment(start=t, end=t + length, label=label, skill=f"left/{label}@{step_frame[k]}", frame=step_frame[k]))
            t += length
        walk = np.cumsum(rng.normal(0, 0.005, (t, 3)), axis=0) + [0.5, 0.2, 0.0]
        left = np.hstack([walk, np.tile([0.0, 0.0, 0.0, 1.0], (t, 1)), np.full((t, 1), 0.08)])
        poses = {name: [[0.6 + 0.05 * j + rng.normal(0, 0.02), rng.normal(0, 0.05), -0.2, 0.0, 0.0, 0.0, 1.0]] * t for j, name in enumerate(OBJECTS)}
        demonstrations.append(m.Demonstration(
            stamp_ns=0, demo_id=demo_id, start_ns=0, end_ns=(t - 1) * 100_000_000, times_ns=[k * 100_000_000 for k in range(t)],
            left=left.tolist(), right=left.tolist(), active_arm=["left"] * t, object_poses=poses,
        ))  # fmt: skip
        entries.append(m.DemoSegmentation(demo_id=demo_id, arm="left", labels=[], segments=segs))
        starts[demo_id] = demonstrations[-1].first_seen_object_poses()
    seg = m.Segmentation(
        stamp_ns=0, request_id="bench", demos=entries, seed=seed, chains=1, iterations=1, log_probability=0.0,
        chain_log_probabilities=[], object_poses_at_start=starts,
    )  # fmt: skip
    return seg, demonstrations


def _median_s(fn, repeats: int):
    times, value = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        value = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), value


def run(args: argparse.Namespace) -> int:
    from services.planner.fsa.classifier import exemplar_observations, transition_classifiers
    from services.planner.fsa.construction import fsa_from_segmentation
    from services.planner.fsa.observation import FeatureSpace, common_objects
    from services.planner.fsa.splitting import split_nodes

    seg, demos = synthetic_task(args.demos, args.segments, args.labels, args.seed)
    by_id = {d.demo_id: d for d in demos}
    build_s, basic = _median_s(lambda: fsa_from_segmentation(seg), args.repeats)
    split_s, (graph, splits) = _median_s(lambda: split_nodes(basic, alpha=0.05), args.repeats)
    both_s, _ = _median_s(lambda: split_nodes(fsa_from_segmentation(seg), alpha=0.05), args.repeats)
    space = FeatureSpace(common_objects(demos))
    classify_s, classifiers = _median_s(lambda: transition_classifiers(graph, exemplar_observations(graph, by_id, space)), args.repeats)
    criteria: dict[str, int] = {}
    for s in splits:
        for c in s.criteria:
            criteria[c] = criteria.get(c, 0) + 1
    doc = {
        "benchmark": "fsa",
        "demos": args.demos,
        "segments_per_demo": args.segments,
        "exemplars": len(basic.exemplars),
        "nodes_before_splitting": len(basic.node_order),
        "nodes_after_splitting": len(graph.node_order),
        "splits": len(splits),
        "splits_by_criterion": criteria,
        "transition_classifiers": len(classifiers),
        "build_ms": round(build_s * 1e3, 2),
        "split_ms": round(split_s * 1e3, 2),
        "build_and_split_ms": round(both_s * 1e3, 2),
        "features_and_classifiers_ms": round(classify_s * 1e3, 2),
        "repeats": args.repeats,
        "target_build_and_split_ms": 1000,
        "meets_target": both_s < 1.0,
    }
    print(json.dumps(doc, indent=1))
    return 0
