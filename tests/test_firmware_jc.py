"""The joint-controller firmware on a single-joint rig: states, E2E acceptance, tracking, watchdog, telemetry."""

from __future__ import annotations

import math

import can
import pytest

from dualarm_hil.bus import Codec, Decoded, E2ESender, load_database
from dualarm_hil.component import Component
from firmware_sim import Fault, JCConfig, JointController, Mode, SingleJointRig, State
from firmware_sim.states import FAULT_SIGNALS

MS = 1_000_000
TICK = 5 * MS
CYCLE = 250 * MS
RATE_5DEG = math.radians(5.0)


class Bench:
    """A JC on a rig, a planner codec sending SYNC at each cycle start and the JC's command 40 ms later."""

    def __init__(self, inertia=1.0, config=None, node="JC_A1", q0=0.3, torque_limit=30.0):
        self.rig = SingleJointRig(inertia=inertia, damping=0.5, torque_limit_nm=torque_limit, q0=q0)
        self.jc = JointController(node, self.rig, config)
        self.planner = Codec(node="PLANNER")
        self.sender = E2ESender(self.planner, f"JC_CMD_{node[3:]}")
        self.estop = E2ESender(self.planner, "ESTOP")
        self.t = 0
        self.cycle = 0
        self.sent: list[can.Message] = []
        self.max_err = 0.0

    def sync(self) -> can.Message:
        self.cycle += 1
        return self.planner.encode("SYNC", {"CycleCounter": self.cycle, "PlannerTime": self.t / 1e9},
                                   timestamp=self.t / 1e9)

    def cmd(self, angle, rate, mode="TRACK") -> can.Message:
        return self.sender.encode({"Mode": mode, "AngleSetpoint": angle, "RateSetpoint": rate},
                                  timestamp=self.t / 1e9)

    def run(self, seconds, setpoint=None, mode="TRACK", extra=None, measure_after=None):
        """Step for ``seconds``; ``setpoint(t_s)`` gives (angle, rate) for the command of each cycle."""
        for _ in range(int(round(seconds * 1e9 / TICK))):
            rx = []
            if self.t % CYCLE == 0:
                rx.append(self.sync())
            if setpoint is not None and self.t % CYCLE == 40 * MS:
                rx.append(self.cmd(*setpoint(self.t / 1e9), mode=mode))
            if extra is not None:
                rx += extra(self.t)
            self.sent += self.jc.step(self.t, rx)
            if measure_after is not None and self.t >= measure_after * 1e9:
                self.max_err = max(self.max_err, abs(self.jc.q_ref - self.rig.q))
            for _ in range(5):
                self.rig.advance(0.001)
            self.t += TICK

    def step(self, rx):
        self.sent += self.jc.step(self.t, rx)
        for _ in range(5):
            self.rig.advance(0.001)
        self.t += TICK

    def telemetry(self):
        rx = Codec(node="PLANNER")
        return [d for d in (rx.decode(m) for m in self.sent) if isinstance(d, Decoded) and d.name.startswith("JC_")]


def ramp(q0, rate, lead=0.25 + 0.21):
    """The planner's setpoint at a cycle: the ramp's state one sample time ahead (commands go out at +40 ms)."""
    return lambda t: (q0 + rate * (t + lead), rate)


# --- contract ---------------------------------------------------------------------------------------------------

def test_jc_is_a_200_hz_component_named_after_its_node():
    jc = JointController("JC_B3", SingleJointRig())
    assert isinstance(jc, Component)
    assert (jc.name, jc.period_ns, jc.phase_ns) == ("JC_B3", 5 * MS, 0)
    with pytest.raises(ValueError, match="not a joint-controller node"):
        JointController("JC_C1", SingleJointRig())


def test_firmware_numbers_agree_with_the_dbc():
    db = load_database()
    tlm = db.get_message_by_name("JC_TLM_A1")
    assert {int(k): str(v) for k, v in tlm.get_signal_by_name("State").choices.items()} == \
        {s.value: s.name for s in State}
    mode = db.get_message_by_name("JC_CMD_A1").get_signal_by_name("Mode")
    assert {int(k): str(v) for k, v in mode.choices.items()} == {m.value: m.name for m in Mode}
    fault_signals = {s.name for s in tlm.signals if s.name.startswith("Fault")}
    assert set(FAULT_SIGNALS.values()) == fault_signals


