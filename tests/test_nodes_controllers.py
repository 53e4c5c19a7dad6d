"""The reaction-wheel controller and the gripper controllers, driven directly with frames built by the codec."""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import can
import pytest

from dualarm_hil.bus import Codec, Decoded, E2ESender
from dualarm_hil.nodes.controllers import EndEffectorController, ReactionWheelController

MS = 1_000_000
TICK = 5 * MS  # the controllers' default tick
CYCLE = 250 * MS  # the 4 Hz planner cycle (the default run)
J_W = 2.86e-2  # kg·m², the wheels' spin inertia (the robot's, Eq. 89)
TAU_MAX = 2.0  # N·m, the robot's wheel torque limit and the RW_TLM_TORQUE range
KP = 0.5  # the RWC's default speed gain [N·m/(rad/s)]
TORQUE_LSB = 1e-4  # RW_TLM_TORQUE scale
SPEED_LSB = 0.01  # RW_TLM_SPEED scale


# -- fakes and frame helpers --------------------------------------------------------------------------------------

class FakeWheel:
    """A wheel drive whose speed the test sets and which records every torque written to it."""

    def __init__(self, speed: float = 0.0) -> None:
        self.speed = speed
        self.torques: list[float] = []

    def read_speed(self) -> float:
        return self.speed

    def write_torque(self, torque_nm: float) -> None:
        self.torques.append(torque_nm)


class FakeGripper:
    """A gripper that records its commands and is closed only when the test says so."""

    def __init__(self) -> None:
        self.commands: list[bool] = []
        self.closed = False

    def command(self, close: bool) -> None:
        self.commands.append(close)

    def is_closed(self) -> bool:
        return self.closed


def planner_codec() -> Codec:
    return Codec(node="PLANNER")


def sync(t_ns: int, cycle: int = 0) -> can.Message:
    return planner_codec().encode("SYNC", {"CycleCounter": cycle, "PlannerTime": t_ns / 1e9}, timestamp=t_ns / 1e9)


def decode(frames: Sequence[can.Message]) -> dict[str, Mapping[str, float | int]]:
    """The planner's view of what a node sent: values by message name (each name once)."""
    rx = planner_codec()
    out: dict[str, Mapping[str, float | int]] = {}
    for f in frames:
        d = rx.decode(f)
        assert isinstance(d, Decoded), d
        assert d.name not in out
        out[d.name] = d.values
    return out


def corrupt_crc(msg: can.Message, codec: Codec, name: str) -> can.Message:
    """A copy of an E2E frame with one bit of its CRC byte (position from the DBC) flipped."""
    e2e = codec.spec(name).e2e
    assert e2e is not None
    data = bytearray(msg.data)
    data[e2e.crc_byte] ^= 0x01
    return can.Message(arbitration_id=msg.arbitration_id, data=data, dlc=msg.dlc, is_extended_id=False,
                       timestamp=msg.timestamp)


class WheelBench:
    """An RWC on three fake wheels, with a planner-side sender of RW_CMD."""

    def __init__(self, *, J: float = J_W, kp: float = KP, cycle_ns: int = CYCLE, speeds: Sequence[float] = (0, 0, 0),
                 torque_limit_nm: float = TAU_MAX) -> None:
        self.wheels = [FakeWheel(float(s)) for s in speeds]
        self.rwc = ReactionWheelController(self.wheels, wheel_inertia=J, torque_limit_nm=torque_limit_nm,
                                           cycle_ns=cycle_ns, kp=kp, codec=Codec(node="RWC"))
        self.cmd = E2ESender(planner_codec(), "RW_CMD")

    def command(self, t_ns: int, x: float, y: float = 0.0, z: float = 0.0) -> can.Message:
        return self.cmd.encode({"SpeedSetpointX": x, "SpeedSetpointY": y, "SpeedSetpointZ": z}, timestamp=t_ns / 1e9)

    def step(self, t_ns: int, rx: Sequence[can.Message] = ()) -> tuple[list[float], dict[str, Mapping]]:
        """One step: the torques written to the wheels (x, y, z) and the telemetry sent (heartbeats left out)."""
        out = decode(self.rwc.step(t_ns, list(rx)))
        out.pop("HB_RWC", None)
        return [w.torques[-1] for w in self.wheels], out


