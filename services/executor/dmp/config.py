"""Typed settings of the discrete DMPs (docs/algorithms.md section 5, paper section 2.3).

Time inside the transformation system is scaled by tau (seconds), so the gains K, D and
the canonical constant alpha are dimensionless. The defaults are the reference client's
values (K = 100, D = 2 sqrt(K) = 20, 200 Fourier bases, plans at 0.1 s, goal threshold
0.001, 95 % phase convergence at the end of the demonstration).
"""

from __future__ import annotations

import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class RegressionConfig(BaseModel):
    """How the forcing-term weights are found from the demonstration (linear regression)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    target: Literal["forcing", "phase_divided", "trajectory"] = Field("trajectory", description=(
        "Least-squares objective, all plain linear regression. 'forcing': the paper's, "
        "minimise the error of f(s) against f_target of eq. (5), i.e. regress f_target on "
        "psi_i(s)*s. 'phase_divided': the reference code's, regress f_target/s on psi_i(s) "
        "(dividing by s, down to 0.05, amplifies the last samples' noise up to 20x). "
        "'trajectory': minimise the error of the reproduced positions themselves: the "
        "rollout from the demonstrated start at rest is linear in the weights, so the "
        "design matrix is each basis function's response through the transformation "
        "system. Finite-difference accelerations (spiky on real data) then no longer "
        "dominate the fit, only what they do to the path."))
    ridge: float = Field(1e-9, ge=0.0, description=(
        "Tikhonov weight, relative (unitless): lambda = ridge * trace(X^T X) / n_bases, so it "
        "does not depend on the data's units or length. 0 gives the exact (minimum-norm when "
        "there are more bases than samples) least-squares solution; the small default only "
        "tames numerically null directions of high-order cosines on short demonstrations."))
    smoothness: float = Field(2.0, ge=0.0, le=8.0, description=(
        "Order p of the smoothness prior: the solve minimises the norm of w_i * (1 + i)^p "
        "rather than of w (unitless). p = 0 is the reference's plain minimum-norm solution, "
        "which with more bases than samples aliases energy into high orders and makes f "
        "oscillate between the samples; p > 0 picks the smoothest fit instead. With more "
        "samples than bases and ridge = 0 it has no effect."))
    trajectory_iterations: int = Field(10, ge=0, le=50, description=(
        "Gauss-Newton steps of the 'trajectory' objective for the quaternion DMP, which is "
        "nonlinear (the scalar DMP's trajectory fit is exact in one solve). Each costs one "
        "rollout; a step that does not lower the error ends the refinement."))
    rcond: float = Field(1e-10, gt=0.0, lt=1.0, description=(
        "Relative singular-value cutoff of the minimum-norm solve (as the reference's "
        "pseudo-inverse, 1e-10)."))


class PlanConfig(BaseModel):
    """How a fitted DMP is rolled out into a plan."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dt_s: float = Field(0.1, gt=0.0, description=(
        "Spacing of the plan's samples (s). Reference client: 0.1 s; the executor "
        "interpolates to the control rate."))
    goal_threshold: float = Field(0.001, gt=0.0, description=(
        "A plan ends once every dimension is within this of its goal (units of the "
        "dimension: m for positions, rad of rotation angle for a quaternion DMP). "
        "Reference: 0.001."))
    max_steps: int = Field(1000, ge=1, description=(
        "Hard cap on plan samples after the start, so an oscillating or stuck plan still "
        "ends; the plan then reports converged = False."))
    plan_at_least_tau: bool = Field(True, description=(
        "Never stop before t = tau (the demonstration's duration), as the reference does: "
        "a path that passes near the goal early (a loop) is not cut short."))
    max_substep_s: float = Field(0.01, gt=0.0, description=(
        "Longest internal integration step (s). Plan samples are dt_s apart; the forcing "
        "term is sampled at least this finely between them (high Fourier orders oscillate "
        "faster than dt_s)."))
    steps_per_basis_period: int = Field(8, ge=2, description=(
        "The internal step is also short enough that the fastest cosine (period 2 tau / "
        "(n_bases - 1)) is sampled this many times per period, so fit and plan see the same "
        "continuous forcing term whatever their grids."))