def test_clock_drift_changes_the_tick_but_not_the_firmware_time():
    cfg = JCConfig(clock_drift_ppm=100.0)
    jc = JointController("JC_A1", SingleJointRig(), cfg)
    assert jc.period_ns == 5_000_500
    for k in range(4):
        jc.step(k * jc.period_ns, [])
    assert jc._local_ns == 3 * 5 * MS


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="activation"):
        JCConfig(activation="later")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="stream_period_ns"):
        JCConfig(stream_period_ns=7 * MS)


# --- state machine ----------------------------------------------------------------------------------------------

def test_boot_then_pre_operational_with_a_heartbeat_and_no_torque_while_booting():
    b = Bench()
    b.step([])
    assert b.jc.state is State.BOOT and b.jc.torque == 0.0
    hb = Codec(node="PLANNER").decode(b.sent[0])
    assert hb.name == "HB_JC_A1" and hb.values["State"] == State.BOOT
    b.run(0.02)
    assert b.jc.state is State.PRE_OPERATIONAL
    assert b.jc.stats.transitions[0][1:] == (State.BOOT, State.PRE_OPERATIONAL, "boot complete")


def test_pre_operational_holds_the_joint_against_a_disturbance():
    b = Bench(inertia=2.0)
    b.run(0.05)
    b.rig.disturbance = 5.0
    b.run(3.0)
    assert b.jc.state is State.PRE_OPERATIONAL
    assert b.rig.q == pytest.approx(0.3, abs=1e-4)
    assert b.rig.v == pytest.approx(0.0, abs=1e-4)


def test_track_command_moves_pre_operational_to_operational():
    b = Bench()
    b.run(0.5, setpoint=lambda t: (0.3, 0.0))
    assert b.jc.state is State.OPERATIONAL
    assert [tr[2] for tr in b.jc.stats.transitions] == [State.PRE_OPERATIONAL, State.OPERATIONAL]


def test_idle_returns_to_pre_operational_and_hold_stops_in_operational():
    b = Bench()
    b.run(1.0, setpoint=ramp(0.3, RATE_5DEG))
    b.run(1.0, setpoint=lambda t: (0.0, 0.0), mode="HOLD")
    assert b.jc.state is State.OPERATIONAL and b.rig.v == pytest.approx(0.0, abs=1e-3)
    held = b.rig.q
    b.run(0.5, setpoint=lambda t: (0.0, 0.0), mode="IDLE")
    assert b.jc.state is State.PRE_OPERATIONAL and b.rig.q == pytest.approx(held, abs=1e-3)


# --- tracking -----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("inertia", [0.3, 1.0, 2.5, 5.0])
def test_tracks_a_4_hz_ramp_at_5_deg_s_within_1e_3_rad(inertia):
    b = Bench(inertia=inertia)
    b.run(0.25)
    b.run(6.0, setpoint=ramp(0.3, RATE_5DEG), measure_after=2.0)
    assert b.jc.state is State.OPERATIONAL
    assert b.max_err < 1e-3
    # each command is reached one period after it is received: the reference runs 0.46 - 0.25 s ahead of time
    assert b.rig.q == pytest.approx(0.3 + RATE_5DEG * (b.t / 1e9 + 0.21), abs=2e-3)


@pytest.mark.parametrize("inertia", [0.3, 5.0])
def test_tracks_a_4_hz_sampled_sine_with_bounded_error(inertia):
    amp, w = 0.2, 2 * math.pi / 8.0  # 0.157 rad/s peak rate

    def sine(t):
        tt = t + 0.46
        return 0.3 + amp * math.sin(w * tt), amp * w * math.cos(w * tt)

    b = Bench(inertia=inertia)
    b.run(0.25)
    b.run(10.0, setpoint=sine, measure_after=2.5)
    assert b.max_err < 5e-3
    assert b.jc.stats.accepted == 40 and not b.jc.stats.rejected


def test_next_sync_activation_waits_for_the_sync():
    b = Bench(config=JCConfig(activation="next_sync"))
    b.run(0.25)
    b.step([b.cmd(0.31, 0.0)])
    q_before = b.jc.q_ref
    b.run(0.2)  # no SYNC yet (t < 0.25 s after the last one): still holding
    assert b.jc.state is State.OPERATIONAL and b.jc.q_ref == pytest.approx(q_before, abs=1e-12)
    b.run(0.3)  # the SYNC at 0.5 s starts the spline towards 0.31
    assert b.jc.q_ref == pytest.approx(0.31, abs=1e-4)


