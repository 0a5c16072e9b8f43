"""Shared command-line flags for every service (one place, as zenoh-python's examples/common)."""

from __future__ import annotations

import argparse
import logging
import os

from services.bus.config import DEFAULT_ROUTER_ENDPOINT, BusConfig


def add_bus_args(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("bus")
    group.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help=f"router endpoint (default $LFD_ROUTER or {DEFAULT_ROUTER_ENDPOINT}); repeatable",
    )
    group.add_argument("--session", metavar="ID", help="session id (default $LFD_SESSION or 'default')")
    if "--verbose" not in parser._option_string_actions:  # `lfd` subcommands already have it
        group.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def bus_config_from_args(args: argparse.Namespace, **overrides: object) -> BusConfig:
    values: dict[str, object] = {}
    if getattr(args, "connect", None):
        values["connect"] = list(args.connect)
    if getattr(args, "session", None):
        values["session_id"] = args.session
    values.update(overrides)
    return BusConfig(**values)


def env_float(name: str) -> float | None:
    """A number flag's default from the environment: ``float($NAME)``, None when unset or empty."""
    value = os.environ.get(name)
    return float(value) if value else None


def setup_logging(args: argparse.Namespace | None = None) -> None:
    verbose = bool(getattr(args, "verbose", False)) or os.environ.get("LFD_DEBUG") == "1"
    logging.basicConfig(
        level=logging.DEBUG if verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
