"""`lfd experiment assembly-fsa`: the assembly task's FSA from the teacher's 8 demonstrations (paper 4.3.1, Figure 13).

The two-arm teacher demonstrates the table assembly in ``demo-1`` .. ``demo-8`` (the paper's
eight demonstrations, no corrections), the BP-AR-HMM segments each arm's stretches
separately and frames are detected; then the FSA is built from the segmentation and the
demonstrations before and after node splitting (docs/algorithms.md section 8), as the
planner builds it. No replay: the full assembly experiment (corrections, the paper's Table 1)
is its own experiment.

    lfd experiment assembly-fsa [--demos 8] [--seed S] [--alpha 0.05] [--out DIR]

Writes ``<out>/result.json`` (the common layout, no trials; ``fsa`` holds both automata's
node and edge counts and every split with its criterion), ``<out>/fsa-basic/`` and
``<out>/fsa-split/`` (``fsa.json``, ``fsa.dot``, ``fsa.svg``, ``skills.json``, as
``lfd fsa build`` writes them: the paper's Figure 13 (a) and (b)) and the segmentation figure.
"""

from __future__ import annotations

import argparse
import sys

from tools.experiments.harness import ExperimentError, Harness, add_common_args, segmentation_json

TASK = "assembly"
DESCRIPTION = "the paper's Figure 13: the assembly task's FSA from 8 teacher demonstrations, before and after node splitting"


def register(parser: argparse.ArgumentParser) -> None:
    add_common_args(parser, trials=0)
    parser.add_argument("--demos", type=int, default=8, help="demonstrations, in the task's demonstration configurations")
    parser.add_argument("--alpha", type=float, default=0.05, help="significance level of the segment-length KS test")


def body(h: Harness, args: argparse.Namespace, result: dict) -> None:
    """Demonstrate, segment, build both FSAs; ``result`` is filled as each step finishes."""
    from sim.tasks import make_task

    if args.demos < 1:
        raise ExperimentError("needs at least one demonstration")
    demo_names = list(make_task(TASK).configuration_sets()["demo"][: args.demos])
    result["task"] = TASK
    h.demonstrate(TASK, demo_names, teacher_seed=args.seed * 100, result=result)
    print(f"segmenting {len(demo_names)} demonstrations ({args.chains} chains x {args.iters} sweeps)", file=sys.stderr)
    seg = h.segment(chains=args.chains, iters=args.iters, seed=args.seed, timeout_s=3600.0)
    result.update({
        "segmentation": segmentation_json(seg),
        "segmentation_log_probability": seg.log_probability,
        "all_segments_framed": all(s.frame is not None for d in seg.demos for s in d.segments),
    })
    from services.planner.errors import PlannerError
    from tools.fsa_cmd import write_fsa_outputs

    demos = list(h.assembled_demonstrations().values())
    summary: dict[str, dict] = {}
    result["fsa"] = summary
    for variant in ("fsa-basic", "fsa-split"):
        try:
            built = write_fsa_outputs(seg, demos, variant=variant, alpha=args.alpha, out_dir=args.out_dir / variant)
        except PlannerError as exc:
            raise ExperimentError(f"{variant}: {exc}") from None
        summary[variant] = built
        print(f"{variant}: {built['nodes']} nodes, {built['edges']} transitions, {len(built['splits'])} splits; "
              f"branches at {', '.join(built['branching_nodes']) or 'none'}", file=sys.stderr)
        for line in built["splits"]:
            print(f"  split {line['line']}", file=sys.stderr)
