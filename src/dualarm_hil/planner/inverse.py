"""Joint rates from EE velocities: the decomposed method (Eqs. 60–69), the full GJM (Eq. 35) and the
mission/balance arm split of Sect. 3.2 (Eqs. 74, 77, 78, 80)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from dualarm_hil.planner.sspdr import DampedFactor, DampingParams, SspdrFactor, damped_factor, sspdr_factor
from dualarm_hil.robot.kinematics import RobotFK, jacobian_manipulator, robot_fk
from dualarm_hil.robot.momentum import generalized_jacobian, momentum
from dualarm_hil.robot.params import Robot
from dualarm_hil.robot.virtual_links import OTHER, virtual_chains, virtual_jacobians

Array = NDArray[np.float64]
Method = Literal["decomposed", "gjm"]
BalanceLaw = Literal["eq77", "eq78"]


def _to_base(A0: Array, M: Array) -> Array:
    """diag(A_0ᵀ, A_0ᵀ) M: inertial 6-rows into the base frame (Eq. 63)."""
    out = np.empty_like(M)
    out[:3] = A0.T @ M[:3]
    out[3:] = A0.T @ M[3:]
    return out


@dataclass
class SolveStats:
    """Smallest singular values seen per arm (arm and wrist blocks), for the run statistics."""

    sigma_min: dict[str, tuple[float, float]] = field(default_factory=dict)


@dataclass(frozen=True)
class DecomposedFactor:
    """What Eqs. (62)–(69) need besides the commanded EE velocities: per solved arm, the offset
    ⁰Ĵ_b^k ω_0 + ⁰J̆_m^o Θ̇^o of Eqs. (64, 69) and the SSPDR factorisation of ⁰Ĵ_m^k (Eqs. 65–68)."""

    A0: Array
    n: dict[str, int]
    parts: dict[str, tuple[Array, SspdrFactor]]

    def solve(self, xdot_d: dict[str, Array], stats: SolveStats | None = None) -> Array:
        """Θ̇_d for ``xdot_d`` (each (6,) or (6, m)); arms without a part get zero rates."""
        A0 = self.A0
        shape = np.shape(xdot_d["a"])[1:]
        out = {k: np.zeros((n, *shape)) for k, n in self.n.items()}
        for k, (offset, factor) in self.parts.items():
            x0 = _to_base(A0, np.asarray(xdot_d[k]).reshape(6, -1))
            res = factor.solve((x0 - offset[:, None]).reshape(6, *shape))
            out[k] = res.dtheta
            if stats is not None:
                stats.sigma_min[k] = (float(res.sigma_arm.min()), float(res.sigma_wrist.min()))
        return np.concatenate([out["a"], out["b"]])


def decomposed_factor(robot: Robot, fk: RobotFK, w0: Array, dtheta: Array, damping: DampingParams,
                      arms: tuple[str, ...] = ("a", "b")) -> DecomposedFactor:
    """The configuration-dependent part of `decomposed_rates` (everything but the EE velocities)."""
    chains = virtual_chains(robot, fk)
    A0 = fk.A0
    n_a = robot.arms["a"].n
    rates = {"a": dtheta[:n_a], "b": dtheta[n_a:]}
    parts = {}
    for k in arms:
        vj = virtual_jacobians(fk, chains, k)
        offset = _to_base(A0, vj.J_b_hat) @ w0 + _to_base(A0, vj.J_m_breve) @ rates[OTHER[k]]
        J0 = _to_base(A0, vj.J_m_hat)
        # the virtual chain's joint points p̂_i = p_e − Σ_{j≥i}(â_j + b̂_j), in the base frame
        tail = np.cumsum(chains[k].hat_l[::-1], axis=0)[::-1]
        p_e = fk.arms[k].p_e
        parts[k] = (offset, sspdr_factor(J0, A0.T @ p_e, (p_e - tail) @ A0, fk.arms[k].k @ A0, damping))
    return DecomposedFactor(A0, {k: robot.arms[k].n for k in ("a", "b")}, parts)


def decomposed_rates(
    robot: Robot, fk: RobotFK, w0: Array, dtheta: Array, xdot_d: dict[str, Array], damping: DampingParams,
    stats: SolveStats | None = None, arms: tuple[str, ...] = ("a", "b"),
) -> Array:
    """Eqs. (62)–(69): each arm on its own, the other arm's and the base's motion taken at time t.

    ⁰ẏ_ed^k = ⁰ẋ_ed^k − ⁰Ĵ_b^k ω_0(t) − ⁰J̆_m^o Θ̇^o(t)   (Eqs. 64, 69), then ⁰Ĵ_m^k Θ̇_d^k = ⁰ẏ_ed^k (Eqs. 65, 68)
    solved by SSPDR on the wrist-partitioned virtual Jacobian. Arms not in ``arms`` get zero rates. Each
    ``xdot_d[k]`` may be one EE twist (6,) or several as columns (6, m); the result is then (12,) or (12, m).
    """
    return decomposed_factor(robot, fk, w0, dtheta, damping, arms).solve(xdot_d, stats)


def gjm_factor(robot: Robot, fk: RobotFK, damping: DampingParams) -> DampedFactor:
    """The damped SVD of the GJM J_g (Eq. 34) that Eq. (35) inverts."""
    return damped_factor(generalized_jacobian(robot, fk, momentum(robot, fk)), damping.eps_arm, damping.lam_arm)


def gjm_rates(robot: Robot, fk: RobotFK, xdot_d: dict[str, Array], damping: DampingParams) -> Array:
    """Eq. (35): [Θ̇_d^a; Θ̇_d^b] = J_g⁻¹ [ẋ_ed^a; ẋ_ed^b], with damped reciprocals near dynamic singularities."""
    return gjm_factor(robot, fk, damping).solve(np.concatenate([xdot_d["a"], xdot_d["b"]]))


@dataclass(frozen=True)
class MissionArmFactor:
    """The SSPDR factorisation of arm-a's J_m in the base frame, for Eq. (74)."""

    A0: Array
    factor: SspdrFactor

    def solve(self, xdot_d: Array) -> Array:
        """Θ̇_d^a for ẋ_ed^a ((6,) or (6, m))."""
        shape = np.shape(xdot_d)[1:]
        y = _to_base(self.A0, np.asarray(xdot_d).reshape(6, -1)).reshape(6, *shape)
        return self.factor.solve(y).dtheta


