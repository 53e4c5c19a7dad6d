"""Bus errors in a run's summary and table: the ``bus_errors`` section of a lockstep run on the bus model (a JC
whose frames are always destroyed goes bus-off, recovers, goes bus-off again), with recovery switched off, on a
healthy bus, on the ideal channel and where the counters are not measured (a real-time run); ``frames.bus_off``;
the `run` table's "bus errors" row; the ``bus_off_recovery`` knob's validation."""

from __future__ import annotations

import io

import numpy as np
import pytest
from rich.console import Console

from dualarm_hil.bus.busmodel_faults import Injection
from dualarm_hil.cli.summary_table import bus_errors_line, print_summary
from dualarm_hil.system import lockstep_run
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.recorder import COLUMNS
from dualarm_hil.system.run_summary import build_summary

T_FAULT_NS = 1_500_000_000
IDLE_RECOVERY_S = (6 + 128 * 11) * 1e-6  # after the bus-off error flag began, on an idle 1 Mbit/s bus


@pytest.fixture
def a3_always_corrupted(monkeypatch):
    """Every lockstep run in the test gets JC_A3's frames destroyed on the bus from 1.5 s on."""
    make_channel = lockstep_run.make_channel

    def with_fault(*args, **kwargs):
        channel = make_channel(*args, **kwargs)
        channel.inject(Injection(node="JC_A3", corrupt=1.0, start_ns=T_FAULT_NS))
        return channel

    monkeypatch.setattr(lockstep_run, "make_channel", with_fault)


def test_a_jc_whose_frames_are_always_destroyed_goes_bus_off_recovers_and_the_summary_counts_it(a3_always_corrupted):
    result = lockstep_run.run_capture(RunConfig(t_max_s=3.0))
    s, bus = result.summary, result.channel
    be = s["bus_errors"]
    a3 = be["nodes"]["JC_A3"]
    events = be["bus_off_events"]
    assert be["modelled"] and len(events) == a3["bus_off"] == a3["recoveries"] >= 5
    assert {e["node"] for e in events} == {"JC_A3"} and events[0]["t_s"] > T_FAULT_NS / 1e9
    assert all(e["recovered_t_s"] - e["t_s"] >= IDLE_RECOVERY_S - 1e-9 for e in events)
    assert min(e["recovered_t_s"] - e["t_s"] for e in events) == pytest.approx(IDLE_RECOVERY_S, abs=1e-9)
    assert be["error_frames"] == bus.error_frames == 32 * len(events)  # 32 errors from TEC 0 to bus-off, each time
    assert a3["tec_max"] == 256 and a3["error_passive_entries"] == len(events) and a3["tx_errors"] == 32 * len(events)
    # the frames that vanished are counted: in the summary's frames, the bus section and the node's report
    assert s["frames"]["bus_off"] == s["bus"]["bus_off"] == a3["frames_dropped"] == be["frames_dropped_bus_off"] > 0
    assert s["frames"]["lost"] == 0  # nothing was dropped before its queue
    assert s["bus"]["frames"]["JC_TLM_A3"]["bus_off"] > 0
    # every receiver counted the errors, and the nodes that never saw one are left out
    assert be["nodes"]["PLANNER"]["rx_errors"] == be["error_frames"] and be["nodes"]["PLANNER"]["tec_max"] == 0
    assert set(be["nodes"]) <= set(bus.error_reports())


def test_with_recovery_off_the_jc_stays_bus_off_to_the_end_and_the_table_says_not_recovered(a3_always_corrupted):
    s = lockstep_run.run_capture(RunConfig(t_max_s=3.0, bus_off_recovery=False)).summary
    be = s["bus_errors"]
    (event,) = be["bus_off_events"]
    assert event["node"] == "JC_A3" and event["recovered_t_s"] is None
    assert be["nodes"]["JC_A3"]["state"] == "bus-off" and be["error_frames"] == 32 and not be["recovery"]
    assert s["frames"]["bus_off"] > 5  # its telemetry and heartbeats after the bus-off vanished
    assert "JC_A3 bus-off at " in bus_errors_line(be) and "(not recovered)" in bus_errors_line(be)


