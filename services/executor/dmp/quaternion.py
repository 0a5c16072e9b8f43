"""A DMP on SO(3) for orientation (Ude, Nemec, Petric, Morimoto 2014), in the paper's form.

State: unit quaternion q (xyzw) and scaled angular velocity eta = tau omega (rad, world
frame). With the log-map error e(q) = Log(g q^-1) (a rotation vector, rad):

    tau eta' = K e(q) - D eta - K e(q0) s + K f(s),    tau q' = 1/2 eta * q,

the rotational counterpart of eq. (1): e plays the part of g - x and omega of x'. The
orientation is advanced by the exponential map, q <- Exp(h omega) q, so it stays a unit
quaternion by construction and goes to g along the shorter way. The forcing term is the
same Fourier expansion as the scalar DMP, one weight vector per rotation axis, fitted to the
forcing target of eq. (5); with the 'trajectory' objective a few Gauss-Newton steps on the
reproduced orientations follow (the system is nonlinear, see `_refine_on_trajectory`).
It is never goal-scaled.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ._checks import check_samples, check_times, check_unit_quaternions, check_vector
from .basis import fit_weights, forcing_values, phase, solve_weights
from .config import DmpConfig, PlanConfig
from .discrete import basis_responses, forcing_target
from .errors import TimeStampError
from .planning import plan_until_converged, step_limit_s, substeps

logger = logging.getLogger(__name__)

#: accepted deviation of an input quaternion's norm from 1 before it is renormalised
QUATERNION_NORM_TOLERANCE = 0.05


def _mul(a: tuple, b: tuple) -> tuple:
    """Hamilton product of xyzw quaternions given as 4-tuples of floats."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def _log(q: tuple) -> tuple:
    """Rotation vector (rad) of an xyzw unit quaternion, shorter way (angle <= pi)."""
    x, y, z, w = q
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z)
    if n < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    k = 2.0 * math.atan2(n, w) / n
    return (k * x, k * y, k * z)


def _exp(r: tuple) -> tuple:
    """xyzw unit quaternion of a rotation vector (rad)."""
    rx, ry, rz = r
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:
        return (0.5 * rx, 0.5 * ry, 0.5 * rz, 1.0)
    k = math.sin(0.5 * angle) / angle
    return (k * rx, k * ry, k * rz, math.cos(0.5 * angle))


def _normalise(q: tuple) -> tuple:
    n = math.sqrt(sum(c * c for c in q))
    return tuple(c / n for c in q)


@dataclass(frozen=True)
class QuaternionPlan:
    """times_s (T,), quaternions (T, 4) xyzw unit norm, angular_velocities (T, 3) rad/s."""

    times_s: np.ndarray
    quaternions: np.ndarray
    angular_velocities: np.ndarray
    converged: bool


def make_continuous(quaternions: np.ndarray) -> np.ndarray:
    """Flip signs so each quaternion (T, 4) is in the hemisphere of the previous one."""
    q = np.array(quaternions, dtype=float)
    for k in range(1, q.shape[0]):
        if np.dot(q[k], q[k - 1]) < 0.0:
            q[k] = -q[k]
    return q


def angular_velocity(times_s: np.ndarray, quaternions: np.ndarray) -> np.ndarray:
    """World-frame angular velocity (T, 3) rad/s of quaternions (T, 4) at times (T,).

    Interval rates Log(q[k+1] q[k]^-1) / dt are combined like `numpy.gradient` (second order
    inside, first order at the ends).
    """
    rot = Rotation.from_quat(quaternions)
    dt = np.diff(times_s)
    mid = (rot[1:] * rot[:-1].inv()).as_rotvec() / dt[:, None]     # (T-1, 3)
    out = np.empty((times_s.shape[0], 3))
    out[0], out[-1] = mid[0], mid[-1]
    if times_s.shape[0] > 2:
        h_prev, h_next = dt[:-1, None], dt[1:, None]
        out[1:-1] = (h_prev * mid[1:] + h_next * mid[:-1]) / (h_prev + h_next)
    return out


