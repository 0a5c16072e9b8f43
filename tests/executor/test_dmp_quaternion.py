"""Quaternion DMP on SO(3): unit norm everywhere, goal orientations reached, reproduction."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from services.executor.dmp import DmpConfig, RegressionConfig, fit_quaternion_dmp
from services.executor.dmp.quaternion import angular_velocity, make_continuous


def _demo(n: int = 31, duration_s: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, duration_s, n)
    u = t / duration_s
    blend = 10 * u**3 - 15 * u**4 + 6 * u**5
    rotvec = np.stack([0.9 * blend, 0.4 * np.sin(np.pi * u), -0.6 * blend], 1)
    return t, Rotation.from_rotvec(rotvec).as_quat()


def test_reproduces_and_stays_on_unit_sphere() -> None:
    t, q = _demo()
    model = fit_quaternion_dmp(t, q)
    out = model.rollout(t)
    assert np.allclose(np.linalg.norm(out.quaternions, axis=1), 1.0, atol=1e-12)
    angle = (Rotation.from_quat(out.quaternions) * Rotation.from_quat(q).inv()).magnitude()
    assert np.max(angle) < 0.02                                # rad


def test_trajectory_refinement_beats_forcing_objective() -> None:
    t, q = _demo()
    errs = {}
    for target in ("forcing", "trajectory"):
        model = fit_quaternion_dmp(t, q, DmpConfig(regression=RegressionConfig(target=target)))
        out = model.rollout(t)
        errs[target] = np.mean((Rotation.from_quat(out.quaternions)
                                * Rotation.from_quat(q).inv()).magnitude())
    assert errs["trajectory"] < errs["forcing"]


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_reaches_random_goal_orientations(seed: int) -> None:
    t, q = _demo()
    model = fit_quaternion_dmp(t, q)
    rng = np.random.default_rng(seed)
    goal = Rotation.random(random_state=rng).as_quat()
    start = Rotation.random(random_state=rng).as_quat()
    plan = model.plan(start=start, goal=goal)
    assert plan.converged
    assert np.allclose(np.linalg.norm(plan.quaternions, axis=1), 1.0, atol=1e-12)
    assert model.angle_to_goal(plan.quaternions[-1:], goal)[0] <= 0.001
    assert model.angle_to_goal(plan.quaternions[:1], start)[0] < 1e-9
    # sign-continuous output (no jumps between q and -q)
    assert np.all(np.sum(plan.quaternions[1:] * plan.quaternions[:-1], axis=1) > 0.0)


def test_sign_flipped_input_is_the_same_orientation() -> None:
    t, q = _demo()
    flipped = q.copy()
    flipped[::3] *= -1.0
    a = fit_quaternion_dmp(t, q).rollout(t).quaternions
    b = fit_quaternion_dmp(t, flipped).rollout(t).quaternions
    assert np.max((Rotation.from_quat(a) * Rotation.from_quat(b).inv()).magnitude()) < 1e-6
    assert np.all(np.sum(make_continuous(flipped)[1:] * make_continuous(flipped)[:-1], 1) > 0)


def test_angular_velocity_of_constant_spin() -> None:
    t = np.linspace(0.0, 1.0, 11)
    q = Rotation.from_rotvec(np.outer(t, [0.0, 0.0, 2.0])).as_quat()
    assert np.allclose(angular_velocity(t, q), [0.0, 0.0, 2.0])
