#!/usr/bin/env python3
"""The platform's floor for real-time loops: one process sleeping to absolute 1 ms deadlines, nothing else to do.

    python benchmarks/bench_wakeup.py [--seconds S] [--period-us P] [--rt-priority N] [--spin-us U] [--cpu N]

Prints the wake-up lateness (p50, p99, p99.9, max) and the stalls over 1 ms and 5 ms with when they happened, and
the hypervisor's steal time over the run. What a lone sleeper cannot meet, no layout of the HIL's processes can.
With --spin-us it sleeps to U µs before each deadline and spins the rest (is the stall in waking up, or in running?).
Its loop is the one of the probes `run --realtime --probe` pins on each CPU (dualarm_hil.realtime.diagnostics.probe).
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from dualarm_hil.executors.timing import percentile
from dualarm_hil.realtime.diagnostics.probe import prepare_loop, sleep_loop


def steal_s() -> float:
    """Steal time so far (s) from /proc/stat."""
    try:
        return int(Path("/proc/stat").read_text().split()[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=30.0, help="how long to run [%(default)s]")
    ap.add_argument("--period-us", type=int, default=1000, help="loop period [%(default)s µs]")
    ap.add_argument("--rt-priority", type=int, default=None, help="SCHED_FIFO priority (default: SCHED_OTHER)")
    ap.add_argument("--spin-us", type=int, default=0, help="sleep to this long before each deadline, then spin [0]")
    ap.add_argument("--cpu", type=int, default=None, help="pin to this CPU (default: any)")
    args = ap.parse_args()
    try:
        stop, notes = prepare_loop(args.cpu, args.rt_priority)
    except ValueError as exc:
        ap.error(str(exc))
    for note in notes:
        print("note:", note)
    period = args.period_us * 1000
    spin = args.spin_us * 1000
    n = int(args.seconds * 1e9 // period)
    steal0 = steal_s()
    _t0, late = sleep_loop(period, n, stop, spin)
    steal = steal_s() - steal0
    n = len(late)
    values = sorted(late)
    stalls = [(k * period / 1e9, v / 1e6) for k, v in enumerate(late) if v > 5_000_000]
    policy = f"SCHED_FIFO {args.rt_priority}" if args.rt_priority else "SCHED_OTHER"
    print(f"lone sleeper, {args.period_us} µs period, {policy}, spin {args.spin_us} µs, "
          f"{n} cycles, load {os.getloadavg()[0]:.2f}, steal {steal:.2f} s")
    print(f"  lateness p50 {percentile(values, 50) / 1e3:.0f} µs, p99 {percentile(values, 99) / 1e3:.0f} µs, "
          f"p99.9 {percentile(values, 99.9) / 1e3:.0f} µs, max {values[-1] / 1e3:.0f} µs")
    print(f"  over 1 ms: {sum(v > 1_000_000 for v in late)}, over 5 ms: {len(stalls)}"
          + (f" at (s, ms) {[(round(t, 2), round(v, 1)) for t, v in stalls[:10]]}" if stalls else ""))


if __name__ == "__main__":
    main()
