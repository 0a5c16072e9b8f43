"""`lfd experiment NAME [options]`: one of the paper's experiments on the real stack.

The experiments are registered in :data:`tools.experiments.EXPERIMENTS`; ``lfd experiment
NAME --help`` lists each one's options. Every experiment writes ``<out>/result.json`` in the
common layout (``trial_results`` with ``config``, ``success`` and the ``reason`` of a failure;
``successes``) and records its session to MCAP. Exit 0 when every trial succeeded.
"""

from __future__ import annotations

import argparse
import importlib

from tools.experiments import EXPERIMENTS


def register(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="experiment", metavar="NAME", required=True)
    for name, module_name in EXPERIMENTS.items():
        module = importlib.import_module(module_name)
        child = sub.add_parser(name, help=module.DESCRIPTION, description=module.__doc__.splitlines()[0])
        module.register(child)
        child.add_argument("-v", "--verbose", action="store_true", help="debug logging")
        child.set_defaults(experiment_module=module)


def run(args: argparse.Namespace) -> int:
    from tools.experiments.harness import run_experiment

    module = args.experiment_module
    env = module.service_env(args) if hasattr(module, "service_env") else {}
    return run_experiment(args.experiment, args, module.body, env=env)
