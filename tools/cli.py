"""The `lfd` command line.

Each subcommand lives in its own module under ``tools/`` and exposes two functions::

    register(parser: argparse.ArgumentParser) -> None   # add its arguments
    run(args: argparse.Namespace) -> int                # do the work, return the exit code

Modules are imported lazily, so ``lfd status`` does not pay for SAPIEN or numba.
A command with sub-commands of its own (``lfd bench bus``) handles them in its module.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import signal
import sys
import threading

#: subcommand -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "up": ("tools.launcher_cmd", "start the stack (or some services) as local processes"),
    "down": ("tools.launcher_cmd", "stop the stack started by `lfd up`"),
    "status": ("tools.status_cmd", "list the live processes on the bus"),
    "schemas": ("tools.schemas_cmd", "schema utilities (`lfd schemas dump DIR`)"),
    "record": ("tools.record_cmd", "run the MCAP recorder alone"),
    "inspect": ("tools.inspect_cmd", "print topics, counts, rates and time range of an MCAP file"),
    "replay": ("tools.replay_cmd", "publish a recorded MCAP session back onto the bus"),
    "view": ("tools.view_cmd", "draw a recorded session into a Rerun recording (.rrd; open it with `rerun FILE.rrd`)"),
    "teleop": ("tools.teleop_cmd", "send joystick, stop and correction events"),
    "teach": ("tools.teach_cmd", "run a scripted teacher against the running stack"),
    "markers": ("tools.markers_cmd", "write the simulated tasks' marker map for perception"),
    "segment": ("tools.segment_cmd", "segment demonstrations offline with the BP-AR-HMM"),
    "dmp": ("tools.dmp_cmd", "DMP utilities (`lfd dmp reproduce`)"),
    "fsa": ("tools.fsa_cmd", "the task's finite-state automaton offline (`lfd fsa build`)"),
    "experiment": ("tools.experiment_cmd", "run a full learning experiment on the real stack"),
    "bench": ("tools.bench_cmd", "benchmarks that print JSON (`lfd bench bus|load|sim|segment|dmp|perception|fsa|skills`)"),
    "demo": ("tools.demo_cmd", "the main job: start the stack, teach, learn, replay (what `make demo` runs)"),
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="lfd", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (_module, help_text) in COMMANDS.items():
        sub.add_parser(name, help=help_text, add_help=False)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser()
    # Global flags come before the command; everything after it belongs to the command.
    position = next((i for i, a in enumerate(argv) if not a.startswith("-")), len(argv))
    known = parser.parse_args(argv[: position + 1])
    if known.command is None:
        parser.print_help()
        return 2
    module_name, help_text = COMMANDS[known.command]
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name == module_name:
            print(f"lfd {known.command}: not available in this build", file=sys.stderr)
            return 2
        raise
    cmd_parser = argparse.ArgumentParser(prog=f"lfd {known.command}", description=help_text)
    module.register(cmd_parser)
    if "--verbose" not in cmd_parser._option_string_actions:
        cmd_parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    cmd_parser.set_defaults(command=known.command)
    cmd_argv = argv[position + 1 :]
    if known.verbose:
        cmd_argv.append("--verbose")
    args = cmd_parser.parse_args(cmd_argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_terminated) if in_main_thread else None
    try:
        return int(module.run(args) or 0)
    except Terminated:
        return 143
    except KeyboardInterrupt:
        return 130
    finally:
        if in_main_thread:
            signal.signal(signal.SIGTERM, previous)


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C so that every command cleans up on its way out (a stack
    it started is taken down, worker processes are stopped, files are finished)."""


def _raise_terminated(signum, frame) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # a second SIGTERM ends the process at once
    raise Terminated()


if __name__ == "__main__":
    raise SystemExit(main())
