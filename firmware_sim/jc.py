"""The joint-controller firmware: one instance per JC of Fig. 4, a Component stepped every 5 ms.

Each tick it reads the encoder through its JointWire, takes the frames the bus delivered (its own JC_CMD_*, SYNC,
ESTOP; everything else is dropped as a CAN acceptance filter would), runs the state machine and the watchdog,
follows a cubic Hermite reference with a PID and writes the motor torque; it answers SYNC with JC_TLM_* and sends
HB_JC_* every second. It owns no clock: its time is its tick count times its nominal period.
"""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import can
from cantools.database.can import Database

from dualarm_hil.bus import Codec, Decoded, Reason, Rejected
from dualarm_hil.wires import JointWire
from firmware_sim.config import JCConfig
from firmware_sim.pid import Pid
from firmware_sim.spline import HermiteSegment
from firmware_sim.states import FAULT_SIGNALS, Fault, Mode, State

DEFAULT_TORQUE_LIMIT_NM = 80.0
_NODE = re.compile(r"JC_([AB][1-6])")
_E2E_REASONS = frozenset({Reason.BAD_CRC, Reason.REPEATED_COUNTER, Reason.SKIPPED_COUNTER, Reason.WRONG_DLC,
                          Reason.UNDECODABLE})
# Fault bits as plain ints: IntFlag arithmetic costs a microsecond per operation in the 200 Hz loop.
_WATCHDOG, _E2E, _SETPOINT = int(Fault.WATCHDOG), int(Fault.E2E), int(Fault.SETPOINT)
_TORQUE_SAT, _TRACKING, _ESTOP, _ENCODER = int(Fault.TORQUE_SAT), int(Fault.TRACKING), int(Fault.ESTOP), \
    int(Fault.ENCODER)
#: Faults that stay set until a RESET command (the others are reported per tick or per telemetry frame).
LATCHED = _WATCHDOG | _ESTOP | _ENCODER
_FAULT_SIGNALS = tuple((int(bit), name) for bit, name in FAULT_SIGNALS.items())
_IDLE, _TRACK, _HOLD, _RESET = int(Mode.IDLE), int(Mode.TRACK), int(Mode.HOLD), int(Mode.RESET)
_BOOT = State.BOOT


@dataclass
class JCStats:
    """What the firmware did with its input: accepted setpoints, rejections by reason, state transitions."""

    accepted: int = 0
    rejected: Counter[str] = field(default_factory=Counter)
    ignored: Counter[str] = field(default_factory=Counter)
    filtered: int = 0
    #: frames taken that are neither a setpoint (``accepted``) nor counted above: "SYNC", "ESTOP" (a decoded
    #: stop or release), and the commands "HOLD", "IDLE", "RESET" the JC acted on; with ``accepted``, ``rejected``,
    #: ``ignored``, ``filtered`` and the codecs' rejections every received frame is counted exactly once
    taken: Counter[str] = field(default_factory=Counter)
    #: (bus time [ns], from, to, cause) for every state change.
    transitions: list[tuple[int, State, State, str]] = field(default_factory=list)
    #: control ticks whose reference the joint's angle or rate limit cut (see `JointController._cut`)
    reference_limited: int = 0


