"""The reaction-wheel controller (RWC) and the end-effector (gripper) controllers (EEC_A, EEC_B).

Both accept only E2E-valid commands addressed to them, drive the plant through their `dualarm_hil.wires`
(`WheelWire`, `GripperWire`), and report on SYNC.
"""

from __future__ import annotations

from collections.abc import Sequence

import can

from dualarm_hil.bus import Codec
from dualarm_hil.nodes.common import NodeBase
from dualarm_hil.wires import GripperWire, WheelWire

#: The paper's planner cycle (4 Hz), the default of the RWC's ramp and watchdog.
PLANNER_PERIOD_NS = 250_000_000


class ReactionWheelController(NodeBase):
    """Drives three wheels to the speed setpoints of RW_CMD (Eq. 80), ramped over one planner cycle.

    Control law per wheel: τ = J_w dΩ_ref/dt + k_p (Ω_ref − Ω), saturated at the torque limit; the ramp makes the
    wheels' momentum follow the arms' smoothly between the planner's setpoints, as the JCs' splines do for the
    joints. ``cycle_ns`` is the planner's cycle: the ramp lasts one, and the watchdog trips after
    ``watchdog_periods`` of them without a command (then the wheels hold the speed they have). An active ESTOP
    makes them hold the speed they have too, and every RW_CMD is ignored until ESTOP is released.
    """

    def __init__(self, wheels: Sequence[WheelWire], *, wheel_inertia: float, torque_limit_nm: float,
                 tick_ns: int = 5_000_000, cycle_ns: int = PLANNER_PERIOD_NS, kp: float = 0.5,
                 watchdog_periods: int = 3, codec: Codec | None = None) -> None:
        super().__init__("RWC", period_ns=tick_ns, codec=codec)
        if len(wheels) != 3:
            raise ValueError(f"the RWC drives 3 wheels, got {len(wheels)}")
        self.wheels = tuple(wheels)
        self.J = float(wheel_inertia)
        self.tau_max = float(torque_limit_nm)
        if not isinstance(cycle_ns, int) or cycle_ns <= 0:
            raise ValueError(f"cycle_ns must be a positive int of ns, got {cycle_ns!r}")
        self.ramp_ns = cycle_ns
        self.kp = float(kp)
        self.watchdog_ns = int(watchdog_periods) * cycle_ns
        self._from = [0.0, 0.0, 0.0]
        self._to = [0.0, 0.0, 0.0]
        self._t0 = 0
        self._last_cmd_ns: int | None = None
        self.torque = [0.0, 0.0, 0.0]
        self._speed_range = self.codec.spec("RW_TLM_SPEED").range_of("SpeedX")
        self.torque_min = 0.0
        self.torque_max = 0.0
        self.saturated = False
        self.watchdog_fault = False
        #: how often the watchdog tripped (commands stopped for ``watchdog_periods`` cycles)
        self.watchdog_trips = 0
        #: an ESTOP is active (the wheels hold), and the commands it made the RWC ignore
        self.estop_active = False
        self.ignored_in_estop = 0

    def _reference(self, t_ns: int) -> tuple[list[float], list[float]]:
        s = min(max((t_ns - self._t0) / self.ramp_ns, 0.0), 1.0)
        ref = [f + s * (t - f) for f, t in zip(self._from, self._to, strict=True)]
        ramp_s = self.ramp_ns / 1e9
        rate = [(t - f) / ramp_s if s < 1.0 else 0.0 for f, t in zip(self._from, self._to, strict=True)]
        return ref, rate

    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """Take new setpoints, run the speed loop, report on SYNC."""
        out: list[can.Message] = []
        sync = False
        for res, _t in self.decode_all(rx) if rx else ():
            if res.name == "ESTOP":
                if res.values["Active"] and not self.estop_active:
                    ref, _ = self._reference(t_ns)
                    self._from = self._to = ref  # hold the momentum the wheels have, as the watchdog does
                self.estop_active = bool(res.values["Active"])
            elif res.name == "RW_CMD" and self.estop_active:
                self.ignored_in_estop += 1
            elif res.name == "RW_CMD":
                self._from, _ = self._reference(t_ns)
                self._to = [res.values["SpeedSetpointX"], res.values["SpeedSetpointY"], res.values["SpeedSetpointZ"]]
                self._t0 = t_ns
                self._last_cmd_ns = t_ns
                self.watchdog_fault = False
            elif res.name == "SYNC":
                sync = True
        if self._last_cmd_ns is not None and t_ns - self._last_cmd_ns > self.watchdog_ns and not self.watchdog_fault:
            ref, _ = self._reference(t_ns)
            self._from = self._to = ref  # hold the momentum the wheels have: no sudden dump into the base
            self.watchdog_fault = True
            self.watchdog_trips += 1
        speeds = [w.read_speed() for w in self.wheels]
        ref, rate = self._reference(t_ns)
        J, kp, lim = self.J, self.kp, self.tau_max
        torque = []
        self.saturated = False
        for w, om, r, dr in zip(self.wheels, speeds, ref, rate, strict=True):
            tau = J * dr + kp * (r - om)
            if abs(tau) > lim:
                self.saturated = True
                tau = lim if tau > 0 else -lim
            w.write_torque(tau)
            torque.append(tau)
        self.torque = torque
        self.torque_min = min(self.torque_min, *torque)
        self.torque_max = max(self.torque_max, *torque)
        if sync:
            ts = t_ns / 1e9
            lo, hi = self._speed_range
            s = [min(max(v, lo), hi) for v in speeds]
            over = int(any(not lo <= v <= hi for v in speeds))
            out.append(self.codec.encode("RW_TLM_SPEED", {"SpeedX": s[0], "SpeedY": s[1], "SpeedZ": s[2],
                                                          "State": self.state, "FaultE2E": 0,
                                                          "FaultWatchdog": int(self.watchdog_fault),
                                                          "FaultSpeedLimit": over, "Alive": self._alive},
                                         timestamp=ts))
            self._alive = (self._alive + 1) & 0xF
            out.append(self.codec.encode("RW_TLM_TORQUE", {"TorqueX": torque[0], "TorqueY": torque[1],
                                                           "TorqueZ": torque[2],
                                                           "FaultTorqueSat": int(self.saturated)}, timestamp=ts))
        return out + self.heartbeat(t_ns)


