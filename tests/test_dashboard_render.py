"""The dashboard screen rendered from recorded candump logs into a fixed 120x40 console: values, staleness, faults."""

from __future__ import annotations

import io
import re
from pathlib import Path

import can
import pytest
from rich.console import Console

from dualarm_hil.dashboard import DashboardModel
from dualarm_hil.dashboard.render import render
from dualarm_hil.dashboard.synthetic import SyntheticTraffic, write_log

CYCLE = 0.25


def record(path: Path, n_cycles: int, **per_cycle) -> Path:
    """A candump log of ``n_cycles`` synthetic planner cycles; ``per_cycle(k, t)`` gives cycle() keywords."""
    traffic = SyntheticTraffic()
    frames = []
    for k in range(n_cycles):
        t = k * CYCLE
        kwargs = per_cycle["kw"](k, t) if "kw" in per_cycle else {}
        frames += sorted(traffic.cycle(k, t, **kwargs), key=lambda m: m.timestamp)
    frames += per_cycle.get("extra", [])
    write_log(path, sorted(frames, key=lambda m: m.timestamp))
    return path


def screen_of(log: Path, *, styles: bool = False) -> str:
    model = DashboardModel()
    for msg in can.LogReader(log):
        model.absorb(msg)
    console = Console(width=120, height=40, record=True, force_terminal=True, file=io.StringIO())
    console.print(render(model.view()))
    return console.export_text(styles=styles)


def row(text: str, joint: str) -> str:
    lines = [ln for ln in text.splitlines() if ln.startswith(f"{joint} ")]
    assert len(lines) == 1, f"expected one row for {joint}, got {lines}"
    return lines[0]


@pytest.fixture(scope="module")
def fault_log(tmp_path_factory) -> Path:
    """3 s of cycles; JC_A3 in SAFE_HOLD with FaultWatchdog; JC_B2's telemetry stops at 1 s; GNC never beats."""
    def kw(k: int, t: float) -> dict:
        silent = {"HB_GNC"} | ({"B2"} if t >= 1.0 else set())
        return {"tlm": {"A3": {"State": "SAFE_HOLD", "FaultWatchdog": 1, "FaultTracking": 1}},
                "silent": frozenset(silent), "captured": t >= 2.0}
    return record(tmp_path_factory.mktemp("logs") / "fault.log", 12, kw=kw)


def test_screen_fits_120_by_40(fault_log: Path) -> None:
    lines = screen_of(fault_log).splitlines()
    assert len(lines) <= 40
    assert max(len(ln) for ln in lines) <= 120


def test_joint_rows_show_desired_actual_error_rate_torque_and_state(fault_log: Path) -> None:
    text = screen_of(fault_log)
    # A2 at the last cycle (t = 2.75 s): command = Θ0 + 0.5°/s × 3.0 s = -128.5°; telemetry at 2.755 s lags
    # the synthetic angle by 0.1°; the setpoint in effect then was the one sent at 2.54 s (for 2.75 s).
    a2 = row(text, "A2")
    assert "TRACK" in a2 and "-128.500" in a2 and "-128.722" in a2 and "OPERATIONAL" in a2
    assert re.search(r"-0\.09\d", a2), a2  # tracking error ≈ -0.0975° (0.1° lag, +0.0025° of ramp)
    assert "+0.500" in a2 and "+0.60" in a2  # rate setpoint 0.5°/s; torque 0.5 + 0.1 × index
    assert re.search(r"\b0\.04s$", a2.rstrip()), a2  # telemetry 0.035 s before the last frame


def test_safe_hold_with_watchdog_fault_is_shown_on_its_row_only(fault_log: Path) -> None:
    text = screen_of(fault_log)
    a3 = row(text, "A3")
    assert "SAFE_HOLD" in a3 and "Watchdog" in a3 and "Tracking" in a3
    others = [row(text, j) for j in ("A1", "A2", "A4", "B1", "B6")]
    assert all("SAFE_HOLD" not in r and "Watchdog" not in r for r in others)


def test_joint_whose_telemetry_stopped_is_marked_stale_with_its_age(fault_log: Path) -> None:
    text = screen_of(fault_log)
    b2 = row(text, "B2")
    # Last B2 telemetry at 0.755 s, last frame of the log at 2.79 s: 2.035 s old, > 2.5 × 250 ms.
    assert "STALE 2.0s" in b2
    assert all("STALE" not in row(text, j) for j in ("A1", "B1", "B3"))
    # Its values are still shown (the last ones received), dimmed: SGR 2 on the B2 line only.
    styled = screen_of(fault_log, styles=True)
    b2_styled = next(ln for ln in styled.splitlines() if re.sub(r"\x1b\[[0-9;]*m", "", ln).startswith("B2 "))
    b1_styled = next(ln for ln in styled.splitlines() if re.sub(r"\x1b\[[0-9;]*m", "", ln).startswith("B1 "))
    assert "\x1b[2m" in b2_styled and "\x1b[2m" not in b1_styled


def test_missing_heartbeat_capture_and_arm_values_are_shown(fault_log: Path) -> None:
    text = screen_of(fault_log)
    assert "18/19 seen, 1 missing" in text and "MISSING GNC" in text
    assert re.search(r"captured\s+yes\s+yes", text)
    assert re.search(r"handle x mm\s+\+100\.0\s+\+110\.0", text)  # RelPosX 0.10 / 0.11 m
    assert re.search(r"yaw °\s+\+10\.00\s+\+10\.00", text)
    assert "CLOSED 0%" in text and re.search(r"grip force N\s+20\.0\s+20\.0", text)
    assert "planner cycle #11  4.00 Hz" in text
    assert "+0.200 -0.100 +0.050" in text  # GNC yaw, pitch, roll in degrees
    assert "wheels rad/s  +12.5 -3.2 +0.0" in text  # -3.25 rounds half to even


