"""The coordinated planner as a CAN node: the paper's 4 Hz cycle (Sect. 3.1.2 steps 1–9, Sect. 3.2).

Cycle k starts at t_k = k·T with SYNC. The JCs answer with telemetry, the cameras and the GNC sample on SYNC and
report after their latencies. At t_k + compute_ns the planner plans with what it has (each input's age known,
stale inputs counted), and sends the 12 joint commands (the desired state at the next sample time), the
reaction-wheel command (case balance) and, when an arm is in the capture box, that arm's gripper CLOSE.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import can
import numpy as np
from numpy.typing import NDArray

from dualarm_hil.bus import Codec, E2ESender
from dualarm_hil.nodes.common import NodeBase
from dualarm_hil.planner.inverse import (
    BalanceLaw,
    DecomposedFactor,
    Method,
    MissionArmFactor,
    SolveStats,
    balance_arm_rates,
    decomposed_factor,
    gjm_factor,
    mission_arm_factor,
    wheel_speeds,
)
from dualarm_hil.planner.sspdr import DampedFactor, DampingParams
from dualarm_hil.planner.target_estimator import EstimatorParams, HandleEstimator
from dualarm_hil.planner.velocity import VelocityGains, in_capture_box, orientation_error, plan_ee_velocity
from dualarm_hil.robot.kinematics import ArmFK, RobotFK, jacobian_manipulator, robot_fk, translated
from dualarm_hil.robot.momentum import generalized_jacobian, momentum
from dualarm_hil.robot.params import ARMS, Robot
from dualarm_hil.robot.rotations import matrix_from_euler_zyx, matrix_from_rotvec

Array = NDArray[np.float64]
#: A joint-rate solver's configuration-only part, by method: decomposed, full GJM, or the mission arm's.
Factor = DecomposedFactor | DampedFactor | MissionArmFactor
JOINTS = tuple(f"{arm.upper()}{i}" for arm in ARMS for i in range(1, 7))
TRACK, HOLD, RESET = 1, 2, 3
SAFE_HOLD = 3  # JC_TLM State
CLOSE = 2


@dataclass(frozen=True)
class PlannerConfig:
    """Everything the planner needs besides the robot: schedule, method, gains and limits."""

    case: Literal["dual", "balance"] = "dual"
    method: Method = "decomposed"
    balance_law: BalanceLaw = "eq77"
    cycle_ns: int = 250_000_000
    compute_ns: int = 40_000_000
    tick_ns: int = 1_000_000
    gains: VelocityGains = field(default_factory=VelocityGains)
    damping: DampingParams = field(default_factory=DampingParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    joint_rate_limit: float = float(np.deg2rad(5.0))
    stale_after_cycles: float = 1.5
    #: Beyond the paper: plan for the middle of the interval each command acts over (docs/planner.md).
    compensate_latency: bool = False
    #: "together": in case dual the grippers close in the first cycle that finds every open arm in its capture
    #: box (the coordinated capture of Sect. 4.2); "each": an arm closes as soon as it is inside its own box.
    capture_policy: Literal["together", "each"] = "together"
    #: Send RESET to a JC that reports SAFE_HOLD and re-plan its joint from the measured angle (counted).
    recover_safe_hold: bool = True

    def __post_init__(self) -> None:
        if self.case not in ("dual", "balance"):
            raise ValueError(f"case must be 'dual' or 'balance', got {self.case!r}")
        if self.method not in ("decomposed", "gjm"):
            raise ValueError(f"method must be 'decomposed' or 'gjm', got {self.method!r}")
        if self.capture_policy not in ("together", "each"):
            raise ValueError(f"capture_policy must be 'together' or 'each', got {self.capture_policy!r}")
        if self.balance_law not in ("eq77", "eq78"):
            raise ValueError(f"balance_law must be 'eq77' or 'eq78', got {self.balance_law!r}")
        if self.cycle_ns <= 0 or self.tick_ns <= 0 or self.cycle_ns % self.tick_ns:
            raise ValueError(f"cycle {self.cycle_ns} ns must be a positive multiple of the tick {self.tick_ns} ns")
        if not 0 <= self.compute_ns < self.cycle_ns or self.compute_ns % self.tick_ns:
            raise ValueError(f"compute time {self.compute_ns} ns must be a multiple of the tick {self.tick_ns} ns "
                             f"and shorter than the cycle {self.cycle_ns} ns")


@dataclass
class Sample:
    """A value as last received and when (integer ns, in the receiver's time base)."""

    value: object
    t_ns: int


@dataclass
class CameraSample:
    """Both halves of one camera measurement and the time it was taken."""

    r_eh: Array
    A_eh: Array
    taken_ns: int
    seq: int


@dataclass
class PlannerStats:
    """What the planner saw: cycles, stale inputs by name, solve conditioning, captures."""

    cycles: int = 0
    planned: int = 0
    #: plans that used the FK and factorisation `_prepare` made before the release (same inputs)
    prepared_used: int = 0
    #: handle-estimator updates the plan adopted from `_prepare_estimates` (made when the camera frames came in)
    estimates_prepared_used: int = 0
    stale: Counter = field(default_factory=Counter)
    missing: Counter = field(default_factory=Counter)
    max_age_ms: dict[str, float] = field(default_factory=dict)
    sigma_min: dict[str, float] = field(default_factory=dict)
    capture_ns: dict[str, int] = field(default_factory=dict)
    rate_limited: Counter = field(default_factory=Counter)
    resets: Counter = field(default_factory=Counter)
    last_errors: dict[str, tuple[float, float]] = field(default_factory=dict)

    def age(self, name: str, age_ns: int) -> None:
        self.max_age_ms[name] = max(self.max_age_ms.get(name, 0.0), age_ns / 1e6)


class PlannerNode(NodeBase):
    """The coordinated planner of Fig. 4 on the bus."""

    def __init__(self, robot: Robot, config: PlannerConfig | None = None, *, codec: Codec | None = None) -> None:
        config = config or PlannerConfig(case=robot.case)
        super().__init__("PLANNER", period_ns=config.tick_ns, codec=codec)
        self.robot = robot
        self.config = config
        self.cmd = {j: E2ESender(self.codec, f"JC_CMD_{j}") for j in JOINTS}
        self.rw_cmd = E2ESender(self.codec, "RW_CMD")
        self.grip_cmd = {k: E2ESender(self.codec, f"GRIPPER_CMD_{k.upper()}") for k in ARMS}
        self.telemetry: dict[str, Sample] = {}
        self.gnc_att: Sample | None = None
        self.gnc_rate: Sample | None = None
        self._cam_halves: dict[str, dict[str, tuple[int, Array, int]]] = {}
        self.camera: dict[str, CameraSample] = {}
        self.estimators = {k: HandleEstimator(config.estimator) for k in ARMS}
        self.theta_d: Array | None = None
        self.rate_d = np.zeros(12)
        self.xdot_d: dict[str, Array] = {}
        # the FK of the last telemetry samples, to pair camera measurements with: 8 s of them at the cycle rate
        self._fk_history: deque[tuple[int, RobotFK]] = deque(maxlen=max(16, int(8e9 // config.cycle_ns)))
        self.r_g: Array | None = None
        #: (cycle start, inputs key, FK, solver factorisation) prepared before the planning release (`_prepare`)
        self._prepared: tuple[int, tuple, RobotFK, Factor] | None = None
        #: per arm: (inputs key, the FK the measurement was paired with, p_h, A_h, the updated estimator copy)
        self._estimates: dict[str, tuple[tuple, RobotFK, Array, Array, HandleEstimator]] = {}
        self.captured: dict[str, int] = {}
        self.close_sent: set[str] = set()
        self.stats = PlannerStats()
        self.cycle = 0
        self.mission_arms = ("a", "b") if config.case == "dual" else ("a",)
        self.log: list[dict] = []

    # ---- inputs -----------------------------------------------------------------------------------------------

    def _absorb(self, rx: Sequence[can.Message], t_ns: int) -> None:
        for res, t_rx in self.decode_all(rx):
            name, v = res.name, res.values
            if name.startswith("JC_TLM_"):
                self.telemetry[name[7:]] = Sample((v["Angle"], v["Rate"], int(v["State"])), t_rx)
            elif name == "GNC_ATT" and v["Valid"]:
                self.gnc_att = Sample(np.array([v["Yaw"], v["Pitch"], v["Roll"]]), t_rx)
            elif name == "GNC_RATE" and v["Valid"]:
                self.gnc_rate = Sample(np.array([v["RateX"], v["RateY"], v["RateZ"]]), t_rx)
            elif name.startswith("CAM_") and name.endswith(("_POS", "_ATT")):
                # the two halves of one measurement share a Seq; they may arrive in either order (jitter)
                k, half = name[4].lower(), name[-3:]
                if half == "POS" and not v["Valid"]:
                    continue
                taken = t_rx - int(round(v["Age"] * 1e9))
                if half == "POS":
                    value: Array = np.array([v["RelPosX"], v["RelPosY"], v["RelPosZ"]])
                else:
                    value = matrix_from_euler_zyx(np.array([v["RelYaw"], v["RelPitch"], v["RelRoll"]]))
                halves = self._cam_halves.setdefault(k, {})
                halves[half] = (int(v["Seq"]), value, taken)
                pos, att = halves.get("POS"), halves.get("ATT")
                if pos is not None and att is not None and pos[0] == att[0]:
                    self.camera[k] = CameraSample(pos[1], att[1], min(pos[2], att[2]), pos[0])
                    halves.clear()

    def _fresh(self, name: str, sample_t_ns: int | None, t_ns: int) -> bool:
        """Count a missing or stale input; True when it is usable at all."""
        if sample_t_ns is None:
            self.stats.missing[name] += 1
            return False
        age = t_ns - sample_t_ns
        self.stats.age(name, age)
        if age > self.config.stale_after_cycles * self.config.cycle_ns:
            self.stats.stale[name] += 1
        return True

    # ---- the cycle --------------------------------------------------------------------------------------------

    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """SYNC at the cycle start; plan and command compute_ns later."""
        phase = t_ns % self.config.cycle_ns
        if not rx and phase != 0 and phase != self.config.compute_ns and t_ns < self._next_heartbeat_ns:
            return []  # an idle tick (most of them): nothing arrived, nothing due
        if rx:
            self._absorb(rx, t_ns)
            if phase < self.config.compute_ns:
                self._prepare(t_ns)
                self._prepare_estimates()
        out: list[can.Message] = []
        ts = t_ns / 1e9
        if phase == 0:
            self.cycle = t_ns // self.config.cycle_ns
            self.stats.cycles += 1
            out.append(self.codec.encode("SYNC", {"CycleCounter": self.cycle % (1 << 24), "PlannerTime": ts},
                                         timestamp=ts))
        if phase == self.config.compute_ns:
            out.extend(self._plan(t_ns))
        return out + self.heartbeat(t_ns)

    def _state(self, t_ns: int) -> tuple[Array, Array, Array, Array, int] | None:
        """Θ, Θ̇ (telemetry), A_0 (GNC_ATT), ω_0 in Σ_I (GNC_RATE) and the telemetry's time, or None if missing."""
        theta, rate = np.zeros(12), np.zeros(12)
        t_tel = t_ns
        ok = True
        for i, j in enumerate(JOINTS):
            s = self.telemetry.get(j)
            if not self._fresh(f"JC_TLM_{j}", None if s is None else s.t_ns, t_ns):
                ok = False
                continue
            theta[i], rate[i], _state = s.value  # type: ignore[misc]
            t_tel = min(t_tel, s.t_ns)
        att_ok = self._fresh("GNC_ATT", None if self.gnc_att is None else self.gnc_att.t_ns, t_ns)
        self._fresh("GNC_RATE", None if self.gnc_rate is None else self.gnc_rate.t_ns, t_ns)  # counted; optional
        if not (ok and att_ok):
            return None
        A0, w0 = self._base_attitude()
        return theta, rate, A0, w0, t_tel

    def _base_attitude(self) -> tuple[Array, Array]:
        """A_0 from GNC_ATT and ω_0 in Σ_I from GNC_RATE (zero while no rate has arrived); GNC_ATT must be there."""
        assert self.gnc_att is not None
        A0 = matrix_from_euler_zyx(self.gnc_att.value)
        return A0, (A0 @ self.gnc_rate.value if self.gnc_rate is not None else np.zeros(3))

    def _inputs_key(self) -> tuple:
        """What the FK and the solver's factorisation depend on: the telemetry and GNC samples (their times and
        values) and the plans made so far (the decomposed method uses the last commanded rates)."""
        tel = tuple(None if s is None else (s.t_ns, s.value) for s in map(self.telemetry.get, JOINTS))
        att, rate = self.gnc_att, self.gnc_rate
        return (tel, None if att is None else (att.t_ns, tuple(att.value)),
                None if rate is None else (rate.t_ns, tuple(rate.value)), self.stats.planned)

    def _fk(self, theta: Array, A0: Array) -> RobotFK:
        """FK with the base from the fixed system CM (Eq. 38); Σ_I is the base frame at t = 0, so r_g is fixed at
        the first plan."""
        fk0 = robot_fk(self.robot, np.zeros(3), A0, theta)
        if self.r_g is None:
            self.r_g = fk0.r_g.copy()
        return translated(fk0, self.r_g - fk0.r_g)  # the same FK with r_0 = r_g − (r_g at r_0 = 0)

    def _prepare(self, t_ns: int) -> None:
        """Once this cycle's telemetry and GNC attitude are all in (before the planning release), do the part of
        the plan that depends on them alone: FK and the solver's factorisation. The plan reuses it when its inputs
        are still the same, so the results do not change; the release is left with the camera-dependent part."""
        start = t_ns - t_ns % self.config.cycle_ns
        if self.r_g is None or (self._prepared is not None and self._prepared[0] == start):
            return
        samples = [self.telemetry.get(j) for j in JOINTS]
        att = self.gnc_att
        if att is None or att.t_ns < start or any(s is None or s.t_ns < start for s in samples):
            return
        theta = np.array([s.value[0] for s in samples])  # type: ignore[union-attr]
        A0, w0 = self._base_attitude()
        fk = self._fk(theta, A0)
        self._prepared = (start, self._inputs_key(), fk, self._factor(fk, w0))

    @staticmethod
    def _remember(history: deque[tuple[int, RobotFK]], t_tel: int, fk: RobotFK) -> None:
        """Add ``fk`` of the telemetry at ``t_tel`` unless it is the newest entry already (the oldest drops out)."""
        if not history or history[-1][0] != t_tel:
            history.append((t_tel, fk))

    def _history_with(self, t_tel: int, fk: RobotFK) -> deque[tuple[int, RobotFK]]:
        """The FK history as it is once the plan has remembered ``fk`` of the telemetry at ``t_tel``."""
        history = deque(self._fk_history, maxlen=self._fk_history.maxlen)
        self._remember(history, t_tel, fk)
        return history

    @staticmethod
    def _fk_at(history: Sequence[tuple[int, RobotFK]], t_ns: int, default: RobotFK) -> RobotFK:
        """The robot's FK at the telemetry sample nearest ``t_ns`` (a camera's sampling time), from ``history``."""
        best = min(history, key=lambda item: abs(item[0] - t_ns), default=None)
        return default if best is None else best[1]

    @staticmethod
    def _handle_pose(afk_m: ArmFK, cam: CameraSample) -> tuple[Array, Array]:
        """The handle's pose in Σ_I from the EE pose (at the camera's sampling time) and the camera's r_eh, A_eh."""
        return afk_m.p_e + afk_m.A_e @ cam.r_eh, afk_m.A_e @ cam.A_eh

    def _estimate_key(self, k: str, cam: CameraSample) -> tuple:
        est = self.estimators[k]
        return cam.seq, cam.taken_ns, est.t, est.updates

    def _prepare_estimates(self) -> None:
        """Once an arm's camera measurement is in and this cycle's FK is prepared (both before the release), pair
        the measurement with its FK and update a copy of that arm's handle estimator (Step 4). The plan adopts the
        copy when the measurement, the pairing and the estimator are still those, so the results do not change."""
        prepared = self._prepared
        if prepared is None:
            return
        due = []
        for k in self.mission_arms:
            cam = self.camera.get(k)
            if cam is None or k in self.captured:
                continue
            est = self.estimators[k]
            if est.t is not None and cam.taken_ns / 1e9 <= est.t:
                continue  # a measurement the filter has already had: the plan's update is a no-op
            key = self._estimate_key(k, cam)
            if k not in self._estimates or self._estimates[k][0] != key:
                due.append((k, cam, est, key))
        if not due or prepared[1] != self._inputs_key():
            return  # nothing new to filter, or the FK prepared is no longer the plan's
        fk = prepared[2]
        history = self._history_with(min(s.t_ns for s in self.telemetry.values()), fk)
        for k, cam, est, key in due:
            paired = self._fk_at(history, cam.taken_ns, fk)
            p_h, A_h = self._handle_pose(paired.arms[k], cam)
            ahead = est.copy()
            ahead.update(cam.taken_ns / 1e9, p_h, A_h)
            self._estimates[k] = (key, paired, p_h, A_h, ahead)

    def _plan(self, t_ns: int) -> list[can.Message]:
        cfg = self.config
        st = self._state(t_ns)
        if st is None:
            return []  # nothing safe to command: the JCs keep their last setpoint, then their watchdogs act
        theta, rate, A0, w0, t_tel = st
        if self.theta_d is None:
            self.theta_d = theta.copy()
        prepared = self._prepared
        factor: Factor | None = None
        if prepared is not None and prepared[1] == self._inputs_key():
            _, _, fk, factor = prepared  # computed from these very inputs by `_prepare`
            self.stats.prepared_used += 1
        else:
            fk = self._fk(theta, A0)
        self._remember(self._fk_history, t_tel, fk)
        out: list[can.Message] = []
        xdot: dict[str, Array] = {}
        entry: dict = {"t": t_ns / 1e9}
        in_box: list[str] = []
        for k in ARMS:
            xdot[k] = np.zeros(6)
            if k not in self.mission_arms or k in self.captured:
                continue
            cam = self.camera.get(k)
            if not self._fresh(f"CAM_{k.upper()}", None if cam is None else cam.taken_ns, t_ns):
                continue
            afk = fk.arms[k]
            # the handle in Σ_I from the EE pose at the camera's own sampling time (it can be cycles older than
            # the newest telemetry when the camera's latency exceeds the planner's compute time)
            paired = self._fk_at(self._fk_history, cam.taken_ns, fk)
            afk_m = paired.arms[k]
            ready = self._estimates.pop(k, None)
            if ready is not None and ready[0] == self._estimate_key(k, cam) and ready[1] is paired:
                _, _, p_h, A_h, est = ready  # `_prepare_estimates` made this very update from these inputs
                self.estimators[k] = est
                self.stats.estimates_prepared_used += 1
            else:
                p_h, A_h = self._handle_pose(afk_m, cam)
                est = self.estimators[k]
                est.update(cam.taken_ns / 1e9, p_h, A_h)
            dO_meas = orientation_error(afk_m.A_e, A_h)
            e_p, e_o = float(np.linalg.norm(cam.r_eh)), float(np.linalg.norm(dO_meas))
            self.stats.last_errors[k] = (e_p, e_o)
            entry[f"e_p_{k}"], entry[f"e_o_{k}"] = e_p, e_o
            # Step 3: inside the capture box? ("each": close at once; "together": when every open arm is inside)
            if in_capture_box(cam.r_eh, dO_meas, self.robot.limits.capture_position, self.robot.limits.capture_angle):
                in_box.append(k)
                if cfg.capture_policy == "each":
                    out.append(self._close(k, t_ns))
                    continue
            # Step 4: the handle's motion from the estimator
            if est.updates > 1:
                _, v_h, _, w_h = est.predict(cam.taken_ns / 1e9)
            else:
                v_h, w_h = np.zeros(3), np.zeros(3)
            rel = afk_m.A_e @ cam.r_eh
            dO = dO_meas
            if cfg.compensate_latency and est.updates > 1:
                # Beyond the paper: plan for the middle of the interval the command acts over. The handle is
                # predicted there by the estimator; the EE from its newest telemetry pose moved on by the EE
                # velocity commanded last cycle (what the JCs are executing meanwhile).
                t_act = t_ns + cfg.cycle_ns // 2
                p_h, v_h, A_h, w_h = est.predict(t_act / 1e9)
                last = self._executed_ee_velocity(fk)[k]
                dt_e = (t_act - t_tel) / 1e9
                rel = p_h - (afk.p_e + last[:3] * dt_e)
                dO = orientation_error(matrix_from_rotvec(last[3:] * dt_e) @ afk.A_e, A_h)
            entry[f"rel_{k}"], entry[f"dO_{k}"] = rel.tolist(), dO.tolist()
            # Step 6: Eq. (57) with Eq. (87)'s limits
            xdot[k] = plan_ee_velocity(rel, dO, v_h, w_h, cfg.gains, self.robot.limits.v_max,
                                       self.robot.limits.omega_max)
        self.xdot_d = {k: v.copy() for k, v in xdot.items()}
        waiting = [k for k in self.mission_arms if k not in self.captured]
        if cfg.capture_policy == "together" and waiting and all(k in in_box for k in waiting):
            out.extend(self._close(k, t_ns) for k in waiting)
            for k in waiting:
                xdot[k] = np.zeros(6)
        entry["in_box"] = in_box
        # Step 7: joint rates, within the joint-rate limit (orientation yields first, then everything)
        solve = SolveStats()
        d = self._limited_rates(factor if factor is not None else self._factor(fk, w0), fk, xdot, solve)
        if cfg.case == "dual":
            for k, sl in (("a", slice(0, 6)), ("b", slice(6, 12))):
                if k in self.captured:
                    d[sl] = 0.0  # a closed gripper holds: this arm's joints stop
        for k, (s_arm, s_wrist) in solve.sigma_min.items():
            self.stats.sigma_min[k] = min(self.stats.sigma_min.get(k, np.inf), s_arm, s_wrist)
        # Step 8: the desired state at the next sample time, planned recursively
        self.rate_d = d
        self.theta_d = self.theta_d + d * (cfg.cycle_ns / 1e9)
        ts = t_ns / 1e9
        for i, j in enumerate(JOINTS):
            arm = "a" if i < 6 else "b"
            mode = HOLD if (arm in self.captured and cfg.case == "dual") else TRACK
            rate_i = float(d[i])
            if cfg.recover_safe_hold and self.telemetry[j].value[2] == SAFE_HOLD:  # type: ignore[index]
                # the JC stopped on a fault (a watchdog after lost commands, E2E failures): ask it to reset,
                # and plan this joint on from where it actually stands, so the next TRACK is no jump
                mode = RESET
                rate_i = 0.0
                self.theta_d[i] = theta[i]
                self.rate_d[i] = 0.0
                self.stats.resets[j] += 1
            out.append(self.cmd[j].encode({"Mode": mode, "AngleSetpoint": float(self.theta_d[i]),
                                           "RateSetpoint": rate_i}, timestamp=ts))
        if cfg.case == "balance":
            fk_next = robot_fk(self.robot, fk.r0, A0, self.theta_d)
            lo, hi = self.codec.spec("RW_CMD").range_of("SpeedSetpointX")
            Omega = np.clip(wheel_speeds(self.robot, fk_next, d), lo, hi)  # beyond the wheels' range: saturate
            out.append(self.rw_cmd.encode({"SpeedSetpointX": Omega[0], "SpeedSetpointY": Omega[1],
                                           "SpeedSetpointZ": Omega[2]}, timestamp=ts))
            entry["rw_speed_cmd"] = Omega.tolist()
        self.stats.planned += 1
        entry["rate_d"] = d.tolist()
        self.log.append(entry)
        return out

    def _executed_ee_velocity(self, fk: RobotFK) -> dict[str, Array]:
        """The EE twists the joint rates commanded last cycle produce: Eq. (34) (base free) or Eq. (74) (base still).

        This, not the planned twist, is what moves the EE while a measurement is in flight: the joint-rate limit
        may have cut the planned twist down.
        """
        if self.config.case == "dual":
            x = generalized_jacobian(self.robot, fk, momentum(self.robot, fk)) @ self.rate_d
            return {"a": x[:6], "b": x[6:]}
        return {k: jacobian_manipulator(fk.arms[k]) @ self.rate_d[sl] for k, sl in (("a", slice(0, 6)),
                                                                                   ("b", slice(6, 12)))}

    def _close(self, k: str, t_ns: int) -> can.Message:
        """Record arm k's capture and command its gripper CLOSE."""
        self.captured[k] = t_ns
        self.stats.capture_ns[k] = t_ns
        return self.grip_cmd[k].encode({"Command": CLOSE, "ForceLimit": 50.0}, timestamp=t_ns / 1e9)

    def _factor(self, fk: RobotFK, w0: Array) -> Factor:
        """The configuration-only part of the joint-rate solve by the configured method (Eqs. 35, 62–69 or 74)."""
        cfg = self.config
        if cfg.case == "dual":
            if cfg.method == "gjm":
                return gjm_factor(self.robot, fk, cfg.damping)
            return decomposed_factor(self.robot, fk, w0, self.rate_d, cfg.damping)
        return mission_arm_factor(fk, cfg.damping)

    def _solve(self, factor: Factor, fk: RobotFK, xdot: dict[str, Array], solve: SolveStats | None) -> Array:
        """Joint rates for the EE velocities by the configured method (Eqs. 35, 62–69 or 74/77/78)."""
        if isinstance(factor, DecomposedFactor):
            return factor.solve(xdot, solve)
        if isinstance(factor, DampedFactor):
            return factor.solve(np.concatenate([xdot["a"], xdot["b"]]))
        da = factor.solve(xdot["a"])
        return np.concatenate([da, balance_arm_rates(self.robot, fk, da, self.config.balance_law)])

    def _limited_rates(self, factor: Factor, fk: RobotFK, xdot: dict[str, Array], solve: SolveStats) -> Array:
        """Solve, then keep every joint rate within Eq. (87)'s θ̇_max.

        The rates are affine in the commanded EE velocities, so they split into a translation part d_v and an
        orientation part d_ω. An arm over the limit first gives up orientation (the largest α ≤ 1 with
        d_v + α d_ω within the limit: the handle drifts away while the wrist turns otherwise), and only if
        d_v alone is over the limit are all its rates scaled down together.
        """
        lim = self.config.joint_rate_limit
        both = {k: np.stack([x, np.concatenate([x[:3], np.zeros(3)])], axis=1) for k, x in xdot.items()}
        D = self._solve(factor, fk, both, solve)  # one factorisation, two right-hand sides: [ẋ, ẋ with ω = 0]
        d, d_v = D[:, 0], D[:, 1]
        arms = (("a", slice(0, 6)), ("b", slice(6, 12)))
        if all(np.abs(d[sl]).max() <= lim for _, sl in arms):
            return d
        d_w = d - d_v
        out = d.copy()
        for k, sl in arms:
            if np.abs(d[sl]).max() <= lim:
                continue
            self.stats.rate_limited[k] += 1
            alpha = 1.0
            for dv, dw in zip(d_v[sl], d_w[sl], strict=True):
                if abs(dw) > 1e-15:
                    bound = (np.sign(dw) * lim - dv) / dw  # dv + α dw reaches ±lim in dw's direction
                    alpha = min(alpha, max(bound, 0.0))
            out[sl] = d_v[sl] + alpha * d_w[sl]
            peak = float(np.abs(out[sl]).max())
            if peak > lim:
                out[sl] *= lim / peak
        return out

    @property
    def done(self) -> bool:
        """True when every mission arm has captured its handle."""
        captured = self.captured
        return len(captured) >= len(self.mission_arms) and all(k in captured for k in self.mission_arms)