class EndEffectorController(NodeBase):
    """Gripper controller k: closes on an E2E-valid CLOSE command and reports the gripper state on SYNC; while an
    ESTOP is active the gripper stays as it is (commands are ignored)."""

    def __init__(self, arm: str, gripper: GripperWire, *, tick_ns: int = 5_000_000, codec: Codec | None = None) -> None:
        super().__init__(f"EEC_{arm.upper()}", period_ns=tick_ns, codec=codec)
        self.arm = arm
        self.gripper = gripper
        self.closed_at_ns: int | None = None
        self.commanded_close = False
        self.estop_active = False
        self.ignored_in_estop = 0

    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """Act on gripper commands, report on SYNC."""
        out: list[can.Message] = []
        sync = False
        for res, _t in self.decode_all(rx):
            if res.name == "ESTOP":
                self.estop_active = bool(res.values["Active"])
            elif res.name == f"GRIPPER_CMD_{self.arm.upper()}" and self.estop_active:
                self.ignored_in_estop += 1
            elif res.name == f"GRIPPER_CMD_{self.arm.upper()}":
                cmd = int(res.values["Command"])
                if cmd == 2 and not self.commanded_close:  # CLOSE
                    self.gripper.command(True)
                    self.commanded_close = True
                    self.closed_at_ns = t_ns
                elif cmd == 1 and self.commanded_close:  # OPEN
                    self.gripper.command(False)
                    self.commanded_close = False
            elif res.name == "SYNC":
                sync = True
        if sync:
            closed = self.gripper.is_closed()
            state = 2 if closed else (1 if self.commanded_close else 0)
            out.append(self.codec.encode(f"GRIPPER_STATUS_{self.arm.upper()}", {
                "State": state, "Opening": 0.0 if closed else 1.0, "Force": 0.0, "InCaptureBox": int(closed),
                "Captured": int(closed), "FaultE2E": 0, "FaultWatchdog": 0, "Alive": self._alive},
                timestamp=t_ns / 1e9))
            self._alive = (self._alive + 1) & 0xF
        return out + self.heartbeat(t_ns)