# --- watchdog -----------------------------------------------------------------------------------------------------

def test_watchdog_decelerates_holds_and_reports_when_setpoints_stop():
    cfg = JCConfig(watchdog_periods=3.0, stop_decel_rad_s2=0.5)
    b = Bench(config=cfg)
    b.run(0.25)
    b.run(3.0, setpoint=ramp(0.3, 0.2))
    assert b.jc.state is State.OPERATIONAL and b.rig.v == pytest.approx(0.2, abs=2e-3)
    t_last = b.t - CYCLE + 40 * MS  # the last command
    b.run(0.45)
    assert b.jc.state is State.OPERATIONAL  # 0.66 s < 3 periods since the last command
    b.run(0.15)
    assert b.jc.state is State.SAFE_HOLD and b.jc.faults & Fault.WATCHDOG
    trip = b.jc.stats.transitions[-1]
    assert trip[3] == "watchdog" and 0.75e9 < trip[0] - t_last <= 0.75e9 + TICK
    peak_decel = 0.0
    prev_v = b.rig.v
    for _ in range(100):
        b.run(0.01)
        peak_decel = max(peak_decel, abs(b.rig.v - prev_v) / 0.01)
        prev_v = b.rig.v
    assert peak_decel < 0.7  # a smooth stop at about the configured 0.5 rad/s², not a jerk
    assert b.rig.v == pytest.approx(0.0, abs=1e-3)
    held = b.rig.q
    b.run(2.0)
    assert b.rig.q == pytest.approx(held, abs=1e-4)
    last = b.telemetry()[-1]
    assert last.values["State"] == State.SAFE_HOLD and last.values["FaultWatchdog"] == 1


def test_reset_leaves_safe_hold_and_a_track_resumes():
    b = Bench(config=JCConfig(watchdog_periods=2.0))
    b.run(0.25)
    b.run(1.0, setpoint=lambda t: (0.3, 0.0))
    b.run(1.0)
    assert b.jc.state is State.SAFE_HOLD
    b.run(0.5, setpoint=lambda t: (0.3, 0.0))  # TRACK is ignored in SAFE_HOLD
    assert b.jc.state is State.SAFE_HOLD and b.jc.stats.ignored["in SAFE_HOLD"] == 2
    b.run(0.25, setpoint=lambda t: (0.0, 0.0), mode="RESET")
    assert b.jc.state is State.PRE_OPERATIONAL and not b.jc.faults
    b.run(0.5, setpoint=lambda t: (0.3, 0.0))
    assert b.jc.state is State.OPERATIONAL


# --- E2E and setpoint acceptance ------------------------------------------------------------------------------------

def _unsent(b: Bench, angle: float) -> can.Message:
    """A command carrying the sender's next counter without advancing it (as if the sender's copy were lost)."""
    return b.planner.encode("JC_CMD_A1", {"Mode": 1, "AngleSetpoint": angle, "RateSetpoint": 0.0},
                            counter=b.sender.counter.value)


def _corrupt(msg: can.Message) -> can.Message:
    data = bytearray(msg.data)
    data[3] ^= 0x04
    return can.Message(arbitration_id=msg.arbitration_id, data=data, is_extended_id=False)


def test_only_its_own_command_id_is_taken():
    b = Bench()
    b.run(0.25)
    other = E2ESender(b.planner, "JC_CMD_A2")
    b.step([other.encode({"Mode": "TRACK", "AngleSetpoint": 0.35, "RateSetpoint": 0.0})])
    b.run(0.5)
    assert b.jc.state is State.PRE_OPERATIONAL and b.jc.stats.filtered == 1 and b.jc.stats.accepted == 0


