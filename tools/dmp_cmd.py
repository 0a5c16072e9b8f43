"""`lfd dmp reproduce IN.txt --out OUT.txt [--bases N] [--goal x y ...]`.

IN holds one sample per line: the time in seconds, then the dimensions (whitespace or comma
separated; blank lines and lines starting with '#' are skipped). OUT gets the DMP rollout
from the same start to the same goal (or the one given), sampled at IN's times, in the same
layout. Bad files give a one-line error and exit code 2.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

import numpy as np

from services.executor.dmp import DmpConfig, DmpError, DmpFileError, RegressionConfig, fit_dmp
from services.executor.dmp.discrete import derivatives

logger = logging.getLogger(__name__)


def parse_trajectory(text: str, *, source: str = "input") -> tuple[np.ndarray, np.ndarray]:
    """Rows 'time v1 v2 ...' -> times (T,) s and values (T, D). Raises `DmpFileError`."""
    rows: list[list[float]] = []
    width = None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        fields = stripped.replace(",", " ").split()
        try:
            row = [float(f) for f in fields]
        except ValueError:
            raise DmpFileError(f"{source}:{number}: not a list of numbers: {stripped[:60]!r}") from None
        if width is None:
            width = len(row)
            if width < 2:
                raise DmpFileError(f"{source}:{number}: need a time and at least one dimension")
        elif len(row) != width:
            raise DmpFileError(
                f"{source}:{number}: {len(row)} columns, but the first sample has {width}")
        if not all(np.isfinite(row)):
            raise DmpFileError(f"{source}:{number}: NaN or infinity")
        rows.append(row)
    if not rows:
        raise DmpFileError(f"{source}: no samples")
    data = np.asarray(rows, dtype=float)
    times = data[:, 0]
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0)) + 1
        raise DmpFileError(f"{source}: time must increase strictly; sample {k + 1} "
                           f"({times[k]:g} s) does not come after {times[k - 1]:g} s")
    return times, data[:, 1:]


def format_trajectory(times_s: np.ndarray, values: np.ndarray) -> str:
    """Inverse of `parse_trajectory`: one 'time v1 v2 ...' line per sample."""
    data = np.column_stack([times_s, values])
    return "\n".join(" ".join(f"{v:.10g}" for v in row) for row in data) + "\n"


def reproduce(times_s: np.ndarray, values: np.ndarray, *, config: DmpConfig,
              goal: np.ndarray | None = None, start_velocity: str = "zero") -> np.ndarray:
    """Fit a DMP to (times (T,), values (T, D)) and roll it out at the same times: (T, D)."""
    model = fit_dmp(times_s, values, config)
    xd0 = None
    if start_velocity == "demo":
        xd0 = derivatives(times_s - times_s[0], values)[0][0]
    return model.rollout(times_s - times_s[0], goal=goal, start_velocity=xd0).positions


def register(parser: argparse.ArgumentParser) -> None:
    """Add `reproduce` and its options."""
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    rep = sub.add_parser("reproduce", help="fit a DMP to a trajectory file and write its rollout")
    rep.add_argument("input", type=Path, help="trajectory file: time then dimensions per line")
    rep.add_argument("--out", type=Path, required=True, help="where to write the rollout")
    rep.add_argument("--bases", type=int, default=None,
                     help="number of Fourier basis functions (default 200)")
    rep.add_argument("--goal", type=float, nargs="+", default=None, metavar="X",
                     help="goal, one value per dimension (default: the last sample)")
    rep.add_argument("--regression", choices=["trajectory", "forcing", "phase_divided"],
                     default=None, help="regression objective (see RegressionConfig)")
    rep.add_argument("--start-velocity", choices=["zero", "demo"], default="zero",
                     help="start at rest (default) or with the demonstration's first velocity")


def run(args: argparse.Namespace) -> int:
    """Run `lfd dmp reproduce`; 0 on success, 2 on a bad file or option."""
    try:
        try:
            text = args.input.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise DmpFileError(f"cannot read {args.input}: {exc}") from None
        times, values = parse_trajectory(text, source=str(args.input))
        goal = None
        if args.goal is not None:
            if len(args.goal) != values.shape[1]:
                raise DmpFileError(f"--goal has {len(args.goal)} values but {args.input} has "
                                   f"{values.shape[1]} dimensions")
            goal = np.asarray(args.goal, dtype=float)
        updates: dict = {}
        if args.bases is not None:
            if args.bases < 1:
                raise DmpFileError("--bases must be at least 1")
            updates["n_bases"] = args.bases
        if args.regression is not None:
            updates["regression"] = RegressionConfig(target=args.regression)
        config = DmpConfig(**updates)
        out = reproduce(times, values, config=config, goal=goal, start_velocity=args.start_velocity)
        try:
            args.out.write_text(format_trajectory(times, out))
        except OSError as exc:
            raise DmpFileError(f"cannot write {args.out}: {exc}") from None
    except DmpError as exc:
        print(f"lfd dmp {args.action}: error: {exc}", file=sys.stderr)
        return 2
    logger.info("wrote %d samples x %d dimensions to %s", times.size, values.shape[1], args.out)
    return 0