# -- reaction-wheel controller ---------------------------------------------------------------------------------

@pytest.mark.parametrize("ramp_ns", [CYCLE, 2 * CYCLE, 4 * CYCLE])  # 4, 2 and 1 Hz: the ramp lasts one cycle
def test_wheel_setpoint_is_ramped_linearly_over_the_ramp_time(ramp_ns: int) -> None:
    """With J = 0 the torque is k_p·Ω_ref (Ω = 0), so it traces the reference: a straight line over ramp_ns."""
    bench = WheelBench(J=0.0, cycle_ns=ramp_ns)
    torque, _ = bench.step(0, [bench.command(0, 3.0, -2.0, 1.0)])
    assert torque == [0.0, 0.0, 0.0]  # Ω_ref starts at the old setpoint, 0: no step
    # Ω_ref(t) = s·Ω_cmd with s = t / ramp_ns; τ = 0.5·Ω_ref.
    for frac in (0.2, 0.5, 0.9):
        torque, _ = bench.step(int(frac * ramp_ns))
        assert torque == pytest.approx([0.5 * frac * 3.0, 0.5 * frac * -2.0, 0.5 * frac * 1.0], abs=1e-12)
    for t in (ramp_ns, ramp_ns + 100 * MS):  # the ramp ends at the setpoint and stays there
        torque, _ = bench.step(t)
        assert torque == pytest.approx([1.5, -1.0, 0.5], abs=1e-12)


def test_a_new_wheel_setpoint_ramps_from_the_current_reference_not_from_the_old_target() -> None:
    bench = WheelBench(J=0.0)
    bench.step(0, [bench.command(0, 3.0)])
    # At 125 ms the reference is half-way: 1.5 rad/s. A new setpoint −1 ramps from 1.5 over the next 250 ms.
    torque, _ = bench.step(125 * MS, [bench.command(125 * MS, -1.0)])
    assert torque[0] == pytest.approx(0.5 * 1.5, abs=1e-12)
    torque, _ = bench.step(250 * MS)  # s = 0.5: Ω_ref = 1.5 + 0.5·(−1 − 1.5) = 0.25
    assert torque[0] == pytest.approx(0.5 * 0.25, abs=1e-12)
    torque, _ = bench.step(375 * MS)  # s = 1: Ω_ref = −1
    assert torque[0] == pytest.approx(-0.5, abs=1e-12)


def test_wheel_feed_forward_is_inertia_times_the_ramp_rate_and_ends_with_the_ramp() -> None:
    """k_p = 0 leaves only J_w·dΩ_ref/dt."""
    bench = WheelBench(kp=0.0)
    # dΩ_ref/dt = (10, −5, 0) rad/s / 0.25 s = (40, −20, 0) rad/s²; τ = 2.86e-2 · that = (1.144, −0.572, 0) N·m.
    torque, _ = bench.step(0, [bench.command(0, 10.0, -5.0, 0.0)])
    assert torque == pytest.approx([1.144, -0.572, 0.0], abs=1e-12)
    for t in (100 * MS, 245 * MS):
        torque, _ = bench.step(t)
        assert torque == pytest.approx([1.144, -0.572, 0.0], abs=1e-12)
    torque, _ = bench.step(250 * MS)  # the ramp is over: no acceleration, no feed-forward
    assert torque == [0.0, 0.0, 0.0]