def test_a_bad_crc_is_rejected_reported_and_not_applied():
    b = Bench()
    b.run(0.5, setpoint=lambda t: (0.3, 0.0))
    b.step([_corrupt(b.cmd(0.32, 0.0))])
    assert b.jc.stats.rejected["bad_crc"] == 1
    assert b.jc.fault_flags & Fault.E2E
    b.run(0.3)
    assert b.jc.q_ref == pytest.approx(0.3, abs=1e-9)
    tlm = [d for d in b.telemetry() if d.name == "JC_TLM_A1"]
    assert tlm[-1].values["FaultE2E"] == 1  # reported in the next telemetry frame
    b.run(0.3)
    assert [d for d in b.telemetry() if d.name == "JC_TLM_A1"][-1].values["FaultE2E"] == 0


def test_repeated_and_skipped_counters_are_rejected():
    b = Bench()
    b.run(0.3, setpoint=lambda t: (0.3, 0.0))
    frame = b.cmd(0.3, 0.0)
    b.step([frame])
    b.step([frame])
    b.cmd(0.3, 0.0)  # lost on the way
    b.step([b.cmd(0.3, 0.0)])
    assert b.jc.stats.rejected == {"repeated_counter": 1, "skipped_counter": 1}


def test_consecutive_e2e_failures_put_the_jc_in_safe_hold():
    b = Bench(config=JCConfig(e2e_fault_limit=3))
    b.run(0.5, setpoint=lambda t: (0.3, 0.0))
    for _ in range(2):
        b.step([_corrupt(_unsent(b, 0.3))])  # corrupted on the wire: the good copy's counter comes next
    b.step([b.cmd(0.3, 0.0)])  # a good frame in between restarts the count
    assert b.jc.state is State.OPERATIONAL
    for _ in range(3):
        b.step([_corrupt(_unsent(b, 0.3))])
    assert b.jc.state is State.SAFE_HOLD and "E2E" in b.jc.stats.transitions[-1][3]


def test_setpoint_beyond_the_rate_limit_or_jump_is_rejected_and_not_applied():
    cfg = JCConfig(rate_limit_rad_s=0.3, jump_margin=2.0)  # largest jump 0.3 * 0.25 * 2 = 0.15 rad
    b = Bench(config=cfg)
    b.run(0.5, setpoint=lambda t: (0.3, 0.0))
    b.step([b.cmd(0.3, 0.35)])
    b.step([b.cmd(0.46, 0.0)])
    assert b.jc.stats.rejected == {"rate_limit": 1, "jump": 1}
    assert b.jc.fault_flags & Fault.SETPOINT and b.jc.state is State.OPERATIONAL
    b.run(0.3)
    assert b.jc.q_ref == pytest.approx(0.3, abs=1e-9)
    b.step([b.cmd(0.44, 0.0)])  # within the allowed jump
    assert b.jc.stats.accepted == 3
    b.step([b.cmd(3.0, 0.0)])
    b.step([b.cmd(3.0, 0.0)])
    b.step([b.cmd(3.0, 0.0)])
    assert b.jc.state is State.SAFE_HOLD and "rejected setpoints" in b.jc.stats.transitions[-1][3]


def test_estop_forces_safe_hold_and_reset_waits_for_release():
    b = Bench()
    b.run(0.5, setpoint=lambda t: (0.3, 0.0))
    b.step([b.estop.encode({"Reason": "OPERATOR", "Active": "STOP"})])
    assert b.jc.state is State.SAFE_HOLD and b.jc.faults & Fault.ESTOP
    b.step([b.cmd(0.3, 0.0, mode="RESET")])
    assert b.jc.state is State.SAFE_HOLD and b.jc.stats.ignored["RESET refused"] == 1
    b.estop.encode({"Reason": "OPERATOR", "Active": "STOP"})  # a lost e-stop frame: the gap is no reason to refuse
    b.step([b.estop.encode({"Reason": "NONE", "Active": "RELEASE"})])
    assert not b.jc.estop_active and b.jc.state is State.SAFE_HOLD
    b.step([b.cmd(0.3, 0.0, mode="RESET")])
    assert b.jc.state is State.PRE_OPERATIONAL


def test_estop_during_boot_holds_where_the_joint_is():
    b = Bench(q0=-1.2)
    b.step([b.estop.encode({"Reason": "TEST", "Active": "STOP"})])
    b.run(1.0)
    assert b.jc.state is State.SAFE_HOLD and b.rig.q == pytest.approx(-1.2, abs=1e-4)


