"""End to end in real time on udp_multicast (this machine, no vcan needed): the case-dual capture as 15 node
processes, against the lockstep run with the same parameters; and a run killed with SIGINT mid-capture."""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest
from interrupts import default_sigint

from dualarm_hil.bus import load_database
from dualarm_hil.realtime.diagnostics.deadlines import unexplained_watchdog_stops
from dualarm_hil.realtime.diagnostics.stalls import load_traces, unexplained_missing
from dualarm_hil.realtime.launcher import RealtimeOptions, run_realtime
from dualarm_hil.realtime.process import ENV_RUN_ID, fifo_refusal
from dualarm_hil.realtime.recording import check_recording
from dualarm_hil.realtime.summary import nodes_of
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture
from firmware_sim import JCConfig

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops

ROOT = Path(__file__).resolve().parents[1]


def processes_of_run(run_id: str) -> list[int]:
    """Every live process started for the run ``run_id`` (the launcher marks them in their environment)."""
    marker = f"{ENV_RUN_ID}={run_id}".encode()
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                if marker in (d / "environ").read_bytes().split(b"\0"):
                    pids.append(int(d.name))
            except OSError:
                continue
    return pids

JOINTS = [f"{k}{i}" for k in "AB" for i in range(1, 7)]


def udp_port() -> dict[str, int]:
    return {"port": random.randint(40000, 60000)}  # a bus of our own: parallel runs must not hear each other


@pytest.fixture(scope="module")
def dual(tmp_path_factory):
    cfg = RunConfig(case="dual")
    lockstep = run_capture(cfg, plots=False).summary
    out = tmp_path_factory.mktemp("realtime-dual")
    realtime = run_realtime(cfg, RealtimeOptions(interface="udp_multicast", bus_kwargs=udp_port(), out_dir=out,
                                                 plots=False), say=lambda _line: None)
    return lockstep, realtime.summary, out


@pytest.mark.slow
def test_realtime_dual_capture_on_udp_multicast_is_within_15_percent_of_lockstep(dual):
    lockstep, rt, out = dual
    assert rt["status"] == "completed", rt["error"]
    assert rt["captured"] and lockstep["captured"]
    assert rt["capture_time_s"] == pytest.approx(lockstep["capture_time_s"], rel=0.15)
    # the default scheduling: SCHED_FIFO where this user may, else normal; the summary says which and why
    sched = rt["timing"]["scheduling"]
    assert sched["policy"] == ("SCHED_FIFO" if fifo_refusal(13) is None else "SCHED_OTHER")
    assert sched["reason"].startswith("scheduling: ") and "(default" in sched["reason"]
    assert rt["momentum_drift"]["linear"] <= 1e-6
    assert rt["frames"]["rejected"] == 0  # a lossless bus: no frame fails its checks, however late
    # a JC holds safe when its commands stop for its watchdog's time: allowed only where a planner cycle in that
    # span missed its deadline or never ran (the run's own per-cycle timing), never for another cause
    assert set(rt["jc_safe_hold_causes"]) <= {"watchdog"}, rt["jc_safe_hold_causes"]
    nodes = nodes_of({p.stem: json.loads(p.read_text()) for p in (out / "nodes").glob("*.json")})
    assert {f"JC_{j}" for j in JOINTS} <= set(nodes) and nodes["PLANNER"]["job_cycles"]
    watchdog_ns = int(JCConfig().watchdog_periods * RunConfig().cycle_ns)
    assert unexplained_watchdog_stops(nodes, RunConfig().cycle_ns, watchdog_ns, 1.0) == [], rt["timing"]


