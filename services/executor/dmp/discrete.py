"""The discrete DMP of the paper (eqs. 1-5) for any number of scalar dimensions.

Transformation system (Pastor et al. 2009), one per dimension, one shared canonical system:

    tau v' = K (g - x) - D v - K (g - x0) s + K f(s),    tau x' = v,    tau s' = -alpha s.

Learning from a demonstration x(t), t in [0, T]: g = x(T), x0 = x(0), tau = T and
alpha = -ln(1 - convergence) so the phase has decayed by `phase_convergence` at t = T; the
target forcing term is eq. (1) solved for f,

    f_target = (tau^2 x'' + D tau x') / K - (g - x) + (g - x0) s,

fitted by linear regression on the Fourier features (see `basis`). With
forcing_scaling = 'goal_offset' the target is divided by (g - x0) (eq. 5 as printed) and the
forcing term multiplied by the new (g - x0) at plan time. With the default 'none' a goal
equal to the start is safe: the shape is reproduced and the plan returns to the goal.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.interpolate

from ._checks import check_samples, check_times, check_vector
from .basis import fit_weights, forcing_values, fourier_features, phase, solve_weights
from .config import DmpConfig, PlanConfig
from .errors import TimeStampError
from .integrate import hold_discretisation, simulate_linear
from .planning import plan_until_converged, step_limit_s, substeps

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class DmpPlan:
    """A rollout: times_s (T,) from 0, positions (T, D), velocities (T, D) in units/s."""

    times_s: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray
    converged: bool


@dataclass(frozen=True)
class DmpModel:
    """A fitted multi-dimensional DMP.

    weights (N, D); demo_start, demo_goal (D,) as demonstrated; amplitude (D,) the
    demonstration's g - x0 where the forcing term is goal-offset scaled and 1 elsewhere;
    scaled (D,) bool marks those dimensions; tau_s the demonstration's duration.
    """

    weights: np.ndarray
    tau_s: float
    demo_start: np.ndarray
    demo_goal: np.ndarray
    scaled: np.ndarray
    config: DmpConfig

    @property
    def n_dims(self) -> int:
        """Number of scalar dimensions D."""
        return int(self.weights.shape[1])

    def forcing(self, times_s: np.ndarray) -> np.ndarray:
        """The learned forcing term f at times (M,) seconds -> (M, D), before goal scaling."""
        return forcing_values(np.asarray(times_s, float) / self.tau_s, self.weights,
                              alpha=self.config.alpha)

    def forcing_scale(self, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """(D,) multiplier of the learned forcing term for a plan from ``start`` to ``goal``:
        g - x0, clipped to goal_offset_max_ratio times the demonstrated |g - x0| (only
        meaningful on the ``scaled`` dimensions)."""
        offset = np.asarray(goal, float) - np.asarray(start, float)
        ratio = self.config.goal_offset_max_ratio
        if ratio is None:
            return offset
        bound = ratio * np.abs(self.demo_goal - self.demo_start)
        return np.clip(offset, -bound, bound)

    def _step_limit(self, plan: PlanConfig) -> float:
        return step_limit_s(plan=plan, tau_s=self.tau_s, n_bases=self.config.n_bases)

    def _resolve(self, start, goal, start_velocity) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        x0 = check_vector(start, default=self.demo_start, name="start")
        g = check_vector(goal, default=self.demo_goal, name="goal")
        xd0 = check_vector(start_velocity, default=np.zeros(self.n_dims), name="start_velocity")
        return x0, g, xd0

    def _input(self, t_grid: np.ndarray, x0: np.ndarray, g: np.ndarray) -> np.ndarray:
        """w(t) = g - (g - x0) s + a f on the grid (M,) -> (M, D)."""
        u = t_grid / self.tau_s
        s = phase(u, alpha=self.config.alpha)[:, None]
        scale = np.where(self.scaled, self.forcing_scale(x0, g), 1.0)
        return g - (g - x0) * s + scale * forcing_values(u, self.weights, alpha=self.config.alpha)

    def _simulate(self, *, x0: np.ndarray, g: np.ndarray, xd0: np.ndarray, step_s: float,
                  n_fine: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        cfg = self.config
        phi, g0, g1 = hold_discretisation(stiffness=cfg.stiffness, damping=cfg.damping_value,
                                          tau_s=self.tau_s, step_s=step_s)
        t = np.arange(n_fine + 1) * step_s
        x, v = simulate_linear(phi=phi, g0=g0, g1=g1, x0=x0, v0=xd0 * self.tau_s,
                               w=self._input(t, x0, g))
        return t, x, v / self.tau_s

    def simulate_plan(self, n_steps: int, *, start: np.ndarray | None = None,
                      goal: np.ndarray | None = None, start_velocity: np.ndarray | None = None,
                      plan: PlanConfig | None = None) -> DmpPlan:
        """Exactly n_steps plan samples after the start (n_steps + 1 in all), no stopping.

        `converged` tells whether the last sample is within the plan's goal threshold.
        """
        pc = plan or self.config.plan
        x0, g, xd0 = self._resolve(start, goal, start_velocity)
        n_sub = substeps(pc.dt_s, self._step_limit(pc))
        _, x, xd = self._simulate(x0=x0, g=g, xd0=xd0, step_s=pc.dt_s / n_sub,
                                  n_fine=n_steps * n_sub)
        x, xd = x[::n_sub], xd[::n_sub]
        return DmpPlan(times_s=np.arange(n_steps + 1) * pc.dt_s, positions=x, velocities=xd,
                       converged=bool(np.all(np.abs(x[-1] - g) <= pc.goal_threshold)))

    def within_goal(self, positions: np.ndarray, goal: np.ndarray | None = None, *,
                    threshold: float | np.ndarray) -> np.ndarray:
        """For plan samples (T, D): is every dimension within threshold of the goal? (T,) bool."""
        g = check_vector(goal, default=self.demo_goal, name="goal")
        thr = np.broadcast_to(np.asarray(threshold, float), (self.n_dims,))
        return np.all(np.abs(positions - g) <= thr, axis=1)

    def plan(self, *, start: np.ndarray | None = None, goal: np.ndarray | None = None,
             start_velocity: np.ndarray | None = None, plan: PlanConfig | None = None,
             goal_threshold: float | np.ndarray | None = None) -> DmpPlan:
        """Roll out from `start` (D,) to `goal` (D,) at plan.dt_s until within threshold.

        Defaults: the demonstrated start and goal, zero start velocity (units/s), the
        model's plan settings. `goal_threshold` (scalar or (D,)) overrides the config's.
        The plan holds at least the samples up to t = tau and at most plan.max_steps + 1;
        `converged` is False when the cap ended it.
        """
        pc = plan or self.config.plan
        thr = pc.goal_threshold if goal_threshold is None else goal_threshold

        def simulate(n: int):
            out = self.simulate_plan(n, start=start, goal=goal, start_velocity=start_velocity,
                                     plan=pc)
            return out, self.within_goal(out.positions, goal, threshold=thr)

        out, last, ok = plan_until_converged(simulate=simulate, tau_s=self.tau_s, plan=pc)
        return DmpPlan(times_s=out.times_s[: last + 1], positions=out.positions[: last + 1],
                       velocities=out.velocities[: last + 1], converged=ok)

    def rollout(self, times_s: np.ndarray, *, start: np.ndarray | None = None,
                goal: np.ndarray | None = None, start_velocity: np.ndarray | None = None
                ) -> DmpPlan:
        """The DMP's trajectory sampled at times (M,) seconds from the start, any spacing.

        Integrates on a uniform grid no coarser than the plan's step limit (nor than the
        median sample spacing) and interpolates with cubic Hermite splines; on uniform
        times the samples fall on the grid. `converged` tells whether the last sample is
        within the plan's goal threshold.
        """
        times = np.asarray(times_s, dtype=float)
        if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)):
            raise TimeStampError(
                "rollout times must be a non-empty finite 1-D array")
        if times[0] < 0.0 or np.any(np.diff(times) < 0.0):
            raise TimeStampError(
                "rollout times must be non-negative and non-decreasing")
        x0, g, xd0 = self._resolve(start, goal, start_velocity)
        t_end = float(times[-1])
        if t_end == 0.0:
            pos = np.repeat(x0[None], times.size, axis=0)
            return DmpPlan(times_s=times, positions=pos,
                           velocities=np.repeat(xd0[None], times.size, axis=0),
                           converged=bool(np.all(np.abs(x0 - g) <= self.config.plan.goal_threshold)))
        spacing = float(np.median(np.diff(times))) if times.size > 1 else t_end
        spacing = spacing if spacing > 0.0 else t_end
        step = spacing / substeps(spacing, self._step_limit(self.config.plan))
        n_fine = max(1, int(round(t_end / step)))
        t, x, xd = self._simulate(x0=x0, g=g, xd0=xd0, step_s=t_end / n_fine, n_fine=n_fine)
        spline = scipy.interpolate.CubicHermiteSpline(t, x, xd, axis=0)
        pos = spline(times)
        vel = spline(times, 1)
        return DmpPlan(times_s=times, positions=pos, velocities=vel,
                       converged=bool(np.all(np.abs(pos[-1] - g) <= self.config.plan.goal_threshold)))


def derivatives(times_s: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First and second time derivatives of samples (T, D) at times (T,): two (T, D) arrays.

    Second-order finite differences that respect uneven spacing (`numpy.gradient`).
    """
    edge = 2 if times_s.shape[0] >= 3 else 1
    vel = np.gradient(values, times_s, axis=0, edge_order=edge)
    acc = np.gradient(vel, times_s, axis=0, edge_order=edge)
    return vel, acc


