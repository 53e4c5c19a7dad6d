"""Faults in real time on udp_multicast (this machine): a JC's process stopped (hang) or killed (dead) by its
fault is caught by the planner's supervision, which stops the run; the launcher's process poll does not."""

from __future__ import annotations

import random

import pytest

from dualarm_hil.realtime.launcher import RealtimeOptions, run_realtime
from dualarm_hil.system.config import RunConfig

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops

ONSET_S = 3.0
CYCLE_S, COMPUTE_S = 0.25, 0.04


def run(tmp_path, *faults: str, t_max_s: float = 10.0):
    cfg = RunConfig(case="dual", faults=faults, t_max_s=t_max_s)
    options = RealtimeOptions(interface="udp_multicast", bus_kwargs={"port": random.randint(40000, 60000)},
                              out_dir=tmp_path, plots=False)
    return run_realtime(cfg, options, say=lambda _line: None).summary


def late_planner_s(summary: dict) -> float:
    """How late the planner's releases were at worst in this run (its own deadline report), in s."""
    deadlines = summary["timing"]["planner_deadlines"] or {}
    worst = [(deadlines.get(key) or {}).get("max") or 0.0
             for key in ("sync_lateness_us", "commands_sent_after_release_us")]
    return max(worst) / 1e6


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["hang", "dead"])
def test_a_hung_or_dead_jc_process_is_detected_and_the_run_stops_on_it(tmp_path, kind) -> None:
    s = run(tmp_path, f"JC_A3:{kind}@{ONSET_S:g}")
    proc = s["timing"]["processes"]["jc-A3"]
    if kind == "dead":
        assert proc["exit_code"] == -9 and proc["status"] == "no report"  # SIGKILL: it could write nothing
    else:
        assert proc["status"] == "stopped"  # continued at the end, it stopped as asked and wrote its report
    assert s["status"] == "fault_stop" and s["error"] is None  # not "failed": the poll left the faulted process
    first = next(d for d in s["faults"]["detected"] if d["node"] == "JC_A3")
    assert first["kind"] == "lost" and first["t_s"] >= ONSET_S
    # two planning windows after the first missing answer to SYNC (the one at the onset), as in lockstep, unless
    # this run's planner was itself late
    assert first["latency_s"] <= 2 * CYCLE_S + COMPUTE_S + late_planner_s(s) + 1e-9
    assert s["faults"]["stopped_s"] == pytest.approx(first["t_s"])
    assert s["faults"]["injected"][0]["applied_by"] == ("SIGKILL" if kind == "dead" else "SIGSTOP") + \
        " of its process"
    assert not s["safety"]["unsafe"] and "JC_A3" not in s["safety"]["live_joints_checked"]
    stopped = {n for n, jc in s["joint_controllers"].items() if jc["state"] == "SAFE_HOLD"}
    assert stopped >= {f"JC_{j}" for j in ("A1", "A2", "A4", "A5", "A6", "B1", "B2", "B3", "B4", "B5", "B6")}
    # the plant process switched JC_A3's drive off once its writes stopped (250 ms after the last one in bus
    # time; the exact instant is pinned in lockstep, tests/test_faults_lockstep.py)
    a3 = [d["t_s"] for d in s["faults"]["drive_watchdog_trips"] if d["drive"] == "JC_A3"]
    assert len(a3) == 1 and ONSET_S < a3[0] < s["sim_time_s"]


@pytest.mark.slow
def test_a_silent_camera_in_the_shared_sensor_process_is_faulted_in_process(tmp_path) -> None:
    s = run(tmp_path, f"CAM_A:silent@{ONSET_S:g}")
    assert s["faults"]["injected"][0]["applied_by"] == "the node process's fault wrapper"
    first = next(d for d in s["faults"]["detected"] if d["node"] == "CAM_A")
    assert first["t_s"] >= ONSET_S and s["status"] == "fault_stop"
    assert s["timing"]["processes"]["sensors"]["status"] == "stopped"  # the process lived on


def test_wire_faults_are_refused_before_anything_starts(tmp_path) -> None:
    with pytest.raises(ValueError, match="babble and corrupt act on the wire"):
        run(tmp_path / "x", "CAM_A:babble@3+1")
    assert not (tmp_path / "x").exists()
