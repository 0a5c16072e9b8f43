"""Bad input gives a `DmpError` subclass with a message, never a NaN plan."""

from __future__ import annotations

import numpy as np
import pytest

from services.executor.dmp import (
    DemonstrationError,
    DmpError,
    GoalError,
    NonFiniteInputError,
    TimeStampError,
    TooFewSamplesError,
    fit_dmp,
    fit_pose_dmp,
    fit_quaternion_dmp,
)


def test_too_few_samples() -> None:
    with pytest.raises(TooFewSamplesError, match="at least 3"):
        fit_dmp(np.array([0.0, 1.0]), np.zeros((2, 3)))


def test_non_finite_positions() -> None:
    x = np.zeros((5, 2))
    x[3, 1] = np.nan
    with pytest.raises(NonFiniteInputError, match="sample 3, column 1"):
        fit_dmp(np.arange(5.0), x)


@pytest.mark.parametrize("times", [[0.0, 1.0, 1.0, 2.0], [0.0, 2.0, 1.0, 3.0]])
def test_non_monotonic_times(times: list[float]) -> None:
    with pytest.raises(TimeStampError, match="increase strictly"):
        fit_dmp(np.asarray(times), np.zeros((4, 1)))


def test_shape_mismatch() -> None:
    with pytest.raises(DemonstrationError):
        fit_dmp(np.arange(4.0), np.zeros((5, 2)))


def test_wrong_goal_length_and_nan_goal() -> None:
    model = fit_dmp(np.linspace(0, 1, 10), np.linspace(0, 1, 20).reshape(10, 2))
    with pytest.raises(GoalError, match="2 values"):
        model.plan(goal=np.zeros(3))
    with pytest.raises(GoalError):
        model.plan(goal=np.array([np.nan, 0.0]))


def test_bad_quaternions() -> None:
    t = np.linspace(0, 1, 5)
    with pytest.raises(DmpError):
        fit_quaternion_dmp(t, np.zeros((5, 4)))
    with pytest.raises(DmpError):
        fit_pose_dmp(t, np.zeros((5, 7)))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (5, 1))
    model = fit_quaternion_dmp(t, q)
    with pytest.raises(GoalError):
        model.plan(goal=np.array([0.0, 0.0, 0.0, 3.0]))


def test_errors_are_value_errors_too() -> None:
    assert issubclass(TooFewSamplesError, ValueError) and issubclass(GoalError, DmpError)