def test_invalid_encoder_reading_cuts_the_torque_and_is_reported():
    class DeadEncoder(SingleJointRig):
        def read_encoder(self):
            return math.nan, 0.0

    rig = DeadEncoder()
    jc = JointController("JC_A1", rig)
    out = jc.step(0, [])
    assert jc.state is State.SAFE_HOLD and jc.faults & Fault.ENCODER and rig.torque == 0.0
    assert Codec(node="PLANNER").decode(out[0]).values["FaultActive"] == 1


# --- telemetry ------------------------------------------------------------------------------------------------------

def test_telemetry_answers_each_sync_with_the_measured_state():
    b = Bench()
    b.run(2.0, setpoint=ramp(0.3, RATE_5DEG))
    tlm = [d for d in b.telemetry() if d.name == "JC_TLM_A1"]
    assert len(tlm) == 8  # one per SYNC
    assert tlm[-1].values["State"] == State.OPERATIONAL
    assert tlm[-1].values["Rate"] == pytest.approx(RATE_5DEG, abs=1e-3)
    # at a steady rate the drive only overcomes the rig's viscous damping: 0.5 N·m·s/rad × 5°/s = 0.0436 N·m,
    # reported at the DBC's 0.01 N·m resolution (and the PID's small correction on top)
    assert tlm[-1].values["Torque"] == pytest.approx(0.5 * RATE_5DEG, abs=0.011)
    assert tlm[-1].timestamp == pytest.approx(1.75)


def test_telemetry_can_also_stream_at_200_hz():
    b = Bench(config=JCConfig(stream_period_ns=5 * MS))
    b.run(0.5)
    assert len([d for d in b.telemetry() if d.name == "JC_TLM_A1"]) == 100


def test_two_controllers_share_no_state_and_are_deterministic():
    a, b = Bench(), Bench()
    other = Bench(node="JC_B6")
    a.run(2.0, setpoint=ramp(0.3, RATE_5DEG))
    other.run(1.0)
    b.run(2.0, setpoint=ramp(0.3, RATE_5DEG))
    assert [bytes(m.data) for m in a.sent] == [bytes(m.data) for m in b.sent]
    assert other.jc.state is State.PRE_OPERATIONAL and other.jc.stats.accepted == 0


# --- the reference stays inside the joint's limits ------------------------------------------------------------------

def test_the_reference_never_leaves_the_angle_limit_when_the_planner_falls_silent_at_it():
    """A ramp at +0.5 rad/s up to 2π, then no more commands: the spline's constant-rate run-out would carry the
    reference past 2π until the watchdog stops it; it is held at 2π."""
    top = 2.0 * math.pi
    b = Bench(q0=top - 0.9)
    refs = []
    for _ in range(int(3.5 * 1e9 / TICK)):  # commands for 1.6 s, then planner silence (the watchdog trips)
        rx = []
        if b.t % CYCLE == 0:
            rx.append(b.sync())
        if b.t % CYCLE == 40 * MS and b.t < 1.6e9:
            # a ramp at the rate limit, begun from rest within it (its first setpoint a quarter-period's way off)
            q_d = top - 0.9 + 0.0625 + 0.5 * (b.t / 1e9 - 0.04)
            rx.append(b.cmd(min(q_d, top), 0.5 if q_d < top else 0.0))
        b.step(rx)
        refs.append(b.jc.q_ref)
    assert b.jc.stats.rejected == {}  # every setpoint was accepted: the limit is the reference's, not a rejection
    assert max(refs) <= top and b.jc.stats.reference_limited > 0
    assert b.rig.q <= top + 0.01  # the joint stops at the limit, within its tracking error


