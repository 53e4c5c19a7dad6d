"""The planner's cycle without the bus: Steps 3–8 of Sect. 3.1.2 (and Sect. 3.2 for case balance) as a pure function.

`plan_cycle` takes what the planner measured (`PlanInputs`) and what it carries from cycle to cycle (`PlanState`),
and returns what it commands (`Plan`, with the next state). numpy in, numpy out: decoding, input freshness and
encoding are the node's (`node.py`). The configuration-only work (`Prepared`) and Step 4's filter update
(`HandleUpdate`) can be made ahead of the planning release and handed in; the results are the same floats.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import partial

import numpy as np
from numpy.typing import NDArray

from dualarm_hil.planner.config import PlannerConfig
from dualarm_hil.planner.inverse import SolveStats, position_level_balance, wheel_speeds
from dualarm_hil.planner.joint_rates import ARM_JOINTS, Factor, Solve, limited_rates, rate_factor, solve_rates
from dualarm_hil.planner.rate_shaping import startup_shaped
from dualarm_hil.planner.target_estimator import EstimatorParams, HandleEstimator
from dualarm_hil.planner.velocity import in_capture_box, orientation_error, plan_ee_velocity, pose_errors
from dualarm_hil.robot.kinematics import ArmFK, RobotFK, jacobian_manipulator, robot_fk, translated
from dualarm_hil.robot.momentum import generalized_jacobian, momentum
from dualarm_hil.robot.params import ARMS, Robot
from dualarm_hil.robot.rotations import matrix_from_rotvec

Array = NDArray[np.float64]
#: JC_CMD Mode values
TRACK, HOLD, RESET = 1, 2, 3
#: The FK of past telemetry samples, oldest first, to pair camera measurements with: (telemetry time ns, FK).
FKHistory = tuple[tuple[int, RobotFK], ...]


@dataclass(frozen=True)
class CameraSample:
    """One camera measurement of its handle relative to the EE (Eq. 56, A_eh from Ψ_eh) and when it was taken."""

    r_eh: Array
    A_eh: Array
    taken_ns: int
    seq: int


@dataclass(frozen=True)
class PlanInputs:
    """What the planner measured for one plan (Steps 2 and 5): the base in Σ_I, the handles in the EE frames."""

    #: the plan's time (the planning release)
    t_ns: int
    #: (12,) Θ = [Θ^a; Θ^b] from the JCs' telemetry
    theta: Array
    #: (12,) bool: the JC reports SAFE_HOLD
    safe_hold: Array
    #: the oldest of the telemetry samples' times
    t_tel_ns: int
    #: the base attitude A_0 (from Ψ_b)
    A0: Array
    #: the base's angular velocity ω_0 (zero while none was measured)
    w0: Array
    #: per arm, its camera's latest complete measurement (arms without one absent)
    cameras: Mapping[str, CameraSample]
    #: arms the planner holds after a fault on them (`reaction.respond`): no capture, joints at rest, HOLD
    held_arms: frozenset[str] = frozenset()


@dataclass(frozen=True)
class PlanState:
    """What the planner carries from one cycle to the next."""

    #: Θ_d, planned recursively from the first measured Θ (None before the first plan)
    theta_d: Array | None
    #: Θ̇_d commanded last
    rate_d: Array
    #: the system CM the base position is recovered from (Eq. 38), fixed at the first plan
    r_g: Array | None
    fk_history: FKHistory
    #: Step 4's handle estimator per arm
    estimators: dict[str, HandleEstimator]
    #: arm -> the plan time its gripper was commanded closed
    captured: dict[str, int]
    #: the first plan's time (None before it): the start-up ramp counts from it
    started_ns: int | None = None

    @classmethod
    def initial(cls, params: EstimatorParams) -> PlanState:
        """The state before the first plan."""
        return cls(None, np.zeros(12), None, (), {k: HandleEstimator(params) for k in ARMS}, {})


@dataclass(frozen=True)
class Prepared:
    """The configuration-only part of a plan (Steps 5 and 7): the FK about the fixed CM and the solver's factor."""

    fk: RobotFK
    factor: Factor
    #: the system CM the FK was placed about (Eq. 38)
    r_g: Array


@dataclass(frozen=True)
class HandleUpdate:
    """Step 4 for one arm and one camera measurement: the measurement paired with the FK of its sampling time, the
    handle's pose in Σ_I, and the arm's estimator updated by it (a copy: the estimator it started from is kept)."""

    seq: int
    taken_ns: int
    #: the time and update count of the estimator it started from
    from_t: float | None
    from_updates: int
    paired: RobotFK
    p_h: Array
    A_h: Array
    estimator: HandleEstimator

    def matches(self, cam: CameraSample, est: HandleEstimator) -> bool:
        """True when made from this measurement and an estimator in this state."""
        return (self.seq, self.taken_ns, self.from_t, self.from_updates) == (cam.seq, cam.taken_ns, est.t, est.updates)