def mission_arm_factor(fk: RobotFK, damping: DampingParams) -> MissionArmFactor:
    """The configuration-dependent part of `mission_arm_rates`."""
    afk = fk.arms["a"]
    A0 = fk.A0
    J0 = _to_base(A0, jacobian_manipulator(afk))
    return MissionArmFactor(A0, sspdr_factor(J0, A0.T @ afk.p_e, afk.p @ A0, afk.k @ A0, damping))


def mission_arm_rates(fk: RobotFK, xdot_d: Array, damping: DampingParams) -> Array:
    """Eq. (74): ẋ_ed^a = J_m^a Θ̇_d^a with the base taken as fixed (Eq. 73), solved by SSPDR ((6,) or (6, m))."""
    return mission_arm_factor(fk, damping).solve(xdot_d)


def balance_arm_rates(robot: Robot, fk: RobotFK, dtheta_a: Array, law: BalanceLaw = "eq77") -> Array:
    """The balance arm: Eq. (77) Θ̇_d^b = Θ̇_d^a, or the general Eq. (78) in rate form.

    Eq. (78) holds M_a r_Σ^a + M_b r_Σ^b fixed, i.e. J_Tw^a Θ̇^a + J_Tw^b Θ̇^b = 0 (Eq. 18 with the base still);
    it is solved for the least-norm Θ̇^b.
    """
    if law == "eq77":
        return dtheta_a.copy()
    mom = momentum(robot, fk)
    return -np.linalg.lstsq(mom.J_Tw["b"], mom.J_Tw["a"] @ dtheta_a, rcond=None)[0]


def arms_first_moment(robot: Robot, theta: Array) -> tuple[Array, RobotFK]:
    """M_a r_Σ^a(Θ_a) + M_b r_Σ^b(Θ_b) of Eq. (78), in the base frame about the base CM, and the FK it came from.

    With r_0 = 0 and A_0 = E, Eq. (36) reads M r_g = M_a r_Σ^a + M_b r_Σ^b (the base term vanishes)."""
    fk = robot_fk(robot, np.zeros(3), np.eye(3), theta)
    return robot.total_mass * fk.r_g, fk