@dataclass(frozen=True)
class QuaternionDmpModel:
    """A fitted orientation DMP: weights (N, 3); demo_start, demo_goal (4,) xyzw."""

    weights: np.ndarray
    tau_s: float
    demo_start: np.ndarray
    demo_goal: np.ndarray
    config: DmpConfig

    def _resolve(self, start, goal, start_angular_velocity):
        q0 = self.demo_start if start is None else check_unit_quaternions(
            check_vector(start, default=self.demo_start, name="start orientation"),
            name="start orientation", tol=QUATERNION_NORM_TOLERANCE)
        g = self.demo_goal if goal is None else check_unit_quaternions(
            check_vector(goal, default=self.demo_goal, name="goal orientation"),
            name="goal orientation", tol=QUATERNION_NORM_TOLERANCE)
        w0 = check_vector(start_angular_velocity, default=np.zeros(3), name="start angular velocity")
        return q0, g, w0

    def _integrate(self, *, q0: np.ndarray, g: np.ndarray, w0: np.ndarray, step_s: float,
                   n_fine: int) -> tuple[np.ndarray, np.ndarray]:
        """Semi-implicit Euler on the fine grid: quaternions (n+1, 4), omega (n+1, 3)."""
        cfg = self.config
        k, d, tau = cfg.stiffness, cfg.damping_value, self.tau_s
        u = np.arange(n_fine + 1) * step_s / tau
        s = phase(u, alpha=cfg.alpha)
        f = forcing_values(u, self.weights, alpha=cfg.alpha)
        goal = tuple(float(c) for c in g)
        rot = tuple(float(c) for c in q0)
        conj = lambda q: (-q[0], -q[1], -q[2], q[3])  # noqa: E731
        e0 = np.array(_log(_mul(goal, conj(rot))))
        # everything but the log-map error is known in advance: c[i] = K (f - e0 s) (3,)
        drive = k * (f - e0[None, :] * s[:, None])
        eta = [float(c) for c in w0 * tau]
        quats = np.empty((n_fine + 1, 4))
        omegas = np.empty((n_fine + 1, 3))
        quats[0], omegas[0] = rot, w0
        a = step_s / tau
        for i in range(n_fine):
            e = _log(_mul(goal, conj(rot)))
            di = drive[i]
            eta = [eta[j] + a * (k * e[j] + di[j] - d * eta[j]) for j in range(3)]
            rot = _normalise(_mul(_exp((a * eta[0], a * eta[1], a * eta[2])), rot))
            quats[i + 1] = rot
            omegas[i + 1] = eta
        omegas[1:] /= tau
        return make_continuous(quats), omegas

    def _step_limit(self, plan: PlanConfig) -> float:
        # explicit integration: keep h * sqrt(K) / tau small whatever the segment's length
        return min(step_limit_s(plan=plan, tau_s=self.tau_s, n_bases=self.config.n_bases),
                   0.02 * self.tau_s)

    def simulate_plan(self, n_steps: int, *, start: np.ndarray | None = None,
                      goal: np.ndarray | None = None,
                      start_angular_velocity: np.ndarray | None = None,
                      plan: PlanConfig | None = None) -> QuaternionPlan:
        """Exactly n_steps plan samples after the start, no stopping."""
        pc = plan or self.config.plan
        q0, g, w0 = self._resolve(start, goal, start_angular_velocity)
        n_sub = substeps(pc.dt_s, self._step_limit(pc))
        q, w = self._integrate(q0=q0, g=g, w0=w0, step_s=pc.dt_s / n_sub, n_fine=n_steps * n_sub)
        q, w = q[::n_sub], w[::n_sub]
        return QuaternionPlan(times_s=np.arange(n_steps + 1) * pc.dt_s, quaternions=q,
                              angular_velocities=w,
                              converged=bool(self.angle_to_goal(q[-1:], g)[0] <= pc.goal_threshold))

    def angle_to_goal(self, quaternions: np.ndarray, goal: np.ndarray | None = None) -> np.ndarray:
        """Rotation angle (T,) rad from each quaternion (T, 4) to the goal (4,)."""
        g = self.demo_goal if goal is None else np.asarray(goal, float)
        rel = Rotation.from_quat(g) * Rotation.from_quat(quaternions).inv()
        return rel.magnitude()

    def plan(self, *, start: np.ndarray | None = None, goal: np.ndarray | None = None,
             start_angular_velocity: np.ndarray | None = None, plan: PlanConfig | None = None,
             goal_threshold_rad: float | None = None) -> QuaternionPlan:
        """Roll out from `start` to `goal` (xyzw) at plan.dt_s until within the angle threshold."""
        pc = plan or self.config.plan
        thr = pc.goal_threshold if goal_threshold_rad is None else goal_threshold_rad
        g = self._resolve(start, goal, start_angular_velocity)[1]

        def simulate(n: int):
            out = self.simulate_plan(n, start=start, goal=goal,
                                     start_angular_velocity=start_angular_velocity, plan=pc)
            return out, self.angle_to_goal(out.quaternions, g) <= thr

        out, last, ok = plan_until_converged(simulate=simulate, tau_s=self.tau_s, plan=pc)
        return QuaternionPlan(times_s=out.times_s[: last + 1],
                              quaternions=out.quaternions[: last + 1],
                              angular_velocities=out.angular_velocities[: last + 1], converged=ok)

    def rollout(self, times_s: np.ndarray, *, start: np.ndarray | None = None,
                goal: np.ndarray | None = None,
                start_angular_velocity: np.ndarray | None = None) -> QuaternionPlan:
        """The orientation trajectory sampled at times (M,) s from the start (slerp between
        integration steps)."""
        times = np.asarray(times_s, dtype=float)
        if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)) \
                or times[0] < 0.0 or np.any(np.diff(times) < 0.0):
            raise TimeStampError("rollout times must be a non-empty, finite, non-negative, "
                                 "non-decreasing 1-D array")
        q0, g, w0 = self._resolve(start, goal, start_angular_velocity)
        t_end = float(times[-1])
        step = self._step_limit(self.config.plan)
        n_fine = max(1, int(np.ceil(t_end / step - 1e-9)))
        q, w = self._integrate(q0=q0, g=g, w0=w0, step_s=t_end / n_fine if t_end > 0 else step,
                               n_fine=n_fine)
        grid = np.linspace(0.0, t_end, n_fine + 1) if t_end > 0 else np.arange(n_fine + 1) * step
        quats = Slerp(grid, Rotation.from_quat(q))(np.clip(times, grid[0], grid[-1])).as_quat()
        omegas = np.stack([np.interp(times, grid, w[:, j]) for j in range(3)], axis=1)
        quats = make_continuous(quats)
        return QuaternionPlan(times_s=times, quaternions=quats, angular_velocities=omegas,
                              converged=bool(self.angle_to_goal(quats[-1:], g)[0]
                                             <= self.config.plan.goal_threshold))


