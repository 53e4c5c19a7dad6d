"""Step 7 of Sect. 3.1.2: joint rates for the planned EE velocities by the configured method, within Eq. (87)'s θ̇_max.

The solve splits into a configuration-only part (`rate_factor`: FK-dependent Jacobians and their factorisations,
which the node prepares ahead of the planning release) and the solve for the EE velocities (`solve_rates`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from dualarm_hil.planner.config import PlannerConfig
from dualarm_hil.planner.inverse import (
    BalanceLaw,
    DecomposedFactor,
    MissionArmFactor,
    SolveStats,
    balance_arm_rates,
    decomposed_factor,
    gjm_factor,
    mission_arm_factor,
)
from dualarm_hil.planner.sspdr import DampedFactor
from dualarm_hil.robot.kinematics import RobotFK
from dualarm_hil.robot.params import Robot

Array = NDArray[np.float64]
#: A joint-rate solver's configuration-only part, by method: decomposed, full GJM, or the mission arm's.
Factor = DecomposedFactor | DampedFactor | MissionArmFactor
#: `solve_rates` with the robot and the balance law bound: (factor, FK, EE velocities per arm, stats) -> rates.
Solve = Callable[[Factor, RobotFK, dict[str, Array], SolveStats | None], Array]
#: Each arm's slice of the 12 joint rates [Θ̇^a; Θ̇^b].
ARM_JOINTS: tuple[tuple[str, slice], ...] = (("a", slice(0, 6)), ("b", slice(6, 12)))


def rate_factor(robot: Robot, config: PlannerConfig, fk: RobotFK, w0: Array, rate_d: Array) -> Factor:
    """The configuration-only part of the joint-rate solve by the configured method (Eqs. 35, 62–69 or 74);
    the decomposed method takes the other arm's motion as the rates ``rate_d`` commanded last (Eq. 62)."""
    if config.case == "dual":
        if config.method == "gjm":
            return gjm_factor(robot, fk, config.damping)
        return decomposed_factor(robot, fk, w0, rate_d, config.damping)
    return mission_arm_factor(fk, config.damping)


def solve_rates(robot: Robot, law: BalanceLaw, factor: Factor, fk: RobotFK, xdot: dict[str, Array],
                stats: SolveStats | None) -> Array:
    """Joint rates for the EE velocities ``xdot`` (each (6,) or (6, m)) by the factor's method (Eqs. 35, 62–69 or
    74 with the balance arm's Eq. 77/78)."""
    if isinstance(factor, DecomposedFactor):
        return factor.solve(xdot, stats)
    if isinstance(factor, DampedFactor):
        return factor.solve(np.concatenate([xdot["a"], xdot["b"]]))
    da = factor.solve(xdot["a"])
    return np.concatenate([da, balance_arm_rates(robot, fk, da, law)])


def limited_rates(factor: Factor, fk: RobotFK, xdot: dict[str, Array], stats: SolveStats, limit: float,
                  solve: Solve) -> tuple[Array, tuple[str, ...]]:
    """Solve, then keep every joint rate within Eq. (87)'s θ̇_max = ``limit``; also the arms that were limited.

    The rates are affine in the commanded EE velocities, so they split into a translation part d_v and an
    orientation part d_ω. An arm over the limit first gives up orientation (the largest α ≤ 1 with
    d_v + α d_ω within the limit: the handle drifts away while the wrist turns otherwise), and only if
    d_v alone is over the limit are all its rates scaled down together.
    """
    both = {k: np.stack([x, np.concatenate([x[:3], np.zeros(3)])], axis=1) for k, x in xdot.items()}
    D = solve(factor, fk, both, stats)  # one factorisation, two right-hand sides: [ẋ, ẋ with ω = 0]
    d, d_v = D[:, 0], D[:, 1]
    if all(np.abs(d[sl]).max() <= limit for _, sl in ARM_JOINTS):
        return d, ()
    d_w = d - d_v
    out = d.copy()
    limited = []
    for k, sl in ARM_JOINTS:
        if np.abs(d[sl]).max() <= limit:
            continue
        limited.append(k)
        alpha = 1.0
        for dv, dw in zip(d_v[sl], d_w[sl], strict=True):
            if abs(dw) > 1e-15:
                bound = (np.sign(dw) * limit - dv) / dw  # dv + α dw reaches ±limit in dw's direction
                alpha = min(alpha, max(bound, 0.0))
        out[sl] = d_v[sl] + alpha * d_w[sl]
        peak = float(np.abs(out[sl]).max())
        if peak > limit:
            out[sl] *= limit / peak
    return out, tuple(limited)