def position_level_balance(robot: Robot, theta_d: Array, rates: Array, dt: float, base_offset: Array,
                           gain: float, limit: float, iterations: int = 3) -> Array:
    """Eq. (78) at position level, with feedback on the measured base offset: arm-b's rates of ``rates``
    replaced so that the next desired configuration keeps the arms' first moment where the feedback wants it.

    Eq. (75) with the system CM fixed (zero momentum, Sect. 2) makes the base CM move by Δr_0 = −A_0 Δc / M,
    where c = M_a r_Σ^a + M_b r_Σ^b is the arms' first moment in the base frame (`arms_first_moment`): the base
    stays put while c keeps its value, which is Eq. (78). A rate law (Eq. 77, or Eq. 78's rate form
    J_Tw^a Θ̇^a + J_Tw^b Θ̇^b = 0 solved at the measured Θ) integrated at 4 Hz only keeps c to first order,
    and the JCs track with errors, so the base drifts (docs/reproduction.md). Here, with Θ_d the desired
    configuration now and Θ_d' = Θ_d + Θ̇_d Δt the next one, arm-b's part of Θ_d' is moved by Gauss–Newton
    steps of least norm, δΘ^b = (J_Tw^b)⁺ (c* − c(Θ_d')), until

        c(Θ_d'^a, Θ_d'^b) = c* = c(Θ_d) + K_b Δt M A_0ᵀ Δr_0,

    with Δr_0 the base CM's offset from its start as the planner recovers it from the measured Θ and the fixed
    system CM (Eq. 38), and K_b = ``gain`` [1/s]. The increment makes c follow ċ = −K_b Δc on the measured
    offset (an integral action on the plan, which also takes out what the JCs' tracking leaves); with K_b = 0
    the plan keeps c exactly at its knots. The steps start from the rate law's Θ̇_d^b, so the balance arm's
    redundancy (3 constraints, 6 joints) keeps that law's motion in the null space of J_Tw^b: with Eq. (77)
    arm-b follows arm-a except for the least change that holds c. ``base_offset`` is A_0ᵀ Δr_0 (base frame).

    Eq. (87)'s θ̇_max = ``limit`` holds for the result: a joint the steps push past it is held at it and the
    others re-solved (the redundancy again; at least three stay free), and as a last guard arm-b's rates become
    Θ̇_law + α δ with the largest α ≤ 1 that keeps every one within the limit (α = 0 when δ is not finite), so a
    wild measurement or a near-singular J_Tw^b cannot make the balance arm command past the limit.
    """
    n_a = robot.arms["a"].n
    c_now, _ = arms_first_moment(robot, theta_d)
    target = c_now + gain * dt * robot.total_mass * np.asarray(base_offset, float)
    if not np.all(np.isfinite(target)):
        return np.array(rates, float)
    law = np.asarray(rates, float)[n_a:]
    theta_b = theta_d[n_a:]
    nxt = np.array(theta_d + np.asarray(rates, float) * dt, float)
    free = np.ones(len(law), bool)
    for _ in range(len(law) - 3 + 1):  # joints pushed past θ̇_max are held at it and the rest re-solved
        for _ in range(iterations):
            c, fk = arms_first_moment(robot, nxt)
            err = target - c
            if not np.any(np.abs(err) > 1e-12) or not np.all(np.isfinite(err)):
                break
            J = momentum(robot, fk).J_Tw["b"][:, free]
            nxt[n_a:][free] += np.linalg.lstsq(J, err, rcond=None)[0]
        rate_b = (nxt[n_a:] - theta_b) / dt
        over = free & (np.abs(rate_b) > limit)
        if not over.any() or free.sum() - over.sum() < 3:
            break
        nxt[n_a:][over] = theta_b[over] + np.sign(rate_b[over]) * limit * dt
        free &= ~over
    delta = (nxt[n_a:] - theta_b) / dt - law
    alpha = 1.0 if np.all(np.isfinite(delta)) else 0.0
    if alpha:  # the last guard: what is still past θ̇_max cuts the whole correction down
        for r, dr in zip(law, delta, strict=True):
            if abs(r + dr) > limit and abs(dr) > 1e-15:
                bound = (np.sign(dr) * limit - r) / dr  # r + α dr reaches ±limit in dr's direction
                alpha = min(alpha, max(bound, 0.0))
    out = np.array(rates, float)
    out[n_a:] = law + alpha * delta if alpha else law
    return out


def wheel_speeds(robot: Robot, fk: RobotFK, dtheta: Array) -> Array:
    """Eq. (80) with the sign of Eq. (79): Ω = −H_w⁻¹ (H_Θ^a Θ̇_d^a + H_Θ^b Θ̇_d^b), in the base frame.

    Eq. (79) reads H_Θ^a Θ̇^a + H_Θ^b Θ̇^b + H_w Ω = 0, so the printed Eq. (80) has lost its minus sign; the
    wheels must carry the opposite of the arms' angular momentum.
    """
    mom = momentum(robot, fk)
    n_a = robot.arms["a"].n
    h_arms = mom.H_theta["a"] @ dtheta[:n_a] + mom.H_theta["b"] @ dtheta[n_a:]
    return -(fk.A0.T @ h_arms) / robot.wheel_inertia