def test_wheel_torque_is_feed_forward_plus_gain_times_speed_error() -> None:
    bench = WheelBench(speeds=(1.5, -3.0, 0.25))
    bench.step(0, [bench.command(0, 5.0, 0.0, 0.0)])
    # At 100 ms: x: Ω_ref = 0.4·5 = 2, rate 5/0.25 = 20 → τ = 2.86e-2·20 + 0.5·(2 − 1.5) = 0.572 + 0.25 = 0.822;
    # y: Ω_ref = 0, rate 0 → τ = 0.5·(0 + 3) = 1.5; z: τ = 0.5·(0 − 0.25) = −0.125.
    torque, tlm = bench.step(100 * MS, [sync(100 * MS)])
    assert torque == pytest.approx([0.822, 1.5, -0.125], abs=1e-12)
    sent = tlm["RW_TLM_TORQUE"]
    assert [sent["TorqueX"], sent["TorqueY"], sent["TorqueZ"]] == pytest.approx([0.822, 1.5, -0.125],
                                                                                abs=TORQUE_LSB / 2)
    assert sent["FaultTorqueSat"] == 0


def test_wheel_torque_saturates_at_the_limit_and_reports_fault_torque_sat_while_it_does() -> None:
    bench = WheelBench()
    # ±50 rad/s in 0.25 s: ±200 rad/s², J_w·200 = 5.72 N·m > 2 N·m, so x and y saturate, z (no command) gives 0.
    torque, tlm = bench.step(0, [bench.command(0, -50.0, 50.0, 0.0), sync(0)])
    assert torque == [-TAU_MAX, TAU_MAX, 0.0]
    sent = tlm["RW_TLM_TORQUE"]
    assert [sent["TorqueX"], sent["TorqueY"], sent["TorqueZ"]] == pytest.approx([-2.0, 2.0, 0.0], abs=TORQUE_LSB / 2)
    assert sent["FaultTorqueSat"] == 1
    assert (bench.rwc.torque_min, bench.rwc.torque_max) == (-TAU_MAX, TAU_MAX)
    # The ramp is over and the wheels are at their setpoints: no torque, and the bit clears.
    for w, s in zip(bench.wheels, (-50.0, 50.0, 0.0), strict=True):
        w.speed = s
    torque, tlm = bench.step(250 * MS, [sync(250 * MS, 1)])
    assert torque == [0.0, 0.0, 0.0]
    assert tlm["RW_TLM_TORQUE"]["FaultTorqueSat"] == 0


def test_wheel_torque_just_below_the_limit_is_passed_unsaturated() -> None:
    bench = WheelBench()
    # 17 rad/s in 0.25 s: 68 rad/s², J_w·68 = 1.9448 N·m < 2 N·m.
    torque, tlm = bench.step(0, [bench.command(0, 17.0), sync(0)])
    assert torque[0] == pytest.approx(1.9448, abs=1e-12)
    assert tlm["RW_TLM_TORQUE"]["TorqueX"] == pytest.approx(1.9448, abs=TORQUE_LSB / 2)
    assert tlm["RW_TLM_TORQUE"]["FaultTorqueSat"] == 0


