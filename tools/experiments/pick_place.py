"""`lfd experiment pick-place`: the paper's experiment 1 (section 3.3.1) on the real stack.

The scripted teacher demonstrates the task in the task's demonstration configurations (the
paper's Figure 4), the BP-AR-HMM segments the demonstrations and frames are detected, then
the task is replayed in novel configurations drawn from the seed, sequenced by each
``--method`` in turn (``sequence``: Algorithm 1; ``fsa-split``, ``fsa-basic``, ``asm``: the
planner's learned automata, docs/algorithms.md section 8); each trial is judged by the
simulator's success predicate (red block resting on green).

    lfd experiment pick-place [--demos 5] [--trials 20] [--seed S] [--method fsa-split[,sequence...]] [--json OUT]

Writes ``<out>/result.json`` (each trial with its ``method``; ``methods``: trials and
successes per method), ``<out>/segmentation.png`` (one coloured bar per skill per
demonstration, like the paper's Figure 5) and, per FSA method, ``<out>/<method>/`` with the
automaton as ``lfd fsa build`` writes it. Exit 0 when every trial succeeded.
"""

from __future__ import annotations

import argparse
import sys

from tools.experiments.harness import (
    ExperimentError,
    Harness,
    add_common_args,
    novel_configurations,
    segment_and_score,
    trial_record,
    write_automata,
)

TASK = "pick-place"
#: the planner's sequencing methods (services/planner/policies.py registers them)
METHODS = ("fsa-split", "fsa-basic", "asm", "sequence")
DESCRIPTION = "the paper's experiment 1: pick-and-place learned from 5 demonstrations, replayed in novel configurations"


def register(parser: argparse.ArgumentParser) -> None:
    add_common_args(parser, trials=20)
    parser.add_argument("--demos", type=int, default=5, help="demonstrations, in the task's demonstration configurations")
    parser.add_argument(
        "--method", type=methods_arg, default=["fsa-split"], metavar="M[,M...]",
        help=f"sequencing methods, each replaying every trial ({', '.join(METHODS)}; default fsa-split)",
    )


def methods_arg(text: str) -> list[str]:
    """``fsa-split,sequence`` -> ``['fsa-split', 'sequence']``, each a method the planner has."""
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in METHODS]
    if not names or unknown:
        raise argparse.ArgumentTypeError(f"unknown method {', '.join(unknown) or text!r}; choose from {', '.join(METHODS)}")
    return list(dict.fromkeys(names))


def body(h: Harness, args: argparse.Namespace, result: dict) -> None:
    """Demonstrate, segment, replay; ``result`` is filled as each step finishes."""
    from sim.tasks import make_task

    if args.demos < 1:
        raise ExperimentError("needs at least one demonstration")
    demo_names = list(make_task(TASK).configuration_sets()["demo"][: args.demos])
    result["task"] = TASK
    phases = h.demonstrate(TASK, demo_names, teacher_seed=args.seed * 100, result=result)
    seg = segment_and_score(h, args, TASK, phases, result)
    write_automata(seg, list(h.assembled_demonstrations().values()), args.method, args.out_dir, result)
    trials: list[dict] = []
    result["trial_results"] = trials
    per_method = result.setdefault("methods", {})
    for k, name in enumerate(novel_configurations(args.seed, args.trials)):
        for method in args.method:
            h.reset_and_settle(TASK, name, args.perception_settle)
            success, detail = h.replay(TASK, timeout_s=args.trial_timeout, method=method)
            trials.append(trial_record(name, success, detail, method=method))
            tally = per_method.setdefault(method, {"trials": 0, "successes": 0})
            tally["trials"] += 1
            tally["successes"] += bool(success)
            print(f"trial {k + 1}/{args.trials} {name} {method}: {'success' if success else 'FAILED'} ({detail})", file=sys.stderr)