def fit_quaternion_dmp(times_s: np.ndarray, quaternions: np.ndarray,
                       config: DmpConfig | None = None) -> QuaternionDmpModel:
    """Learn an orientation DMP from times (T,) s and quaternions (T, 4) xyzw.

    Quaternions within 5 % of unit norm are renormalised and made sign-continuous.
    """
    cfg = config or DmpConfig()
    t = check_times(times_s, min_samples=cfg.min_samples)
    q = check_samples(quaternions, n_samples=t.shape[0], name="quaternions", width=4)
    q = make_continuous(check_unit_quaternions(q, name="quaternions", tol=QUATERNION_NORM_TOLERANCE))
    tau = float(t[-1])
    rot = Rotation.from_quat(q)
    goal = rot[-1]
    error = (goal * rot.inv()).as_rotvec()                 # (T, 3) Log(g q^-1)
    omega = angular_velocity(t, q)
    omega_dot = np.gradient(omega, t, axis=0, edge_order=2 if t.shape[0] >= 3 else 1)
    u = t / tau
    f = forcing_target(u=u, error=error, start_error=error[0], velocity_s=omega,
                       acceleration_s=omega_dot, tau_s=tau, config=cfg)
    fit_cfg = cfg
    if cfg.regression.target == "trajectory":
        fit_cfg = cfg.model_copy(update={"regression": cfg.regression.model_copy(
            update={"target": "forcing"})})
    weights = fit_weights(u, f, fit_cfg)
    model = QuaternionDmpModel(weights=weights, tau_s=tau, demo_start=q[0].copy(),
                               demo_goal=q[-1].copy(), config=cfg)
    if cfg.regression.target == "trajectory":
        model = _refine_on_trajectory(model, t, error)
    return model


def _refine_on_trajectory(model: QuaternionDmpModel, t: np.ndarray, error: np.ndarray
                          ) -> QuaternionDmpModel:
    """Gauss-Newton on the reproduced orientations, from the forcing-objective weights.

    In the goal's log-map coordinates y = -e the SO(3) DMP is, to first order, the scalar DMP
    with goal 0, so the scalar system's basis responses are the Jacobian of the reproduced y
    with respect to the weights. Each step rolls the model out from the demonstrated start at
    rest, solves for the weight correction that cancels e_rollout - e_demo, and takes the
    largest of 1, 1/2, 1/4 of it that lowers the RMS error (else the refinement stops).
    """
    cfg = model.config
    zeros = np.zeros(3)
    _, design = basis_responses(t, x0=zeros, g=zeros, tau_s=model.tau_s, config=cfg)
    goal = Rotation.from_quat(model.demo_goal)

    def residual(m: QuaternionDmpModel) -> np.ndarray:
        rolled = Rotation.from_quat(m.rollout(t).quaternions)
        return (goal * rolled.inv()).as_rotvec() - error

    res = residual(model)
    cost = float(np.mean(np.sum(res ** 2, axis=1)))
    for _ in range(cfg.regression.trajectory_iterations):
        step = solve_weights(design, res, cfg)
        for fraction in (1.0, 0.5, 0.25):        # backtracking: the Jacobian is approximate
            trial = replace(model, weights=model.weights + fraction * step)
            trial_res = residual(trial)
            trial_cost = float(np.mean(np.sum(trial_res ** 2, axis=1)))
            if trial_cost < cost:
                break
        if not trial_cost < cost:
            break
        model, res, cost = trial, trial_res, trial_cost
    logger.debug("quaternion DMP trajectory fit: RMS error %.3g rad", math.sqrt(cost))
    return model
