"""`lfd record [--out DIR] [--session ID] [bus flags]`: run the MCAP recorder alone, until Ctrl-C."""

from __future__ import annotations

import argparse

from services.recorder.__main__ import add_recorder_args, run_from_args


def register(parser: argparse.ArgumentParser) -> None:
    add_recorder_args(parser)


def run(args: argparse.Namespace) -> int:
    return run_from_args(args, prog="lfd record")