def forcing_target(*, u: np.ndarray, error: np.ndarray, start_error: np.ndarray,
                   velocity_s: np.ndarray, acceleration_s: np.ndarray, tau_s: float,
                   config: DmpConfig) -> np.ndarray:
    """Eq. (1) solved for f: (tau^2 x'' + D tau x') / K - e + e0 s, all (M, D).

    `error` is g - x (or the log-map error of a quaternion DMP), `start_error` (D,) its value
    at the start, velocities and accelerations in units/s and units/s^2.
    """
    s = phase(u, alpha=config.alpha)[:, None]
    return ((tau_s ** 2 * acceleration_s + config.damping_value * tau_s * velocity_s)
            / config.stiffness - error + start_error * s)


def basis_responses(t: np.ndarray, *, x0: np.ndarray, g: np.ndarray, tau_s: float,
                    config: DmpConfig) -> tuple[np.ndarray, np.ndarray]:
    """Rollout pieces at demo times t (T,): homogeneous positions (T, D), responses (T, N).

    The rollout from x0 at rest to g is x_h(t) + sum_i R_i(t) a w_i, with x_h the response
    to the input g - (g - x0) s and R_i the response to the unit forcing s psi_i, both from
    the plan's own integrator, so a fit on them is exact for the system the plan runs.
    """
    spacing = float(np.median(np.diff(t)))
    step = min(spacing, step_limit_s(plan=config.plan, tau_s=tau_s, n_bases=config.n_bases))
    n_fine = max(1, int(round(tau_s / step)))
    step = tau_s / n_fine
    grid = np.arange(n_fine + 1) * step
    u = grid / tau_s
    phi, g0, g1 = hold_discretisation(stiffness=config.stiffness, damping=config.damping_value,
                                      tau_s=tau_s, step_s=step)
    s = phase(u, alpha=config.alpha)[:, None]
    xh, vh = simulate_linear(phi=phi, g0=g0, g1=g1, x0=x0, v0=np.zeros_like(x0),
                             w=g - (g - x0) * s)
    unit = fourier_features(u, config.n_bases) * s
    unit[u >= 1.0] = 0.0
    zeros = np.zeros(config.n_bases)
    rx, rv = simulate_linear(phi=phi, g0=g0, g1=g1, x0=zeros, v0=zeros, w=unit)
    on_grid = np.abs(t / step - np.round(t / step)) < 1e-6
    if np.all(on_grid):
        idx = np.round(t / step).astype(int)
        return xh[idx], rx[idx]
    base = scipy.interpolate.CubicHermiteSpline(grid, xh, vh / tau_s, axis=0)(t)
    design = scipy.interpolate.CubicHermiteSpline(grid, rx, rv / tau_s, axis=0)(t)
    return base, design


