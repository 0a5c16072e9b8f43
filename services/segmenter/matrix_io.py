"""Reading whitespace-separated numeric matrices (one time step per line) with clear errors."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import numpy as np

from services.segmenter.errors import InputDataError

logger = logging.getLogger(__name__)


def parse_matrix(text: str, *, source: str = "<text>") -> np.ndarray:
    """Parse a (T, D) float matrix; blank lines and lines starting with '#' are skipped."""
    rows: list[list[float]] = []
    width = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        tokens = stripped.split()
        try:
            values = [float(tok) for tok in tokens]
        except ValueError:
            bad = next(tok for tok in tokens if not _is_float(tok))
            raise InputDataError(f"{source}:{lineno}: '{bad}' is not a number") from None
        for col, v in enumerate(values, start=1):
            if not math.isfinite(v):
                raise InputDataError(f"{source}:{lineno}: column {col} is {tokens[col - 1]} (NaN/inf not allowed)")
        if width is None:
            width = len(values)
        elif len(values) != width:
            raise InputDataError(f"{source}:{lineno}: {len(values)} columns, expected {width} like line 1")
        rows.append(values)
    if not rows:
        raise InputDataError(f"{source}: no numeric rows")
    return np.asarray(rows, dtype=np.float64)


def _is_float(tok: str) -> bool:
    try:
        float(tok)
    except ValueError:
        return False
    return True


def load_matrix(path: str | Path) -> np.ndarray:
    """Load a whitespace-separated numeric matrix file as (T, D) float64."""
    p = Path(path)
    try:
        text = p.read_text()
    except FileNotFoundError:
        raise InputDataError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputDataError(f"{p}: cannot read ({exc})") from None
    return parse_matrix(text, source=str(p))


def load_label_rows(path: str | Path) -> list[np.ndarray]:
    """Load a label file with one whitespace-separated integer row per sequence (e.g. zTrue.dat)."""
    p = Path(path)
    try:
        lines = [ln for ln in p.read_text().splitlines() if ln.strip()]
    except OSError as exc:
        raise InputDataError(f"{p}: cannot read ({exc})") from None
    out = []
    for lineno, ln in enumerate(lines, start=1):
        try:
            out.append(np.array([int(float(tok)) for tok in ln.split()], np.int64))
        except ValueError:
            raise InputDataError(f"{p}:{lineno}: labels must be integers") from None
    return out