def test_a_healthy_run_has_no_bus_errors_and_its_table_says_none():
    s = lockstep_run.run_capture(RunConfig(t_max_s=1.0)).summary
    assert s["bus_errors"] == {"modelled": True, "error_frames": 0, "recovery": True, "frames_dropped_bus_off": 0,
                               "nodes": {}, "bus_off_events": []}
    assert s["frames"]["bus_off"] == 0
    out = io.StringIO()
    print_summary(s, None, Console(file=out, width=200, force_terminal=False))
    (row,) = [line for line in out.getvalue().splitlines() if "bus errors" in line]
    assert row.split("bus errors")[1].strip(" │|") == "none"


def test_the_ideal_channel_and_a_run_without_a_modelled_bus_say_the_counters_are_not_measured():
    ideal = lockstep_run.run_capture(RunConfig(t_max_s=0.6, bus="ideal")).summary["bus_errors"]
    assert ideal["modelled"] is False and ideal["error_frames"] == 0 and ideal["nodes"] == {}
    rt = build_summary(RunConfig(), {}, np.zeros((0, len(COLUMNS))), t_ns=0, wall_s=1.0, frames_sent=0, lost=0,
                       status="completed", error=None, true_pose_at_close={}, error_frames_seen=3)
    assert rt["bus_errors"]["modelled"] is False and rt["bus_errors"]["error_frames"] == 3
    assert rt["frames"]["bus_off"] is None  # not measured, not zero
    assert bus_errors_line(rt["bus_errors"]) == "3 error frames (counters not measured)"


def test_the_bus_errors_line_names_error_frames_bus_off_and_error_passive_nodes():
    section = {"modelled": True, "error_frames": 37, "frames_dropped_bus_off": 0,
               "bus_off_events": [{"node": "JC_A3", "t_s": 10.02, "recovered_t_s": 10.0314}],
               "nodes": {"JC_A3": {"error_passive_entries": 0}, "PLANNER": {"error_passive_entries": 2}}}
    assert bus_errors_line(section) == ("37 error frames; JC_A3 bus-off at 10.02 s (recovered 10.03 s); "
                                        "PLANNER error-passive 2×")
    section["bus_off_events"].append({"node": "JC_A3", "t_s": 12.5, "recovered_t_s": None})
    section["frames_dropped_bus_off"] = 4
    assert bus_errors_line(section) == ("37 error frames; JC_A3 bus-off 2× (first at 10.02 s, recovered 10.03 s; "
                                        "last at 12.50 s, not recovered); PLANNER error-passive 2×; 4 frames dropped "
                                        "while their sender was bus-off")


def test_bus_off_recovery_must_be_a_bool_and_only_applies_to_the_bus_model():
    with pytest.raises(ValueError, match="bus_off_recovery must be True or False"):
        RunConfig(bus_off_recovery="no")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="bus_off_recovery: only with bus='model'"):
        RunConfig(bus="ideal", bus_off_recovery=False)
    assert lockstep_run.make_channel(RunConfig(bus_off_recovery=False), None, np.random.default_rng(0)) \
        .bus_off_recovery is False


def test_the_command_line_corrupts_a_node_and_switches_recovery_off(tmp_path, capsys):
    import json

    from dualarm_hil.cli import main

    argv = ["run", "--fault", "JC_A3:corrupt@1", "--fault-reaction", "report", "--t-max", "2", "--json",
            "--no-plots", "--no-render"]
    main([*argv, "--out", str(tmp_path / "on")])
    on = json.loads(capsys.readouterr().out)["bus_errors"]
    main([*argv, "--no-bus-off-recovery", "--out", str(tmp_path / "off")])
    off = json.loads(capsys.readouterr().out)["bus_errors"]
    assert on["recovery"] is True and len(on["bus_off_events"]) > 1  # off, back after 1.4 ms, off again, ...
    assert all(e["node"] == "JC_A3" and e["recovered_t_s"] is not None for e in on["bus_off_events"][:-1])
    assert off["recovery"] is False and [(e["node"], e["recovered_t_s"]) for e in off["bus_off_events"]] == \
        [("JC_A3", None)]
