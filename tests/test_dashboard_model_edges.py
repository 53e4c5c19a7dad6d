"""The dashboard model at the edges of its input: a SYNC counter that goes back (planner restart, 24-bit wrap, a
late SYNC), telemetry that arrives before any command, and frames whose timestamps are out of order."""

from __future__ import annotations

import can
import pytest
from test_dashboard_model import tlm

from dualarm_hil.bus import Codec, E2ESender
from dualarm_hil.dashboard import DashboardModel

ANGLE_LSB = 1e-5  # dbc: JC_TLM_*.Angle scale 1e-05
SETPOINT_LSB = 1e-6  # dbc: JC_CMD_*.AngleSetpoint scale 1e-06
STALE_S = 2.5 * 0.25  # DEFAULT_STALE_FACTOR × GenMsgCycleTime 250 ms of JC_TLM_*, JC_CMD_* and SYNC
COUNTER_WRAP = 1 << 24  # dbc: SYNC.CycleCounter 0|24 [0|16777215]


@pytest.fixture()
def codec() -> Codec:
    return Codec(node=None)


def sync(codec: Codec, counter: int, t: float) -> can.Message:
    return codec.encode("SYNC", {"CycleCounter": counter, "PlannerTime": t}, timestamp=t)


def command(sender: E2ESender, setpoint: float, t: float) -> can.Message:
    return sender.encode({"Mode": "TRACK", "AngleSetpoint": setpoint, "RateSetpoint": 0.0}, timestamp=t)


# ---- a SYNC counter that goes back ---------------------------------------------------------------------------------

def test_a_planner_restart_measures_the_rate_afresh_from_the_new_counter_and_counts_no_gap(codec: Codec) -> None:
    m = DashboardModel(codec)
    for k, t in ((10, 2.5), (11, 2.75), (12, 3.0)):
        m.absorb(sync(codec, k, t))
    assert m.view().planner_rate_hz == pytest.approx(4.0)  # (12 − 10) cycles / (3.0 − 2.5) s
    m.absorb(sync(codec, 0, 3.5))  # the planner restarted: counter 0, one cycle later
    view = m.view()
    assert view.planner_rate_hz is None  # one SYNC since the restart: no rate yet (not (0 − 10)/(3.5 − 2.5) = −10)
    assert view.sync_gaps == 0 and int(view.sync["CycleCounter"]) == 0 and not view.sync.stale
    m.absorb(sync(codec, 1, 3.75))
    assert m.view().planner_rate_hz == pytest.approx(4.0)  # (1 − 0) / (3.75 − 3.5), the old SYNCs forgotten
    m.absorb(sync(codec, 3, 4.25))  # SYNC 2 lost after the restart: counted from the new counter
    view = m.view()
    assert view.sync_gaps == 1 and view.planner_rate_hz == pytest.approx(4.0)  # (3 − 0) / (4.25 − 3.5)
    assert view.absorbed == view.decoded == 6 and view.bus.rejections == {}


def test_a_cycle_counter_wrapping_at_24_bits_counts_no_lost_sync_and_the_rate_reads_4_hz_after_it(
        codec: Codec) -> None:
    m = DashboardModel(codec)
    counters = (COUNTER_WRAP - 3, COUNTER_WRAP - 2, COUNTER_WRAP - 1, 0, 1)  # 16777213 … 16777215, 0, 1
    for i, k in enumerate(counters):
        m.absorb(sync(codec, k, 0.25 * i))
    view = m.view()
    assert view.sync_gaps == 0  # every step is +1 modulo 2²⁴
    assert view.planner_rate_hz == pytest.approx(4.0)  # not (1 − 16777213) / 1.0 s
    assert int(view.sync["CycleCounter"]) == 1 and view.decoded == 5


def test_a_late_sync_with_a_lower_counter_is_shown_and_keeps_the_rate(codec: Codec) -> None:
    m = DashboardModel(codec)
    m.absorb(sync(codec, 3, 0.75))
    m.absorb(sync(codec, 4, 1.0))
    assert m.view().planner_rate_hz == pytest.approx(4.0)
    m.absorb(sync(codec, 3, 0.75))  # SYNC 3 again, stamped 0.75 s, arriving after SYNC 4 (a merged log)
    view = m.view()
    assert view.planner_rate_hz == pytest.approx(4.0) and view.sync_gaps == 0  # not a restart
    assert int(view.sync["CycleCounter"]) == 3 and view.sync.age == pytest.approx(0.25)  # the last received
    assert view.now == 1.0  # "now" is the newest timestamp seen: it does not go back with the late frame


