"""`lfd experiment assembly`: the paper's Table 1 (section 4.3.2) on the real stack.

    lfd experiment assembly [--methods asm,fsa-basic,fsa-split,fsa-ic] [--trials 10] [--seed S] [--json OUT]
                            [--demos 8] [--corrections-in far-1,difficult-angle-1]

1. The two-arm teacher demonstrates the task in ``demo-1`` .. ``demo-8``; the BP-AR-HMM
   segments every demonstration (``--chains`` x ``--iters``).
2. Corrections: ``fsa-split`` replays each contingency configuration (a far leg, a difficult
   angle) with the correction teacher watching (:mod:`tools.experiments.watched_replay`);
   where the replay goes wrong it stops the robot and demonstrates the rest.
3. The trials of ``asm``, ``fsa-basic`` and ``fsa-split`` (learned from the demonstrations:
   they leave corrections out), then integration (Algorithm 2: the demonstrations and every
   correction segmented from scratch, timed, ``integration_s``) and the trials of ``fsa-ic``.
   The trials are novel configurations drawn from the seed, 4 straight, 3 far, 3 difficult
   angle per 10, the same for every method; nobody corrects them, the watcher only says
   what went wrong, and the scripted assistant (the paper's operator,
   :mod:`sim.teachers.assembly_assistant`) moves the leg or the top by at most 5 cm where a
   skill ended short of where the task needs it.

``result.json`` has, per method (``methods``), ``trial_results`` (each with ``config``,
``family``, ``success`` (with the assistant's help: the paper's protocol), ``assists`` (how many),
``assisted`` (what was moved, how far and why), ``strict_success`` (succeeded with no assist: the
trial without assists, since an assist comes only where a skill ended short), the node
path the planner chose, and when it failed the ``reason``: ``a loop`` (the planner's step or
no-progress limit), ``a missed grasp`` / ``out of reach`` (the watcher's verdict, or a skill refused as out of reach), ``a failed
insertion`` (the leg was held, the task not done), ``misclassification`` (the planner reached
its end node with the leg never held), ``timed out`` (the trial's time-out stopped the replay) or the planner's own words), ``successes``,
``strict_successes`` and ``assists_per_success`` (the paper's Table 1 column); the
corrections collected (``corrections``); the automata as ``lfd fsa build`` writes them under
``<out>/<method>/`` (``fsa``). Exit 0 when every trial succeeded.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from tools.experiments.harness import ExperimentError, Harness, add_common_args, segmentation_json, trial_record

TASK = "assembly"
METHODS = ("asm", "fsa-basic", "fsa-split", "fsa-ic")
DESCRIPTION = "the paper's Table 1: the assembly task by four sequencing methods, with interactive corrections for fsa-ic"
#: the family of each of 10 trials, in the paper's proportions (Table 1's rows)
FAMILY_PATTERN = ("straight",) * 4 + ("far",) * 3 + ("difficult-angle",) * 3


def register(parser: argparse.ArgumentParser) -> None:
    add_common_args(parser, trials=10)
    parser.add_argument("--demos", type=int, default=8, help="demonstrations, in the task's demonstration configurations")
    parser.add_argument("--methods", type=_methods, default=list(METHODS), metavar="M[,M...]", help=f"sequencing methods ({', '.join(METHODS)})")
    parser.add_argument(
        "--wrist-roll-speed", type=float, default=3.0, metavar="RAD_S",
        help="the executor's speed limit of the wrist roll (default 3 rad/s, the URDF's 3.6 less a margin; the other joints keep "
             "1 rad/s): the screwing is a wrist turn the teacher makes at 2-4 rad/s, and at 1 rad/s its replay took 54-106 s",
    )  # fmt: skip
    parser.add_argument(
        "--phase-convergence", type=float, default=0.999, metavar="FRACTION",
        help="the executor's DMP phase convergence at the demonstration's end (default 0.999; the paper's 0.95 leaves 5%% of a "
             "new start's offset at that time, and an insertion started far from the demonstrated start lands on the rim: "
             "docs/algorithms.md 8.10)",
    )  # fmt: skip
    parser.add_argument(
        "--grasp-split", type=float, default=0.05, metavar="M",
        help="the segmenter cuts a segment where a grasp ends when the tool then travels farther than M metres (default 0.05, "
             "the frame clusters' radius; 0: off, the paper's): the descent onto the leg and the carry to the top were one skill "
             "framed in the top in some chains, and replayed there the fingers closed off the leg (docs/algorithms.md 4)",
    )  # fmt: skip
    parser.add_argument(
        "--held-aim", action=argparse.BooleanOptionalAction, default=True,
        help="the planner moves the tool so the leg, as perception sees it in the hand, follows the demonstration (default on; "
             "--no-held-aim: the tool follows it, the paper's): a leg grasped 4-5 mm further along left the screw above the "
             "thread's engagement depth (docs/algorithms.md 8.12)",
    )  # fmt: skip
    parser.add_argument("--corrections-in", type=_names, default=["far-1", "difficult-angle-1"], metavar="C[,C...]",
                        help="contingency configurations fsa-split replays for the correction teacher to correct")  # fmt: skip


def service_env(args: argparse.Namespace) -> dict[str, str]:
    """The executor's wrist-roll speed limit (``--wrist-roll-speed``) and DMP phase convergence (``--phase-convergence``),
    the segmenter's grasp split (``--grasp-split``) and the planner's held-object aim (``--held-aim``)."""
    return {"LFD_EXECUTOR_WRIST_ROLL_SPEED_RAD_S": f"{args.wrist_roll_speed:g}",
            "LFD_EXECUTOR_PHASE_CONVERGENCE": f"{args.phase_convergence:g}",
            "LFD_SEGMENTER_GRASP_SPLIT_M": f"{args.grasp_split:g}",
            "LFD_PLANNER_HELD_AIM": "1" if args.held_aim else "0"}


def _names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def _methods(text: str) -> list[str]:
    names = _names(text)
    unknown = [n for n in names if n not in METHODS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f"unknown method {', '.join(unknown) or text!r}; choose from {', '.join(METHODS)}")
    return list(dict.fromkeys(names))


def trial_configurations(seed: int, trials: int) -> list[str]:
    """``trials`` novel configuration names (``seed-<n>``), families in :data:`FAMILY_PATTERN`'s
    proportions and order, drawn from ``seed`` (``seed-<n>`` has family ``FAMILIES[n % 3]``)."""
    from sim.tasks.assembly import FAMILIES

    rng = np.random.default_rng([int(seed), 15])
    out: list[str] = []
    for k in range(trials):
        family = FAMILY_PATTERN[k % len(FAMILY_PATTERN)]
        while True:
            n = 3 * int(rng.integers(7_000, 300_000)) + FAMILIES.index(family)
            if f"seed-{n}" not in out:
                break
        out.append(f"seed-{n}")
    return out


def failure_reason(outcome) -> str:
    """Why a trial failed, from the planner's last status and what the watcher saw (see the module docstring)."""
    detail = outcome.detail
    if "no progress" in detail or "step limit" in detail:
        return "a loop"
    if detail.startswith("timed out"):
        return "timed out"  # the trial's time-out stopped a replay still going (a slow skill, or a loop the limits did not catch)
    if outcome.verdict is not None:
        if outcome.verdict.contingency == "gave up" and detail.startswith("done"):
            return "misclassification"  # the automaton went to its end with the leg never held
        return {"missed grasp": "a missed grasp", "stopped short": "out of reach", "gave up": detail or "the planner gave up"}[
            outcome.verdict.contingency]  # fmt: skip
    if "refused" in detail and not detail.startswith("done"):  # the planner gave up on a skill the executor would not run
        return "out of reach" if ("unreachable" in detail or "IK failed" in detail) else detail
    if outcome.held:
        return "a failed insertion"
    if detail.startswith("done"):
        return "misclassification"
    return detail or "the task's success predicate is false"