@dataclass(frozen=True)
class ArmPlan:
    """One arm's Steps 3–6: its pose errors (Eq. 59), whether it is in the capture box, and its EE velocity."""

    e_p: float
    e_o: float
    in_box: bool
    #: r_eh in Σ_I and ΔO the velocity was planned from (None when the arm closes at once, policy "each")
    rel: Array | None
    dO: Array | None
    #: ẋ_ed of Eq. (57)
    xdot: Array


@dataclass(frozen=True)
class Plan:
    """What one cycle commands, and the state the next cycle starts from."""

    state: PlanState
    #: per joint: TRACK, HOLD (its arm has captured, case dual, or is held after a fault) or RESET (its JC is in
    #: SAFE_HOLD)
    modes: tuple[int, ...]
    #: (12,) Θ_d(t + Δt), the desired angles at the next sample time (Step 8)
    angles: Array
    #: (12,) Θ̇_d
    rates: Array
    #: the arms whose grippers close now, in arm order
    close: tuple[str, ...]
    #: (3,) Ω of Eq. (80) in the base frame, case balance (unsaturated); None in case dual
    wheel_speeds: Array | None
    #: Steps 3–6 for each arm the plan aimed (mission arms still open, with a camera measurement)
    arms: dict[str, ArmPlan]
    #: ẋ_ed per arm as planned by Eq. (57) (zero for arms not aimed), before a capture stops them
    ee_velocities: dict[str, Array]
    #: the arms whose joint rates the limit cut down
    rate_limited: tuple[str, ...]
    #: the joints reset from SAFE_HOLD (indices into Θ)
    resets: tuple[int, ...]
    #: per solved arm, the smallest singular values (arm block, wrist block) of the solve
    sigma_min: dict[str, tuple[float, float]] = field(default_factory=dict)
    #: how many of the handed-in `HandleUpdate`s the plan adopted
    updates_adopted: int = 0


