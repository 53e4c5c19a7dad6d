"""The JC firmware's rules one by one, at their edges (`firmware_sim.jc`): the first frames of a fresh board, the
cause of every transition, the books of every frame kind, which fault bits accumulate and which clear, and the
limits of setpoint and reference to the last bit. The encoder is a stub the test sets, so every value is exact."""

from __future__ import annotations

import math

import can
import cantools
import numpy as np
import pytest

from dualarm_hil.bus import Codec, Decoded, E2ESender
from dualarm_hil.bus.dbc import dbc_path
from firmware_sim import Fault, JCConfig, JointController, State
from firmware_sim.jc import DEFAULT_TORQUE_LIMIT_NM
from firmware_sim.states import FAULT_SIGNALS

MS = 1_000_000
TICK = 5 * MS
TOP = 2.0 * math.pi


class Wire:
    """An encoder that reads what the test sets and a drive that records what it is told."""

    def __init__(self, q: float = 0.5, v: float = 0.0, torque_limit_nm: float | None = 30.0) -> None:
        self.q, self.v, self.torque = q, v, 0.0
        if torque_limit_nm is not None:
            self.torque_limit_nm = torque_limit_nm

    def read_encoder(self) -> tuple[float, float]:
        return self.q, self.v

    def write_torque(self, torque_nm: float) -> None:
        self.torque = torque_nm


class Board:
    """One JC on a stub wire, stepped tick by tick with the frames a test gives, its output decoded."""

    def __init__(self, config: JCConfig | None = None, q: float = 0.5, node: str = "JC_A1",
                 wire: Wire | None = None) -> None:
        self.wire = wire or Wire(q)
        self.jc = JointController(node, self.wire, config)
        self.planner = Codec(node="PLANNER")
        self.cmd_tx = E2ESender(self.planner, f"JC_CMD_{node[3:]}")
        self.estop_tx = E2ESender(self.planner, "ESTOP")
        #: frames to corrupt come from senders of their own, so that the good frames' counters run on unbroken
        self.spoiled_cmd = E2ESender(Codec(node="PLANNER"), f"JC_CMD_{node[3:]}")
        self.spoiled_estop = E2ESender(Codec(node="PLANNER"), "ESTOP")
        self.listener = Codec(check_counters=False)
        self.t = 0
        self.cycle = 0

    def sync(self) -> can.Message:
        self.cycle += 1
        return self.planner.encode("SYNC", {"CycleCounter": self.cycle, "PlannerTime": self.t / 1e9})

    def cmd(self, q: float, v: float = 0.0, mode: str = "TRACK") -> can.Message:
        return self.cmd_tx.encode({"Mode": mode, "AngleSetpoint": q, "RateSetpoint": v})

    def estop(self, active: bool) -> can.Message:
        return self.estop_tx.encode({"Reason": 1, "Active": "STOP" if active else "RELEASE"})

    def tick(self, *rx: can.Message) -> list[Decoded]:
        out = self.jc.step(self.t, list(rx))
        self.t += TICK
        decoded = [self.listener.decode(m) for m in out]
        assert all(isinstance(d, Decoded) for d in decoded)
        return decoded  # type: ignore[return-value]

    def ticks(self, n: int, *rx: can.Message) -> list[Decoded]:
        out = self.tick(*rx)
        for _ in range(n - 1):
            out += self.tick()
        return out

    def booted(self) -> Board:
        self.ticks(3)  # BOOT lasts 10 ms: PRE_OPERATIONAL from the third tick
        assert self.jc.state is State.PRE_OPERATIONAL
        return self

    def tracking(self, q: float | None = None) -> Board:
        """Booted and OPERATIONAL on a setpoint where the joint is."""
        self.booted().tick(self.cmd(self.wire.q if q is None else q))
        assert self.jc.state is State.OPERATIONAL
        return self

    def telemetry(self) -> dict[str, float]:
        (tlm,) = [d for d in self.tick(self.sync()) if d.name.startswith("JC_TLM_")]
        return tlm.values


    def bad_cmd(self, q: float = 0.5) -> can.Message:
        """A command whose CRC is wrong."""
        return spoil(self.spoiled_cmd.encode({"Mode": "TRACK", "AngleSetpoint": q, "RateSetpoint": 0.0}))

    def bad_estop(self) -> can.Message:
        """An ESTOP whose CRC is wrong."""
        return spoil(self.spoiled_estop.encode({"Reason": 1, "Active": "STOP"}))


