"""The planner's core without a bus: `plan_cycle` driven with numpy inputs directly (Steps 3–8 of Sect. 3.1.2 and
Sect. 3.2), its expected values derived from the robot's FK and the scenario, not from the planner's own code."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from numpy.typing import NDArray

from dualarm_hil.planner.config import PlannerConfig
from dualarm_hil.planner.core import (
    HOLD,
    RESET,
    TRACK,
    CameraSample,
    Plan,
    PlanInputs,
    PlanState,
    plan_cycle,
    prepare,
    update_handle,
)
from dualarm_hil.planner.inverse import SolveStats, arms_first_moment
from dualarm_hil.planner.joint_rates import limited_rates
from dualarm_hil.robot.kinematics import robot_fk
from dualarm_hil.robot.momentum import generalized_jacobian, momentum
from dualarm_hil.robot.params import Robot, build_robot
from dualarm_hil.robot.rotations import matrix_from_euler_zyx, matrix_from_rotvec, rotvec_from_matrix
from dualarm_hil.robot.summary import handle_relative_pose

Array = NDArray[np.float64]
MS = 1_000_000
CYCLE_S = 0.25  # PlannerConfig.cycle_ns: the paper's 4 Hz
T_PLAN = 40 * MS  # the planning release of cycle 0 (PlannerConfig.compute_ns)
T_SAMPLE = 5 * MS  # when the telemetry and the cameras sampled
K_GAIN = 0.28  # VelocityGains() default: the calibrated k_p = k_o = 0.28 /s (docs/reproduction.md)
V_MAX, W_MAX = 0.030, np.deg2rad(5.0)  # Eq. (87): 30 mm/s, 5°/s
THETA_DOT_MAX = np.deg2rad(5.0)  # Eq. (87): θ̇_max


def camera(robot: Robot, theta: Array, k: str) -> CameraSample:
    """Camera k's measurement at Θ with the base at rest at the origin: the scenario's handle in the EE frame."""
    afk = robot_fk(robot, np.zeros(3), np.eye(3), theta).arms[k]
    r_eh, A_eh = handle_relative_pose(robot, afk.p_e, afk.A_e, k)
    return CameraSample(r_eh, A_eh, T_SAMPLE, 0)


def near(r_eh: tuple[float, float, float], rotvec: tuple[float, float, float] = (0, 0, 0)) -> CameraSample:
    """A camera measurement of a handle at r_eh, turned by ``rotvec`` from the EE (both in the EE frame)."""
    return CameraSample(np.array(r_eh, float), matrix_from_rotvec(np.array(rotvec, float)), T_SAMPLE, 0)


def measured(robot: Robot, config: PlannerConfig, theta: Array | None = None, *, t_ns: int = T_PLAN,
             safe_hold: tuple[int, ...] = (), **cameras: CameraSample) -> PlanInputs:
    """The inputs of a robot at rest at Θ (default Θ0), base attitude Σ_I; each mission arm's camera sees its
    handle where the scenario puts it unless a measurement is given by arm name."""
    theta = robot.theta0 if theta is None else theta
    hold = np.zeros(12, bool)
    hold[list(safe_hold)] = True
    cams = {k: cameras.get(k) or camera(robot, theta, k) for k in config.mission_arms}
    return PlanInputs(t_ns, theta, hold, T_SAMPLE, np.eye(3), np.zeros(3), cams)


def first_plan(robot: Robot, config: PlannerConfig, **kw) -> Plan:
    return plan_cycle(measured(robot, config, **kw), PlanState.initial(config.estimator), config, robot)


def unit(v: Array) -> Array:
    return v / np.linalg.norm(v)


@pytest.fixture(scope="module")
def dual() -> Robot:
    return build_robot("dual")


@pytest.fixture(scope="module")
def balance() -> Robot:
    return build_robot("balance")


# ---- Steps 4 and 6: the EE velocities of Eq. (57) --------------------------------------------------------------------

def test_at_theta0_the_first_plan_aims_each_ee_at_its_handle_by_eq57(dual: Robot) -> None:
    # One measurement so far: the estimator has no handle velocity yet (v_h = ω_h = 0), so Eq. (57) is
    # K [r_eh; ΔO] in Σ_I. r_eh is the handle's position from the EE, ΔO = sin φ u for the rotation (u, φ) that
    # carries Σ_e onto Σ_h (Eq. 58); each half is limited to Eq. (87)'s bounds keeping its direction.
    plan = first_plan(dual, PlannerConfig())
    fk = robot_fk(dual, np.zeros(3), np.eye(3), dual.theta0)
    for k in "ab":
        afk = fk.arms[k]
        to_handle = dual.target.handle_positions[k] - afk.p_e
        turn = rotvec_from_matrix(matrix_from_euler_zyx(dual.target.handle_euler_zyx_rad[k]) @ afk.A_e.T)
        xdot = plan.ee_velocities[k]
        assert K_GAIN * np.linalg.norm(to_handle) < V_MAX  # 46 mm and 57 mm away: the gain alone sets the speed
        np.testing.assert_allclose(xdot[:3], K_GAIN * to_handle, atol=1e-12)
        assert K_GAIN * np.sin(np.linalg.norm(turn)) > W_MAX  # turned far off: the bound sets the turn rate
        np.testing.assert_allclose(xdot[3:], W_MAX * unit(turn), atol=1e-12)
        assert plan.arms[k].e_p == pytest.approx(np.linalg.norm(to_handle), abs=1e-12)  # Eq. (59)
        assert not plan.arms[k].in_box
    assert plan.close == () and plan.modes == (TRACK,) * 12 and plan.wheel_speeds is None


def test_at_theta0_the_first_plan_moves_each_ee_towards_its_handle(dual: Robot) -> None:
    # The EE velocities the planned rates produce on the free-floating robot, by the GJM of Eq. (34) (zero
    # momentum): within the joint-rate limit they cannot be the planned ones, but each points at its handle.
    plan = first_plan(dual, PlannerConfig())
    fk = robot_fk(dual, np.zeros(3), np.eye(3), dual.theta0)
    x = generalized_jacobian(dual, fk, momentum(dual, fk)) @ plan.rates
    for k, v in (("a", x[:3]), ("b", x[6:9])):
        to_handle = dual.target.handle_positions[k] - fk.arms[k].p_e
        assert unit(v) @ unit(to_handle) > 0.9


def test_with_the_full_gjm_and_no_limit_reached_the_rates_realise_the_planned_ee_velocities(dual: Robot) -> None:
    plan = first_plan(dual, PlannerConfig(method="gjm", joint_rate_limit=1.0))
    fk = robot_fk(dual, np.zeros(3), np.eye(3), dual.theta0)
    assert plan.rate_limited == ()
    planned = np.concatenate([plan.ee_velocities["a"], plan.ee_velocities["b"]])
    np.testing.assert_allclose(generalized_jacobian(dual, fk, momentum(dual, fk)) @ plan.rates, planned, atol=1e-12)


# ---- Step 7: Eq. (87)'s joint-rate limit -----------------------------------------------------------------------------

def test_at_theta0_both_arms_reach_the_joint_rate_limit_and_no_rate_exceeds_it(dual: Robot) -> None:
    free = first_plan(dual, PlannerConfig(joint_rate_limit=1.0)).rates
    plan = first_plan(dual, PlannerConfig())
    assert np.abs(free[:6]).max() > THETA_DOT_MAX and np.abs(free[6:]).max() > THETA_DOT_MAX
    assert plan.rate_limited == ("a", "b")
    for sl in (slice(0, 6), slice(6, 12)):
        assert np.abs(plan.rates[sl]).max() == pytest.approx(THETA_DOT_MAX, rel=1e-12)  # each arm up to the limit


def hand_solve(factor: object, fk: object, xdot: dict[str, Array], stats: SolveStats | None) -> Array:
    """A solver by hand: per arm J⁻¹ = [[I, I], [0, I]], i.e. d[0:3] = v + ω and d[3:6] = ω of the twist [v; ω]."""
    inv = np.block([[np.eye(3), np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    return np.concatenate([inv @ xdot["a"], inv @ xdot["b"]])


def test_the_limit_takes_orientation_first_then_scales_the_arm() -> None:
    # a: v = 0.03, ω = 0.05 on x: d = [0.08, 0, 0, 0.05, 0, 0] is over 0.06; d_v = [0.03, 0...], d_ω = [0.05, 0, 0,
    #    0.05, 0, 0]: joint 1 reaches the limit at α = (0.06 − 0.03)/0.05 = 0.6 → [0.06, 0, 0, 0.03, 0, 0].
    # b: v = 0.1 on z, no ω: d_v = [0, 0, 0.1, 0, 0, 0] is over the limit by itself: scaled by 0.6 → 0.06.
    xdot = {"a": np.array([0.03, 0, 0, 0.05, 0, 0]), "b": np.array([0, 0, 0.1, 0, 0, 0])}
    d, limited = limited_rates(None, None, xdot, SolveStats(), 0.06, hand_solve)  # type: ignore[arg-type]
    np.testing.assert_allclose(d, [0.06, 0, 0, 0.03, 0, 0, 0, 0, 0.06, 0, 0, 0], atol=1e-15)
    assert limited == ("a", "b")
    within = {"a": np.array([0.02, 0, 0, 0.03, 0, 0]), "b": np.zeros(6)}  # peak 0.05 ≤ 0.06: untouched
    d, limited = limited_rates(None, None, within, SolveStats(), 0.06, hand_solve)  # type: ignore[arg-type]
    np.testing.assert_allclose(d, [0.05, 0, 0, 0.03, 0, 0] + [0] * 6, atol=1e-15)
    assert limited == ()


# ---- Step 3: the capture box of Step 1 (ε_p = 20 mm, ε_o = 2°) -------------------------------------------------------

def test_both_arms_inside_their_boxes_close_together_and_their_joints_hold(dual: Robot) -> None:
    plan = first_plan(dual, PlannerConfig(), a=near((0.005, 0, 0)), b=near((0, 0.005, 0)))
    assert plan.close == ("a", "b") and plan.state.captured == {"a": T_PLAN, "b": T_PLAN}
    assert plan.modes == (HOLD,) * 12
    np.testing.assert_array_equal(plan.rates, np.zeros(12))
    np.testing.assert_array_equal(plan.angles, dual.theta0)  # the joints stay where they were measured


@pytest.mark.parametrize(("cam", "inside"), [
    (near((0.019, 0, 0)), True), (near((0.021, 0, 0)), False),
    (near((0, 0.001, 0), (0, 0, np.deg2rad(1.9))), True), (near((0, 0.001, 0), (0, 0, np.deg2rad(2.1))), False),
])
def test_the_capture_box_is_20_mm_and_2_degrees(dual: Robot, cam: CameraSample, inside: bool) -> None:
    plan = first_plan(dual, PlannerConfig(), a=cam)
    assert plan.arms["a"].in_box is inside and not plan.arms["b"].in_box  # b sees its handle 57 mm away
    assert plan.close == ()  # "together": arm a waits for arm b


def test_capturing_each_closes_the_arm_in_its_box_alone_and_the_other_goes_on(dual: Robot) -> None:
    config = PlannerConfig(capture_policy="each")
    plan = first_plan(dual, config, a=near((0.005, 0, 0)))
    assert plan.close == ("a",) and plan.state.captured == {"a": T_PLAN}
    assert plan.modes == (HOLD,) * 6 + (TRACK,) * 6
    np.testing.assert_array_equal(plan.rates[:6], np.zeros(6))
    np.testing.assert_array_equal(plan.ee_velocities["a"], np.zeros(6))
    assert np.abs(plan.rates[6:]).max() > 0
    # the next cycle: arm a, captured, is no longer aimed (its camera is ignored) and holds
    later = plan_cycle(measured(dual, config, t_ns=290 * MS, a=near((0.005, 0, 0))), plan.state, config, dual)
    assert set(later.arms) == {"b"} and later.modes[:6] == (HOLD,) * 6
    np.testing.assert_array_equal(later.rates[:6], np.zeros(6))


# ---- Step 8: the desired state at the next sample time ---------------------------------------------------------------

def test_the_desired_angles_are_planned_recursively_from_the_first_measured_theta(dual: Robot) -> None:
    config = PlannerConfig()
    first = first_plan(dual, config)
    np.testing.assert_allclose(first.angles, dual.theta0 + first.rates * CYCLE_S, atol=1e-15)
    lagging = dual.theta0 + 1e-3  # the joints lag behind the plan: Θ_d goes on from Θ_d, not from Θ
    second = plan_cycle(measured(dual, config, lagging, t_ns=290 * MS), first.state, config, dual)
    np.testing.assert_allclose(second.angles, first.angles + second.rates * CYCLE_S, atol=1e-15)
    np.testing.assert_array_equal(second.state.theta_d, second.angles)
    np.testing.assert_array_equal(second.state.rate_d, second.rates)


def test_a_jc_in_safe_hold_is_reset_and_replanned_from_its_measured_angle(dual: Robot) -> None:
    theta = dual.theta0.copy()
    theta[1] += 0.01  # A2 stopped 10 mrad away
    plan = first_plan(dual, PlannerConfig(), theta=theta, safe_hold=(1,))
    assert plan.modes[1] == RESET and plan.modes[:1] + plan.modes[2:] == (TRACK,) * 11
    assert plan.angles[1] == theta[1] and plan.rates[1] == 0.0 and plan.resets == (1,)
    kept = first_plan(dual, PlannerConfig(recover_safe_hold=False), theta=theta, safe_hold=(1,))
    assert kept.modes == (TRACK,) * 12 and kept.resets == () and kept.rates[1] != 0.0


# ---- Sect. 3.2, case balance: the balance arm (Eq. 77/78) and the wheels (Eq. 80) ------------------------------------

def arm_momenta(robot: Robot, theta: Array, d: Array, h: float = 1e-6) -> tuple[Array, Array]:
    """The arms' angular momentum about the system CM and their linear momentum with the base still at the origin,
    at Θ moving at Θ̇ = d: Σ I_i ω_i + m_i (r_i − r_g) × ṙ_i and Σ m_i ṙ_i, by central differences of the FK."""
    fk0, fkp, fkm = (robot_fk(robot, np.zeros(3), np.eye(3), theta + s * h * d) for s in (0, 1, -1))
    L, P = np.zeros(3), np.zeros(3)
    for k in "ab":
        for i, link in enumerate(robot.arms[k].links):
            r_dot = (fkp.arms[k].r[i] - fkm.arms[k].r[i]) / (2 * h)
            w = rotvec_from_matrix(fkp.arms[k].A[i] @ fkm.arms[k].A[i].T) / (2 * h)
            L += fk0.arms[k].inertia[i] @ w + link.mass * np.cross(fk0.arms[k].r[i] - fk0.r_g, r_dot)
            P += link.mass * r_dot
    return L, P


@pytest.mark.parametrize("law", ["eq77", "eq78"])
def test_the_wheels_carry_the_opposite_of_the_arms_angular_momentum(balance: Robot, law: str) -> None:
    # Eq. (79): H_Θ^a Θ̇^a + H_Θ^b Θ̇^b + H_w Ω = 0 with the base still, so Ω = −H_w⁻¹ L (Eq. 80, with Eq. 79's sign),
    # at the configuration the rates act from next (Θ_d(t + Δt)); the base frame is Σ_I here.
    plan = first_plan(balance, PlannerConfig(case="balance", balance_law=law))
    L, _ = arm_momenta(balance, plan.angles, plan.rates)
    assert plan.wheel_speeds is not None
    np.testing.assert_allclose(plan.wheel_speeds, -L / balance.wheel_inertia, rtol=1e-6, atol=1e-6)
    assert np.linalg.norm(plan.wheel_speeds) > 10.0  # rad/s: a real command, not a vanishing one
    assert set(plan.arms) == {"a"}  # arm b balances: it has no handle to aim at


def test_eq77_moves_the_balance_arm_as_the_mission_arm(balance: Robot) -> None:
    plan = first_plan(balance, PlannerConfig(case="balance", balance_feedback=False))
    np.testing.assert_array_equal(plan.rates[6:], plan.rates[:6])
    assert plan.modes == (TRACK,) * 12


def test_the_default_balance_plan_keeps_the_arms_first_moment_at_its_next_knot(balance: Robot) -> None:
    # Eq. (78) at position level (the default): arm-a as planned, arm-b the least change from Eq. (77) that keeps
    # M_a r_Σ^a + M_b r_Σ^b at Θ_d(t + Δt) where it was at Θ0 (Eq. 77 alone moves it along y)
    plan = first_plan(balance, PlannerConfig(case="balance"))
    plain = first_plan(balance, PlannerConfig(case="balance", balance_feedback=False))
    np.testing.assert_array_equal(plan.rates[:6], plain.rates[:6])
    c0 = arms_first_moment(balance, balance.theta0)[0]
    np.testing.assert_allclose(arms_first_moment(balance, plan.angles)[0], c0, atol=1e-9)
    assert np.abs(arms_first_moment(balance, plain.angles)[0] - c0).max() > 1e-4


def test_eq78_keeps_the_arms_linear_momentum_zero_when_no_rate_is_limited(balance: Robot) -> None:
    # Eq. (78) in rate form: J_Tw^a Θ̇^a + J_Tw^b Θ̇^b = 0, the arms' CM (so the base's) stays put. Within the limit
    # only: the limit cuts each arm's rates on its own (docs/planner.md), which breaks the balance when it acts.
    plan = first_plan(balance, PlannerConfig(case="balance", balance_law="eq78", balance_feedback=False,
                                             joint_rate_limit=1.0))
    _, P = arm_momenta(balance, balance.theta0, plan.rates)
    _, P_a = arm_momenta(balance, balance.theta0, np.concatenate([plan.rates[:6], np.zeros(6)]))
    assert plan.rate_limited == () and np.linalg.norm(P_a) > 0.1
    assert np.linalg.norm(P) < 1e-6 * np.linalg.norm(P_a)


# ---- the core is pure, and work handed in changes no result ----------------------------------------------------------

def test_plan_cycle_changes_neither_its_state_nor_its_result_when_called_again(dual: Robot) -> None:
    config = PlannerConfig()
    state = PlanState.initial(config.estimator)
    inputs = measured(dual, config)
    one, two = (plan_cycle(inputs, state, config, dual) for _ in range(2))
    assert state.theta_d is None and state.r_g is None and state.fk_history == () and state.captured == {}
    assert all(est.updates == 0 for est in state.estimators.values())
    assert one.state.estimators["a"].updates == 1
    np.testing.assert_array_equal(one.rates, two.rates)
    np.testing.assert_array_equal(one.angles, two.angles)


def test_a_handle_update_made_ahead_is_adopted_only_from_the_same_fk_and_estimator(dual: Robot) -> None:
    config = PlannerConfig()
    state = PlanState.initial(config.estimator)
    inputs = measured(dual, config)
    prepared = prepare(dual, config, inputs.theta, inputs.A0, inputs.w0, state)
    own = plan_cycle(inputs, state, config, dual, prepared=prepared)
    ahead = {k: update_handle(k, inputs.cameras[k], state.estimators[k], prepared.fk) for k in "ab"}
    adopted = plan_cycle(inputs, state, config, dual, prepared=prepared, updates=ahead)
    assert own.updates_adopted == 0 and adopted.updates_adopted == 2
    np.testing.assert_array_equal(adopted.rates, own.rates)
    assert adopted.state.estimators["a"] is ahead["a"].estimator
    # paired with an FK of the same values but not the plan's own: filtered afresh
    other_fk = prepare(dual, config, inputs.theta, inputs.A0, inputs.w0, state).fk
    elsewhere = {k: dataclasses.replace(u, paired=other_fk) for k, u in ahead.items()}
    assert plan_cycle(inputs, state, config, dual, prepared=prepared, updates=elsewhere).updates_adopted == 0
    # made from an estimator in another state than the plan's: filtered afresh
    moved = PlanState.initial(config.estimator)
    moved.estimators["a"].update(0.001, np.zeros(3), np.eye(3))
    assert plan_cycle(inputs, moved, config, dual, prepared=prepared, updates=ahead).updates_adopted == 1


def test_a_joint_planned_past_its_angle_range_is_held_at_the_limit(dual: Robot) -> None:
    """Θ_d that would leave [-2π, 2π] is clipped there and the joint's planned rate set to 0 (before, the plan went
    on past the DBC range and the command failed to encode: EncodeError out of the planner)."""
    config = PlannerConfig()
    first = first_plan(dual, config)
    moving = int(np.flatnonzero(first.rates)[0])  # a joint the plan moves, and which way
    sign = float(np.sign(first.rates[moving]))
    at_edge = first.state.theta_d.copy()
    at_edge[moving] = sign * (config.angle_limit_rad - 1e-6)  # its desired angle 1 µrad from the limit
    state = dataclasses.replace(first.state, theta_d=at_edge)
    plan = plan_cycle(measured(dual, config, t_ns=290 * MS), state, config, dual)
    assert plan.angles[moving] == sign * config.angle_limit_rad and plan.rates[moving] == 0.0
    others = [i for i in range(12) if i != moving]
    assert np.all(np.abs(plan.angles[others]) < config.angle_limit_rad)


def test_the_planners_angle_limit_is_the_dbc_setpoint_range() -> None:
    from dualarm_hil.bus import Codec

    lo, hi = Codec().spec("JC_CMD_A1").range_of("AngleSetpoint")
    assert -lo == hi == pytest.approx(PlannerConfig().angle_limit_rad, abs=1e-4)  # the DBC rounds 2π to 6.2832