@pytest.mark.slow
def test_realtime_summary_has_the_lockstep_schema_plus_timing(dual):
    lockstep, rt, out = dual
    assert set(lockstep) - set(rt) == set()
    for key in ("frames", "planner"):
        assert set(lockstep[key]) - set(rt[key]) == set(), key
    assert set(rt["joint_controllers"]) == set(lockstep["joint_controllers"])
    assert rt["bus_errors"]["modelled"] is False and lockstep["bus_errors"]["modelled"] is True
    assert rt["frames"]["bus_off"] is None and lockstep["frames"]["bus_off"] == 0
    timing = rt["timing"]
    assert timing["time_scale"] == 1.0 and timing["layout"] == "per-node"
    for node in ("plant", "PLANNER", *rt["joint_controllers"]):
        t = timing["nodes"][node]
        assert t["cycles"] > 0 and {"p50", "p99", "max"} <= set(t["lateness_us"])
        assert t["overruns"] >= 0 and 0.0 <= t["overrun_pct"] <= 100.0
    assert timing["planner_deadlines"]["cycles"] >= rt["planner"]["cycles"] - 1
    assert set(timing["targets"]) == {"jc_p99", "jc_overruns", "planner_deadlines"}
    assert all(isinstance(v, bool) for v in timing["targets"].values())
    # every process left its loops' lateness traces, which the stall search read
    assert {p.name[: -len(".lateness.npz")] for p in (out / "nodes").glob("*.lateness.npz")} == set(timing["processes"])
    stalls = timing["stalls"]
    assert isinstance(stalls["count"], int) and stalls["processes"] == len(timing["processes"])
    assert set(stalls["targets_outside_stalls"]) == set(timing["targets"])
    assert json.loads((out / "summary.json").read_text())["capture_time_s"] == rt["capture_time_s"]


@pytest.mark.slow
def test_realtime_bus_log_decodes_and_every_cycle_holds_the_schedule(dual):
    _, rt, out = dual
    check = check_recording(out / "bus.log")
    assert check.frames == rt["bus"]["frames_logged"] > 0
    assert check.decoded == check.frames
    assert check.complete_cycles >= rt["planner"]["cycles"] - 3
    # every cycle holds the schedule, except where the host held a frame's sender past the cycle's end, as the
    # run's own lateness traces show: a frame late by the host, not a frame the design left out
    db = load_database()
    unexplained = unexplained_missing(check.missing_cycles(), load_traces(out / "nodes"),
                                      rt["timing"]["epoch_wall_ns"], lambda f: db.get_message_by_name(f).senders)
    assert unexplained == [], check.as_dict()


@pytest.mark.slow
def test_realtime_run_leaves_no_process_and_no_shared_memory_behind(dual):
    _, rt, _ = dual
    assert processes_of_run(rt["timing"]["run_id"]) == []
    assert not Path("/dev/shm", rt["timing"]["shm"]).exists()
    assert all(p["exit_code"] == 0 and not p["killed"] for p in rt["timing"]["processes"].values())


@pytest.mark.slow
def test_sigint_mid_capture_leaves_a_log_an_interrupted_summary_and_no_process(tmp_path):
    out = tmp_path / "run"
    path = [str(ROOT / "src"), str(ROOT), os.environ.get("PYTHONPATH", "")]  # this checkout's code, as the test's
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
    cmd = [sys.executable, "-m", "dualarm_hil", "run", "--realtime", "--interface", "udp_multicast",
           "--bus-kwargs", f"port={udp_port()['port']}", "--time-scale", "2", "--out", str(out), "--no-plots",
           "--json"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, cwd=tmp_path,
                            preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 300  # a wait for the capture to be under way; the bound only stops a hang
        log = out / "bus.log"
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 20_000):
            time.sleep(0.2)  # wait until the capture is under way (the logger flushes every 0.5 s)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, stderr.decode()[-2000:]
    summary = json.loads(stdout)
    assert summary["status"] == "interrupted" and not summary["captured"]
    assert summary["timing"]["time_scale"] == 2.0
    assert 0 < summary["sim_time_s"] < summary["wall_time_s"]  # slowed by the time scale
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    frames = list(can.LogReader(str(out / "bus.log")))
    assert len(frames) > 100 and all(f.dlc <= 8 for f in frames)
    assert processes_of_run(summary["timing"]["run_id"]) == []
    assert all(p["exit_code"] == 0 for p in summary["timing"]["processes"].values())
