"""Reproduction metrics on cases with known answers."""

from __future__ import annotations

import numpy as np

from services.executor.dmp.metrics import dtw_distance, rmse, swept_error_area


def test_rmse_of_constant_offset() -> None:
    a = np.zeros((10, 2))
    assert rmse(a, a + [3.0, 4.0]) == 5.0


def test_swept_area_between_parallel_lines() -> None:
    x = np.linspace(0.0, 2.0, 21)
    a = np.stack([x, np.zeros_like(x)], 1)
    b = np.stack([x, np.full_like(x, 0.5)], 1)
    assert np.isclose(swept_error_area(a, b), 1.0)


def test_dtw_ignores_time_shift_rmse_does_not() -> None:
    t = np.linspace(0.0, 1.0, 200)
    a = np.stack([np.sin(2 * np.pi * t), t], 1)
    b = np.stack([np.sin(2 * np.pi * np.clip(t - 0.05, 0, 1)), np.clip(t - 0.05, 0, 1)], 1)
    assert dtw_distance(a, a) == 0.0
    assert dtw_distance(a, b) < 0.2 * rmse(a, b)