def failure_evidence(decisions: list[dict]) -> str:
    """What the recorded decisions show of a failure (the report's "why"): a node chosen again
    and again (a loop), and the last decision that had a choice, its pick against the others'
    distances; "no decision was made" when the planner decided nothing."""
    if not decisions:
        return "no decision was made"
    chosen = [d["chosen"] for d in decisions]
    parts = []
    repeated = max(set(chosen), key=chosen.count)
    if chosen.count(repeated) > 2:
        parts.append(f"{repeated} chosen {chosen.count(repeated)} times in {len(chosen)} decisions")
    choices = [d for d in decisions if len(d["candidates"]) > 1]
    if choices:
        d = choices[-1]
        others = ", ".join(f"{n} {'-' if v is None else f'{v:.3f}'}" for n, v in d["candidates"].items() if n != d["chosen"])
        mine = d["candidates"].get(d["chosen"])
        parts.append(f"at {d['node']} ({d['rule']}) chose {d['chosen']} ({'-' if mine is None else f'{mine:.3f}'}) over {others}")
    else:
        parts.append("no decision had a choice: " + " -> ".join(chosen))
    return "; ".join(parts)


def body(h: Harness, args: argparse.Namespace, result: dict) -> None:
    """Demonstrate, segment, collect corrections, run the trials, integrate, run fsa-ic's trials."""
    from sim.tasks import make_task

    if args.demos < 1:
        raise ExperimentError("needs at least one demonstration")
    task = make_task(TASK)
    demo_names = list(task.configuration_sets()["demo"][: args.demos])
    result["task"] = TASK
    result["wrist_roll_speed_rad_s"] = args.wrist_roll_speed
    result["phase_convergence"] = args.phase_convergence
    result["grasp_split_m"] = args.grasp_split
    result["held_aim"] = args.held_aim
    h.demonstrate(TASK, demo_names, teacher_seed=args.seed * 100, result=result)
    print(f"segmenting {len(demo_names)} demonstrations ({args.chains} chains x {args.iters} sweeps)", file=sys.stderr)
    seg = h.segment(chains=args.chains, iters=args.iters, seed=args.seed, timeout_s=3600.0)
    result.update({"segmentation": segmentation_json(seg), "segmentation_log_probability": seg.log_probability})
    from sim.teachers.assembly_assistant import AssemblyAssistant
    from tools.experiments.watched_replay import decision_inbox, watched_replay

    decisions = decision_inbox(h)

    # ---- corrections, where fsa-split goes wrong in the contingency configurations
    corrections: list[dict] = []
    result["corrections"] = corrections
    for k, name in enumerate(args.corrections_in):
        h.reset_and_settle(TASK, name, args.perception_settle)
        outcome = watched_replay(h, task.configuration(name), decisions=decisions, method="fsa-split", correct=True,
                                 timeout_s=args.trial_timeout, teacher_seed=args.seed * 100 + 50 + k)  # fmt: skip
        corrections.append({
            "config": name, "corrected": outcome.corrected, "demo_id": outcome.correction_id, "success": bool(outcome.success),
            "what_went_wrong": outcome.verdict.detail if outcome.verdict else None, "path": outcome.path, "detail": outcome.detail,
        })  # fmt: skip
        print(f"correction run {name}: {'corrected' if outcome.corrected else 'not corrected'} ({outcome.detail})", file=sys.stderr)
    collected = [c["demo_id"] for c in corrections if c["corrected"]]
    assembled = h.assembled_demonstrations()
    for c in corrections:
        demo = assembled.get(c["demo_id"]) if c["demo_id"] else None
        c["correction_node"] = demo.correction_node if demo is not None else None

    trials = trial_configurations(args.seed, args.trials)
    result["trial_configs"] = trials
    result["trial_results"] = []
    per_method: dict = result.setdefault("methods", {})

    def run_trials(method: str) -> None:
        rows = per_method.setdefault(method, {"trial_results": [], "successes": 0, "strict_successes": 0})
        for k, name in enumerate(trials):
            config = task.configuration(name)
            h.reset_and_settle(TASK, name, args.perception_settle)
            outcome = watched_replay(h, config, decisions=decisions, method=method, correct=False, timeout_s=args.trial_timeout,  # type: ignore[arg-type]
                                     assistant=AssemblyAssistant())  # fmt: skip
            assisted = [{"object": a.object, "offset_m": [round(v, 4) for v in a.offset_m], "why": a.why} for a in outcome.assists]
            record = trial_record(name, outcome.success, outcome.detail, method=method, family=str(config.params.get("family")),
                                  assists=len(assisted), assisted=assisted, strict_success=bool(outcome.success) and not assisted,
                                  path=outcome.path, decisions=outcome.decisions)  # fmt: skip
            if not outcome.success:
                record["reason"] = failure_reason(outcome)
                record["evidence"] = failure_evidence(outcome.decisions)
            rows["trial_results"].append(record)
            rows["successes"] += bool(outcome.success)
            rows["strict_successes"] += record["strict_success"]
            helped = sum(r["assists"] for r in rows["trial_results"] if r["success"])
            rows["assists_per_success"] = round(helped / rows["successes"], 2) if rows["successes"] else None
            result["trial_results"].append(record)
            print(f"trial {k + 1}/{len(trials)} {name} ({record['family']}) {method}: "
                  f"{'success' if outcome.success else 'FAILED: ' + record['reason']}"
                  f"{f' ({len(assisted)} assist)' if assisted else ''}", file=sys.stderr)  # fmt: skip

    for method in (name for name in args.methods if name != "fsa-ic"):
        _write_automaton(seg, list(h.assembled_demonstrations().values()), method, args, result)
        run_trials(method)
    if "fsa-ic" in args.methods:
        ids = [d.demo_id for d in h.assembled_demonstrations().values()]
        print(f"integration: segmenting {len(ids)} demonstrations and corrections from scratch", file=sys.stderr)
        started = time.monotonic()
        seg_ic = h.segment(chains=args.chains, iters=args.iters, seed=args.seed, timeout_s=3600.0, demo_ids=ids)
        result["integration_s"] = round(time.monotonic() - started, 1)
        result["integration_segmentation"] = segmentation_json(seg_ic)
        result["corrections_integrated"] = collected
        _write_automaton(seg_ic, list(h.assembled_demonstrations().values()), "fsa-ic", args, result)
        run_trials("fsa-ic")


def _write_automaton(seg, demos: list, method: str, args: argparse.Namespace, result: dict) -> None:
    from services.planner.config import FsaConfig
    from services.planner.errors import PlannerError
    from tools.fsa_cmd import write_fsa_outputs

    try:
        summary = write_fsa_outputs(seg, demos, variant=method, alpha=FsaConfig().alpha, out_dir=args.out_dir / method)
    except PlannerError as exc:
        summary = {"error": str(exc)}
    result.setdefault("fsa", {})[method] = summary