class DmpConfig(BaseModel):
    """One discrete DMP (transformation system, canonical system, Fourier forcing term)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    stiffness: float = Field(100.0, gt=0.0, description=(
        "Spring constant K (dimensionless, time scaled by tau). Reference 100."))
    damping: float | None = Field(None, gt=0.0, description=(
        "Damping constant D (dimensionless). None = critical damping 2*sqrt(K) (20 for "
        "K = 100), the reference's choice."))
    n_bases: int = Field(200, ge=1, le=5000, description=(
        "Number of Fourier basis functions psi_i(u) = cos(pi*i*u), i = 0..n_bases-1, over "
        "scaled time u = t/tau in [0, 1] (the constant term included). Reference 200, often "
        "more than samples: the regression then takes the minimum-norm solution."))
    phase_convergence: float = Field(0.95, gt=0.0, lt=1.0, description=(
        "Fraction by which the phase s has decayed at t = tau, the demonstration's end "
        "(paper: 95 %). Sets alpha = -ln(1 - phase_convergence)."))
    forcing_scaling: Literal["none", "goal_offset"] = Field("none", description=(
        "'none': the forcing term is K*f(s), as in the paper's eq. (1) and the authors' code "
        "(Pastor et al. 2009); a goal equal to the start is harmless. 'goal_offset': f is "
        "learned divided by (g - x0), as eq. (5) is printed, and multiplied by the new "
        "(g - x0) at plan time (shape scales with the movement's amplitude). A dimension "
        "whose demonstrated |g - x0| is below goal_offset_guard is left unscaled."))
    goal_offset_guard: float = Field(1e-6, gt=0.0, description=(
        "Smallest |g - x0| (units of the dimension) treated as a real displacement by "
        "forcing_scaling = 'goal_offset'; below it the dimension uses unscaled forcing."))
    goal_offset_min_range_fraction: float = Field(0.0, ge=0.0, le=1.0, description=(
        "forcing_scaling = 'goal_offset' scales a dimension only if its demonstrated |g - x0| "
        "is at least this fraction of its range of motion (max - min over the demonstration; "
        "unitless). A dimension that travels out and back (a via point: return home, then "
        "reach) has a displacement small against its range; scaling its shape by the new "
        "displacement would blow the via excursion up. 0 scales every dimension above the "
        "guard."))
    goal_offset_max_ratio: float | None = Field(None, gt=0.0, description=(
        "forcing_scaling = 'goal_offset': at plan time the new (g - x0) of a scaled dimension "
        "is clipped to at most this multiple of the demonstrated |g - x0| (unitless), so the "
        "shape is stretched at most this much; the plan still ends at the goal (the forcing "
        "term vanishes with the phase). None: no clip."))
    min_samples: int = Field(3, ge=3, description=(
        "Fewest demonstration samples accepted: 3 are needed for an acceleration."))
    regression: RegressionConfig = Field(default_factory=RegressionConfig)
    plan: PlanConfig = Field(default_factory=PlanConfig)

    @property
    def damping_value(self) -> float:
        """D, with None resolved to critical damping 2*sqrt(K)."""
        return 2.0 * math.sqrt(self.stiffness) if self.damping is None else self.damping

    @property
    def alpha(self) -> float:
        """Canonical-system constant: s(tau) = 1 - phase_convergence."""
        return -math.log(1.0 - self.phase_convergence)


class PoseDmpConfig(BaseModel):
    """The 8-D skill DMP: position (3) + quaternion xyzw (4) + gripper opening (1)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dmp: DmpConfig = Field(default_factory=DmpConfig, description=(
        "Gains, basis, regression and plan settings shared by all parts (the reference used "
        "the same K/D for all 8 dimensions). forcing_scaling applies to the scalar parts "
        "only; the quaternion DMP's forcing term is always unscaled."))
    orientation: Literal["quaternion", "reference"] = Field("quaternion", description=(
        "'quaternion': a DMP on SO(3) (Ude et al. 2014: log-map error, angular velocity), "
        "always a unit quaternion. 'reference': the authors' choice, 4 independent scalar "
        "DMPs renormalised afterwards (kept to measure the difference)."))
    position_goal_threshold_m: float = Field(0.001, gt=0.0, description=(
        "Plan convergence threshold for each position coordinate (m)."))
    orientation_goal_threshold_rad: float = Field(0.001, gt=0.0, description=(
        "Plan convergence threshold on the rotation angle to the goal orientation (rad); "
        "with 'reference' it applies to each quaternion component instead (unitless)."))
    gripper_goal_threshold_m: float = Field(0.001, gt=0.0, description=(
        "Plan convergence threshold on the gripper opening (m)."))