class JointController:
    """The firmware of joint controller ``node`` (``"JC_A1"`` … ``"JC_B6"``) driving ``wire``."""

    def __init__(self, node: str, wire: JointWire, config: JCConfig | None = None, *,
                 db: Database | None = None) -> None:
        match = _NODE.fullmatch(node)
        if match is None:
            raise ValueError(f"not a joint-controller node: {node!r} (expected JC_A1..JC_A6, JC_B1..JC_B6)")
        cfg = config or JCConfig()
        self.name = node
        self.node = node
        self.config = cfg
        self.period_ns = cfg.tick_ns
        self.phase_ns = cfg.phase_ns
        self.wire = wire
        self.codec = Codec(db, node=node, counter_tolerance=cfg.counter_tolerance)
        # A stop is never refused for a sequence gap: the e-stop's CRC and range are checked, its counter is not.
        self._estop_codec = Codec(self.codec.db, node=node, check_counters=False)
        joint = match.group(1)
        self.cmd_name, self.tlm_name, self.hb_name = f"JC_CMD_{joint}", f"JC_TLM_{joint}", f"HB_{node}"
        self._cmd_id = self.codec.frame_id(self.cmd_name)
        self._sync_id = self.codec.frame_id("SYNC")
        self._estop_id = self.codec.frame_id("ESTOP")
        tlm = self.codec.spec(self.tlm_name)
        self._angle_range = tlm.range_of("Angle")
        self._rate_range = tlm.range_of("Rate")
        self._torque_range = tlm.range_of("Torque")
        limit = cfg.torque_limit_nm
        if limit is None:
            limit = float(getattr(wire, "torque_limit_nm", DEFAULT_TORQUE_LIMIT_NM))
        self.torque_limit_nm = limit
        self.pid = Pid(cfg.gains, limit, cfg.period_ns * 1e-9)
        self._max_jump = cfg.rate_limit_rad_s * cfg.planner_period_ns * 1e-9 * cfg.jump_margin
        self._watchdog_ns = int(cfg.watchdog_periods * cfg.planner_period_ns)
        self._stream_every = cfg.stream_period_ns // cfg.period_ns if cfg.stream_period_ns else 0
        self._tracking_fault = cfg.tracking_fault_rad
        self._on_receipt = cfg.activation == "on_receipt"
        self._q_lo, self._q_hi = cfg.angle_limits_rad  # the reference's limits (`_cut`), looked up once
        self._vmax = cfg.rate_limit_rad_s
        #: the farthest the reference may move in one tick: the rate limit for a tick, and 1e-9 of it more for the
        #: spline's own rounding when it runs at exactly the limit
        self._max_step = cfg.rate_limit_rad_s * cfg.period_ns * 1e-9 * (1.0 + 1e-9)

        self.state = State.BOOT
        self.faults = 0  # latched Fault bits (an int)
        self._events = 0  # E2E / setpoint rejection bits since the last telemetry frame
        self.segment = HermiteSegment.hold(0, 0.0)
        self._staged: tuple[float, float] | None = None
        self._last_cmd_ns = 0
        self._e2e_run = 0
        self._setpoint_run = 0
        self.estop_active = False
        self._ticks = 0
        self._local_ns = 0
        self._t_ns = 0
        self._next_heartbeat_ns = 0
        #: JC_TLM's Alive counter: +1 mod 16 per telemetry frame, so the planner can tell a frozen board
        self._alive = 0
        self.last_sync_cycle: int | None = None
        self.stats = JCStats()
        # the last tick's signals, for telemetry and for tests
        self.q = self.v = self.torque = 0.0
        self.q_ref = self.v_ref = self.a_ref = 0.0
        self._tick_faults = 0

    # -- the Component ---------------------------------------------------------------------------------------
    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """One 5 ms tick: frames in, state machine, reference, PID, torque out; telemetry/heartbeat frames out."""
        cfg = self.config
        local = self._ticks * cfg.period_ns
        self._ticks += 1
        self._local_ns = local
        self._t_ns = t_ns
        q, v = self.wire.read_encoder()
        if not (math.isfinite(q) and math.isfinite(v)):
            if not self.faults & _ENCODER:
                self.faults |= _ENCODER
                self._enter(State.SAFE_HOLD, "encoder")
        else:
            self.q, self.v = q, v
        sync = False
        cmd_id, sync_id, estop_id = self._cmd_id, self._sync_id, self._estop_id
        for msg in rx:
            fid = msg.arbitration_id
            if fid == cmd_id:
                self._on_command(self.codec.decode(msg))
            elif fid == sync_id:
                res = self.codec.decode(msg)
                if isinstance(res, Decoded):
                    sync = True
                    self.last_sync_cycle = int(res.values["CycleCounter"])
                    self.stats.taken["SYNC"] += 1
            elif fid == estop_id:
                self._on_estop(self._estop_codec.decode(msg))
            else:
                self.stats.filtered += 1
        state = self.state
        if state is State.BOOT and local >= cfg.boot_ns:
            self._hold_here(local)
            self.pid.reset()
            self._enter(State.PRE_OPERATIONAL, "boot complete")
        elif state is State.OPERATIONAL:
            if sync and self._staged is not None:
                self._activate(*self._staged)
                self._staged = None
            if local - self._last_cmd_ns > self._watchdog_ns:
                self.faults |= _WATCHDOG
                self._enter(State.SAFE_HOLD, "watchdog")
        self._control(local)
        out: list[can.Message] = []
        if sync or (self._stream_every and self._ticks % self._stream_every == 0):
            out.append(self._telemetry(t_ns))
        if local >= self._next_heartbeat_ns:
            self._next_heartbeat_ns = local + cfg.heartbeat_period_ns
            out.append(self.codec.encode(self.hb_name, {
                "State": int(self.state), "FaultActive": int(self.state is State.SAFE_HOLD or bool(self.faults))},
                timestamp=t_ns * 1e-9))
        return out

    # -- control ----------------------------------------------------------------------------------------------
    def _control(self, local: int) -> None:
        faults = 0
        if self.state is _BOOT or self.faults & _ENCODER:
            tau = 0.0  # nothing to hold with: no torque
            self.q_ref, self.v_ref, self.a_ref = self.q, 0.0, 0.0
        else:
            q_ref, v_ref, a_ref, limited = self._reference(local)
            if limited:
                self.stats.reference_limited += 1
            tau, saturated = self.pid.update(q_ref, v_ref, a_ref, self.q, self.v)
            self.q_ref, self.v_ref, self.a_ref = q_ref, v_ref, a_ref
            faults = _TORQUE_SAT if saturated else 0
            if abs(q_ref - self.q) > self._tracking_fault:
                faults |= _TRACKING
        self.torque = tau
        self._tick_faults = faults
        self.wire.write_torque(tau)

    def _cut(self, q: float, v: float) -> tuple[float, float, float]:
        """A reference outside the joint's limits brought inside them: the angle held at the limit of
        ``angle_limits_rad`` it passed (its rate kept only if it points back inside), else the rate cut to
        ±``rate_limit_rad_s``. The setpoint checks keep every setpoint inside the limits; this keeps what the spline
        makes of them there too (its constant-rate run-out after a segment, the overshoot of zig-zag setpoints)."""
        if q > self._q_hi:
            return self._q_hi, min(v, 0.0), 0.0
        if q < self._q_lo:
            return self._q_lo, max(v, 0.0), 0.0
        return q, (self._vmax if v > 0 else -self._vmax), 0.0

    def _reference(self, local: int) -> tuple[float, float, float, bool]:
        """The reference at ``local``: the spline's, moved no farther from the last tick's reference than the rate
        limit allows (the reference's motion obeys the limit, not only the rate it reports: zig-zag setpoints
        inside every limit make the spline swing at 1.6 rad/s), brought inside the joint's limits by `_cut`, and
        whether it had to be (the PID follows it, and counts the ticks it was cut).

        Every new segment (a setpoint, a stop) starts from it and the jump check measures from it, not from the
        raw spline: a spline that ran out past the angle limit (the reference held at the limit meanwhile) would
        otherwise leave a stop, and after a RESET every setpoint near the joint, a jump away."""
        q, v, a = self.segment.evaluate(local)
        vmax, prev, step = self._vmax, self.q_ref, self._max_step
        limited = False
        if q > prev + step:
            q, v, a, limited = prev + step, vmax, 0.0, True
        elif q < prev - step:
            q, v, a, limited = prev - step, -vmax, 0.0, True
        if not (self._q_lo <= q <= self._q_hi and -vmax <= v <= vmax):
            q, v, a = self._cut(q, v)
            limited = True
        return q, v, a, limited

    def _activate(self, q_d: float, v_d: float) -> None:
        """Start the spline from the current reference state to (q_d, v_d) over one planner period."""
        local = self._local_ns
        q0, v0, _, _ = self._reference(local)
        self.segment = HermiteSegment(local, self.config.planner_period_ns, q0, v0, q_d, v_d)

    def _stop(self) -> None:
        """Decelerate smoothly from the current reference to rest and hold there."""
        local = self._local_ns
        q0, v0, _, _ = self._reference(local)
        self.segment = HermiteSegment.stop(local, q0, v0, self.config.stop_decel_rad_s2, self.config.period_ns)
        self._staged = None

    def _enter(self, new: State, cause: str) -> None:
        old = self.state
        if new is old:
            return
        self.state = new
        self.stats.transitions.append((self._t_ns, old, new, cause))
        if new is State.SAFE_HOLD:
            if old is State.BOOT:
                self._hold_here(self._local_ns)
            else:
                self._stop()

    def _hold_here(self, local: int) -> None:
        """Hold the joint where the encoder has it: the first reference of a board leaving BOOT, from which the
        rate limit of `_reference` then counts."""
        self.segment = HermiteSegment.hold(local, self.q)
        self.q_ref = self.q

    # -- input ------------------------------------------------------------------------------------------------
    def _on_command(self, res: Decoded | Rejected) -> None:
        if isinstance(res, Rejected):
            self.stats.rejected[res.reason.value] += 1
            if res.reason == Reason.OUT_OF_RANGE:
                self._reject_setpoint(None)
            elif res.reason in _E2E_REASONS:
                self._events |= _E2E
                self._e2e_run += 1
                if self._e2e_run >= self.config.e2e_fault_limit and self.state is State.OPERATIONAL:
                    self._enter(State.SAFE_HOLD, f"{self._e2e_run} consecutive E2E failures")
            return
        self._e2e_run = 0
        values = res.values
        mode = values["Mode"]
        state = self.state
        if state is State.BOOT:
            self.stats.ignored["in BOOT"] += 1
            return
        if state is State.SAFE_HOLD:
            if mode == _RESET:
                self._reset()
            else:
                self.stats.ignored["in SAFE_HOLD"] += 1
            return
        self._last_cmd_ns = self._local_ns  # every valid command feeds the watchdog
        if mode == _TRACK:
            q_d, v_d = values["AngleSetpoint"], values["RateSetpoint"]
            problem = self._check_setpoint(q_d, v_d, self._reference(self._local_ns)[0])
            if problem is not None:
                self._reject_setpoint(problem)
                return
            self._setpoint_run = 0
            self.stats.accepted += 1
            if state is State.PRE_OPERATIONAL:
                self._enter(State.OPERATIONAL, "TRACK")
            if self._on_receipt:
                self._activate(q_d, v_d)
            else:
                self._staged = (q_d, v_d)
        elif mode == _HOLD:
            self.stats.taken["HOLD"] += 1
            if state is State.OPERATIONAL:
                self._stop()
        elif mode == _IDLE:
            self.stats.taken["IDLE"] += 1
            if state is State.OPERATIONAL:
                self._stop()
                self._enter(State.PRE_OPERATIONAL, "IDLE")
        else:
            self.stats.ignored["RESET outside SAFE_HOLD"] += 1

    def _check_setpoint(self, q_d: float, v_d: float, q_ref: float) -> str | None:
        """Why the setpoint breaks the rate limit, the soft joint limits or the jump limit; None if it does not."""
        cfg = self.config
        if abs(v_d) > cfg.rate_limit_rad_s:
            return "rate_limit"
        lo, hi = cfg.angle_limits_rad
        if not lo <= q_d <= hi:
            return "angle_limit"
        if abs(q_d - q_ref) > self._max_jump:
            return "jump"
        return None

    def _reject_setpoint(self, problem: str | None) -> None:
        if problem is not None:
            self.stats.rejected[problem] += 1
        self._events |= _SETPOINT
        self._setpoint_run += 1
        if self._setpoint_run >= self.config.setpoint_fault_limit and self.state is State.OPERATIONAL:
            self._enter(State.SAFE_HOLD, f"{self._setpoint_run} consecutive rejected setpoints")

    def _reset(self) -> None:
        if self.estop_active or self.faults & _ENCODER:
            self.stats.ignored["RESET refused"] += 1
            return
        self.faults &= ~LATCHED
        self._events = 0
        self._e2e_run = self._setpoint_run = 0
        self.stats.taken["RESET"] += 1
        self._stop()  # hold where the reference is (already at rest after the SAFE_HOLD stop)
        self._enter(State.PRE_OPERATIONAL, "RESET")

    def _on_estop(self, res: Decoded | Rejected) -> None:
        if isinstance(res, Rejected):
            self.stats.rejected[f"ESTOP {res.reason.value}"] += 1
            return
        self.stats.taken["ESTOP"] += 1
        self.estop_active = bool(res.values["Active"])
        if self.estop_active:
            self.faults |= _ESTOP
            self._enter(State.SAFE_HOLD, "e-stop")
        else:
            self.faults &= ~_ESTOP

    # -- output -----------------------------------------------------------------------------------------------
    def _telemetry(self, t_ns: int) -> can.Message:
        faults = self.faults | self._events | self._tick_faults
        self._events = 0
        (alo, ahi), (rlo, rhi), (tlo, thi) = self._angle_range, self._rate_range, self._torque_range
        values = {
            "Angle": min(max(self.q, alo), ahi),
            "Rate": min(max(self.v, rlo), rhi),
            "Torque": min(max(self.torque, tlo), thi),
            "State": int(self.state),
            "Alive": self._alive,
        }
        self._alive = (self._alive + 1) & 0xF
        for bit, signal in _FAULT_SIGNALS:
            values[signal] = 1 if faults & bit else 0
        return self.codec.encode(self.tlm_name, values, timestamp=t_ns * 1e-9)

    @property
    def fault_flags(self) -> Fault:
        """Every fault bit the next telemetry frame would report."""
        return Fault(self.faults | self._events | self._tick_faults)

    @property
    def latched_faults(self) -> Fault:
        """The faults that stay set until a RESET (watchdog, e-stop, encoder)."""
        return Fault(self.faults)
