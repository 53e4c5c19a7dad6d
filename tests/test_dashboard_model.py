"""The dashboard's model: only decoded frames change it; tracking error, planner rate, bus load, staleness."""

from __future__ import annotations

import math

import can
import pytest

from dualarm_hil.bus import Codec, E2ESender
from dualarm_hil.bus.bitlen import message_bits
from dualarm_hil.dashboard import DashboardModel
from dualarm_hil.dashboard.catalog import catalog_of, family_of
from dualarm_hil.dashboard.synthetic import SyntheticTraffic


@pytest.fixture()
def codec() -> Codec:
    return Codec(node=None)


def tlm(codec: Codec, joint: str, t: float, angle: float, **kw) -> can.Message:
    values = {"Angle": angle, "Rate": 0.0, "Torque": 0.0, "State": "OPERATIONAL", "FaultWatchdog": 0,
              "FaultE2E": 0, "FaultSetpoint": 0, "FaultTorqueSat": 0, "FaultTracking": 0, "FaultEStop": 0,
              "FaultEncoder": 0, "Alive": 0, **kw}
    return codec.encode(f"JC_TLM_{joint}", values, timestamp=t)


def test_catalog_reads_twelve_joints_two_arms_and_every_node_heartbeat_from_the_dbc(codec: Codec) -> None:
    cat = catalog_of(codec.db)
    assert [j.name for j in cat.joints] == [f"{a}{i}" for a in "AB" for i in range(1, 7)]
    assert cat.arms == ("A", "B") and len(cat.heartbeats) == len(codec.db.nodes) == 19
    assert cat.jc_faults[0] == "FaultWatchdog" and "FaultEncoder" in cat.jc_faults
    assert cat.cycle_s["JC_TLM_A1"] == 0.25 and cat.cycle_s["HB_GNC"] == 1.0 and cat.cycle_s["ESTOP"] == 0.0
    assert cat.bitrate == 1_000_000
    assert [family_of(n) for n in ("JC_TLM_B6", "CAM_A_POS", "GRIPPER_STATUS_B", "HB_JC_A1", "SYNC")] == [
        "JC_TLM_*", "CAM_*_POS", "GRIPPER_STATUS_*", "HB_*", "SYNC"]


def test_tracking_error_uses_the_setpoint_in_effect_when_the_telemetry_was_sent(codec: Codec) -> None:
    m = DashboardModel(codec)
    cmd = E2ESender(codec, "JC_CMD_A1")
    m.absorb(cmd.encode({"Mode": "TRACK", "AngleSetpoint": 1.0, "RateSetpoint": 0.0}, timestamp=0.04))
    m.absorb(tlm(codec, "A1", 0.255, 0.9))
    m.absorb(cmd.encode({"Mode": "TRACK", "AngleSetpoint": 2.0, "RateSetpoint": 0.0}, timestamp=0.29))
    j = m.view().joints[0]
    assert j.error == pytest.approx(-0.1, abs=1e-5)  # not 0.9 - 2.0: that setpoint is for the next sample
    assert j.cmd["AngleSetpoint"] == pytest.approx(2.0) and j.mode == "TRACK"


def test_a_rejected_frame_is_counted_by_reason_and_changes_nothing(codec: Codec) -> None:
    m = DashboardModel(codec)
    good = E2ESender(codec, "JC_CMD_A1").encode({"Mode": "HOLD", "AngleSetpoint": 1.0, "RateSetpoint": 0.0},
                                                timestamp=0.1)
    m.absorb(good)
    bad = can.Message(arbitration_id=good.arbitration_id, data=bytes([good.data[0] ^ 0xFF, *good.data[1:]]),
                      is_extended_id=False, timestamp=0.2)
    m.absorb(bad)
    m.absorb(can.Message(arbitration_id=0x301, data=bytes(3), is_extended_id=False, timestamp=0.3))  # short
    view = m.view()
    assert view.bus.rejections == {"bad_crc": 1, "wrong_dlc": 1}
    assert view.joints[0].cmd.age == pytest.approx(0.2) and view.absorbed == 3 and view.decoded == 1
    assert view.joints[0].tlm is None


def test_planner_rate_comes_from_the_cycle_counter_so_a_lost_sync_is_counted(codec: Codec) -> None:
    m = DashboardModel(codec)
    for k in (0, 1, 2, 4, 5):  # SYNC of cycle 3 lost
        m.absorb(codec.encode("SYNC", {"CycleCounter": k, "PlannerTime": k * 0.25}, timestamp=k * 0.25))
    view = m.view()
    assert view.planner_rate_hz == pytest.approx(4.0) and view.sync_gaps == 1
    assert int(view.sync["CycleCounter"]) == 5


def test_load_is_the_exact_bits_of_the_last_second_over_the_bitrate(codec: Codec) -> None:
    frames = list(SyntheticTraffic(codec).cycles(2.0))
    m = DashboardModel(codec)
    m.absorb_all(frames)
    now = frames[-1].timestamp
    in_window = [f for f in frames if now - 1.0 < f.timestamp <= now]
    bits = sum(message_bits(f).total for f in in_window)
    view = m.view(now)
    assert view.bus.load == pytest.approx(bits / 1e6)
    assert view.bus.frames_per_s == len(in_window)
    assert DashboardModel(codec, bitrate=500_000).view().bus.load == 0.0
    half = DashboardModel(codec, bitrate=500_000)
    half.absorb_all(frames)
    assert half.view(now).bus.load == pytest.approx(2 * view.bus.load)


def test_staleness_is_age_against_the_given_now_and_the_stale_factor(codec: Codec) -> None:
    m = DashboardModel(codec)
    m.absorb(tlm(codec, "B2", 1.0, 0.5))
    assert not m.view(1.6).joints[7].tlm.stale  # 0.6 s < 2.5 × 0.25 s
    late = m.view(1.7).joints[7].tlm
    assert late.stale and late.age == pytest.approx(0.7)
    relaxed = DashboardModel(codec, stale_factor=10.0)
    relaxed.absorb(tlm(codec, "B2", 1.0, 0.5))
    assert not relaxed.view(3.0).joints[7].tlm.stale


def test_heartbeats_go_missing_after_two_and_a_half_cycles_never_seen_ones_once_listened_long_enough(
        codec: Codec) -> None:
    m = DashboardModel(codec)
    m.absorb(codec.encode("HB_GNC", {"State": "OPERATIONAL", "FaultActive": 0}, timestamp=0.0))
    hb = {h.node: h for h in m.view(2.4).heartbeats}
    assert not hb["GNC"].missing and not hb["RWC"].missing  # RWC never seen, but only 2.4 s listened
    hb = {h.node: h for h in m.view(2.6).heartbeats}
    assert hb["GNC"].missing and hb["RWC"].missing and hb["RWC"].reading is None


def test_joint_state_and_fault_names_come_from_the_dbc(codec: Codec) -> None:
    m = DashboardModel(codec)
    m.absorb(tlm(codec, "A3", 0.0, math.pi / 2, State="SAFE_HOLD", FaultWatchdog=1, FaultE2E=1))
    j = m.view().joints[2]
    assert j.state == "SAFE_HOLD" and j.faults == ("Watchdog", "E2E")


def test_bad_settings_are_clear_errors(codec: Codec) -> None:
    with pytest.raises(ValueError, match="stale factor"):
        DashboardModel(codec, stale_factor=0)
    with pytest.raises(ValueError, match="bitrate"):
        DashboardModel(codec, bitrate=0)
    with pytest.raises(ValueError, match="window"):
        DashboardModel(codec, window_s=0)
