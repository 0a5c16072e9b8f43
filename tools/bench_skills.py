"""`lfd bench skills`: are the teachers' named skills recognised, on every session and sampler seed?

For every task and session (``--sessions N``: sessions 0 .. N-1), the session's demonstration
set (:mod:`tools.demo_sets`: recorded once through the stack, then reused from ``--data``) is
segmented with every sampler seed through the segmenter service's own pipeline
(:func:`services.segmenter.pipeline.segment_demonstrations` with
:class:`~services.segmenter.config.SegmenterConfig`'s settings: the paper's 10 chains x 1000
sweeps), and the segmentation is scored against the teacher's phases as the experiments score
it (:func:`tools.skill_recognition.score_segmentation`: a phase is recognised when the segment
covering most of it has the skill's frame). Sampler seeds are offsets from the session number
(``--seeds 0,7,20``: session k is segmented with seeds k, k + 7 and k + 20).

A run *reaches the bar* when it recognises at least 96 % of its phases (the issue's 24 of 25 for
pick-place, scaled: ``ceil(0.96 n)``). ``--set KEY=VALUE`` changes a sampler setting and
``--preprocess KEY=VALUE`` a preprocessing setting, to compare variants on the same sets and
seeds. One JSON document goes to stdout (and ``--json OUT``); a table of the runs to stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

#: fraction of a run's phases that must be recognised (24 of 25 for pick-place)
BAR_FRACTION = 0.96


def register(parser: argparse.ArgumentParser) -> None:
    from tools.demo_sets import DEFAULT_DATA_DIR, DEMO_CONFIG_SETS

    parser.add_argument("--tasks", nargs="+", default=list(DEMO_CONFIG_SETS), choices=list(DEMO_CONFIG_SETS),
                        help="tasks (default: all four)")
    parser.add_argument("--sessions", type=int, default=5, help="demonstration sets per task: sessions 0 .. N-1 (default 5)")
    parser.add_argument("--first-session", type=int, default=0, help="number of the first session (default 0)")
    parser.add_argument("--seeds", default="0,7,20", help="sampler seed offsets from the session number (default 0,7,20)")
    parser.add_argument("--chains", type=int, default=None, help="chains (default: the segmenter's, 10)")
    parser.add_argument("--iters", type=int, default=None, help="sweeps per chain (default: the segmenter's, 1000)")
    parser.add_argument("--set", dest="settings", action="append", default=[], metavar="KEY=VALUE",
                        help="a sampler setting (SamplerConfig field), repeatable")
    parser.add_argument("--preprocess", dest="preprocess", action="append", default=[], metavar="KEY=VALUE",
                        help="a preprocessing setting (PreprocessConfig field), repeatable")
    parser.add_argument("--chain-choice", choices=["framed", "log_prob"], default=None,
                        help="which chain is kept (default: the segmenter's, framed)")
    parser.add_argument("--data", type=Path, default=DEFAULT_DATA_DIR, help=f"demonstration sets (default {DEFAULT_DATA_DIR})")
    parser.add_argument("--no-record", action="store_true", help="fail instead of recording a missing set")
    parser.add_argument("--json", type=Path, help="also write the JSON document here")


def bar(phases: int) -> int:
    """Recognised phases a run needs: ceil(0.96 n)."""
    return int(math.ceil(BAR_FRACTION * phases - 1e-9))


def misses(skills: dict) -> list[str]:
    """'<demo>[/<arm>] <skill>: <frame>' for every phase not recognised."""
    out = []
    for row in skills["demos"]:
        for p in row["phases"]:
            if not p["recognised"]:
                where = row["demo_id"].split("/")[1] + (f"/{row['arm']}" if "arm" in row else "")
                out.append(f"{where} {p['skill']}: {p['frame']} (cover {p['coverage']})")
    return out


def score_run(demo_set, seg) -> dict:
    """Score one segmentation (a :class:`~schemas.messages.Segmentation`) of ``demo_set``."""
    from tools.experiments.harness import segmentation_json
    from tools.skill_recognition import PAPER_SKILL_FRAMES, score_segmentation

    times = {d.demo_id: np.asarray(d.times_ns) for d in demo_set.demonstrations}
    skills = score_segmentation(segmentation_json(seg), demo_set.phases, times, PAPER_SKILL_FRAMES[demo_set.task])
    return {
        "recognised": skills["recognised"],
        "phases": skills["phases"],
        "at_bar": skills["recognised"] >= bar(skills["phases"]),
        "all_segments_framed": all(s.frame is not None for d in seg.demos for s in d.segments),
        "labels": {arm: len({s.label for d in seg.demos if d.arm == arm for s in d.segments}) for arm in ("left", "right")
                   if any(d.arm == arm for d in seg.demos)},
        "log_prob": round(seg.log_probability, 2),
        "missed": misses(skills),
        "consistent_labels": skills["consistent_labels"],
    }


def run(args: argparse.Namespace) -> int:
    from services.segmenter.config import SegmenterConfig
    from services.segmenter.errors import SegmenterError
    from services.segmenter.pipeline import segment_demonstrations
    from tools.demo_sets import DemoSetError, ensure_sets
    from tools.segment_cmd import preprocess_config, sampler_config

    try:
        offsets = [int(s) for s in str(args.seeds).split(",") if s.strip()]
        service = SegmenterConfig()
        sampler = sampler_config(service.sampler.model_dump(), args.settings, chains=args.chains, iterations=args.iters)
        preprocess = preprocess_config(service.preprocess.model_dump(), args.preprocess)
    except (ValueError, SegmenterError) as exc:
        print(f"lfd bench skills: invalid setting: {exc}", file=sys.stderr)
        return 2
    chain_choice = args.chain_choice or service.chain_choice
    sessions = list(range(args.first_session, args.first_session + args.sessions))
    try:
        sets = ensure_sets([(t, s) for t in args.tasks for s in sessions], args.data, record=not args.no_record)
    except DemoSetError as exc:
        print(f"lfd bench skills: {exc}", file=sys.stderr)
        return 2
    doc: dict = {
        "benchmark": "skills",
        "sampler": sampler.model_dump(mode="json"),
        "preprocess": preprocess.model_dump(mode="json"),
        "seed_offsets": offsets,
        "chain_choice": chain_choice,
        "tasks": {},
    }
    for demo_set in sets:
        entry = doc["tasks"].setdefault(demo_set.task, {"runs": []})
        for offset in offsets:
            seed = demo_set.session + offset
            t0 = time.monotonic()
            try:
                seg = segment_demonstrations(list(demo_set.demonstrations), sampler=sampler, preprocess=preprocess,
                                             frames=service.frames, min_segment_samples=service.min_segment_samples, seed=seed,
                                             chain_choice=chain_choice)
            except SegmenterError as exc:
                entry["runs"].append({"session": demo_set.session, "seed": seed, "error": str(exc), "at_bar": False})
                print(f"{demo_set.task} session {demo_set.session} seed {seed}: failed: {exc}", file=sys.stderr)
                continue
            row = {"session": demo_set.session, "seed": seed, **score_run(demo_set, seg),
                   "wall_s": round(time.monotonic() - t0, 1), "load": [round(v, 2) for v in os.getloadavg()]}
            entry["runs"].append(row)
            print(f"{demo_set.task} session {demo_set.session} seed {seed}: {row['recognised']}/{row['phases']}"
                  f"{'' if row['at_bar'] else ' (below the bar)'} labels {row['labels']} log p {row['log_prob']}"
                  + (f"; missed: {'; '.join(row['missed'])}" if row["missed"] else ""), file=sys.stderr)
    for entry in doc["tasks"].values():
        runs = entry["runs"]
        scored = [r for r in runs if "recognised" in r]
        entry["runs_at_bar"] = sum(bool(r["at_bar"]) for r in runs)
        entry["n_runs"] = len(runs)
        entry["recognised"] = sum(r["recognised"] for r in scored)
        entry["phases"] = sum(r["phases"] for r in scored)
        entry["min_recognised"] = min((f"{r['recognised']}/{r['phases']}" for r in scored),
                                      key=lambda s: int(s.split("/")[0]) / int(s.split("/")[1]), default=None)
    doc["all_runs_at_bar"] = all(e["runs_at_bar"] == e["n_runs"] for e in doc["tasks"].values())
    text = json.dumps(doc, indent=1)
    print(text)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(text)
    for task, entry in doc["tasks"].items():
        print(f"{task}: {entry['runs_at_bar']}/{entry['n_runs']} runs at the bar, "
              f"{entry['recognised']}/{entry['phases']} phases, worst {entry['min_recognised']}", file=sys.stderr)
    return 0
