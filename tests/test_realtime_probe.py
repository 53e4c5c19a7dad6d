"""The host probes: a sleeper pinned per CPU whose late wake-ups are the host's holds, and the targets outside them."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from array import array

import numpy as np
import pytest
from rich.console import Console

from dualarm_hil.cli.run_realtime import print_timing
from dualarm_hil.realtime.diagnostics.probe import HOLD_NS, PERIOD_NS, host_holds_report, probe_path
from dualarm_hil.realtime.diagnostics.stalls import load_traces
from dualarm_hil.realtime.launcher import RealtimeOptions, run_realtime
from dualarm_hil.realtime.node_main import trace_path, write_traces
from dualarm_hil.system.config import RunConfig

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops

MS = 1_000_000
EPOCH = 1_800_000_000_000_000_000


def probe_cmd(trace, seconds):
    cpu = min(os.sched_getaffinity(0))  # a CPU this machine lets us use
    return [sys.executable, "-m", "dualarm_hil.realtime.diagnostics.probe", "--cpu", str(cpu),
            "--seconds", str(seconds), "--trace", str(trace)]


def test_a_probe_traces_every_cycle_of_its_loop(tmp_path):
    trace = tmp_path / "probe-cpu0.npz"
    subprocess.run(probe_cmd(trace, 0.2), check=True, timeout=60)
    with np.load(trace) as z:
        release, late = z["release_wall_ns"], z["lateness_ns"]
    assert len(release) == 200 and len(late) == 200
    assert (np.diff(release) == PERIOD_NS).all() and (late >= 0).all()
    assert abs(release[0] - time.time_ns()) < 60e9  # CLOCK_REALTIME, the run epoch's clock


def test_a_probe_on_a_cpu_it_may_not_use_is_refused_naming_the_ones_it_may(tmp_path):
    cmd = probe_cmd(tmp_path / "p.npz", 1)
    cmd[cmd.index("--cpu") + 1] = "4096"
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "--cpu 4096: not a CPU this process may run on (these are: " in result.stderr
    assert not (tmp_path / "p.npz").exists()


def test_a_probe_stopped_by_sigterm_still_writes_its_trace(tmp_path):
    trace = tmp_path / "probe-cpu0.npz"
    proc = subprocess.Popen(probe_cmd(trace, 600), stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and "tracing to" in proc.stdout.readline()  # its loop has begun
    time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(timeout=30) == 0
    with np.load(trace) as z:
        assert 0 < len(z["lateness_ns"]) < 600_000


def jc_loop(n, late):
    lat = array("q", [50_000] * n)
    for k, v in late.items():
        lat[k] = v
    return {"lateness_ns": lat, "duration_ns": array("q", [100_000] * n), "first_release_ns": 0,
            "period_ns": 5 * MS}


def write_probe(nodes, cpu, late):
    n = 2000  # 2 s of 1 ms cycles from the epoch
    lat = np.full(n, 40_000, dtype=np.int64)
    for k, v in late.items():
        lat[k] = v
    np.savez(probe_path(nodes, cpu), release_wall_ns=EPOCH + PERIOD_NS * np.arange(n, dtype=np.int64),
             lateness_ns=lat)


def test_host_holds_are_the_probes_late_cycles_and_the_targets_are_judged_outside_them(tmp_path):
    # JC_A1 held 8 ms at 500 ms (one overrun); the probe of cpu1 held 8 ms at the same instant, cpu0 never
    write_traces(trace_path(tmp_path / "jc-A1.json"), {"JC_A1": jc_loop(400, {100: 8 * MS, 101: 3 * MS})})
    write_probe(tmp_path, 0, {})
    write_probe(tmp_path, 1, {500 + k: (8 - k) * MS for k in range(8)} | {1500: HOLD_NS // 2})
    rep = host_holds_report(tmp_path, EPOCH, EPOCH + 2_000 * MS, load_traces(tmp_path), None, 250 * MS,
                            40 * MS, 1.0)
    assert rep["cpus"]["0"]["count"] == 0 and rep["cpus"]["0"]["cycles"] == 2000
    assert rep["cpus"]["0"]["lateness_p99_us"] == 40.0
    assert rep["cpus"]["1"]["count"] == 1 and rep["cpus"]["1"]["longest_ms"] == 8.0  # 0.5 ms late is no hold
    assert rep["cpus"]["1"]["windows"] == [[0.5, 8.0]]
    assert rep["outside"]["jc_overrun_pct"] == 0.0 and rep["jc_cycles_excluded"] == 4
    assert rep["targets_outside_host_holds"]["jc_overruns"] is True


def test_a_run_without_probe_traces_reports_why(tmp_path):
    assert "no probe trace" in host_holds_report(tmp_path, EPOCH, EPOCH + MS, [], None, 250 * MS, 40 * MS,
                                                 1.0)["error"]


def test_probing_a_run_under_normal_scheduling_is_refused_before_anything_starts(tmp_path):
    with pytest.raises(ValueError, match="--probe needs the loops on SCHED_FIFO"):
        options = RealtimeOptions(out_dir=tmp_path / "run", rt_priority="off", interface="udp_multicast", probe=True)
        run_realtime(RunConfig(case="dual", t_max_s=1.0), options, say=lambda _line: None)
    assert not (tmp_path / "run").exists()


def test_the_command_line_names_the_host_holds_and_puts_the_misses_on_the_host():
    jc = {"period_ms": 5.0, "cycles": 4515, "lateness_us": {"p50": 50, "p99": 400, "max": 9000}, "overruns": 9,
          "overrun_pct": 0.2}
    holds = {"priority": 98, "hold_threshold_us": 1000.0,
             "cpus": {"0": {"count": 12, "longest_ms": 8.1, "lateness_p99_us": 420.0},
                      "1": {"count": 3, "longest_ms": 2.0, "lateness_p99_us": 150.0}},
             "outside": {"jc_lateness_p99_us": 310, "jc_overrun_pct": 0.0, "planner_missed": 0},
             "targets_outside_host_holds": {"jc_p99": True, "jc_overruns": True, "planner_deadlines": True}}
    summary = {"bus": {"interface": "udp_multicast", "channel": "239.74.163.2", "reason": "default",
                       "frames_logged": 3624, "logs": ["bus.log"]},
               "timing": {"time_scale": 1.0, "layout": "per-node", "nodes": {"JC_A1": jc},
                          "planner_deadlines": {"cycles": 0}, "scheduling": {"policy": "SCHED_FIFO"},
                          "targets": {"jc_p99": True, "jc_overruns": False, "planner_deadlines": True},
                          "stalls": {"count": 0}, "host_holds": holds}}
    console = Console(record=True, width=250)
    print_timing(summary, console)
    text = console.export_text()
    assert "host holds (a probe on each CPU at SCHED_FIFO 98, above every loop, late over 1 ms): cpu0 12 (the " \
           "longest 8.1 ms, probe p99 420 µs), cpu1 3 (the longest 2.0 ms, probe p99 150 µs); outside them: JC " \
           "p99 310 µs, overruns 0.000 %" in text
    assert "they hold outside the holds the probes saw: the misses are the host's" in text
    holds["targets_outside_host_holds"]["jc_overruns"] = False
    console = Console(record=True, width=250)
    print_timing(summary, console)
    assert "they are missed outside the probes' holds too" in console.export_text()


def test_a_probe_that_fails_to_start_leaves_none_of_the_others_running(tmp_path, monkeypatch):
    import dualarm_hil.realtime.diagnostics.probe as probe

    started = []

    class FakeProbe:
        def __init__(self, argv, **_kw):
            if started:
                raise OSError("no more processes")
            self.argv, self.killed, self.waited = argv, False, False
            started.append(self)

        def kill(self):
            self.killed = True

        def wait(self):
            self.waited = True

    monkeypatch.setattr(probe.os, "sched_getaffinity", lambda _pid: {0, 1})
    monkeypatch.setattr(probe.subprocess, "Popen", FakeProbe)
    with pytest.raises(OSError, match="no more processes"):
        probe.start_probes(tmp_path, tmp_path, 10.0, {})
    assert len(started) == 1 and started[0].killed and started[0].waited
    assert started[0].argv[started[0].argv.index("--priority") + 1] == str(probe.PROBE_PRIORITY)
