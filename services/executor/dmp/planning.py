"""Plan length: roll out until every dimension is within its threshold of the goal."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import TypeVar

import numpy as np

from .config import PlanConfig

logger = logging.getLogger(__name__)

T = TypeVar("T")


def step_limit_s(*, plan: PlanConfig, tau_s: float, n_bases: int) -> float:
    """Longest internal step (s): max_substep_s, and fine enough for the fastest basis."""
    fastest_period_s = 2.0 * tau_s / max(n_bases - 1, 1)
    return min(plan.max_substep_s, fastest_period_s / plan.steps_per_basis_period)


def substeps(dt_s: float, max_substep_s: float) -> int:
    """Internal integration steps per plan sample so that each is at most max_substep_s."""
    return max(1, math.ceil(dt_s / max_substep_s - 1e-9))


def plan_until_converged(*, simulate: Callable[[int], tuple[T, np.ndarray]], tau_s: float,
                         plan: PlanConfig) -> tuple[T, int, bool]:
    """Run `simulate(n_steps)` on growing horizons until the plan reaches its goal.

    `simulate(n)` returns (data, within) where `within` (n+1,) tells for each plan sample
    (k = 0..n, t = k dt) whether every dimension is within its threshold. The answer is
    (data, last index to keep, converged): the first sample with t >= tau (when
    `plan.plan_at_least_tau`) that is within threshold, or the cap `plan.max_steps`.
    """
    k_min = math.ceil(tau_s / plan.dt_s - 1e-9) if plan.plan_at_least_tau else 0
    n = min(plan.max_steps, max(k_min + 10, math.ceil(1.5 * tau_s / plan.dt_s)))
    while True:
        data, within = simulate(n)
        hits = np.flatnonzero(within[k_min:]) if k_min <= n else np.empty(0, dtype=int)
        if hits.size:
            return data, int(hits[0] + k_min), True
        if n >= plan.max_steps:
            logger.warning("DMP plan hit the cap of %d steps (%.2f s) before reaching its goal",
                           plan.max_steps, plan.max_steps * plan.dt_s)
            return data, n, False
        n = min(plan.max_steps, 2 * n)
