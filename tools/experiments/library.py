"""`lfd experiment library`: the paper's experiment 2 (section 3.3.2), a skill library on the real stack.

The teacher demonstrates pick-and-place in the task's five demonstration configurations (as in
experiment 1); the segmenter segments them and that segmentation becomes a frozen skill
library (``services/segmenter/library.py``: each skill's AR parameters, the normalisation, and
its segments as exemplars for frame detection). Then the teacher gives one new demonstration,
in a configuration of its own, which the segmenter segments against the library
(``SegmentRequest.library_demo_ids``): the library's skills are recognised by their frozen
parameters, never re-estimated, new skills could still be born. Each segment of the new
demonstration is reported with the library skill it was recognised as, and each of its phases
(the teacher's script) is checked against the library skill the same phase had in the
library's own demonstrations: the same label and the same frame. The planner then replays the
task in novel configurations from that one demonstration (Algorithm 1: its segments are the
exemplars, its frames come from clustering its segments' end points with the library's).

    lfd experiment library [--trials 10] [--seed S] [--json OUT]

Writes ``<out>/result.json`` (the common layout, plus ``library``: the library session's
skills; ``new_demonstration``: the recognition per segment and per phase) and
``<out>/segmentation.png`` (the library's demonstrations and the new one). Exit 0 when every
trial succeeded.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter

import numpy as np

from tools.experiments.harness import (
    ExperimentError,
    Harness,
    add_common_args,
    novel_configurations,
    segmentation_json,
    trial_record,
)
from tools.skill_recognition import PAPER_SKILL_FRAMES, score_segmentation

TASK = "pick-place"
DESCRIPTION = ("the paper's experiment 2: a segmented pick-place session becomes a skill library; one new demonstration "
               "is segmented against it and replayed in novel configurations")


def register(parser: argparse.ArgumentParser) -> None:
    add_common_args(parser, trials=10)
    parser.add_argument("--demos", type=int, default=5, help="demonstrations of the library session (default 5)")


def new_demonstration_config(seed: int) -> str:
    """The configuration of the single new demonstration: a draw of its own (not a trial's)."""
    draw = int(np.random.SeedSequence([int(seed), 2]).generate_state(1)[0])
    return f"seed-{draw % 1_000_000 + 10_000}"


def library_skill_of_phases(skills: dict) -> list[tuple[int | None, str | None]]:
    """The (label, frame) each phase position has in most of the library's demonstrations."""
    rows = [row["phases"] for row in skills["demos"]]
    n = min((len(r) for r in rows), default=0)
    return [Counter((r[i]["label"], r[i]["frame"]) for r in rows).most_common(1)[0][0] for i in range(n)]


def recognition(new_seg: list[dict], new_skills: dict, expected: list[tuple[int | None, str | None]],
                library_skills: dict[str, int]) -> dict:
    """Which library skill each segment and each phase of the new demonstration was recognised as."""
    segments = [
        {"arm": d["arm"], "start": s["start"], "end": s["end"], "label": s["label"], "skill": s["skill"], "frame": s["frame"],
         "library_skill": s["label"] < library_skills.get(d["arm"], 0)}
        for d in new_seg for s in d["segments"]
    ]
    phases = []
    for row in new_skills["demos"]:
        for i, p in enumerate(row["phases"]):
            want = expected[i] if i < len(expected) else (None, None)
            phases.append({"skill": p["skill"], "label": p["label"], "frame": p["frame"], "coverage": p["coverage"],
                           "library_label": want[0], "library_frame": want[1],
                           "right": (p["label"], p["frame"]) == want and want[0] is not None})
    return {
        "segments": segments,
        "phases": phases,
        "every_segment_a_library_skill": bool(segments) and all(s["library_skill"] for s in segments),
        "every_phase_the_right_library_skill": bool(phases) and all(p["right"] for p in phases),
    }


def body(h: Harness, args: argparse.Namespace, result: dict) -> None:
    """Library session, new demonstration, library segmentation, replay; ``result`` filled as it goes."""
    from sim.tasks import make_task

    if args.demos < 2:
        raise ExperimentError("a library needs at least two demonstrations (frames need two examples)")
    result["task"] = TASK
    library_names = list(make_task(TASK).configuration_sets()["demo"][: args.demos])
    library_phases = h.demonstrate(TASK, library_names, teacher_seed=args.seed * 100, result=result)
    new_name = new_demonstration_config(args.seed)
    print(f"the new demonstration: {new_name}", file=sys.stderr)
    new_phases = h.demonstrate(TASK, [new_name], teacher_seed=args.seed * 100 + 50, result=result)
    library_ids, new_ids = list(library_phases), list(new_phases)
    frames = PAPER_SKILL_FRAMES[TASK]

    print(f"segmenting the library's {len(library_ids)} demonstrations ({args.chains} chains x {args.iters} sweeps)", file=sys.stderr)
    lib_seg = h.segment(chains=args.chains, iters=args.iters, seed=args.seed, timeout_s=1800.0, demo_ids=library_ids)
    times = {demo_id: np.asarray(d.times_ns) for demo_id, d in h.assembled_demonstrations().items()}
    lib_json = segmentation_json(lib_seg)
    lib_skills = score_segmentation(lib_json, library_phases, times, frames)
    result["library"] = {"demo_ids": library_ids, "segmentation_log_probability": lib_seg.log_probability,
                         "paper_skills": lib_skills, "skills_per_phase": library_skill_of_phases(lib_skills)}
    result["segmentation"] = lib_json
    print(f"library: paper skills recognised in {lib_skills['recognised']}/{lib_skills['phases']} phases", file=sys.stderr)

    print("segmenting the new demonstration against the library", file=sys.stderr)
    new_seg = h.segment(chains=args.chains, iters=args.iters, seed=args.seed, timeout_s=1800.0, demo_ids=new_ids,
                        library_demo_ids=library_ids)
    times = {demo_id: np.asarray(d.times_ns) for demo_id, d in h.assembled_demonstrations().items()}
    new_json = segmentation_json(new_seg)
    new_skills = score_segmentation(new_json, new_phases, times, frames)
    rec = recognition(new_json, new_skills, result["library"]["skills_per_phase"], new_seg.library_skills)
    result["new_demonstration"] = {"config": new_name, "demo_id": new_ids[0], "library_skills": new_seg.library_skills,
                                   "segmentation_log_probability": new_seg.log_probability, "paper_skills": new_skills, **rec}
    result["segmentation"] = lib_json + new_json
    result["all_segments_framed"] = all(s.frame is not None for d in new_seg.demos for s in d.segments)
    for p in rec["phases"]:
        print(f"  {p['skill']}: label {p['label']} @ {p['frame']} (library: {p['library_label']} @ {p['library_frame']})"
              f"{'' if p['right'] else '  WRONG'}", file=sys.stderr)

    trials: list[dict] = []
    result["trial_results"] = trials
    for k, name in enumerate(novel_configurations(args.seed, args.trials)):
        h.reset_and_settle(TASK, name, args.perception_settle)
        success, detail = h.replay(TASK, timeout_s=args.trial_timeout)
        trials.append(trial_record(name, success, detail))
        print(f"trial {k + 1}/{args.trials} {name}: {'success' if success else 'FAILED'} ({detail})", file=sys.stderr)
