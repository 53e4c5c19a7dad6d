"""The planner's limits and capture policy, driven frame by frame: the joint-rate limit (orientation yields first,
then the arm is scaled) and its per-arm counter, ``capture_policy="each"`` against the default "together", and the
reaction-wheel command of case balance saturated per axis at the DBC range of RW_CMD."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import can
import numpy as np
import pytest
from numpy.typing import NDArray
from test_planner_node import LISTENER, MS, decoded, inputs

from dualarm_hil.bus import Decoded
from dualarm_hil.planner.inverse import SolveStats
from dualarm_hil.planner.node import JOINTS, PlannerConfig, PlannerNode
from dualarm_hil.planner.sspdr import DampedFactor, damped_factor
from dualarm_hil.planner.velocity import VelocityGains
from dualarm_hil.robot.kinematics import robot_fk
from dualarm_hil.robot.params import Robot, build_robot

Array = NDArray[np.float64]
CYCLE_S = 0.25  # PlannerConfig.cycle_ns: the paper's 4 Hz
RATE_LSB = 1e-6  # dbc: JC_CMD_*.RateSetpoint and AngleSetpoint scale 1e-06
ANGLE_LSB = 1e-5  # dbc: JC_TLM_*.Angle scale 1e-05 (what the planner reads Θ from)
WHEEL_LSB = 0.01  # dbc: RW_CMD.SpeedSetpoint* scale 0.01
WHEEL_RANGE = 650.0  # dbc: RW_CMD.SpeedSetpointX/Y/Z [-650|650] rad/s
MODE = LISTENER.spec("JC_CMD_A1").choices["Mode"]  # VAL_ 257 Mode: TRACK 1, HOLD 2
CLOSE = LISTENER.spec("GRIPPER_CMD_A").choices["Command"]["CLOSE"]  # VAL_ 304 Command: CLOSE 2


def first_plan(robot: Robot, config: PlannerConfig,
               frames: Sequence[can.Message] | None = None) -> tuple[PlannerNode, dict[str, Decoded]]:
    """Cycle 0 of a fresh planner: SYNC at 0, the inputs at 10 ms (sampled at 5 ms), the plan at 40 ms."""
    node = PlannerNode(robot, config)
    node.step(0, [])
    node.step(10 * MS, list(frames) if frames is not None else inputs(robot, 5 * MS))
    return node, {d.name: d for d in decoded(node.step(40 * MS, []))}


def rate_setpoints(out: dict[str, Decoded]) -> Array:
    return np.array([out[f"JC_CMD_{j}"].values["RateSetpoint"] for j in JOINTS])


def camera_a_near(robot: Robot, t_ns: int) -> list[can.Message]:
    """Frames at t_ns with arm A's camera 5 mm from its handle (inside the 20 mm box) and arm B's where Θ0 puts it."""
    far = inputs(robot, t_ns)
    near = inputs(robot, t_ns, cam_offset=np.array([0.005, 0.0, 0.0]))
    return ([f for f in far if not LISTENER.name_of(f.arbitration_id).startswith("CAM_A")]
            + [f for f in near if LISTENER.name_of(f.arbitration_id).startswith("CAM_A")])


@pytest.fixture
def robot() -> Robot:
    return build_robot("dual")


# ---- the joint-rate limit on a solver whose rates are known by hand --------------------------------------------------

def hand_limiter(lim: float) -> tuple[PlannerNode, DampedFactor]:
    """A planner with limit ``lim`` and a solver with a hand-made Jacobian: per arm J = [[I, -I], [0, I]], so
    J⁻¹ = [[I, I], [0, I]] gives the joint rates d[0:3] = v + ω and d[3:6] = ω of the EE twist [v; ω].
    Its singular values (golden ratio 1.618 and 0.618) are far above ε = 0.05: no damping, the solve is exact."""
    robot = build_robot("dual")
    node = PlannerNode(robot, PlannerConfig(joint_rate_limit=lim))
    block = np.block([[np.eye(3), -np.eye(3)], [np.zeros((3, 3)), np.eye(3)]])
    J = np.zeros((12, 12))
    J[:6, :6] = J[6:, 6:] = block
    return node, damped_factor(J, 0.05, 0.05)


def limited(lim: float, a: tuple[Sequence[float], Sequence[float]],
            b: tuple[Sequence[float], Sequence[float]] = ((0, 0, 0), (0, 0, 0)), calls: int = 1) -> tuple[Array, dict]:
    """The limiter's rates for arm twists a = (v, ω) and b, and its counter after ``calls`` identical cycles."""
    node, factor = hand_limiter(lim)
    fk = robot_fk(node.robot, np.zeros(3), np.eye(3), node.robot.theta0)  # unused by this solver
    xdot = {k: np.concatenate([np.asarray(v, float), np.asarray(w, float)]) for k, (v, w) in (("a", a), ("b", b))}
    for _ in range(calls):
        d = node._limited_rates(factor, fk, xdot, SolveStats())
    return d, dict(node.stats.rate_limited)