def history_length(cycle_ns: int) -> int:
    """How many telemetry FKs the planner keeps: 8 s of them at the cycle rate, at least 16."""
    return max(16, int(8e9 // cycle_ns))


def remembered(history: FKHistory, t_tel: int, fk: RobotFK, maxlen: int) -> FKHistory:
    """``history`` with ``fk`` of the telemetry at ``t_tel`` added unless it is the newest entry already (the
    oldest beyond ``maxlen`` drop out)."""
    if history and history[-1][0] == t_tel:
        return history
    return (*history, (t_tel, fk))[-maxlen:]


def fk_at(history: FKHistory, t_ns: int, default: RobotFK) -> RobotFK:
    """The robot's FK at the telemetry sample nearest ``t_ns`` (a camera's sampling time), from ``history``."""
    best = min(history, key=lambda item: abs(item[0] - t_ns), default=None)
    return default if best is None else best[1]


def fixed_cm_fk(robot: Robot, theta: Array, A0: Array, r_g: Array | None) -> tuple[RobotFK, Array]:
    """FK with the base from the fixed system CM r_g (Eq. 38), and r_g; Σ_I is the base frame at t = 0, so with
    ``r_g`` None (the first plan) it is where FK with r_0 = 0 puts it."""
    fk0 = robot_fk(robot, np.zeros(3), A0, theta)
    if r_g is None:
        r_g = fk0.r_g.copy()
    return translated(fk0, r_g - fk0.r_g), r_g  # the same FK with r_0 = r_g − (r_g at r_0 = 0)


def prepare(robot: Robot, config: PlannerConfig, theta: Array, A0: Array, w0: Array, state: PlanState) -> Prepared:
    """The configuration-only part of the plan for Θ, A_0 and ω_0: FK (Eq. 38) and the solver's factor."""
    fk, r_g = fixed_cm_fk(robot, theta, A0, state.r_g)
    return Prepared(fk, rate_factor(robot, config, fk, w0, state.rate_d), r_g)


def handle_pose(afk_m: ArmFK, cam: CameraSample) -> tuple[Array, Array]:
    """The handle's pose in Σ_I from the EE pose (at the camera's sampling time) and the camera's r_eh, A_eh."""
    return afk_m.p_e + afk_m.A_e @ cam.r_eh, afk_m.A_e @ cam.A_eh


def update_handle(k: str, cam: CameraSample, est: HandleEstimator, paired: RobotFK) -> HandleUpdate:
    """Step 4's filter update of arm k's estimator by ``cam``, with the EE pose from ``paired``."""
    p_h, A_h = handle_pose(paired.arms[k], cam)
    ahead = est.copy()
    ahead.update(cam.taken_ns / 1e9, p_h, A_h)
    return HandleUpdate(cam.seq, cam.taken_ns, est.t, est.updates, paired, p_h, A_h, ahead)


def executed_ee_velocity(robot: Robot, case: str, fk: RobotFK, rate_d: Array) -> dict[str, Array]:
    """The EE twists the joint rates ``rate_d`` produce: Eq. (34) (base free) or Eq. (74) (base still).

    This, not the planned twist, is what moves the EE while a measurement is in flight: the joint-rate limit
    may have cut the planned twist down.
    """
    if case == "dual":
        x = generalized_jacobian(robot, fk, momentum(robot, fk)) @ rate_d
        return {"a": x[:6], "b": x[6:]}
    return {k: jacobian_manipulator(fk.arms[k]) @ rate_d[sl] for k, sl in ARM_JOINTS}


def plan_arm(robot: Robot, config: PlannerConfig, k: str, cam: CameraSample, update: HandleUpdate,
             inputs: PlanInputs, fk: RobotFK, rate_d: Array) -> ArmPlan:
    """Steps 3, 4 and 6 for arm k with its camera measurement ``cam`` and Step 4's ``update`` by it."""
    afk_m = update.paired.arms[k]  # the EE at the camera's own sampling time
    est = update.estimator
    dO_meas = orientation_error(afk_m.A_e, update.A_h)
    e_p, e_o = pose_errors(cam.r_eh, dO_meas)  # Eq. (59)
    # Step 3: inside the capture box? ("each": close at once; "together": when every open arm is inside)
    in_box = bool(in_capture_box(cam.r_eh, dO_meas, robot.limits.capture_position, robot.limits.capture_angle))
    if in_box and config.capture_policy == "each":
        return ArmPlan(e_p, e_o, True, None, None, np.zeros(6))
    # Step 4: the handle's motion from the estimator
    if est.updates > 1:
        _, v_h, _, w_h = est.predict(cam.taken_ns / 1e9)
    else:
        v_h, w_h = np.zeros(3), np.zeros(3)
    rel = afk_m.A_e @ cam.r_eh
    dO = dO_meas
    if config.compensate_latency and est.updates > 1:
        # Beyond the paper: plan for the middle of the interval the command acts over. The handle is predicted
        # there by the estimator; the EE from its newest telemetry pose moved on by the EE velocity commanded
        # last cycle (what the JCs are executing meanwhile).
        afk = fk.arms[k]
        t_act = inputs.t_ns + config.cycle_ns // 2
        p_h, v_h, A_h, w_h = est.predict(t_act / 1e9)
        last = executed_ee_velocity(robot, config.case, fk, rate_d)[k]
        dt_e = (t_act - inputs.t_tel_ns) / 1e9
        rel = p_h - (afk.p_e + last[:3] * dt_e)
        dO = orientation_error(matrix_from_rotvec(last[3:] * dt_e) @ afk.A_e, A_h)
    # Step 6: Eq. (57) with Eq. (87)'s limits
    xdot = plan_ee_velocity(rel, dO, v_h, w_h, config.gains, robot.limits.v_max, robot.limits.omega_max)
    return ArmPlan(e_p, e_o, in_box, rel, dO, xdot)


def capture(config: PlannerConfig, arms: Mapping[str, ArmPlan], t_ns: int,
            captured: Mapping[str, int], held: frozenset[str] = frozenset()) -> tuple[tuple[str, ...], dict[str, int]]:
    """Step 3's decision: the arms that close now and the captured arms after it (arm -> its plan time).

    "each" closes every arm in its box; "together" (case dual's coordinated capture, Sect. 4.2) closes the open
    mission arms once all of them are in their boxes (the ``held`` arms of a degraded run wait for nothing).
    """
    in_box = [k for k, a in arms.items() if a.in_box]
    if config.capture_policy == "each":
        close = in_box
    else:
        waiting = [k for k in config.mission_arms if k not in captured and k not in held]
        close = waiting if waiting and all(k in in_box for k in waiting) else []
    return tuple(close), {**captured, **{k: t_ns for k in close}}


def plan_cycle(inputs: PlanInputs, state: PlanState, config: PlannerConfig, robot: Robot, *,
               prepared: Prepared | None = None, updates: Mapping[str, HandleUpdate] | None = None,
               solve: Solve | None = None) -> Plan:
    """One plan: Steps 3–8 for the measured ``inputs`` from ``state``; ``state`` itself is not changed.

    ``prepared`` (the configuration-only work for these inputs and this state) and ``updates`` (Step 4's filter
    updates made ahead) are used when given; an update is adopted only when made from the same measurement,
    estimator state and FK pairing as the plan's own would be. ``solve`` replaces `solve_rates` (the node passes
    its own method, which the benchmarks time).
    """
    if prepared is None:
        prepared = prepare(robot, config, inputs.theta, inputs.A0, inputs.w0, state)
    if solve is None:
        solve = partial(solve_rates, robot, config.balance_law)
    fk = prepared.fk
    history = remembered(state.fk_history, inputs.t_tel_ns, fk, history_length(config.cycle_ns))
    estimators = dict(state.estimators)
    arms: dict[str, ArmPlan] = {}
    adopted = 0
    held = inputs.held_arms
    for k in config.mission_arms:
        cam = inputs.cameras.get(k)
        if cam is None or k in state.captured or k in held:
            continue
        # the handle in Σ_I from the EE pose at the camera's own sampling time (it can be cycles older than
        # the newest telemetry when the camera's latency exceeds the planner's compute time)
        paired = fk_at(history, cam.taken_ns, fk)
        update = (updates or {}).get(k)
        if update is not None and update.matches(cam, estimators[k]) and update.paired is paired:
            adopted += 1
        else:
            update = update_handle(k, cam, estimators[k], paired)
        estimators[k] = update.estimator
        arms[k] = plan_arm(robot, config, k, cam, update, inputs, fk, state.rate_d)
    close, captured = capture(config, arms, inputs.t_ns, state.captured, held)
    xdot = {k: arms[k].xdot if k in arms and k not in close else np.zeros(6) for k in ARMS}
    # Step 7: joint rates, within the joint-rate limit (orientation yields first, then everything)
    solve_stats = SolveStats()
    d, limited = limited_rates(prepared.factor, fk, xdot, solve_stats, config.joint_rate_limit, solve)
    started_ns = inputs.t_ns if state.started_ns is None else state.started_ns
    d = startup_shaped(d, inputs.t_ns, started_ns, config.cycle_ns, config.startup_ramp_s)  # beyond the paper
    for k, sl in ARM_JOINTS:
        if (config.case == "dual" and k in captured) or k in held:
            d[sl] = 0.0  # a closed gripper holds, and a held arm stops: this arm's joints stop
    theta_prev = inputs.theta if state.theta_d is None else state.theta_d
    if config.case == "balance" and config.balance_feedback and "b" not in held:
        # Eq. (78) at position level with feedback on the base offset; after the capture the target's momentum
        # is the system's too and the fixed-CM recovery of r_0 no longer holds, so the feedback stops there
        gain = 0.0 if captured else config.base_feedback_gain
        d = position_level_balance(robot, theta_prev, d, config.cycle_ns / 1e9, inputs.A0.T @ fk.r0, gain,
                                   config.joint_rate_limit)
    # Step 8: the desired state at the next sample time, planned recursively, inside the joints' angle range
    theta_d = theta_prev + d * (config.cycle_ns / 1e9)
    lim = config.angle_limit_rad
    beyond = np.abs(theta_d) > lim
    if beyond.any():  # held at the limit: the JC's own reference may not leave it either
        theta_d = np.clip(theta_d, -lim, lim)
        d[beyond] = 0.0
    arm_of = ["a" if i < 6 else "b" for i in range(12)]
    modes = [HOLD if (config.case == "dual" and arm_of[i] in captured) or arm_of[i] in held else TRACK
             for i in range(12)]
    resets = tuple(int(i) for i in np.flatnonzero(inputs.safe_hold)
                   if arm_of[i] not in held) if config.recover_safe_hold else ()
    for i in resets:
        # the JC stopped on a fault (a watchdog after lost commands, E2E failures): ask it to reset, and plan
        # this joint on from where it actually stands, so the next TRACK is no jump
        modes[i] = RESET
        theta_d[i] = inputs.theta[i]
        d[i] = 0.0
    wheels = None
    if config.case == "balance":  # Eq. (80) at the next sample time's configuration
        wheels = wheel_speeds(robot, robot_fk(robot, fk.r0, inputs.A0, theta_d), d)
    ee_velocities = {k: arms[k].xdot if k in arms else np.zeros(6) for k in ARMS}
    new_state = PlanState(theta_d, d, prepared.r_g, history, estimators, captured, started_ns)
    return Plan(new_state, tuple(modes), theta_d, d, close, wheels, arms, ee_velocities, limited, resets,
                solve_stats.sigma_min, adopted)
