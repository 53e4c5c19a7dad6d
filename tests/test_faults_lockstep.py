"""Injected faults in lockstep runs: each kind is detected, named and answered, and the robot stays safe."""

from __future__ import annotations

from pathlib import Path

import can
import numpy as np
import pytest

from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.fault_spec import FaultSpec, parse_fault
from dualarm_hil.system.lockstep_run import run_capture
from dualarm_hil.system.recorder import COLUMNS

ONSET_S = 2.0
#: the issue's bound: a JC, camera or GNC loss detected within 0.5 s (2 planner cycles at 4 Hz)
DETECTION_BOUND_S = 0.5


def run(case: str = "dual", *faults: str, t_max_s: float = 12.0, **kw):
    return run_capture(RunConfig(case=case, faults=faults, t_max_s=t_max_s, **kw), plots=False)


def column(table, name: str) -> np.ndarray:
    return table[:, COLUMNS.index(name)]


@pytest.mark.parametrize(("spec", "kind"), [
    ("JC_A3:silent@2", "lost"), ("JC_A3:dead@2", "lost"), ("JC_A3:hang@2", "lost"), ("JC_B6:silent@2", "lost"),
    ("CAM_A:silent@2", "lost"), ("GNC:dead@2", "lost"), ("GNC:hang@2+1", "lost"), ("EEC_B:silent@2", "lost"),
    ("JC_B2:corrupt@2", "lost"), ("CAM_A:babble@2+5", "babbling"), ("RWC:silent@2", "lost")])
def test_each_fault_is_detected_named_and_stopped_safely(spec: str, kind: str) -> None:
    r = run("dual", spec)
    s = r.summary
    node = spec.split(":")[0]
    first = [d for d in s["faults"]["detected"] if d["node"] == node]
    assert first and kind in [d["kind"] for d in first], s["faults"]["detected"]
    assert 0 < first[0]["latency_s"] <= DETECTION_BOUND_S
    assert s["status"] == "fault_stop" and s["outcome"] == "fault_stop"
    assert s["faults"]["stopped_s"] == pytest.approx(first[0]["t_s"])
    assert s["safety"]["unsafe"] is False and s["safety"]["max_limit_violation_rad"] == 0.0
    assert s["safety"]["max_live_joint_rate_after_reaction_rad_s"] < 0.01
    # the ESTOP reached every JC still running: each stopped by it, and the run ended 3 s after the stop
    stopped = {name for name, jc in s["joint_controllers"].items() if jc["state"] == "SAFE_HOLD"}
    running = {jc.name for jc in r.system.joints} - ({node} if kind == "lost" and ":silent" not in spec
                                                      and node.startswith("JC_") else set())
    assert running <= stopped and s["jc_safe_hold_causes"].get("e-stop", 0) >= len(running)
    assert s["sim_time_s"] == pytest.approx(first[0]["t_s"] + 3.0, abs=0.01)
    # the ESTOP left at the detecting release itself: the first JC stopped by it within the frame's latency
    t_estop = min(t for jc in r.system.joints for t, _o, _n, why in jc.stats.transitions if why == "e-stop")
    assert 0 <= t_estop / 1e9 - s["faults"]["stopped_s"] < 0.01


def test_a_dead_jc_switches_its_drive_off_and_a_hung_ones_drive_goes_off_at_its_watchdog() -> None:
    dead, hung = run("dual", "JC_A3:dead@2", t_max_s=4), run("dual", "JC_A3:hang@2", t_max_s=4)
    unguarded = run("dual", "JC_A3:hang@2", t_max_s=4, drive_watchdog_ms=0.0)
    for table in (dead.table, hung.table, unguarded.table):
        assert np.abs(column(table, "torque_a3_nm")[column(table, "t_s") < 1.9]).max() > 0.1  # it was driving
    t, torque = column(dead.table, "t_s"), column(dead.table, "torque_a3_nm")
    assert np.all(torque[t > 2.01] == 0.0)
    # the hung JC's drive holds its last torque for the watchdog's 250 ms after the last write, then goes off
    trips = hung.summary["faults"]["drive_watchdog_trips"]
    assert [d["drive"] for d in trips] == ["JC_A3"] and 2.2 < trips[0]["t_s"] <= 2.25
    t, torque = column(hung.table, "t_s"), column(hung.table, "torque_a3_nm")
    held = torque[(t > 2.01) & (t < trips[0]["t_s"])]
    assert len(held) >= 3 and np.all(held == held[0]) and held[0] != 0.0
    assert np.all(torque[t > trips[0]["t_s"] + 0.001] == 0.0)
    # without a drive watchdog it keeps that torque for good; a healthy JC's drive never trips
    t, torque = column(unguarded.table, "t_s"), column(unguarded.table, "torque_a3_nm")
    frozen = torque[t > 2.01]
    assert np.all(frozen == frozen[0]) and frozen[0] != 0.0
    assert unguarded.summary["faults"]["drive_watchdog_trips"] == []
    assert run("dual", t_max_s=4).summary["faults"]["drive_watchdog_trips"] == []