def test_rates_within_the_limit_pass_unchanged_and_are_not_counted() -> None:
    # a: v = 0.05, ω = 0.04 on x → d = [0.05 + 0.04, 0, 0, 0.04, 0, 0]: peak 0.09 ≤ 0.1
    # b: v = 0.08 on y → d_8 = 0.08
    d, counted = limited(0.1, ((0.05, 0, 0), (0.04, 0, 0)), ((0, 0.08, 0), (0, 0, 0)))
    np.testing.assert_allclose(d, [0.09, 0, 0, 0.04, 0, 0, 0, 0.08, 0, 0, 0, 0], atol=1e-12)
    assert counted == {}


def test_an_arm_over_the_limit_gives_up_orientation_first_and_keeps_its_translation() -> None:
    # a: v = 0.06, ω = 0.08 on x: d = [0.14, 0, 0, 0.08, 0, 0] is over 0.1, its translation part d_v = [0.06, 0...]
    # is not. d_ω = [0.08, 0, 0, 0.08, 0, 0]; d_v + α d_ω reaches the limit first at joint 1: α = (0.1 − 0.06)/0.08
    # = 0.5 (joint 4 would allow 0.1/0.08 = 1.25), so the rates are [0.06 + 0.04, 0, 0, 0.04, 0, 0]: no scaling.
    # b: v = 0.05 on y, ω = 0.03 on z → [0, 0.05, 0.03, 0, 0, 0.03], within the limit: untouched and not counted.
    d, counted = limited(0.1, ((0.06, 0, 0), (0.08, 0, 0)), ((0, 0.05, 0), (0, 0, 0.03)))
    np.testing.assert_allclose(d, [0.1, 0, 0, 0.04, 0, 0, 0, 0.05, 0.03, 0, 0, 0.03], atol=1e-12)
    assert counted == {"a": 1}


