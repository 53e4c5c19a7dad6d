#!/usr/bin/env python3
"""Benchmark of a full capture run in lockstep (plots excluded): real-time factor, planner cycle, method cost.

Prints, per case, the simulated and wall time of a whole capture, the time of one planner cycle (its `_prepare`
plus its `_plan`, median and max), and for case dual the time spent solving joint rates (factorisation plus
solve) with the decomposed method against the full GJM (Eq. 35), each in its own run.
Run: python3 benchmarks/bench_capture.py [--repeat N]

``--ratio`` prints instead the figure of issue #16 for each case and method: the run's speed against the
physics-only speed, both measured in this process (``mj_step`` of the same model alone, 1000 steps a simulated
second, best of 3 batches of 2000 before each run, the best of them kept), best of ``--repeat`` runs, with the
machine yardstick and the load average, by the wall clock and by CPU time:

    python3 benchmarks/bench_capture.py --ratio --repeat 3
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture


def timed_run(cfg: RunConfig) -> dict:
    """One run with the planner's work timed from outside (the node reads no clock), summed per cycle.

    A cycle's planning is `_prepare` (FK and the solver's factorisation, once the telemetry is in) and
    `_prepare_estimates` (Step 4's filter update, once the camera frames are in) plus `_plan` at the release;
    its joint-rate cost is `_factor` plus `_solve`, wherever they ran.
    """
    import dualarm_hil.planner.node as node_mod

    cls = node_mod.PlannerNode
    plan_by_cycle: dict[int, float] = {}
    solve_by_cycle: dict[int, float] = {}
    now = {"cycle": 0}
    names = ("_prepare", "_prepare_estimates", "_plan", "_factor", "_solve")
    originals = {name: getattr(cls, name) for name in names}

    def timed(name: str, into: dict[int, float], sets_cycle: bool):
        orig = originals[name]

        def wrapper(self, *args):
            if sets_cycle:
                now["cycle"] = args[0] // self.config.cycle_ns  # _prepare_estimates follows its cycle's _prepare
            t0 = time.perf_counter()
            try:
                return orig(self, *args)
            finally:
                into[now["cycle"]] = into.get(now["cycle"], 0.0) + time.perf_counter() - t0
        return wrapper

    cls._prepare = timed("_prepare", plan_by_cycle, True)
    cls._prepare_estimates = timed("_prepare_estimates", plan_by_cycle, False)
    cls._plan = timed("_plan", plan_by_cycle, True)
    cls._factor = timed("_factor", solve_by_cycle, False)
    cls._solve = timed("_solve", solve_by_cycle, False)
    try:
        s = run_capture(cfg, plots=False).summary
    finally:
        for name, orig in originals.items():
            setattr(cls, name, orig)
    cycles = sorted(set(plan_by_cycle) & set(solve_by_cycle))  # the cycles that planned (not only prepared)
    return {"summary": s, "plan": [plan_by_cycle[c] for c in cycles], "solve": [solve_by_cycle[c] for c in cycles]}


def ratio(repeat: int) -> None:
    """Print, per case and method, the best run's speed as a fraction of the physics-only speed (issue #16).

    Both by the wall clock and by the process's CPU time: on a machine shared with other work the wall clock
    also counts the time the process waited for a core, which the CPU time leaves out for both figures."""
    import os

    sys.path.insert(0, str(Path(__file__).resolve().parent))  # run as a script: profile_run is its sibling
    from profile_run import mj_step_us, yardstick_us

    print(f"yardstick: numpy x + x on (2, 6, 3) = {yardstick_us():.2f} µs; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    configs = (("dual / decomposed", RunConfig(case="dual")), ("dual / gjm", RunConfig(case="dual", method="gjm")),
               ("balance / decomposed", RunConfig(case="balance")),
               ("balance / gjm", RunConfig(case="balance", method="gjm")))
    for label, cfg in configs:
        mj = mj_cpu = float("inf")
        wall: list[float] = []
        cpu: list[float] = []
        for _ in range(repeat):  # the physics timed beside each run: both see the same load, best of each kept
            mj = min(mj, mj_step_us(cfg, repeat=3))
            mj_cpu = min(mj_cpu, mj_step_us(cfg, repeat=3, clock=time.process_time_ns))
            c0 = time.process_time()
            s = run_capture(cfg, plots=False).summary
            cpu.append((time.process_time() - c0) / s["sim_time_s"] * 1e3)  # the whole run_capture
            wall.append(s["wall_time_s"] / s["sim_time_s"] * 1e3)  # run_until alone (the summary's wall time)
        print(f"{label:21s} capture {s['capture_time_s']} s | wall: mj_step alone {mj:.1f} µs, run "
              f"{min(wall):.1f} ms per simulated second (x{1e3 / min(wall):.1f} real time), ratio "
              f"{mj / min(wall):.2f} (best of {repeat}; each {', '.join(f'{mj / x:.2f}' for x in wall)}) | CPU: "
              f"mj_step {mj_cpu:.1f} µs, run {min(cpu):.1f} ms, ratio {mj_cpu / min(cpu):.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1, help="runs per configuration (the best wall time is kept)")
    ap.add_argument("--ratio", action="store_true", help="the run's speed against the physics-only speed (#16)")
    args = ap.parse_args()
    if args.ratio:
        ratio(args.repeat)
        return
    rows = {}
    configs = (("dual / decomposed", RunConfig(case="dual")), ("dual / gjm", RunConfig(case="dual", method="gjm")),
               ("balance", RunConfig(case="balance")))
    for label, cfg in configs:
        best = min((timed_run(cfg) for _ in range(args.repeat)), key=lambda r: r["summary"]["wall_time_s"])
        s = best["summary"]
        rows[label] = best
        print(f"{label:18s} captured={s['captured']} at {s['capture_time_s']} s | sim {s['sim_time_s']:.2f} s in "
              f"{s['wall_time_s']:.2f} s wall = x{s['real_time_factor']:.1f} real time | planner cycle median "
              f"{statistics.median(best['plan']) * 1e3:.2f} ms, max {max(best['plan']) * 1e3:.2f} ms (first cycle "
              f"{best['plan'][0] * 1e3:.2f}, max of the others {max(best['plan'][1:]) * 1e3:.2f}) | "
              f"joint-rate solve median {statistics.median(best['solve']) * 1e3:.3f} ms")
    dec = statistics.median(rows["dual / decomposed"]["solve"])
    gjm = statistics.median(rows["dual / gjm"]["solve"])
    print(f"decomposed / GJM solve-time ratio (medians): {dec / gjm:.2f}")


if __name__ == "__main__":
    main()