def test_wheel_watchdog_trips_750_ms_after_the_last_command_at_4_hz_and_the_wheels_keep_their_setpoint() -> None:
    """Commands 40 ms into each 250 ms cycle, then none after 540 ms: the fault is set from the first tick past
    540 + 3·250 = 1290 ms on (the bit is reported at the next SYNC), and the wheels go on tracking the last setpoint
    (τ = k_p·(Ω_ref − Ω) = 0.5·(2, −1, 0) with Ω = 0), neither braking nor dumping their momentum into the base."""
    bench = WheelBench()
    cmd_times = (40 * MS, 290 * MS, 540 * MS)
    faults: dict[int, int] = {}
    tripped_at = None
    torque: list[float] = []
    for t in range(0, 1600 * MS, TICK):
        rx = [bench.command(t, 2.0, -1.0, 0.0)] if t in cmd_times else []
        if t % CYCLE == 0:
            rx.append(sync(t, t // CYCLE))
        torque, tlm = bench.step(t, rx)
        if "RW_TLM_SPEED" in tlm:
            faults[t // MS] = int(tlm["RW_TLM_SPEED"]["FaultWatchdog"])
        if tripped_at is None and bench.rwc.watchdog_fault:
            tripped_at = t
    assert tripped_at == 1295 * MS
    assert faults == {0: 0, 250: 0, 500: 0, 750: 0, 1000: 0, 1250: 0, 1500: 1}
    assert torque == pytest.approx([1.0, -0.5, 0.0], abs=1e-12)  # at 1595 ms, 300 ms after the trip


def test_a_new_wheel_command_clears_the_watchdog_fault() -> None:
    bench = WheelBench()
    bench.step(0, [bench.command(0, 2.0)])
    _, tlm = bench.step(800 * MS, [sync(800 * MS)])  # 800 > 750 ms without a command
    assert tlm["RW_TLM_SPEED"]["FaultWatchdog"] == 1
    _, tlm = bench.step(900 * MS, [bench.command(900 * MS, 3.0), sync(900 * MS, 1)])
    assert tlm["RW_TLM_SPEED"]["FaultWatchdog"] == 0
    # and the new setpoint is ramped to: at 1150 ms Ω_ref = 3, τ = 0.5·3 = 1.5 (ramp over, no feed-forward)
    torque, _ = bench.step(1150 * MS)
    assert torque[0] == pytest.approx(1.5, abs=1e-12)


def test_wheel_speeds_beyond_the_dbc_range_are_clipped_in_telemetry_and_set_fault_speed_limit() -> None:
    """k_p = 0 and no command: zero torque, so only the speed-limit bit can be set."""
    bench = WheelBench(kp=0.0, speeds=(700.0, -651.0, 12.34))
    _, tlm = bench.step(0, [sync(0)])
    sent = tlm["RW_TLM_SPEED"]
    # RW_TLM_SPEED.Speed* is [−650, 650] rad/s in the DBC.
    assert [sent["SpeedX"], sent["SpeedY"], sent["SpeedZ"]] == pytest.approx([650.0, -650.0, 12.34],
                                                                            abs=SPEED_LSB / 2)
    assert sent["FaultSpeedLimit"] == 1
    assert tlm["RW_TLM_TORQUE"]["FaultTorqueSat"] == 0
    for w, s in zip(bench.wheels, (649.99, -649.99, 0.0), strict=True):
        w.speed = s
    _, tlm = bench.step(250 * MS, [sync(250 * MS, 1)])
    sent = tlm["RW_TLM_SPEED"]
    assert [sent["SpeedX"], sent["SpeedY"], sent["SpeedZ"]] == pytest.approx([649.99, -649.99, 0.0],
                                                                            abs=SPEED_LSB / 2)
    assert sent["FaultSpeedLimit"] == 0


def test_wheel_controller_ignores_a_command_with_a_bad_crc() -> None:
    bench = WheelBench(J=0.0)
    bad = corrupt_crc(bench.command(0, 3.0), bench.rwc.codec, "RW_CMD")
    torque, _ = bench.step(0, [bad])
    torque, _ = bench.step(250 * MS)
    assert torque == [0.0, 0.0, 0.0]  # a genuine frame would have ramped to τ = 0.5·3 = 1.5 by now
    assert bench.rwc.codec.rejections == {"bad_crc": 1}


def test_wheel_telemetry_goes_out_on_sync_only() -> None:
    bench = WheelBench()
    _, tlm = bench.step(5 * MS, [bench.command(5 * MS, 1.0)])
    assert tlm == {}
    _, tlm = bench.step(10 * MS, [sync(10 * MS)])
    assert sorted(tlm) == ["RW_TLM_SPEED", "RW_TLM_TORQUE"]
    assert tlm["RW_TLM_SPEED"]["State"] == 2  # OPERATIONAL


# -- gripper controllers ---------------------------------------------------------------------------------------

class GripperBench:
    """An EEC for arm ``arm`` on a fake gripper, with a planner-side sender of its GRIPPER_CMD."""

    def __init__(self, arm: str) -> None:
        self.arm = arm.upper()
        self.gripper = FakeGripper()
        self.eec = EndEffectorController(arm, self.gripper, codec=Codec(node=f"EEC_{self.arm}"))
        self.cmd = E2ESender(planner_codec(), f"GRIPPER_CMD_{self.arm}")

    def command(self, t_ns: int, command: str) -> can.Message:
        return self.cmd.encode({"Command": command, "ForceLimit": 40.0}, timestamp=t_ns / 1e9)

    def status(self, t_ns: int, rx: Sequence[can.Message] = ()) -> Mapping[str, float | int]:
        """The GRIPPER_STATUS sent at a SYNC at ``t_ns`` (after the frames ``rx``)."""
        out = decode(self.eec.step(t_ns, [*rx, sync(t_ns)]))
        return out[f"GRIPPER_STATUS_{self.arm}"]


OPEN, CLOSING, CLOSED = 0, 1, 2  # GRIPPER_STATUS.State (VAL_ in the DBC)


@pytest.mark.parametrize("arm", ["a", "b"])
def test_gripper_close_then_open_drives_the_gripper_each_way_and_reports_captured_then_open(arm: str) -> None:
    bench = GripperBench(arm)
    st = bench.status(0, [bench.command(0, "CLOSE")])
    assert bench.gripper.commands == [True]
    assert (st["State"], st["Captured"]) == (CLOSING, 0)
    bench.gripper.closed = True  # the plant closed it (at the latch)
    st = bench.status(250 * MS)
    assert (st["State"], st["Opening"], st["InCaptureBox"], st["Captured"]) == (CLOSED, 0.0, 1, 1)
    bench.eec.step(500 * MS, [bench.command(500 * MS, "OPEN")])
    assert bench.gripper.commands == [True, False]
    bench.gripper.closed = False
    st = bench.status(750 * MS)
    assert (st["State"], st["Opening"], st["InCaptureBox"], st["Captured"]) == (OPEN, 1.0, 0, 0)


def test_gripper_ignores_open_when_not_closing_and_a_repeated_close() -> None:
    bench = GripperBench("a")
    bench.eec.step(0, [bench.command(0, "OPEN")])
    assert bench.gripper.commands == []
    bench.eec.step(250 * MS, [bench.command(250 * MS, "CLOSE")])
    bench.eec.step(500 * MS, [bench.command(500 * MS, "CLOSE")])
    bench.eec.step(750 * MS, [bench.command(750 * MS, "NONE")])
    assert bench.gripper.commands == [True]


def test_gripper_commanded_closed_but_not_closed_reports_closing_and_not_captured_with_no_fault() -> None:
    """The EEC has no close timeout: it reports CLOSING, open fingers and no capture for as long as the gripper
    stays open (here 2 s), and never the DBC's FAULT state or a fault bit."""
    bench = GripperBench("b")
    bench.eec.step(0, [bench.command(0, "CLOSE")])
    for n, t in enumerate(range(250 * MS, 2250 * MS, CYCLE)):
        st = bench.status(t)
        assert dict(st) == {"State": CLOSING, "Opening": 1.0, "Force": 0.0, "InCaptureBox": 0, "Captured": 0,
                            "FaultE2E": 0, "FaultWatchdog": 0, "Alive": n % 16}
    assert bench.gripper.commands == [True]


def test_gripper_status_is_open_before_any_command() -> None:
    st = GripperBench("a").status(0)
    assert (st["State"], st["Opening"], st["Captured"]) == (OPEN, 1.0, 0)


def test_gripper_controller_ignores_the_other_arms_command() -> None:
    bench = GripperBench("a")
    other = E2ESender(planner_codec(), "GRIPPER_CMD_B").encode({"Command": "CLOSE", "ForceLimit": 40.0})
    st = bench.status(0, [other])
    assert bench.gripper.commands == []
    assert st["State"] == OPEN
    assert bench.eec.filtered == 1  # dropped by the acceptance filter (SYNC passes it)


def test_gripper_controller_ignores_a_close_command_with_a_bad_crc() -> None:
    bench = GripperBench("a")
    bad = corrupt_crc(bench.command(0, "CLOSE"), bench.eec.codec, "GRIPPER_CMD_A")
    st = bench.status(0, [bad])
    assert bench.gripper.commands == []
    assert st["State"] == OPEN
    assert bench.eec.codec.rejections == {"bad_crc": 1}


@pytest.mark.parametrize("hz", [1, 2, 4, 8])
def test_wheel_watchdog_follows_the_planner_cycle(hz: int) -> None:
    """Commands every cycle never trip it; it trips once three cycles after the last one, at any rate."""
    cycle = 1_000_000_000 // hz
    bench = WheelBench(cycle_ns=cycle)
    t = 0
    for k in range(6):  # a command every cycle, 40 ms into it, and 5 ms ticks in between
        while t <= k * cycle + 40 * MS:
            bench.step(t, [bench.command(t, 1.0)] if t == k * cycle + 40 * MS else [])
            t += 5 * MS
    last = 5 * cycle + 40 * MS
    assert bench.rwc.watchdog_trips == 0
    while t <= last + 3 * cycle:  # 3 cycles after the last command: not yet (the trip needs more than 3)
        bench.step(t)
        t += 5 * MS
    assert bench.rwc.watchdog_trips == 0
    bench.step(last + 3 * cycle + 5 * MS)
    assert bench.rwc.watchdog_trips == 1 and bench.rwc.watchdog_fault


# -- ESTOP --------------------------------------------------------------------------------------------------------

def estop(sender: E2ESender, t_ns: int, active: bool = True) -> can.Message:
    return sender.encode({"Reason": "NODE_LOST", "Active": "STOP" if active else "RELEASE"}, timestamp=t_ns / 1e9)


def test_on_estop_the_wheels_hold_the_speed_they_have_and_ignore_commands_until_it_is_released() -> None:
    """Ramping from 0 to 2 rad/s over 250 ms, an ESTOP at 100 ms freezes the reference at 0.8 rad/s (the ramp's
    value then): τ = k_p·(0.8 − Ω), no feed-forward, and a new RW_CMD changes nothing until the release."""
    bench = WheelBench()
    stop = E2ESender(planner_codec(), "ESTOP")
    bench.step(0, [bench.command(0, 2.0)])
    for t in range(TICK, 100 * MS, TICK):
        bench.step(t)
    torque, _ = bench.step(100 * MS, [estop(stop, 100 * MS)])
    assert bench.rwc.estop_active and torque == pytest.approx([KP * 0.8, 0.0, 0.0], abs=1e-12)
    torque, _ = bench.step(150 * MS, [bench.command(150 * MS, -3.0)])
    assert torque == pytest.approx([KP * 0.8, 0.0, 0.0], abs=1e-12) and bench.rwc.ignored_in_estop == 1
    bench.step(200 * MS, [estop(stop, 200 * MS, active=False)])
    bench.step(205 * MS, [bench.command(205 * MS, 0.0)])
    assert not bench.rwc.estop_active and bench.rwc.ignored_in_estop == 1  # obeyed again after the release


def test_on_estop_the_gripper_stays_as_it_is_and_ignores_commands() -> None:
    bench = GripperBench("a")
    stop = E2ESender(planner_codec(), "ESTOP")
    bench.eec.step(0, [estop(stop, 0)])
    st = bench.status(10 * MS, [bench.command(10 * MS, "CLOSE")])
    assert bench.gripper.commands == [] and st["State"] == OPEN and bench.eec.ignored_in_estop == 1
    bench.eec.step(20 * MS, [estop(stop, 20 * MS, active=False)])
    bench.status(30 * MS, [bench.command(30 * MS, "CLOSE")])
    assert bench.gripper.commands == [True]
