"""The coordinated planner as a CAN node: the paper's 4 Hz cycle (Sect. 3.1.2 steps 1–9, Sect. 3.2).

Cycle k starts at t_k = k·T with SYNC. The JCs answer with telemetry, the cameras and the GNC sample on SYNC and
report after their latencies. At t_k + compute_ns the planner plans with what it has (each input's age known,
stale inputs counted), and sends the 12 joint commands (the desired state at the next sample time), the
reaction-wheel command (case balance) and, when an arm is in the capture box, that arm's gripper CLOSE.
The plan itself (Steps 3–8) is `core.plan_cycle`; this node decodes, judges freshness, prepares the plan's
configuration-only work ahead of the release, and encodes. At each release it first asks its `Supervisor` whether
a node became lost, frozen, babbling or out of limits, and reacts as `reaction.respond` says: ESTOP and no more
commands, or one arm held while the other captures (docs/faults.md).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import can
import numpy as np
from numpy.typing import NDArray

from dualarm_hil.bus import Codec, E2ESender
from dualarm_hil.component import Job, jobs_due
from dualarm_hil.nodes.common import NodeBase
from dualarm_hil.planner.config import PlannerConfig
from dualarm_hil.planner.core import (
    CameraSample,
    HandleUpdate,
    Plan,
    PlanInputs,
    PlanState,
    Prepared,
    fixed_cm_fk,
    fk_at,
    history_length,
    plan_cycle,
    remembered,
    update_handle,
)
from dualarm_hil.planner.inverse import SolveStats
from dualarm_hil.planner.joint_rates import Factor, limited_rates, rate_factor, solve_rates
from dualarm_hil.planner.reaction import ESTOP_REASON, Response, fault_report, respond
from dualarm_hil.planner.supervision import Detection, Supervisor
from dualarm_hil.planner.target_estimator import HandleEstimator
from dualarm_hil.robot.kinematics import RobotFK
from dualarm_hil.robot.params import ARMS, Robot
from dualarm_hil.robot.rotations import matrix_from_euler_zyx

Array = NDArray[np.float64]
JOINTS = tuple(f"{arm.upper()}{i}" for arm in ARMS for i in range(1, 7))
SAFE_HOLD = 3  # JC_TLM State
CLOSE = 2


@dataclass
class Sample:
    """A value as last received and when (integer ns, in the receiver's time base)."""

    value: object
    t_ns: int


@dataclass
class PlannerStats:
    """What the planner saw: cycles, stale inputs by name, solve conditioning, captures."""

    cycles: int = 0
    planned: int = 0
    #: plans that used the FK and factor `_prepare` made before the release (same inputs)
    prepared_used: int = 0
    #: handle-estimator updates the plan adopted from `_prepare_estimates` (made when the camera frames came in)
    estimates_prepared_used: int = 0
    stale: Counter = field(default_factory=Counter)
    missing: Counter = field(default_factory=Counter)
    max_age_ms: dict[str, float] = field(default_factory=dict)
    sigma_min: dict[str, float] = field(default_factory=dict)
    capture_ns: dict[str, int] = field(default_factory=dict)
    #: per arm, the time of the first plan that found it inside its capture box (Step 3)
    in_box_ns: dict[str, int] = field(default_factory=dict)
    rate_limited: Counter = field(default_factory=Counter)
    resets: Counter = field(default_factory=Counter)
    last_errors: dict[str, tuple[float, float]] = field(default_factory=dict)

    def age(self, name: str, age_ns: int) -> None:
        self.max_age_ms[name] = max(self.max_age_ms.get(name, 0.0), age_ns / 1e6)


@dataclass(frozen=True)
class InputsKey:
    """What the prepared work depends on: the telemetry and GNC samples (their times and values) and the plans made
    so far (the decomposed method uses the rates commanded last; r_g is fixed at the first plan)."""

    telemetry: tuple
    attitude: tuple | None
    rate: tuple | None
    planned: int


class PreparedCycle(NamedTuple):
    """The work `_prepare` made for the cycle starting at ``start_ns``, from the inputs ``key``."""

    start_ns: int
    key: InputsKey
    work: Prepared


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
        #: what the plan carries from cycle to cycle: Θ_d, Θ̇_d, r_g, the FK history, the estimators, the captures
        self.plan_state = PlanState.initial(config.estimator)
        #: the EE velocities of the last plan (Eq. 57)
        self.xdot_d: dict[str, Array] = {}
        #: the FK and factor prepared before the planning release (`_prepare`)
        self._prepared: PreparedCycle | None = None
        #: per arm: Step 4's update made when its camera frames came in (`_prepare_estimates`)
        self._estimates: dict[str, HandleUpdate] = {}
        self.stats = PlannerStats()
        self.cycle = 0
        self.mission_arms = config.mission_arms
        self.log: list[dict] = []
        #: the watch on every other node, and what was done about each fault it found
        self.supervisor = Supervisor(self.codec.db, config.cycle_ns, config.supervision)
        self.estop_cmd = E2ESender(self.codec, "ESTOP")
        self.responses: list[tuple[Detection, Response, str | None]] = []
        #: arms held after a fault on them (degraded run); the release that stopped the run, and why
        self.held_arms: frozenset[str] = frozenset()
        self.stopped_ns: int | None = None
        self.stop_cause: Detection | None = None
        #: the jobs of each cycle (`jobs`): SYNC at its start, the plan compute_ns later, and the heartbeat
        self._jobs = (Job("sync", config.cycle_ns, 0, urgent=True),
                      Job("plan", config.cycle_ns, config.compute_ns, urgent=True),
                      Job("heartbeat", self.heartbeat_period_ns, 0))

    def jobs(self) -> tuple[Job, ...]:
        """The planner's periodic jobs: ``sync`` at each cycle start t_k and ``plan`` at t_k + compute_ns, both
        deadline-critical (``urgent``), and ``heartbeat`` once per heartbeat period (it rides on a SYNC when the
        cycle divides the heartbeat period). Every other tick only takes in what arrived."""
        return self._jobs

    def jobs_at(self, t_ns: int) -> tuple[str, ...]:
        """The names of the jobs due at ``t_ns``, in the order of `jobs` (both ``sync`` and ``plan`` when
        compute_ns is 0; none on an idle tick): what the real-time roles ask instead of testing phases."""
        return tuple(job.name for job in jobs_due(self._jobs, t_ns))

    @property
    def estimators(self) -> dict[str, HandleEstimator]:
        """Step 4's handle estimator per arm (the plan state's)."""
        return self.plan_state.estimators

    @property
    def captured(self) -> dict[str, int]:
        """arm -> the plan time its gripper was commanded closed."""
        return self.plan_state.captured

    # ---- inputs -----------------------------------------------------------------------------------------------

    def _absorb(self, rx: Sequence[can.Message], t_ns: int) -> None:
        supervisor = self.supervisor
        for msg in rx:
            supervisor.frame(msg.arbitration_id)
        for res, t_rx in self.decode_all(rx):
            name, v = res.name, res.values
            supervisor.decoded(name, v, t_rx)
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
        """SYNC at the cycle start; plan and command compute_ns later (the jobs of `jobs`)."""
        due = self.jobs_at(t_ns)
        if not rx and not due and t_ns < self._next_heartbeat_ns:
            return []  # an idle tick (most of them): nothing arrived, nothing due
        if rx:
            self._absorb(rx, t_ns)
            if t_ns % self.config.cycle_ns < self.config.compute_ns:  # before this cycle's plan
                self._prepare(t_ns)
                self._prepare_estimates()
        out: list[can.Message] = []
        ts = t_ns / 1e9
        if "sync" in due:
            self.cycle = t_ns // self.config.cycle_ns
            self.stats.cycles += 1
            out.append(self.codec.encode("SYNC", {"CycleCounter": self.cycle % (1 << 24), "PlannerTime": ts},
                                         timestamp=ts))
            if self.stop_cause is not None:
                out.append(self._estop(ts))  # repeated every cycle while stopped: a lost one is made good
        if "plan" in due:
            out.extend(self._release(t_ns))
        return out + self.heartbeat(t_ns)

    # ---- supervision and the safe reaction --------------------------------------------------------------------

    def _release(self, t_ns: int) -> list[can.Message]:
        """The planning release: supervision first, then the plan (or, once stopped, nothing but the ESTOP);
        a FAULT_REPORT for each new detection goes last, after the frames the schedule has."""
        reports = []
        if self.stop_cause is None:
            reports = [self._react(detection, t_ns) for detection in self.supervisor.check(t_ns)]
        if self.stop_cause is not None:
            return ([self._estop(t_ns / 1e9)] if self.stopped_ns == t_ns else []) + reports
        return self._plan(t_ns) + reports

    def _react(self, detection: Detection, t_ns: int) -> can.Message:
        """Act on one detection (`reaction.respond`): stop, hold the faulty arm, or go on; its FAULT_REPORT."""
        response, arm = respond(detection, self.config.case, self.config.fault_reaction, self.held_arms)
        self.responses.append((detection, response, arm))
        if response == "hold_arm" and arm is not None:
            self.held_arms = self.held_arms | {arm}
        elif response == "stop" and self.stop_cause is None:
            self.stopped_ns, self.stop_cause = t_ns, detection
        return self.codec.encode("FAULT_REPORT", fault_report(detection, response, len(self.responses), self.codec),
                                 timestamp=t_ns / 1e9)

    def _estop(self, ts: float) -> can.Message:
        """ESTOP (Active) with the reason of the fault that stopped the run."""
        assert self.stop_cause is not None
        return self.estop_cmd.encode({"Reason": ESTOP_REASON[self.stop_cause.kind], "Active": "STOP"},
                                     timestamp=ts)

    def _inputs(self, t_ns: int) -> PlanInputs | None:
        """The plan's inputs from the latest samples, each one's freshness counted; None when a JC's telemetry or
        GNC_ATT never arrived (nothing safe to plan from). A camera counts only for an arm still to capture."""
        theta, safe_hold = np.zeros(12), np.zeros(12, bool)
        t_tel = t_ns
        ok = True
        faulty, held = self.supervisor.faulty, self.held_arms
        for i, j in enumerate(JOINTS):
            s = self.telemetry.get(j)
            if not self._fresh(f"JC_TLM_{j}", None if s is None else s.t_ns, t_ns):
                ok = False
                continue
            theta[i], _rate, jc_state = s.value  # type: ignore[misc]
            safe_hold[i] = jc_state == SAFE_HOLD
            # a lost JC's last sample (a held arm's) must not age the FK's time; a fault only reported changes
            # nothing, so that `report` plans as an unsupervised run does
            if f"JC_{j}" not in faulty or j[0].lower() not in held:
                t_tel = min(t_tel, s.t_ns)
        att_ok = self._fresh("GNC_ATT", None if self.gnc_att is None else self.gnc_att.t_ns, t_ns)
        self._fresh("GNC_RATE", None if self.gnc_rate is None else self.gnc_rate.t_ns, t_ns)  # counted; optional
        if not (ok and att_ok):
            return None
        A0, w0 = self._base_attitude()
        cameras = {}
        for k in self.mission_arms:
            cam = self.camera.get(k)
            if k in self.captured or k in self.held_arms:
                continue
            if self._fresh(f"CAM_{k.upper()}", None if cam is None else cam.taken_ns, t_ns):
                cameras[k] = cam
        return PlanInputs(t_ns, theta, safe_hold, t_tel, A0, w0, cameras, self.held_arms)

    def _base_attitude(self) -> tuple[Array, Array]:
        """A_0 from GNC_ATT and ω_0 in Σ_I from GNC_RATE (zero while no rate has arrived); GNC_ATT must be there."""
        assert self.gnc_att is not None
        A0 = matrix_from_euler_zyx(self.gnc_att.value)
        return A0, (A0 @ self.gnc_rate.value if self.gnc_rate is not None else np.zeros(3))

    def _inputs_key(self) -> InputsKey:
        """The key of the inputs the prepared work is made from (see `InputsKey`)."""
        tel = tuple(None if s is None else (s.t_ns, s.value) for s in map(self.telemetry.get, JOINTS))
        att, rate = self.gnc_att, self.gnc_rate
        return InputsKey(tel, None if att is None else (att.t_ns, tuple(att.value)),
                         None if rate is None else (rate.t_ns, tuple(rate.value)), self.stats.planned)

    def _work(self, theta: Array, A0: Array, w0: Array) -> Prepared:
        """The configuration-only part of a plan: FK about the fixed CM (Eq. 38) and the solver's factor."""
        fk, r_g = fixed_cm_fk(self.robot, theta, A0, self.plan_state.r_g)
        return Prepared(fk, self._factor(fk, w0), r_g)

    def _prepare(self, t_ns: int) -> None:
        """Once this cycle's telemetry and GNC attitude are all in (before the planning release), do the part of
        the plan that depends on them alone: FK and the solver's factor. The plan reuses it when its inputs
        are still the same, so the results do not change; the release is left with the camera-dependent part."""
        start = t_ns - t_ns % self.config.cycle_ns
        if self.plan_state.r_g is None or (self._prepared is not None and self._prepared.start_ns == start):
            return
        samples = [self.telemetry.get(j) for j in JOINTS]
        att = self.gnc_att
        if att is None or att.t_ns < start or any(s is None or s.t_ns < start for s in samples):
            return
        theta = np.array([s.value[0] for s in samples])  # type: ignore[union-attr]
        A0, w0 = self._base_attitude()
        self._prepared = PreparedCycle(start, self._inputs_key(), self._work(theta, A0, w0))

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
            ready = self._estimates.get(k)
            if ready is None or not ready.matches(cam, est):
                due.append((k, cam, est))
        if not due or prepared.key != self._inputs_key():
            return  # nothing new to filter, or the FK prepared is no longer the plan's
        fk = prepared.work.fk
        t_tel = min(s.t_ns for s in self.telemetry.values())
        history = remembered(self.plan_state.fk_history, t_tel, fk, history_length(self.config.cycle_ns))
        for k, cam, est in due:
            self._estimates[k] = update_handle(k, cam, est, fk_at(history, cam.taken_ns, fk))

    def _plan(self, t_ns: int) -> list[can.Message]:
        """The release: `plan_cycle` on the latest inputs, encoded; nothing when a JC's telemetry or the attitude
        is missing (the JCs keep their last setpoint, then their watchdogs act)."""
        inputs = self._inputs(t_ns)
        if inputs is None:
            return []
        prepared = self._prepared
        if prepared is not None and prepared.key == self._inputs_key():
            work = prepared.work  # made from these very inputs by `_prepare`
            self.stats.prepared_used += 1
        else:
            work = self._work(inputs.theta, inputs.A0, inputs.w0)
        updates, self._estimates = self._estimates, {}
        plan = plan_cycle(inputs, self.plan_state, self.config, self.robot, prepared=work, updates=updates,
                          solve=self._solve)
        self.plan_state = plan.state
        self.xdot_d = plan.ee_velocities
        self._count(plan, t_ns)
        return self._encode(plan, t_ns)

    def _count(self, plan: Plan, t_ns: int) -> None:
        """Add the plan to the run statistics."""
        st = self.stats
        for k, arm in plan.arms.items():
            st.last_errors[k] = (arm.e_p, arm.e_o)
            if arm.in_box:
                st.in_box_ns.setdefault(k, t_ns)
        for k, (s_arm, s_wrist) in plan.sigma_min.items():
            st.sigma_min[k] = min(st.sigma_min.get(k, np.inf), s_arm, s_wrist)
        for k in plan.rate_limited:
            st.rate_limited[k] += 1
        for i in plan.resets:
            st.resets[JOINTS[i]] += 1
        for k in plan.close:
            st.capture_ns[k] = t_ns
        st.estimates_prepared_used += plan.updates_adopted
        st.planned += 1

    def _encode(self, plan: Plan, t_ns: int) -> list[can.Message]:
        """The plan's frames: gripper CLOSEs, the 12 joint commands, the wheel command (case balance); and its
        log entry."""
        ts = t_ns / 1e9
        out = [self.grip_cmd[k].encode({"Command": CLOSE, "ForceLimit": 50.0}, timestamp=ts) for k in plan.close]
        for i, j in enumerate(JOINTS):
            out.append(self.cmd[j].encode({"Mode": plan.modes[i], "AngleSetpoint": float(plan.angles[i]),
                                           "RateSetpoint": float(plan.rates[i])}, timestamp=ts))
        entry: dict = {"t": ts}
        for k, arm in plan.arms.items():
            entry[f"e_p_{k}"], entry[f"e_o_{k}"] = arm.e_p, arm.e_o
            if arm.rel is not None and arm.dO is not None:
                entry[f"rel_{k}"], entry[f"dO_{k}"] = arm.rel.tolist(), arm.dO.tolist()
        entry["in_box"] = [k for k, arm in plan.arms.items() if arm.in_box]
        if plan.wheel_speeds is not None:
            lo, hi = self.codec.spec("RW_CMD").range_of("SpeedSetpointX")
            Omega = np.clip(plan.wheel_speeds, lo, hi)  # beyond the wheels' range: saturate
            out.append(self.rw_cmd.encode({"SpeedSetpointX": Omega[0], "SpeedSetpointY": Omega[1],
                                           "SpeedSetpointZ": Omega[2]}, timestamp=ts))
            entry["rw_speed_cmd"] = Omega.tolist()
        entry["rate_d"] = plan.rates.tolist()
        self.log.append(entry)
        return out

    def _factor(self, fk: RobotFK, w0: Array) -> Factor:
        """`rate_factor` with this planner's robot, config and last rates (Eqs. 35, 62–69 or 74)."""
        return rate_factor(self.robot, self.config, fk, w0, self.plan_state.rate_d)

    def _solve(self, factor: Factor, fk: RobotFK, xdot: dict[str, Array], solve: SolveStats | None) -> Array:
        """`solve_rates` with this planner's robot and balance law; the plan solves through it, so that it is
        one method to time, like `_factor` (benchmarks/bench_capture.py)."""
        return solve_rates(self.robot, self.config.balance_law, factor, fk, xdot, solve)

    def _limited_rates(self, factor: Factor, fk: RobotFK, xdot: dict[str, Array], solve: SolveStats) -> Array:
        """Step 7's solve within Eq. (87)'s θ̇_max alone (`limited_rates`), each limited arm counted as a plan
        counts it (tests/test_planner_limits.py drives the limit through it with a solver made by hand)."""
        d, limited = limited_rates(factor, fk, xdot, solve, self.config.joint_rate_limit, self._solve)
        for k in limited:
            self.stats.rate_limited[k] += 1
        return d

    @property
    def done(self) -> bool:
        """True when every mission arm has captured its handle (every arm not held, in a degraded run)."""
        captured, held = self.plan_state.captured, self.held_arms  # asked after every instant: no list built
        any_open = False
        for k in self.mission_arms:
            if k not in held:
                if k not in captured:
                    return False
                any_open = True
        return any_open

    @property
    def degraded(self) -> bool:
        """True when the run captured with an arm held after a fault (a one-arm capture, or case balance with
        the wheels balancing alone)."""
        return self.done and bool(self.held_arms)
