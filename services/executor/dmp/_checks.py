"""Input checks shared by the DMP modules: each raises a `DmpError` subclass with a message."""

from __future__ import annotations

import numpy as np

from .errors import DemonstrationError, GoalError, NonFiniteInputError, TimeStampError, TooFewSamplesError


def check_times(times_s: np.ndarray, *, min_samples: int) -> np.ndarray:
    """Validate demonstration times (T,) in seconds; return them as float64, starting at 0."""
    times = np.asarray(times_s, dtype=float)
    if times.ndim != 1:
        raise DemonstrationError(f"times must be a 1-D array (T,), got shape {times.shape}")
    if times.shape[0] < min_samples:
        raise TooFewSamplesError(
            f"a demonstration needs at least {min_samples} samples, got {times.shape[0]}")
    if not np.all(np.isfinite(times)):
        raise NonFiniteInputError("times contain NaN or infinity")
    steps = np.diff(times)
    if np.any(steps <= 0.0):
        k = int(np.argmax(steps <= 0.0))
        raise TimeStampError(
            f"times must increase strictly: sample {k + 1} at {times[k + 1]!r} s does not come "
            f"after sample {k} at {times[k]!r} s")
    return times - times[0]


def check_samples(values: np.ndarray, *, n_samples: int, name: str, width: int | None = None) -> np.ndarray:
    """Validate a (T, D) sample array; return it as float64."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1 and width is None:
        arr = arr[:, None]
    if arr.ndim != 2 or arr.shape[0] != n_samples:
        raise DemonstrationError(
            f"{name} must have shape ({n_samples}, D) to match the times, got {arr.shape}")
    if width is not None and arr.shape[1] != width:
        raise DemonstrationError(f"{name} must have {width} columns, got {arr.shape[1]}")
    if arr.shape[1] == 0:
        raise DemonstrationError(f"{name} has no dimensions")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise NonFiniteInputError(f"{name} has a NaN or infinity at sample {bad[0]}, column {bad[1]}")
    return arr


def check_vector(value: np.ndarray | None, *, default: np.ndarray, name: str) -> np.ndarray:
    """Validate a start/goal/velocity vector of the model's size; None gives `default`."""
    if value is None:
        return np.array(default, dtype=float)
    vec = np.asarray(value, dtype=float).reshape(-1)
    if vec.shape != np.shape(default):
        raise GoalError(f"{name} must have {np.size(default)} values, got {vec.size}")
    if not np.all(np.isfinite(vec)):
        raise GoalError(f"{name} contains NaN or infinity")
    return vec


def check_unit_quaternions(quats: np.ndarray, *, name: str, tol: float = 1e-3) -> np.ndarray:
    """Validate (T, 4) or (4,) xyzw quaternions near unit norm; return them normalised."""
    q = np.asarray(quats, dtype=float)
    if q.shape[-1] != 4:
        raise GoalError(f"{name} must have 4 components (x, y, z, w), got shape {q.shape}")
    if not np.all(np.isfinite(q)):
        raise NonFiniteInputError(f"{name} contains NaN or infinity")
    norms = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(np.abs(norms - 1.0) > tol):
        worst = float(np.max(np.abs(norms - 1.0)))
        raise GoalError(f"{name} must be unit quaternions (norm off by up to {worst:.3g})")
    return q / norms