def fit_dmp(times_s: np.ndarray, positions: np.ndarray, config: DmpConfig | None = None
            ) -> DmpModel:
    """Learn a DMP from one demonstration: times (T,) s, positions (T, D) -> `DmpModel`.

    Raises `TooFewSamplesError`, `NonFiniteInputError`, `TimeStampError` or
    `DemonstrationError` for unusable input.
    """
    cfg = config or DmpConfig()
    t = check_times(times_s, min_samples=cfg.min_samples)
    x = check_samples(positions, n_samples=t.shape[0], name="positions")
    tau = float(t[-1])
    x0, g = x[0].copy(), x[-1].copy()
    vel, acc = derivatives(t, x)
    u = t / tau
    f = forcing_target(u=u, error=g - x, start_error=g - x0, velocity_s=vel,
                       acceleration_s=acc, tau_s=tau, config=cfg)
    scaled = np.zeros(x.shape[1], dtype=bool)
    if cfg.forcing_scaling == "goal_offset":
        amp = g - x0
        motion_range = x.max(axis=0) - x.min(axis=0)
        scaled = (np.abs(amp) >= cfg.goal_offset_guard) & (np.abs(amp) >= cfg.goal_offset_min_range_fraction * motion_range)
        if not np.all(scaled):
            logger.info("goal-offset scaling off for dimensions %s: |g - x0| below %g or below %g of the range of motion",
                        np.flatnonzero(~scaled).tolist(), cfg.goal_offset_guard, cfg.goal_offset_min_range_fraction)
        f = np.where(scaled, f / np.where(scaled, amp, 1.0), f)
    if cfg.regression.target == "trajectory":
        amplitude = np.where(scaled, g - x0, 1.0)
        base, design = basis_responses(t, x0=x0, g=g, tau_s=tau, config=cfg)
        weights = solve_weights(design, x - base, cfg) / amplitude
    else:
        weights = fit_weights(u, f, cfg)
    return DmpModel(weights=weights, tau_s=tau, demo_start=x0, demo_goal=g, scaled=scaled,
                    config=cfg)
