"""Probes of the host: a sleeper pinned on each CPU above every loop of a run, whose late wake-ups are the host's.

``python -m dualarm_hil.realtime.diagnostics.probe --cpu N --priority P --trace FILE`` sleeps to absolute 1 ms deadlines
pinned on CPU N at SCHED_FIFO P until SIGTERM/SIGINT (or ``--seconds``), and then writes every cycle's release
(CLOCK_REALTIME ns) and lateness to FILE. At `PROBE_PRIORITY`, above every loop of a run and below only the
kernel's migration threads, no process of the run can delay it: a cycle more than `HOLD_NS` late means the
kernel or the hypervisor held that CPU. `run --realtime --probe` starts one per CPU (`start_probes`) and judges
the loop targets again on the cycles outside those holds (`host_holds_report`, ``timing.host_holds``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from dualarm_hil.executors.realtime import sleep_until
from dualarm_hil.executors.timing import percentile
from dualarm_hil.realtime.diagnostics.stalls import Trace, hold_windows, judge_outside
from dualarm_hil.realtime.process import StopFlag, die_with_parent, leave_real_time, tune_for_real_time

#: The probes' SCHED_FIFO priority: above every loop of a run (base + 3), below the kernel's migration threads (99).
PROBE_PRIORITY = 98
#: A probe cycle later than this is a hold of its CPU (wall ns).
HOLD_NS = 1_000_000
PERIOD_NS = 1_000_000
#: Windows listed per CPU in the summary (the counts and totals cover all).
LISTED = 10


def sleep_loop(period_ns: int, n: int, stop: StopFlag, spin_ns: int = 0) -> tuple[int, list[int]]:
    """Sleep to ``n`` absolute deadlines ``period_ns`` apart as the executor's loops do (spinning the last
    ``spin_ns``), until ``stop()``; the first deadline (CLOCK_MONOTONIC ns) and every cycle's lateness (ns)."""
    late: list[int] = []
    mono = time.monotonic_ns
    t0 = mono() + period_ns
    for k in range(n):
        target = t0 + k * period_ns
        if sleep_until(target - spin_ns, stop):
            break
        while mono() < target:
            pass
        late.append(mono() - target)
    return t0, late


def prepare_loop(cpu: int | None, priority: int | None) -> tuple[StopFlag, list[str]]:
    """Pin to ``cpu`` (if given), stop on SIGTERM/SIGINT/SIGHUP, SCHED_FIFO at ``priority`` (if given): the stop
    flag and notes on what the system refused. A CPU this process may not use raises ValueError naming it."""
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, ValueError) as exc:
            allowed = ", ".join(map(str, sorted(os.sched_getaffinity(0))))
            raise ValueError(f"--cpu {cpu}: not a CPU this process may run on (these are: {allowed}; "
                             f"{exc.strerror if isinstance(exc, OSError) else exc})") from None
    stop = StopFlag()
    stop.install()
    return stop, tune_for_real_time(priority)


def probe_path(nodes_dir: Path, cpu: int) -> Path:
    """Where the probe of ``cpu`` writes its trace in a run folder."""
    return Path(nodes_dir) / f"probe-cpu{cpu}.npz"


def start_probes(nodes_dir: Path, logs_dir: Path, seconds: float, env: dict[str, str]) -> list[subprocess.Popen]:
    """One probe per CPU this process may run on, each pinned there at `PROBE_PRIORITY` (none is left running
    when one fails to start)."""
    procs: list[subprocess.Popen] = []
    try:
        for cpu in sorted(os.sched_getaffinity(0)):
            with open(Path(logs_dir) / f"probe-cpu{cpu}.log", "wb") as log:
                procs.append(subprocess.Popen(
                    [sys.executable, "-m", "dualarm_hil.realtime.diagnostics.probe", "--cpu", str(cpu), "--priority",
                     str(PROBE_PRIORITY), "--seconds", repr(seconds), "--trace", str(probe_path(nodes_dir, cpu))],
                    stdout=log, stderr=subprocess.STDOUT, env=env))
    except BaseException:
        for proc in procs:
            proc.kill()
            proc.wait()
        raise
    return procs


def host_holds_report(nodes_dir: Path, epoch_wall_ns: int, end_wall_ns: int, traces: list[Trace],
                      planner: dict[str, Any] | None, cycle_ns: int, compute_ns: int,
                      time_scale: float) -> dict[str, Any]:
    """``timing.host_holds``: each probe's holds during the run and the loop targets outside all of them.

    Each CPU's lateness p99 is there too: a host that takes a CPU away in slices shorter than `HOLD_NS` (heavy
    steal) leaves few holds but a high p99, and the loops' misses outside the holds are then the host's too."""
    per_cpu: dict[str, Any] = {}
    windows: list[tuple[int, int]] = []
    for path in sorted(Path(nodes_dir).glob("probe-cpu*.npz")):
        with np.load(path) as z:
            release, late = z["release_wall_ns"] - epoch_wall_ns, z["lateness_ns"]
        during = (release >= 0) & (release <= end_wall_ns - epoch_wall_ns)
        held = hold_windows(release[during], late[during], HOLD_NS)
        lengths = [b - a for a, b in held]
        lat = np.sort(late[during])
        per_cpu[path.stem.removeprefix("probe-cpu")] = {
            "cycles": int(during.sum()), "lateness_p99_us": percentile(lat, 99) / 1e3 if len(lat) else None,
            "count": len(held), "total_ms": sum(lengths) / 1e6,
            "longest_ms": max(lengths, default=0) / 1e6,
            "windows": [[round(a / time_scale / 1e9, 4), (b - a) / 1e6] for a, b in held[:LISTED]]}
        windows += held
    if not per_cpu:
        return {"error": f"no probe trace in {nodes_dir}"}
    judged = judge_outside(traces, sorted(windows), planner, cycle_ns, compute_ns, time_scale)
    return {"priority": PROBE_PRIORITY, "hold_threshold_us": HOLD_NS / 1e3, "cpus": per_cpu,
            "outside": judged["outside"], "targets_outside_host_holds": judged["targets"],
            "jc_cycles_excluded": judged["jc_cycles_excluded"],
            "planner_cycles_excluded": judged["planner_cycles_excluded"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dualarm_hil.realtime.diagnostics.probe",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--cpu", type=int, required=True, help="the CPU to pin to")
    ap.add_argument("--priority", type=int, default=None, help="SCHED_FIFO priority (default: normal scheduling)")
    ap.add_argument("--seconds", type=float, default=3600.0, help="stop after this long at the latest [%(default)s]")
    ap.add_argument("--trace", type=Path, required=True, help="the .npz to write")
    args = ap.parse_args(argv)
    die_with_parent()
    try:
        stop, notes = prepare_loop(args.cpu, args.priority)
    except ValueError as exc:
        ap.error(str(exc))
    for note in notes:
        print("probe:", note, flush=True)
    policy = "normal scheduling" if args.priority is None else f"SCHED_FIFO {args.priority}"
    print(f"probe: cpu {args.cpu}, {policy}, {PERIOD_NS // 1000} µs period, tracing to {args.trace}", flush=True)
    to_wall = time.time_ns() - time.monotonic_ns()
    t0, late = sleep_loop(PERIOD_NS, int(args.seconds * 1e9 // PERIOD_NS), stop)
    leave_real_time()
    np.savez(args.trace, release_wall_ns=t0 + to_wall + PERIOD_NS * np.arange(len(late), dtype=np.int64),
             lateness_ns=np.array(late, dtype=np.int64))
    return 0


if __name__ == "__main__":
    sys.exit(main())
