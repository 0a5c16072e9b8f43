"""Scalar DMP: reproduction, moved goals, goal == start, caps, integrator exactness."""

from __future__ import annotations

import numpy as np
import pytest

from services.executor.dmp import DmpConfig, PlanConfig, RegressionConfig, fit_dmp
from services.executor.dmp.basis import fourier_features
from services.executor.dmp.integrate import hold_discretisation, simulate_linear


def _demo(n: int = 41, duration_s: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth 3-D reach that starts and ends at rest: times (n,), positions (n, 3)."""
    t = np.linspace(0.0, duration_s, n)
    u = t / duration_s
    blend = 10 * u**3 - 15 * u**4 + 6 * u**5          # minimum-jerk 0 -> 1
    bump = np.sin(np.pi * u) ** 2
    x = np.stack([0.4 + 0.3 * blend, -0.1 + 0.2 * blend + 0.05 * bump, 0.9 - 0.15 * bump], 1)
    return t, x


@pytest.mark.parametrize("target", ["trajectory", "forcing", "phase_divided"])
def test_reproduces_demonstration(target: str) -> None:
    t, x = _demo()
    model = fit_dmp(t, x, DmpConfig(regression=RegressionConfig(target=target)))
    out = model.rollout(t)
    rms = float(np.sqrt(np.mean(np.sum((out.positions - x) ** 2, axis=1))))
    # 'trajectory' fits the path itself; the force-space objectives are within a few mm
    assert rms < (1e-4 if target == "trajectory" else 5e-3)
    assert np.allclose(out.positions[0], x[0])


def test_plan_defaults_match_reference_settings() -> None:
    cfg = DmpConfig()
    assert cfg.stiffness == 100.0 and cfg.damping_value == pytest.approx(20.0)
    assert cfg.n_bases == 200 and cfg.plan.dt_s == 0.1 and cfg.plan.goal_threshold == 0.001
    assert np.exp(-cfg.alpha) == pytest.approx(0.05)        # 95 % converged at t = tau


def test_plan_reaches_demonstrated_goal_at_plan_rate() -> None:
    t, x = _demo()
    plan = fit_dmp(t, x).plan()
    assert plan.converged
    assert np.allclose(np.diff(plan.times_s), 0.1)
    assert plan.times_s[-1] >= t[-1] - 1e-9                   # never before tau
    assert np.all(np.abs(plan.positions[-1] - x[-1]) <= 0.001)
    assert np.allclose(plan.positions[0], x[0])


@pytest.mark.parametrize("offset", [[0.2, -0.1, 0.05], [-0.3, 0.3, -0.2], [1.0, 0.0, 0.0]])
def test_converges_to_moved_goals(offset: list[float]) -> None:
    t, x = _demo()
    model = fit_dmp(t, x)
    goal = x[-1] + np.asarray(offset)
    start = x[0] + np.array([0.02, 0.0, -0.03])
    plan = model.plan(start=start, goal=goal)
    assert plan.converged
    assert np.all(np.abs(plan.positions[-1] - goal) <= 0.001)
    assert np.allclose(plan.positions[0], start)
    # the shape is kept: the moved plan stays close to the demonstration plus a smooth shift
    assert np.all(np.isfinite(plan.positions))
    assert np.max(np.linalg.norm(plan.positions - goal, axis=1)) < 2.0 * np.linalg.norm(goal - start)


def test_goal_equal_to_start_is_safe() -> None:
    t = np.linspace(0.0, 2.0, 41)
    x = np.stack([0.1 * np.sin(2 * np.pi * t / 2.0), 0.05 * (1 - np.cos(2 * np.pi * t / 2.0))], 1)
    model = fit_dmp(t, x)                                       # loop: g == x0
    assert np.allclose(model.demo_goal, model.demo_start)
    plan = model.plan()
    assert plan.converged and np.all(np.isfinite(plan.positions))
    assert np.max(np.abs(plan.positions)) > 0.05              # the loop is still drawn
    # and with the eq. (5) scaling the guard keeps those dimensions unscaled, no division by 0
    scaled = fit_dmp(t, x, DmpConfig(forcing_scaling="goal_offset"))
    assert not np.any(scaled.scaled)
    assert np.all(np.isfinite(scaled.weights))
    assert scaled.plan().converged


def test_goal_offset_scaling_scales_the_shape() -> None:
    t, x = _demo()
    model = fit_dmp(t, x, DmpConfig(forcing_scaling="goal_offset"))
    # z returns to its start (a bump): the guard leaves it unscaled
    assert model.scaled.tolist() == [True, True, False]
    goal = x[0] + 2.0 * (x[-1] - x[0])
    plan = model.rollout(t, goal=goal)
    # doubling the displacement doubles the path of the scaled dimensions about the start
    expected = np.where(model.scaled, x[0] + 2.0 * (x - x[0]), x)
    assert np.max(np.abs(plan.positions - expected)) < 5e-3


def _via_demo(n: int = 61, duration_s: float = 3.0) -> tuple[np.ndarray, np.ndarray]:
    """Out to a via point and back nearly to the start in x (range 0.3 m, net 0.05 m), a
    plain reach in y: times (n,), positions (n, 2)."""
    t = np.linspace(0.0, duration_s, n)
    u = t / duration_s
    blend = 10 * u**3 - 15 * u**4 + 6 * u**5
    x = np.stack([0.3 * np.sin(np.pi * u) ** 2 + 0.05 * blend, 0.25 * blend], 1)
    return t, x


def test_goal_offset_leaves_out_and_back_dimensions_unscaled() -> None:
    t, x = _via_demo()
    plain = fit_dmp(t, x, DmpConfig(forcing_scaling="goal_offset", goal_offset_guard=0.02))
    assert plain.scaled.tolist() == [True, True]
    guarded = fit_dmp(t, x, DmpConfig(forcing_scaling="goal_offset", goal_offset_guard=0.02,
                                      goal_offset_min_range_fraction=0.75))
    assert guarded.scaled.tolist() == [False, True]
    # the new goal has 6x the demonstrated x displacement: scaling x would stretch the
    # 0.3 m excursion to about 1.8 m; unscaled it keeps its demonstrated height
    goal = x[-1] + np.array([0.25, 0.0])
    blown = plain.plan(goal=goal)
    kept = guarded.plan(goal=goal)
    assert kept.converged and np.all(np.abs(kept.positions[-1] - goal) <= 0.001)
    assert np.max(blown.positions[:, 0]) > 1.0
    assert np.max(kept.positions[:, 0]) < 0.3 + 0.3


def test_goal_offset_ratio_cap_bounds_the_stretch_but_keeps_the_goal() -> None:
    t, x = _demo()
    capped = fit_dmp(t, x, DmpConfig(forcing_scaling="goal_offset", goal_offset_max_ratio=2.0))
    free = fit_dmp(t, x, DmpConfig(forcing_scaling="goal_offset"))
    goal = x[0] + 5.0 * (x[-1] - x[0])
    assert np.allclose(capped.forcing_scale(x[0], goal), 2.0 * (x[-1] - x[0]))
    plan = capped.plan(goal=goal)
    assert plan.converged and np.all(np.abs(plan.positions[-1] - goal) <= 0.001)
    # within the cap, both agree
    small_goal = x[0] + 1.5 * (x[-1] - x[0])
    assert np.allclose(capped.rollout(t, goal=small_goal).positions, free.rollout(t, goal=small_goal).positions)


def test_step_cap_reports_not_converged() -> None:
    t, x = _demo()
    model = fit_dmp(t, x, DmpConfig(plan=PlanConfig(max_steps=5)))
    plan = model.plan()
    assert not plan.converged
    assert plan.times_s.size == 6


def test_more_bases_than_samples_gives_smooth_minimum_norm_fit() -> None:
    t, x = _demo(n=15)
    model = fit_dmp(t, x, DmpConfig(n_bases=200))
    fine = np.linspace(0.0, t[-1], 400)
    dense_t, dense_x = _demo(n=400)
    out = model.rollout(fine)
    assert np.max(np.abs(out.positions - dense_x)) < 0.01     # no aliasing between samples
    plain = fit_dmp(t, x, DmpConfig(n_bases=200, regression=RegressionConfig(
        smoothness=0.0, target="forcing")))
    assert np.all(np.isfinite(plain.weights))


def test_linear_integrator_matches_fine_euler() -> None:
    t, x = _demo()
    model = fit_dmp(t, x)
    out = model.rollout(t)
    # brute-force semi-implicit Euler at 0.1 ms on the same equations
    cfg, tau = model.config, model.tau_s
    h = 2e-4
    pos, vel = x[0].copy(), np.zeros(3)
    steps = int(round(t[-1] / h))
    forcing = model.forcing(np.arange(steps + 1) * h)
    phase = np.exp(-cfg.alpha * np.arange(steps + 1) * h / tau)
    g, x0 = model.demo_goal, model.demo_start
    check = {int(round(tk / h)): k for k, tk in enumerate(t)}
    err = 0.0
    for i in range(steps + 1):
        if i in check:
            err = max(err, float(np.max(np.abs(pos - out.positions[check[i]]))))
        s, f = phase[i], forcing[i]
        vdot = (cfg.stiffness * (g - pos) - cfg.damping_value * vel
                - cfg.stiffness * (g - x0) * s + cfg.stiffness * f) / tau
        vel = vel + h * vdot
        pos = pos + h * vel / tau
    assert err < 1e-3


def test_hold_discretisation_is_exact_for_ramps() -> None:
    phi, g0, g1 = hold_discretisation(stiffness=100.0, damping=20.0, tau_s=1.5, step_s=0.05)
    w = np.linspace(0.0, 1.0, 11)[:, None] * np.ones((1, 2))
    x, _ = simulate_linear(phi=phi, g0=g0, g1=g1, x0=np.zeros(2), v0=np.zeros(2), w=w)
    z = np.zeros(2)
    ref = [0.0]
    for k in range(10):
        z = phi @ z + g0 * w[k, 0] + g1 * (w[k + 1, 0] - w[k, 0])
        ref.append(z[0])
    assert np.allclose(x[:, 0], ref) and np.allclose(x[:, 1], ref)


def test_fourier_features_match_cosines() -> None:
    u = np.linspace(0.0, 1.0, 37)
    assert np.allclose(fourier_features(u, 60), np.cos(np.pi * np.outer(u, np.arange(60))), atol=1e-10)