def test_with_degrade_a_hung_jc_leaves_the_other_arm_to_capture_once_its_drive_goes_off() -> None:
    # JC_A2 hung at 5 s: its last torque, kept, tumbled the base and arm-b never reached its handle (docs/faults.md)
    guarded = run("dual", "JC_A2:hang@5", t_max_s=30, fault_reaction="degrade").summary
    unguarded = run("dual", "JC_A2:hang@5", t_max_s=30, fault_reaction="degrade", drive_watchdog_ms=0.0).summary
    assert unguarded["outcome"] == "no_capture"
    assert guarded["outcome"] == "captured_degraded" and not guarded["safety"]["unsafe"]
    assert [d["drive"] for d in guarded["faults"]["drive_watchdog_trips"]] == ["JC_A2"]


def test_a_silent_planner_finds_itself_cut_off_and_the_jcs_watchdogs_stop_them() -> None:
    s = run("dual", "PLANNER:silent@2").summary
    mine = [d for d in s["faults"]["detected"] if d["node"] == "PLANNER"]
    # its SYNCs stop, so every node falls silent in the same window: the planner names itself ...
    assert mine[0]["by"] == "PLANNER" and mine[0]["latency_s"] == pytest.approx(0.29)
    assert "all 18 nodes lost at once" in mine[0]["detail"]
    # ... but its ESTOP cannot reach anyone: each JC stops on its watchdog, 3 periods after the last command
    # (1.79 s), at its next tick
    by_jcs = [d for d in mine if d["by"] != "PLANNER"]
    assert by_jcs and by_jcs[0]["by"].startswith("JC_") and 0.5 < by_jcs[0]["latency_s"] <= 0.8
    assert s["status"] == "fault_stop" and s["outcome"] == "fault_stop" and not s["safety"]["unsafe"]
    assert s["jc_safe_hold_causes"] == {"watchdog": 12}


def test_a_babbling_planner_is_named_by_itself_from_every_node_going_silent() -> None:
    s = run("dual", "PLANNER:babble@2+2").summary
    injected = s["faults"]["injected"][0]
    assert injected["detected_t_s"] == pytest.approx(2.29) and s["outcome"] == "fault_stop"
    assert s["frames"]["rejected_by_reason"]["bad_crc"] > 1000  # its garbage ESTOPs, refused by every receiver
    assert s["jc_safe_hold_causes"] == {"e-stop": 12}  # its real ESTOP gets through once the babble ends


def test_degrade_lets_the_whole_arm_capture_alone_while_the_faulty_arm_holds() -> None:
    r = run("dual", "JC_B3:silent@10", t_max_s=30, fault_reaction="degrade")
    s = r.summary
    assert s["outcome"] == "captured_degraded" and s["status"] == "completed" and not s["captured"]
    assert s["capture_time_by_arm_s"] == {"a": pytest.approx(15.04, abs=0.26)}  # arm-a alone, as with "each"
    assert s["faults"]["held_arms"] == ["b"] and s["faults"]["stopped_s"] is None
    # from the hold on, the plan itself has arm-b still (Eq. 63's other-arm rate for arm-a's solve is zero too)
    held_at = s["faults"]["responses"][0]["t_s"]
    after = [e["rate_d"] for e in r.system.planner.log if e["t"] > held_at]
    assert after and all(rate == 0.0 for entry in after for rate in entry[6:])
    assert s["safety"]["live_joints_checked"] == [f"JC_B{i}" for i in range(1, 7)] and not s["safety"]["unsafe"]


def test_degrade_stops_when_the_fault_leaves_no_arm_whole() -> None:
    s = run("dual", "GNC:silent@2", fault_reaction="degrade").summary
    assert s["outcome"] == "fault_stop"
    s = run("balance", "JC_A2:silent@2", fault_reaction="degrade").summary  # case balance's only capturing arm
    assert s["outcome"] == "fault_stop"


def test_report_only_records_the_fault_and_changes_nothing_else() -> None:
    reported = run("dual", "JC_A3:silent@2", t_max_s=5, fault_reaction="report").summary
    unsupervised = run("dual", "JC_A3:silent@2", t_max_s=5, supervise=False).summary
    assert [d["node"] for d in reported["faults"]["detected"]] == ["JC_A3"]
    assert unsupervised["faults"]["detected"] == [] and unsupervised["outcome"] == "undetected"
    assert reported["status"] == unsupervised["status"] == "completed"
    # the one frame more is the detection's FAULT_REPORT (the bus logs below differ by it alone)
    assert reported["frames"]["sent"] == unsupervised["frames"]["sent"] + 1