# ---- telemetry before any command ----------------------------------------------------------------------------------

def test_telemetry_before_any_command_shows_no_setpoint_no_mode_and_no_tracking_error(codec: Codec) -> None:
    m = DashboardModel(codec)
    m.absorb(tlm(codec, "A1", 0.255, 0.9))
    view = m.view()
    a1 = view.joints[0]
    assert a1.tlm is not None and a1.tlm["Angle"] == pytest.approx(0.9, abs=ANGLE_LSB)
    assert a1.cmd is None and a1.mode is None and a1.error is None  # no 0.9 − 0 error against a missing setpoint
    assert a1.state == "OPERATIONAL" and a1.faults == () and not a1.tlm.stale
    assert all(j.tlm is None and j.cmd is None and j.error is None for j in view.joints[1:])
    assert set(view.readings) == {"JC_TLM_A1"} and view.decoded == 1

    cmd = E2ESender(codec, "JC_CMD_A1")
    m.absorb(command(cmd, 1.0, 0.29))  # the first command comes after that telemetry was sent
    a1 = m.view().joints[0]
    assert a1.error is None  # that setpoint was not in effect at 0.255 s
    assert a1.mode == "TRACK" and a1.cmd is not None and a1.cmd["AngleSetpoint"] == pytest.approx(1.0)

    # each reading goes stale on its own: at 0.9 s the telemetry is 0.645 s old (> 0.625), the command 0.61 s
    assert not m.view(0.85).joints[0].tlm.stale  # 0.595 s
    late = m.view(0.9).joints[0]
    assert late.tlm.stale and late.tlm.age == pytest.approx(0.645) and not late.cmd.stale

    m.absorb(tlm(codec, "A1", 0.905, 0.95))  # the next telemetry: now there is a setpoint in effect
    assert m.view().joints[0].error == pytest.approx(0.95 - 1.0, abs=ANGLE_LSB + SETPOINT_LSB)


# ---- out-of-order timestamps ---------------------------------------------------------------------------------------

def test_a_late_frame_with_an_older_timestamp_becomes_the_reading_with_its_own_age(codec: Codec) -> None:
    m = DashboardModel(codec)
    m.absorb(tlm(codec, "B2", 1.0, 0.5))
    m.absorb(tlm(codec, "B2", 0.7, 0.4))  # received after the 1.0 s frame, stamped 0.3 s earlier
    view = m.view()
    assert view.now == 1.0 and view.first_t == 1.0  # the newest timestamp; the first frame absorbed
    b2 = view.joints[7].tlm
    assert b2["Angle"] == pytest.approx(0.4, abs=ANGLE_LSB)  # the last received frame is the reading
    assert b2.age == pytest.approx(0.3) and not b2.stale  # 1.0 − 0.7
    assert m.view(1.4).joints[7].tlm.stale  # 0.7 s old by its own timestamp: > 0.625
    assert view.absorbed == view.decoded == 2 and view.bus.rejections == {}


def test_a_late_telemetry_older_than_the_last_command_leaves_the_tracking_error_as_it_was(codec: Codec) -> None:
    m = DashboardModel(codec)
    cmd = E2ESender(codec, "JC_CMD_A1")
    m.absorb(command(cmd, 1.0, 0.04))
    m.absorb(tlm(codec, "A1", 0.255, 0.9))
    m.absorb(command(cmd, 2.0, 0.29))
    assert m.view().joints[0].error == pytest.approx(-0.1, abs=ANGLE_LSB + SETPOINT_LSB)  # 0.9 − 1.0
    m.absorb(tlm(codec, "A1", 0.28, 0.95))  # stamped before the 0.29 s command, received after it
    a1 = m.view().joints[0]
    # the setpoint in effect at 0.28 s (1.0) is no longer kept, and 2.0 was not yet in effect: the error stays
    # at 0.9 − 1.0, not 0.95 − 2.0 = −1.05, while the telemetry shown is the late frame's
    assert a1.error == pytest.approx(-0.1, abs=ANGLE_LSB + SETPOINT_LSB)
    assert a1.tlm["Angle"] == pytest.approx(0.95, abs=ANGLE_LSB)
    m.absorb(tlm(codec, "A1", 0.505, 1.8))
    assert m.view().joints[0].error == pytest.approx(1.8 - 2.0, abs=ANGLE_LSB + SETPOINT_LSB)