def test_bus_panel_counts_frames_per_family_and_rejections(tmp_path: Path) -> None:
    traffic = SyntheticTraffic()
    good = traffic.codec.encode("SYNC", {"CycleCounter": 3, "PlannerTime": 0.75}, timestamp=0.8)
    bad_crc = can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False, timestamp=0.81)
    unknown = can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False, timestamp=0.82)
    log = record(tmp_path / "bus.log", 4, extra=[good, bad_crc, unknown])
    text = screen_of(log)
    assert "rejected 2:" in text and "bad_crc 1" in text and "unknown_id 1" in text
    # Window (-0.18, 0.82] s: four cycles of 12 telemetry and 12 commands; a rejected frame still used the bus.
    assert re.search(r"JC_TLM_\*\s+12\s+48 ", text) and re.search(r"JC_CMD_\*\s+12\s+49 ", text)
    assert re.search(r"\(not in DBC\)\s+1\s+1 ", text)


def test_a_screen_before_any_frame_says_it_is_waiting() -> None:
    console = Console(width=120, height=40, record=True, force_terminal=True, file=io.StringIO())
    console.print(render(DashboardModel().view()))
    text = console.export_text()
    assert "waiting for frames" in text
    assert row(text, "A1").count("—") >= 9  # nothing received: every value is "—", not 0


def test_the_busiest_fault_screen_still_fits_40_rows_with_its_closing_line(tmp_path: Path) -> None:
    from dualarm_hil.bus import E2ESender
    from dualarm_hil.dashboard import Dashboard, ReplayFeed

    traffic = SyntheticTraffic()
    codec = traffic.codec
    silent = frozenset({"HB_GNC", "HB_RWC", "HB_CAM_A", "HB_CAM_B", "HB_EEC_A", "HB_EEC_B"})
    junk = [
        can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False, timestamp=2.0),
        can.Message(is_error_frame=True, timestamp=2.01),
        can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=False, timestamp=2.02),
        can.Message(arbitration_id=0x301, data=bytes(2), is_extended_id=False, timestamp=2.03),
        can.Message(arbitration_id=0x12345, data=bytes(8), is_extended_id=True, timestamp=2.04),
        E2ESender(codec, "ESTOP").encode({"Reason": "OPERATOR", "Active": "STOP"}, timestamp=2.05),
        codec.encode("GNC_ATT", {"Yaw": 0.0, "Pitch": 0.0, "Roll": 0.0, "Valid": 0, "Seq": 1}, timestamp=2.78),
        *(codec.encode("FAULT_REPORT", {"Node": node, "Kind": "LOST", "Reaction": "CONTINUE", "Count": i + 1},
                       timestamp=2.1 + 0.1 * i) for i, node in enumerate(("JC_B2", "GNC", "RWC", "CAM_A", "CAM_B"))),
    ]
    log = record(tmp_path / "worst.log", 12, extra=junk, kw=lambda k, t: {
        "tlm": {"A3": {"State": "SAFE_HOLD", "FaultWatchdog": 1, "FaultE2E": 1, "FaultSetpoint": 1,
                       "FaultTorqueSat": 1, "FaultTracking": 1, "FaultEStop": 1, "FaultEncoder": 1}},
        "silent": silent | ({"B2"} if t > 1 else set())})
    out = io.StringIO()
    feed = ReplayFeed(log, speed=0).start()
    Dashboard(feed, console=Console(width=120, height=40, file=out, force_terminal=False), refresh_hz=50).run()
    feed.close()
    final = out.getvalue().split("dualarm-hil dashboard  ·")[-1].rstrip("\n").splitlines()
    assert len(final) <= 40 and max(len(ln) for ln in final) <= 120
    text = "\n".join(final)
    assert "replay finished" in final[-1] and "6 missing" in text and "STOP (OPERATOR)" in text
    assert "GNC says INVALID" in text and "(error frames)" in text and "(not in DBC)" in text
    assert "rejected 5:" in text  # bad_crc, wrong_dlc, extended_id, unknown_id, error_frame
    assert "CAM_B lost: go on" in text and "#5 2.50s" in text and "RWC lost" not in text  # the newest


def test_the_newest_fault_report_is_shown_with_its_number_node_kind_reaction_and_time(tmp_path: Path) -> None:
    codec = SyntheticTraffic().codec
    reports = [codec.encode("FAULT_REPORT", {"Node": "JC_A3", "Kind": "LOST", "Reaction": "HOLD_ARM", "Count": 1},
                            timestamp=1.29),
               codec.encode("FAULT_REPORT", {"Node": "JC_B1", "Kind": "BABBLING", "Reaction": "STOP", "Count": 2},
                            timestamp=2.04)]
    quiet = [ln for ln in screen_of(record(tmp_path / "quiet.log", 4)).splitlines() if "faults found" in ln]
    assert len(quiet) == 1 and "none reported" in quiet[0]
    text = screen_of(record(tmp_path / "faults.log", 12, extra=reports))
    lines = [ln for ln in text.splitlines() if "faults found" in ln]
    assert len(lines) == 1 and "JC_B1 babbling: stop" in lines[0] and "#2 2.04s" in lines[0]
    model = DashboardModel()
    for msg in can.LogReader(tmp_path / "faults.log"):
        model.absorb(msg)
    assert [(f.node, f.kind, f.reaction, f.count) for f in model.view().faults] == [
        ("JC_A3", "LOST", "HOLD_ARM", 1), ("JC_B1", "BABBLING", "STOP", 2)]