def spoil(msg: can.Message) -> can.Message:
    data = bytearray(msg.data)
    data[0] ^= 0x5A  # the CRC byte
    return can.Message(arbitration_id=msg.arbitration_id, data=bytes(data), is_extended_id=False)


def faults_of(values: dict[str, float]) -> Fault:
    return Fault(sum(int(bit) for bit, signal in FAULT_SIGNALS.items() if values[signal]))


# -- a fresh board -----------------------------------------------------------------------------------------------
def test_a_fresh_jc_has_no_fault_before_its_first_tick() -> None:
    jc = JointController("JC_B2", Wire())
    assert (jc.node, jc.name, jc.fault_flags, jc.latched_faults, jc.state) == ("JC_B2", "JC_B2", Fault.NONE,
                                                                            Fault.NONE, State.BOOT)
    assert (jc.q_ref, jc.v_ref, jc.a_ref, jc.last_sync_cycle) == (0.0, 0.0, 0.0, None)


def test_the_first_tick_answers_sync_with_the_encoder_no_torque_boot_and_no_fault() -> None:
    b = Board(q=0.75)
    b.wire.v = -0.125
    out = b.tick(b.sync())
    assert [d.name for d in out] == ["JC_TLM_A1", "HB_JC_A1"]
    tlm, hb = out
    assert {k: tlm.values[k] for k in ("Angle", "Rate", "Torque", "State", "Alive")} == {
        "Angle": pytest.approx(0.75, abs=1e-5), "Rate": pytest.approx(-0.125, abs=1e-5), "Torque": 0.0,
        "State": int(State.BOOT), "Alive": 0}  # within one LSB of the DBC's scaling
    assert faults_of(tlm.values) == Fault.NONE
    assert hb.values == {"State": int(State.BOOT), "FaultActive": 0}
    assert b.wire.torque == 0.0 and (b.jc.q_ref, b.jc.v_ref, b.jc.a_ref) == (0.75, 0.0, 0.0)


def test_an_encoder_invalid_from_the_first_tick_reports_angle_zero_and_gives_no_torque() -> None:
    b = Board(wire=Wire(math.nan))
    tlm = b.telemetry()
    assert (tlm["Angle"], tlm["Torque"], tlm["State"]) == (0.0, 0.0, int(State.SAFE_HOLD))
    assert faults_of(tlm) == Fault.ENCODER and b.wire.torque == 0.0


def test_alive_counts_each_telemetry_frame_modulo_16() -> None:
    b = Board()
    assert [b.telemetry()["Alive"] for _ in range(18)] == [*range(16), 0, 1]


def test_boot_ends_exactly_at_boot_ns() -> None:
    b = Board()
    b.ticks(2)
    assert b.jc.state is State.BOOT  # 0 and 5 ms
    b.tick()
    assert b.jc.stats.transitions == [(10 * MS, State.BOOT, State.PRE_OPERATIONAL, "boot complete")]