def test_a_frame_stamped_after_the_views_now_has_age_zero_and_is_not_stale(codec: Codec) -> None:
    m = DashboardModel(codec)
    m.absorb(tlm(codec, "A3", 1.0, 0.1))
    r = m.view(0.8).joints[2].tlm
    assert r.age == 0.0 and not r.stale  # max(0, 0.8 − 1.0): never a negative age


def test_a_late_frame_inside_the_statistics_window_counts_in_the_bus_rates(codec: Codec) -> None:
    m = DashboardModel(codec)
    late = tlm(codec, "A1", 0.5, 0.1)
    m.absorb(tlm(codec, "B2", 1.0, 0.5))
    m.absorb(late)  # stamped 0.5 s, received after the 1.0 s frame
    bus = m.view(1.0).bus  # window (0, 1]: both frames
    assert bus.frames_per_s == 2.0
    assert bus.by_id == {codec.frame_id("JC_TLM_B2"): 1.0, late.arbitration_id: 1.0}
    assert bus.families == (("JC_TLM_*", 2, 2.0),)  # one family: 2 IDs, 2 frames in the 1 s window
    assert m.view(2.0).bus.frames_per_s == 0.0  # window (1, 2]: both have left it


def test_reordered_syncs_count_no_gap_and_a_late_one_takes_its_gap_back(codec: Codec) -> None:
    m = DashboardModel(codec)
    for k, t in ((3, 0.75), (4, 1.0), (3, 0.75), (5, 1.25)):  # a late 3 between 4 and 5: nothing was lost
        m.absorb(sync(codec, k, t))
    assert m.view().sync_gaps == 0
    m = DashboardModel(codec)
    m.absorb(sync(codec, 3, 0.75))
    m.absorb(sync(codec, 5, 1.25))
    assert m.view().sync_gaps == 1  # 4 missing so far
    m.absorb(sync(codec, 4, 1.0))  # ... it was only late
    m.absorb(sync(codec, 6, 1.5))
    view = m.view()
    assert view.sync_gaps == 0 and view.planner_rate_hz == pytest.approx(4.0)  # (6 − 3) / (1.5 − 0.75)


def test_a_sync_lost_at_the_24_bit_wrap_is_counted(codec: Codec) -> None:
    m = DashboardModel(codec)
    for i, k in enumerate((COUNTER_WRAP - 2, COUNTER_WRAP - 1)):
        m.absorb(sync(codec, k, 0.25 * i))
    m.absorb(sync(codec, 1, 0.75))  # 0 lost across the wrap: a step of +2 modulo 2²⁴
    view = m.view()
    assert view.sync_gaps == 1 and view.planner_rate_hz == pytest.approx(4.0)  # 3 cycles in 0.75 s


def test_a_late_frame_older_than_the_statistics_window_leaves_it_with_its_own_time(codec: Codec) -> None:
    m = DashboardModel(codec)
    m.absorb(tlm(codec, "B2", 2.0, 0.5))
    m.absorb(tlm(codec, "A1", 0.5, 0.1))  # stamped 0.5 s, received after the 2.0 s frame
    assert m.view(2.0).bus.frames_per_s == 1.0  # window (1, 2]: the late frame is outside it
    m = DashboardModel(codec)
    m.absorb(tlm(codec, "B2", 1.2, 0.5))
    m.absorb(tlm(codec, "A1", 0.5, 0.1))  # inside the window (0.2, 1.2] when it came
    assert m.view(1.2).bus.frames_per_s == 2.0
    assert m.view(1.6).bus.frames_per_s == 1.0  # (0.6, 1.6]: the 0.5 s frame has left, the 1.2 s one stays