def test_an_arm_whose_translation_alone_is_over_the_limit_drops_orientation_and_is_scaled_to_the_limit() -> None:
    # v = (0.15, 0.03, 0), ω = 0.05 on x: d_v = [0.15, 0.03, 0, 0, 0, 0] is over 0.1 by itself. Joint 1's bound
    # (0.1 − 0.15)/0.05 < 0 makes α = 0: out = d_v, then scaled by 0.1/0.15 = 2/3 → [0.1, 0.02, 0, 0, 0, 0].
    # (Scaling all of d instead would give [0.1, 0.015, 0, 0.025, 0, 0].)
    d, counted = limited(0.1, ((0.15, 0.03, 0), (0.05, 0, 0)))
    np.testing.assert_allclose(d[:6], [0.1, 0.02, 0, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(d[6:], 0.0, atol=1e-15)
    assert counted == {"a": 1}


def test_orientation_that_pushes_no_joint_towards_the_limit_is_kept_and_the_arm_scaled_as_a_whole() -> None:
    # v = 0.15, ω = −0.02 on x: d = [0.13, 0, 0, −0.02, 0, 0]. d_ω = [−0.02, 0, 0, −0.02, 0, 0] moves joint 1 away
    # from +0.1 (bound (−0.1 − 0.15)/(−0.02) = 12.5) and joint 4 reaches −0.1 only at α = 5: α stays 1, and the
    # whole of d is scaled by 0.1/0.13 → [0.1, 0, 0, −0.02/1.3, 0, 0].
    d, counted = limited(0.1, ((0.15, 0, 0), (-0.02, 0, 0)))
    np.testing.assert_allclose(d[:6], [0.1, 0, 0, -0.02 / 1.3, 0, 0], atol=1e-12)
    assert counted == {"a": 1}


def test_the_counter_counts_each_limited_cycle_of_each_arm() -> None:
    # both arms over 0.1 (a: d_1 = 0.2; b: d_8 = 0.12), three cycles
    _, counted = limited(0.1, ((0.2, 0, 0), (0, 0, 0)), ((0, 0.12, 0), (0, 0, 0)), calls=3)
    assert counted == {"a": 3, "b": 3}


# ---- the joint-rate limit in the node's commands ---------------------------------------------------------------------

def test_with_no_orientation_error_each_arm_is_scaled_so_its_fastest_joint_commands_exactly_the_limit(
        robot: Robot) -> None:
    # the cameras see each handle 0.1 m ahead along x with no rotation: ω = 0, so the limit can only scale. The
    # same plan with the limit out of the way (1 rad/s) gives the unlimited rates d; limited = d · lim / max|d_arm|.
    frames = inputs(robot, 5 * MS, cam_offset=np.array([0.1, 0.0, 0.0]))
    free = rate_setpoints(first_plan(robot, PlannerConfig(joint_rate_limit=1.0), frames)[1])
    lim = 1e-3
    assert min(np.abs(free[:6]).max(), np.abs(free[6:]).max()) > 5 * lim  # the limit binds on both arms
    node = PlannerNode(robot, PlannerConfig(joint_rate_limit=lim))
    node.step(0, [])
    node.step(10 * MS, frames)
    out = {d.name: d for d in decoded(node.step(40 * MS, []))}
    rates = rate_setpoints(out)
    for sl in (slice(0, 6), slice(6, 12)):
        np.testing.assert_allclose(rates[sl], free[sl] * lim / np.abs(free[sl]).max(), atol=RATE_LSB)
        assert np.abs(rates[sl]).max() == pytest.approx(lim, abs=RATE_LSB)
    assert node.stats.rate_limited == {"a": 1, "b": 1}
    node.step(250 * MS, [])
    node.step(260 * MS, inputs(robot, 255 * MS, cam_offset=np.array([0.1, 0.0, 0.0])))
    node.step(290 * MS, [])
    assert node.stats.rate_limited == {"a": 2, "b": 2}  # one count per arm per limited cycle


def test_in_the_node_orientation_yields_by_the_largest_fraction_that_keeps_every_joint_within_the_limit(
        robot: Robot) -> None:
    # At Θ0 both arms must turn as well as move. d_v: the same plan with no orientation gain (ω = 0); d: with it;
    # both with the limit out of the way. With lim between max|d_v| and max|d| per arm, the commanded rates are
    # d_v + α (d − d_v), α the largest in [0, 1] keeping every joint within ±lim (found here by bisection).
    d_v = rate_setpoints(first_plan(robot, PlannerConfig(joint_rate_limit=1.0,
                                                         gains=VelocityGains(k_orientation=0.0)))[1])
    d = rate_setpoints(first_plan(robot, PlannerConfig(joint_rate_limit=1.0))[1])
    lim = 0.02
    node, out = first_plan(robot, PlannerConfig(joint_rate_limit=lim))
    assert node.stats.rate_limited == {"a": 1, "b": 1}
    rates = rate_setpoints(out)
    for sl in (slice(0, 6), slice(6, 12)):
        assert np.abs(d_v[sl]).max() < lim < np.abs(d[sl]).max()
        lo, hi = 0.0, 1.0
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if np.abs(d_v[sl] + mid * (d[sl] - d_v[sl])).max() <= lim else (lo, mid)
        assert 0.0 < lo < 1.0
        np.testing.assert_allclose(rates[sl], d_v[sl] + lo * (d[sl] - d_v[sl]), atol=3 * RATE_LSB)
        assert np.abs(rates[sl]).max() == pytest.approx(lim, abs=RATE_LSB)  # at the limit, not scaled below it
    # Step 8: the setpoint is the measured angle moved on by one cycle of the commanded rate
    angles = np.array([out[f"JC_CMD_{j}"].values["AngleSetpoint"] for j in JOINTS])
    np.testing.assert_allclose(angles, robot.theta0 + rates * CYCLE_S, atol=ANGLE_LSB + RATE_LSB)


# ---- capture policy --------------------------------------------------------------------------------------------------

def test_capture_policy_each_closes_an_arm_alone_as_soon_as_it_is_in_its_box_where_together_waits(
        robot: Robot) -> None:
    _, together = first_plan(robot, PlannerConfig(capture_policy="together"), camera_a_near(robot, 5 * MS))
    assert not any(name.startswith("GRIPPER_CMD") for name in together)
    assert together["JC_CMD_A1"].values["Mode"] == MODE["TRACK"]

    node = PlannerNode(robot, PlannerConfig(capture_policy="each"))
    node.step(0, [])
    node.step(10 * MS, camera_a_near(robot, 5 * MS))
    out = {d.name: d for d in decoded(node.step(40 * MS, []))}
    assert out["GRIPPER_CMD_A"].values["Command"] == CLOSE and "GRIPPER_CMD_B" not in out
    assert node.captured == {"a": 40 * MS} and not node.done
    for i, j in enumerate(JOINTS[:6]):  # arm A holds where it stands: no motion was planned for it
        assert out[f"JC_CMD_{j}"].values["Mode"] == MODE["HOLD"]
        assert out[f"JC_CMD_{j}"].values["RateSetpoint"] == 0.0
        assert out[f"JC_CMD_{j}"].values["AngleSetpoint"] == pytest.approx(robot.theta0[i], abs=ANGLE_LSB)
    np.testing.assert_array_equal(node.xdot_d["a"], np.zeros(6))
    assert all(out[f"JC_CMD_{j}"].values["Mode"] == MODE["TRACK"] for j in JOINTS[6:])
    assert np.abs(rate_setpoints(out)[6:]).max() > 0.0  # arm B goes on towards its handle

    # next cycle arm B's camera is in its box too: only B closes now; A is not commanded again
    node.step(250 * MS, [])
    near_b = inputs(robot, 255 * MS, cam_offset=np.array([0.0, 0.005, 0.0]))
    node.step(260 * MS, near_b)
    out = {d.name: d for d in decoded(node.step(290 * MS, []))}
    assert out["GRIPPER_CMD_B"].values["Command"] == CLOSE and "GRIPPER_CMD_A" not in out
    assert node.stats.capture_ns == {"a": 40 * MS, "b": 290 * MS} and node.done
    assert all(out[f"JC_CMD_{j}"].values["Mode"] == MODE["HOLD"] for j in JOINTS)
    np.testing.assert_array_equal(rate_setpoints(out), np.zeros(12))


def test_capture_policy_each_closes_both_arms_in_one_cycle_when_both_are_in_their_boxes(robot: Robot) -> None:
    node = PlannerNode(robot, PlannerConfig(capture_policy="each"))
    node.step(0, [])
    node.step(10 * MS, inputs(robot, 5 * MS, cam_offset=np.array([0.005, 0.0, 0.0])))
    out = {d.name: d for d in decoded(node.step(40 * MS, []))}
    assert out["GRIPPER_CMD_A"].values["Command"] == CLOSE and out["GRIPPER_CMD_B"].values["Command"] == CLOSE
    assert node.captured == {"a": 40 * MS, "b": 40 * MS} and node.done


# ---- case balance: the wheel command ---------------------------------------------------------------------------------

def test_the_wheel_command_saturates_each_axis_at_the_dbc_range_and_leaves_the_others() -> None:
    # Eq. (80): Ω = −H_w⁻¹ (arms' angular momentum), inversely proportional to the wheel inertia, which enters
    # nothing else of the plan. With the inertia k = 100 times smaller the joint rates are the same and the
    # unclipped command is k·Ω; each axis is clipped to [−650, 650] on its own (the direction is not kept).
    robot = build_robot("balance")
    light = dataclasses.replace(robot, wheel_inertia=robot.wheel_inertia / 100)
    config = PlannerConfig(case="balance", balance_law="eq78")  # Eq. (78): all three wheels turn at Θ0
    frames = inputs(robot, 5 * MS, skip=("CAM_B",))  # arm B balances: no camera of its own
    node, normal = first_plan(robot, config, frames)
    _, saturated = first_plan(light, config, frames)
    axes = ("SpeedSetpointX", "SpeedSetpointY", "SpeedSetpointZ")
    omega = np.array(node.log[-1]["rw_speed_cmd"])  # the normal command as planned, before its 0.01 rounding
    np.testing.assert_allclose([normal["RW_CMD"].values[a] for a in axes], omega, atol=WHEEL_LSB / 2 + 1e-9)
    assert np.all(np.abs(omega) < WHEEL_RANGE) and np.all(np.abs(omega) > 0.1)  # the normal command: unclipped
    scaled = 100 * omega
    over = np.abs(scaled) > WHEEL_RANGE
    inside = np.abs(scaled) < WHEEL_RANGE
    assert over.any() and inside.any() and (over | inside).all()  # some axes beyond the range, some within it
    got = np.array([saturated["RW_CMD"].values[a] for a in axes])
    np.testing.assert_allclose(got[over], np.sign(scaled[over]) * WHEEL_RANGE, atol=WHEEL_LSB / 2 + 1e-9)
    np.testing.assert_allclose(got[inside], scaled[inside], atol=WHEEL_LSB / 2 + 1e-9)
    np.testing.assert_array_equal(rate_setpoints(saturated), rate_setpoints(normal))  # the arms move the same