def test_each_detection_is_one_fault_report_on_the_bus_naming_node_kind_and_reaction(tmp_path: Path) -> None:
    from dualarm_hil.bus import load_database

    db = load_database()
    report_id = db.get_message_by_name("FAULT_REPORT").frame_id
    logs = {}
    for reaction in ("stop", "report"):
        out = tmp_path / reaction
        s = run_capture(RunConfig(case="dual", t_max_s=5.0, faults=(parse_fault("JC_A3:silent@2"),),
                                  fault_reaction=reaction), out_dir=out, plots=False).summary
        frames = list(can.LogReader(str(out / "bus.log")))
        reports = [(m.timestamp, db.decode_message(m.arbitration_id, m.data)) for m in frames
                   if m.arbitration_id == report_id]
        detected = s["faults"]["detected"]
        assert len(detected) == 1 and len(reports) == 1
        assert reports[0][1] == {"Node": "JC_A3", "Kind": "LOST", "Count": 1,
                                 "Reaction": "STOP" if reaction == "stop" else "CONTINUE"}
        assert 0 < reports[0][0] - detected[0]["t_s"] < 5e-3  # sent at the detecting release; lowest but HB
        logs[reaction] = [(m.arbitration_id, bytes(m.data)) for m in frames if m.arbitration_id != report_id]
    unsupervised = tmp_path / "unsupervised"
    run_capture(RunConfig(case="dual", t_max_s=5.0, faults=(parse_fault("JC_A3:silent@2"),), supervise=False),
                out_dir=unsupervised, plots=False)
    assert logs["report"] == [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(unsupervised / "bus.log"))]


@pytest.mark.parametrize("kw", [{}, {"case": "balance"}, {"cycle_hz": 1.0}, {"cycle_hz": 8.0},
                                {"camera_latency_ms": 200.0}, {"telemetry_stream_hz": 50.0}, {"jitter_us": 300.0},
                                {"bus": "ideal"}, {"method": "gjm"}])
def test_a_healthy_run_detects_nothing(kw: dict) -> None:
    kw = dict(kw)
    s = run(kw.pop("case", "dual"), t_max_s=8, **kw).summary
    assert s["faults"]["detected"] == [] and s["status"] == "completed" and s["outcome"] == "no_capture"


def test_faults_parse_from_their_text_and_bad_ones_say_what_is_wrong() -> None:
    assert parse_fault("JC_A3:silent@10") == FaultSpec("JC_A3", "silent", 10_000_000_000)
    assert parse_fault("cam_a:babble@10+5") == FaultSpec("CAM_A", "babble", 10 * 10**9, 5 * 10**9)
    assert parse_fault("GNC:corrupt=0.25@1.5").probability == 0.25
    assert str(parse_fault("GNC:corrupt=0.25@1.5+2")) == "GNC:corrupt=0.25@1.5+2"
    for text, words in [("JC_A3:silent", "NODE:KIND@ONSET"), ("JC_Z9:silent@1", "unknown node"),
                        ("JC_A3:melt@1", "unknown kind"), ("JC_A3:silent@nan", "onset must be"),
                        ("JC_A3:silent@-1", "onset must be"), ("JC_A3:silent@1+0", "duration must be"),
                        ("JC_A3:silent@1e9", "at most"), ("JC_A3:corrupt=2@1", "(0, 1]"),
                        ("JC_A3:silent=0.5@1", "only corrupt"), ("JC_A3:dead@1+2", "does not come back")]:
        with pytest.raises(ValueError, match=words.replace("(", r"\(").replace("]", r"\]")):
            parse_fault(text)


def test_wire_faults_need_the_bus_model() -> None:
    with pytest.raises(ValueError, match="babble acts on the wire"):
        RunConfig(bus="ideal", faults=("CAM_A:babble@1",))
    assert RunConfig(bus="ideal", faults=("CAM_A:silent@1",)).faults[0].kind == "silent"


def test_run_with_a_fault_prints_it_and_exits_4(tmp_path, capsys) -> None:
    import json

    from dualarm_hil.cli import main

    assert main(["run", "--fault", "JC_A3:silent@2", "--t-max", "8", "--json", "--no-plots",
                 "--out", str(tmp_path)]) == 4
    s = json.loads(capsys.readouterr().out)
    assert s["status"] == "fault_stop" and s["faults"]["detected"][0]["node"] == "JC_A3"
    assert s["faults"]["injected"][0]["latency_s"] <= DETECTION_BOUND_S and s["safety"]["unsafe"] is False
    assert json.loads((tmp_path / "summary.json").read_text())["outcome"] == "fault_stop"
    assert main(["run", "--fault", "JC_A3:silent@2", "--t-max", "8", "--no-plots", "--out", str(tmp_path)]) == 4
    table = capsys.readouterr().out
    assert "faults detected" in table and "JC_A3 lost at 2.29 s (0.29 s after onset)" in table
    assert "ESTOP at 2.29 s" in table and "safe:" in table