def test_a_jc_stopped_at_its_angle_limit_takes_setpoints_back_from_it_after_a_reset():
    """Ramp to 2π, planner silence (the watchdog stops the JC in SAFE_HOLD at the limit), RESET, then setpoints
    leading back from where the joint stands: each is accepted. The spline had run out to 6.76 rad behind the
    reference held at 2π; when the stop, the new segment and the jump check still started from that raw spline,
    every such setpoint was refused as a jump (0.48 rad away) and the JC could never be brought back (found while
    building the frame fuzz test, issue 13 item 9)."""
    top = 2.0 * math.pi
    b = Bench(q0=top - 0.9)
    for _ in range(int(3.5 * 1e9 / TICK)):  # as in the test above: commands for 1.6 s, then silence
        rx = []
        if b.t % CYCLE == 0:
            rx.append(b.sync())
        if b.t % CYCLE == 40 * MS and b.t < 1.6e9:
            q_d = top - 0.9 + 0.0625 + 0.5 * (b.t / 1e9 - 0.04)  # as in the test above
            rx.append(b.cmd(min(q_d, top), 0.5 if q_d < top else 0.0))
        b.step(rx)
    assert b.jc.state is State.SAFE_HOLD and b.jc.q_ref == top
    b.step([b.cmd(0.0, 0.0, mode="RESET")])
    assert b.jc.state is State.PRE_OPERATIONAL
    back = b.rig.q
    for _ in range(8):  # back from the limit at -0.2 rad/s, one setpoint per cycle
        back -= 0.05
        b.step([b.sync(), b.cmd(back, -0.2)])
        for _ in range(CYCLE // TICK - 1):
            b.step([])
    assert "jump" not in b.jc.stats.rejected
    assert b.jc.state is State.OPERATIONAL and b.rig.q == pytest.approx(back, abs=0.02)


def test_zig_zag_setpoints_inside_every_limit_give_a_reference_rate_within_the_rate_limit():
    """Setpoints alternating ±0.12 rad about 0.3 with rate ±0.5 rad/s (each within every limit and the jump
    check) make the cubic spline swing faster than 0.5 rad/s between them (1.69 rad/s before the limit)."""
    b = Bench()
    k = [0]

    def zig(_t):
        k[0] += 1
        return (0.3 + (0.12 if k[0] % 2 else -0.12), 0.5 if k[0] % 2 else -0.5)

    rates = []
    for _ in range(int(3.0 * 1e9 / TICK)):
        rx = []
        if b.t % CYCLE == 0:
            rx.append(b.sync())
        if b.t % CYCLE == 40 * MS:
            rx.append(b.cmd(*zig(b.t / 1e9)))
        b.step(rx)
        rates.append(abs(b.jc.v_ref))
    assert max(rates) <= 0.5 + 1e-12
    assert b.jc.stats.reference_limited > 0  # the limit did cut the spline (the check is not vacuous)


# --- every frame counted once ---------------------------------------------------------------------------------------

def test_every_frame_the_jc_receives_is_counted_exactly_once():
    """Accepted setpoints, rejections by reason, ignored commands, filtered IDs and the frames it took (SYNC, ESTOP,
    HOLD, IDLE, RESET: ``stats.taken``) add up to every frame received, so a fuzz test can balance the books; before
    ``taken``, a decoded SYNC, ESTOP, HOLD, IDLE or successful RESET was counted nowhere."""
    b = Bench()
    for _ in range(3):
        b.step([])  # through BOOT (10 ms), no frame
    bad_crc = b.cmd(0.3, 0.0)
    bad_crc.data[0] ^= 0x5A
    short_sync = b.sync()
    short_sync.data, short_sync.dlc = short_sync.data[:5], 5
    other = Codec(node="JC_B6").encode("HB_JC_B6", {"State": 1, "FaultActive": 0})
    frames = [b.sync(), b.cmd(0.3, 0.0), b.cmd(0.3, 0.0, mode="HOLD"), b.cmd(0.3, 0.0, mode="IDLE"), bad_crc,
              short_sync, other, b.estop.encode({"Reason": 1, "Active": "STOP"}), b.cmd(0.3, 0.0),
              b.estop.encode({"Reason": 0, "Active": "RELEASE"}), b.cmd(0.3, 0.0, mode="RESET")]
    for frame in frames:
        b.step([frame])
    st, jc = b.jc.stats, b.jc
    assert st.taken == {"SYNC": 1, "HOLD": 1, "IDLE": 1, "ESTOP": 2, "RESET": 1}
    assert (st.accepted, st.filtered, dict(st.ignored)) == (1, 1, {"in SAFE_HOLD": 1})
    assert dict(jc.codec.rejections) == {"bad_crc": 1, "wrong_dlc": 1}  # the command's and the SYNC's
    setpoint_rejections = sum(st.rejected[problem] for problem in ("rate_limit", "angle_limit", "jump"))
    counted = (st.accepted + setpoint_rejections + st.filtered + sum(st.ignored.values()) + sum(st.taken.values())
               + sum(jc.codec.rejections.values()) + sum(jc._estop_codec.rejections.values()))
    assert counted == len(frames)