def test_heartbeats_go_out_at_the_first_tick_and_then_every_period() -> None:
    jc = JointController("JC_A1", Wire())
    hb_id, codec = Codec().frame_id("HB_JC_A1"), Codec(check_counters=False)
    beats = [m for k in range(int(2.1e9 // TICK)) for m in jc.step(k * TICK, []) if m.arbitration_id == hb_id]
    assert [m.timestamp for m in beats] == [0.0, 1.0, 2.0]
    assert [codec.decode(m).values["State"] for m in beats] == [int(State.BOOT), int(State.PRE_OPERATIONAL),
                                                                int(State.PRE_OPERATIONAL)]


# -- transitions and their causes ----------------------------------------------------------------------------------
def test_every_transition_names_its_cause() -> None:
    cfg = JCConfig(setpoint_fault_limit=2, e2e_fault_limit=2, rate_limit_rad_s=0.25)
    b = Board(cfg).tracking()
    b.tick(b.cmd(0.5, mode="IDLE"))  # OPERATIONAL -> PRE_OPERATIONAL
    b.tick(b.cmd(0.5))  # -> OPERATIONAL
    b.tick(b.estop(True))  # -> SAFE_HOLD
    b.tick(b.estop(False))
    b.tick(b.cmd(0.5, mode="RESET"))  # -> PRE_OPERATIONAL
    b.tick(b.cmd(0.5))
    b.ticks(int(1.5e9 // TICK))  # no commands: the watchdog
    b.tick(b.cmd(0.5, mode="RESET"))
    b.tick(b.cmd(0.5))
    b.tick(b.cmd(0.5, v=0.4))
    b.tick(b.cmd(0.5, v=0.4))  # two rejected setpoints
    b.tick(b.cmd(0.5, mode="RESET"))
    b.tick(b.cmd(0.5))
    b.tick(b.bad_cmd())
    b.tick(b.bad_cmd())  # two E2E failures
    b.tick(b.cmd(0.5, mode="RESET"))
    b.wire.q = math.inf
    b.tick()
    causes = [(old, new, cause) for _t, old, new, cause in b.jc.stats.transitions]
    P, O, H = State.PRE_OPERATIONAL, State.OPERATIONAL, State.SAFE_HOLD  # noqa: N806
    assert causes == [(State.BOOT, P, "boot complete"), (P, O, "TRACK"), (O, P, "IDLE"), (P, O, "TRACK"),
                      (O, H, "e-stop"), (H, P, "RESET"), (P, O, "TRACK"), (O, H, "watchdog"), (H, P, "RESET"),
                      (P, O, "TRACK"), (O, H, "2 consecutive rejected setpoints"), (H, P, "RESET"), (P, O, "TRACK"),
                      (O, H, "2 consecutive E2E failures"), (H, P, "RESET"), (P, H, "encoder")]


def test_every_frame_kind_is_counted_each_time_it_comes() -> None:
    b = Board(JCConfig(rate_limit_rad_s=0.25))
    b.tick(b.cmd(0.5))
    b.tick(b.cmd(0.5))  # both in BOOT
    b.tick()
    other = Codec(node="JC_B6").encode("HB_JC_B6", {"State": 1, "FaultActive": 0})
    twice = [b.sync(), b.sync(), other, other, b.cmd(0.5, mode="RESET"), b.cmd(0.5, mode="RESET"),
             b.cmd(0.5, v=0.4), b.cmd(0.5, v=0.4), b.cmd(0.5), b.cmd(0.5, mode="HOLD"), b.cmd(0.5, mode="HOLD"),
             b.cmd(0.5, mode="IDLE"), b.cmd(0.5, mode="IDLE"), b.bad_cmd(), b.bad_cmd(),
             b.bad_estop(), b.bad_estop(), b.estop(True), b.cmd(0.5, mode="RESET"),
             b.cmd(0.5, mode="RESET"), b.estop(False), b.cmd(0.5, mode="RESET"), b.estop(True), b.estop(False),
             b.cmd(0.5, mode="RESET"), b.estop(True), b.cmd(0.5), b.cmd(0.5)]
    for frame in twice:
        b.tick(frame)
    st = b.jc.stats
    assert dict(st.ignored) == {"in BOOT": 2, "RESET outside SAFE_HOLD": 2, "RESET refused": 2, "in SAFE_HOLD": 2}
    assert dict(st.taken) == {"SYNC": 2, "HOLD": 2, "IDLE": 2, "ESTOP": 5, "RESET": 2}
    assert dict(st.rejected) == {"rate_limit": 2, "bad_crc": 2, "ESTOP bad_crc": 2}
    assert (st.filtered, st.accepted) == (2, 1)


# -- fault bits: which accumulate, which clear ---------------------------------------------------------------------
def test_latched_faults_accumulate_and_a_release_clears_only_the_estop() -> None:
    b = Board().tracking()
    b.ticks(int(1.5e9 // TICK))  # the watchdog
    assert b.jc.latched_faults == Fault.WATCHDOG
    b.tick(b.estop(True))
    assert b.jc.latched_faults == Fault.WATCHDOG | Fault.ESTOP and b.jc.estop_active is True
    b.tick(b.estop(False))
    assert b.jc.latched_faults == Fault.WATCHDOG and b.jc.estop_active is False
    b.wire.q = math.nan
    b.tick()
    assert b.jc.latched_faults == Fault.WATCHDOG | Fault.ENCODER
    b.wire.q = 0.5
    b.tick(b.cmd(0.5, mode="RESET"))  # refused: the encoder failed
    assert b.jc.latched_faults == Fault.WATCHDOG | Fault.ENCODER


def test_a_reset_clears_every_latched_fault_and_the_events_since_the_last_frame() -> None:
    b = Board().tracking()
    b.ticks(int(1.5e9 // TICK))  # the watchdog latches its bit
    b.tick(b.bad_cmd())  # an E2E event for the next frame
    b.tick(b.cmd(0.5, mode="RESET"))
    assert b.jc.latched_faults == Fault.NONE and b.jc.fault_flags == Fault.NONE
    assert faults_of(b.telemetry()) == Fault.NONE


def test_a_rejected_setpoint_and_an_e2e_failure_in_one_window_are_both_reported_then_cleared() -> None:
    for frames in (("setpoint", "e2e"), ("e2e", "setpoint")):
        b = Board(JCConfig(rate_limit_rad_s=0.25)).tracking()
        b.telemetry()
        for kind in frames:
            b.tick(b.cmd(0.5, v=0.4) if kind == "setpoint" else b.bad_cmd())
        assert faults_of(b.telemetry()) == Fault.SETPOINT | Fault.E2E
        assert faults_of(b.telemetry()) == Fault.NONE


def test_a_tracking_error_of_exactly_the_bound_is_no_fault_and_one_ulp_more_is() -> None:
    cfg = JCConfig(tracking_fault_rad=0.25)
    b = Board(cfg, wire=Wire(0.5, torque_limit_nm=1e6)).booted()  # held at 0.5, a drive that never saturates
    b.wire.q = 0.75
    assert faults_of(b.telemetry()) == Fault.NONE
    b.wire.q = math.nextafter(0.75, 1.0)
    assert Fault.TRACKING in faults_of(b.telemetry())
    b.wire.q = 0.25
    assert faults_of(b.telemetry()) == Fault.NONE


def test_a_saturated_drive_is_reported_alone_and_with_a_tracking_error() -> None:
    b = Board(JCConfig(tracking_fault_rad=0.25), wire=Wire(0.5, torque_limit_nm=1.0)).booted()
    b.wire.q = 0.7  # 0.2 rad off: the PID wants more than 1 N·m, within the tracking bound
    assert faults_of(b.telemetry()) == Fault.TORQUE_SAT
    b.wire.q = 1.0
    assert faults_of(b.telemetry()) == Fault.TORQUE_SAT | Fault.TRACKING
    assert abs(b.wire.torque) == 1.0


def test_the_heartbeat_reports_a_fault_in_safe_hold_and_none_while_tracking() -> None:
    b = Board(JCConfig(e2e_fault_limit=1)).tracking()
    beats = []
    for _ in range(4):  # a second of commands, one a cycle
        beats += [d for d in b.ticks(50, b.cmd(0.5)) if d.name == "HB_JC_A1"]
    assert [d.values["FaultActive"] for d in beats] == [0] and beats[0].values["State"] == int(State.OPERATIONAL)
    b.tick(b.bad_cmd())  # SAFE_HOLD with no latched fault
    assert b.jc.state is State.SAFE_HOLD and b.jc.latched_faults == Fault.NONE
    beats = [d for d in b.ticks(int(1.0e9 // TICK)) if d.name == "HB_JC_A1"]
    assert [d.values["FaultActive"] for d in beats] == [1]


# -- the limits of setpoints and of the reference ------------------------------------------------------------------
def test_a_setpoint_exactly_at_the_jump_limit_is_taken_and_one_ulp_further_is_refused() -> None:
    b = Board().booted()  # reference held at 0.5; the jump limit is 0.5 rad/s × 0.25 s × 2 = 0.25 rad
    b.tick(b.cmd(0.75))  # 1e-6 rad is the setpoint's LSB: 0.75 and 0.750001 arrive exactly
    assert b.jc.stats.accepted == 1
    b = Board().booted()
    b.tick(b.cmd(0.750001))
    assert (b.jc.stats.accepted, dict(b.jc.stats.rejected)) == (0, {"jump": 1})


@pytest.mark.parametrize("top", [1.0, -1.0])
def test_a_setpoint_at_the_angle_limit_is_taken_and_one_lsb_past_it_is_refused(top: float) -> None:
    cfg = JCConfig(angle_limits_rad=(-1.0, 1.0))
    b = Board(cfg, q=top * 0.99).booted()
    b.tick(b.cmd(top))
    assert b.jc.stats.accepted == 1
    b = Board(cfg, q=top * 0.99).booted()
    b.tick(b.cmd(top * 1.000001))
    assert dict(b.jc.stats.rejected) == {"angle_limit": 1}


def test_a_setpoint_rate_at_the_limit_is_taken_and_one_lsb_more_is_refused() -> None:
    b = Board(JCConfig(rate_limit_rad_s=0.25)).booted()
    b.tick(b.cmd(0.5, v=-0.25))
    assert b.jc.stats.accepted == 1
    b.tick(b.cmd(0.5, v=0.250001))
    assert dict(b.jc.stats.rejected) == {"rate_limit": 1}


@pytest.mark.parametrize("top", [TOP, -TOP])
def test_a_joint_held_exactly_at_its_angle_limit_is_not_limited(top: float) -> None:
    b = Board(q=top).booted()
    b.ticks(10)
    assert (b.jc.q_ref, b.jc.v_ref, b.jc.stats.reference_limited) == (top, 0.0, 0)


@pytest.mark.parametrize("rate", [0.5, -0.5])
def test_a_reference_running_out_at_exactly_the_rate_limit_is_not_limited(rate: float) -> None:
    b = Board().booted()  # from rest at 0.5 to 0.5 ± 0.0625 at ±0.5 rad/s: the rate rises linearly to the limit
    b.tick(b.cmd(0.5 + rate / 8, v=rate))
    b.ticks(80)  # the segment (250 ms) and its run-out at the setpoint's rate
    assert (b.jc.v_ref, b.jc.a_ref, b.jc.stats.reference_limited) == (rate, 0.0, 0)


@pytest.mark.parametrize("top", [TOP, -TOP])
def test_a_reference_run_out_past_the_angle_limit_is_held_there_with_no_outward_rate(top: float) -> None:
    sign = 1.0 if top > 0 else -1.0
    b = Board(q=top - sign * 0.05).booted()
    b.tick(b.cmd(top, v=sign * 0.5))  # accepted: at the limit, moving out of it
    b.ticks(80)
    assert (b.jc.q_ref, b.jc.v_ref, b.jc.a_ref) == (top, 0.0, 0.0)
    assert b.jc.stats.reference_limited > 0


def test_a_reference_swinging_faster_than_the_rate_limit_moves_at_the_limit_and_no_faster() -> None:
    """Zig-zag setpoints inside every limit: the spline swings at up to 1.6 rad/s; the reference the PID follows
    moves at most 0.5 rad/s × 5 ms a tick, and reports that rate with the sign it moves in."""
    b = Board(q=0.3).booted()
    step = 0.5 * TICK * 1e-9
    bound = step * (1 + 1e-9) + 1e-15  # the JC's own 1e-9 for the spline's rounding, and this subtraction's
    cut: list[tuple[float, float]] = []
    swings = []
    for k in range(24):
        b.tick(b.sync(), b.cmd(0.3 + (0.12 if k % 2 else -0.12), v=0.5 if k % 2 else -0.5))
        for _ in range(49):
            before, q_before = b.jc.stats.reference_limited, b.jc.q_ref
            swings.append(abs(b.jc.segment.evaluate(b.t)[0] - q_before) / (TICK * 1e-9))
            b.tick()
            moved = b.jc.q_ref - q_before
            assert abs(moved) <= bound and abs(b.jc.v_ref) <= 0.5
            if b.jc.stats.reference_limited != before:
                assert b.jc.stats.reference_limited == before + 1  # one count a tick
                assert b.jc.a_ref == 0.0
                cut.append((moved, b.jc.v_ref))
    assert max(swings) > 1.0  # the spline itself did swing past the limit (else this proves nothing)
    assert cut and all(v == math.copysign(0.5, moved) for moved, v in cut if abs(moved) > step / 2)
    assert {v for _m, v in cut} == {0.5, -0.5}


# -- settings that reach the board -----------------------------------------------------------------------------------
def test_the_torque_limit_comes_from_the_config_else_the_drive_else_the_default() -> None:
    assert JointController("JC_A1", Wire(torque_limit_nm=30.0), JCConfig(torque_limit_nm=12.0)).torque_limit_nm == 12.0
    assert JointController("JC_A1", Wire(torque_limit_nm=30.0)).torque_limit_nm == 30.0
    assert JointController("JC_A1", Wire(torque_limit_nm=None)).torque_limit_nm == DEFAULT_TORQUE_LIMIT_NM == 80.0
    b = Board(JCConfig(torque_limit_nm=2.0)).booted()
    b.wire.q = 1.5
    b.tick()
    assert b.wire.torque == -2.0


def test_the_counter_tolerance_reaches_the_command_decoder_and_not_the_estop() -> None:
    b = Board(JCConfig(counter_tolerance=3)).booted()
    b.tick(b.cmd(0.5))
    b.cmd(0.5)
    b.cmd(0.5)  # two commands lost
    b.tick(b.cmd(0.5))
    assert b.jc.stats.accepted == 2  # a skip of 3 counts is within the tolerance
    db = cantools.database.load_file(str(dbc_path()), strict=True)  # an object of its own, not the cached default
    jc = JointController("JC_A2", Wire(), db=db)
    assert jc.codec.db is db and jc._estop_codec.db is db  # noqa: SLF001 - the board's two decoders
    assert jc.codec.node == "JC_A2" and jc._estop_codec.node == "JC_A2"  # noqa: SLF001


def test_the_last_sync_cycle_is_the_sync_frames_counter() -> None:
    b = Board()
    b.tick(b.sync())
    b.tick(b.sync())
    assert b.jc.last_sync_cycle == 2


def test_a_reference_exactly_at_an_angle_limit_is_not_past_it() -> None:
    jc = JointController("JC_A1", Wire(), JCConfig(angle_limits_rad=(-1.0, 1.0)))
    assert jc._cut(1.0, 0.9) == (1.0, 0.5, 0.0)  # noqa: SLF001 - too fast, not too far: the rate is cut
    assert jc._cut(-1.0, -0.9) == (-1.0, -0.5, 0.0)  # noqa: SLF001
    assert jc._cut(math.nextafter(1.0, 2.0), 0.3) == (1.0, 0.0, 0.0)  # noqa: SLF001
    assert jc._cut(math.nextafter(-1.0, -2.0), 0.3) == (-1.0, 0.3, 0.0)  # noqa: SLF001 - inward: kept


def test_a_corrupt_command_is_counted_while_booting_and_right_after_a_reset() -> None:
    b = Board()
    b.tick(b.bad_cmd())  # the very first frame
    b.booted().tick(b.cmd(0.5))
    b.tick(b.estop(True))
    b.tick(b.estop(False))
    b.tick(b.cmd(0.5, mode="RESET"))
    b.tick(b.bad_cmd())  # the first frame after the RESET
    assert dict(b.jc.stats.rejected) == {"bad_crc": 2} and b.jc.state is State.PRE_OPERATIONAL
    assert faults_of(b.telemetry()) == Fault.E2E


def test_a_repeated_or_skipped_command_counter_is_an_e2e_failure() -> None:
    b = Board().tracking()
    b.telemetry()
    frame = b.cmd(0.5)
    b.tick(frame)
    b.tick(frame)  # the same counter again
    assert dict(b.jc.stats.rejected) == {"repeated_counter": 1} and faults_of(b.telemetry()) == Fault.E2E
    b.cmd(0.5)  # lost on the way: the next frame skips a counter value
    b.tick(b.cmd(0.5))
    assert b.jc.stats.rejected["skipped_counter"] == 1 and faults_of(b.telemetry()) == Fault.E2E


def test_the_reference_obeys_the_rate_limit_at_every_tick_under_100_000_fuzzed_setpoints() -> None:
    """Issue 23: 100 000 seeded setpoints, each one the JC takes (inside the jump, angle and rate limits, measured
    from the reference it holds): zig-zags at the jump limit and the rate limit, random steps, runs into the angle
    limits. A planner at 40 Hz (25 ms, 5 ticks a setpoint) keeps it short; the limits scale with the period. At
    every tick the reference moves at most the rate limit's 2.5 mrad and reports a rate within it."""
    period = 25 * MS
    cfg = JCConfig(planner_period_ns=period, angle_limits_rad=(-1.0, 1.0))
    b = Board(cfg, q=0.0, wire=Wire(0.0, torque_limit_nm=1e6)).booted()
    # 0.025 rad, less the two ticks' motion the reference may make before the check (from the last tick's value)
    jump = cfg.rate_limit_rad_s * period * 1e-9 * cfg.jump_margin - 2 * 0.5 * TICK * 1e-9
    bound = 0.5 * TICK * 1e-9 * (1 + 1e-9) + 1e-15
    rng = np.random.default_rng(20_261_222)
    worst, taken, center = 0.0, 0, 0.0
    for k in range(100_000):
        ref = b.jc.q_ref
        if k % 100 == 0:
            center = ref
        if (k // 100) % 2 == 0:  # a zig-zag about the block's centre, ±0.9 of the jump, at ±the rate limit:
            sign = 1.0 if k % 2 else -1.0  # the spline swings at ~0.8 rad/s between them
            dq, v = center - ref + sign * 0.45 * jump, sign * 0.5
        elif k % 3 == 0:  # toward the nearer angle limit, as fast as allowed
            sign = 1.0 if ref >= 0 else -1.0
            dq, v = sign * jump, sign * 0.5
        else:  # anything allowed
            dq, v = rng.uniform(-jump, jump), rng.uniform(-0.5, 0.5)
        q_d = round(min(max(ref + dq, -1.0), 1.0), 6)  # on the setpoint's 1e-6 grid, inside the angle limits
        before = b.jc.stats.accepted
        for i in range(period // TICK):
            q_prev = b.jc.q_ref
            b.tick(b.cmd(q_d, float(v))) if i == 0 else b.tick()
            moved = abs(b.jc.q_ref - q_prev)
            worst = max(worst, moved)
            assert moved <= bound and abs(b.jc.v_ref) <= 0.5, (k, q_prev, b.jc.q_ref, b.jc.v_ref)
        taken += b.jc.stats.accepted - before
    assert b.jc.state is State.OPERATIONAL and taken > 99_000  # the setpoints were taken, not refused
    assert worst == pytest.approx(0.5 * TICK * 1e-9, rel=1e-6) and b.jc.stats.reference_limited > 10_000


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_reference_far_off_is_approached_one_tick_at_the_rate_limit_and_counted(sign: float) -> None:
    from firmware_sim.spline import HermiteSegment

    b = Board().booted()  # held at 0.5
    step = b.jc._max_step  # noqa: SLF001 - the limit under test
    b.jc.segment = HermiteSegment.hold(b.t, 0.5 + sign * 0.1)  # a reference 0.1 rad away, as a jump would put it
    b.tick()
    assert (b.jc.q_ref, b.jc.v_ref, b.jc.a_ref, b.jc.stats.reference_limited) == (0.5 + sign * step, sign * 0.5,
                                                                                  0.0, 1)
    b.jc.segment = HermiteSegment.hold(b.t, b.jc.q_ref + sign * step)  # exactly one tick's limit away: not cut
    b.tick()
    assert (b.jc.v_ref, b.jc.stats.reference_limited) == (0.0, 1)
