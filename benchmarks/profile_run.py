#!/usr/bin/env python3
"""Where a simulated second of a lockstep capture run goes, beside the physics-only limit (issue #16).

Prints, per simulated second, the wall time of each component's steps (the 12 JCs together, the cameras and the
GNC together, ...), of the plant's latch, of the run's stop test and of the channel (submit, settle, advance,
take_rx), and what is left: the executor's own loop. Beside it: one ``mj_step`` of the same model timed alone
(the physics-only limit, 1000 steps a simulated second) and MuJoCo's own time inside the run.

Each part is timed by a wrapper (``perf_counter_ns`` around the call, ~0.2-0.4 µs a call, charged to the part it
wraps), so the timed run is slower than a plain one; the plain run's wall time is printed first and the ratio
``physics-only / plain run`` is the figure of issue #16 (`bench_capture.py --ratio` prints it best of 3).

    python3 benchmarks/profile_run.py [--case dual|balance] [--method decomposed|gjm]
    python3 benchmarks/profile_run.py --scaling          # wall time against --t-max, sweep against workers
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

import dualarm_hil.executors.lockstep as lockstep_mod
from dualarm_hil.system.assembly import build_system
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture


def yardstick_us() -> float:
    """The machine yardstick of docs/performance.md: numpy ``x + x`` on a (2, 6, 3) array [µs], best of 7."""
    import timeit

    x = np.ones((2, 6, 3))
    return min(timeit.repeat(lambda: x + x, number=20000, repeat=7)) / 20000 * 1e6


def mj_step_us(cfg: RunConfig, *, repeat: int = 5, number: int = 2000,
               clock: Callable[[], int] = time.perf_counter_ns) -> float:
    """One ``mj_step`` of the run's plant model, alone [µs], best of ``repeat`` batches of ``number`` single steps.

    The plant starts as the run does (no weld active, so the constraint stage is off); each batch starts from the
    same state so that the batches are alike. ``clock`` is the wall clock, or ``time.process_time_ns`` for the
    process's CPU time (what a machine shared with other work measures more steadily)."""
    plant = build_system(cfg).plant
    m, d = plant.model, plant.data
    qpos, qvel = d.qpos.copy(), d.qvel.copy()
    best = float("inf")
    for _ in range(repeat):
        d.qpos[:], d.qvel[:] = qpos, qvel
        step = mujoco.mj_step
        t0 = clock()
        for _ in range(number):
            step(m, d)
        best = min(best, (clock() - t0) / number / 1e3)
    return best


def _group(name: str) -> str:
    if name.startswith("JC_"):
        return "JC firmware (12)"
    if name.startswith(("CAM_", "GNC")):
        return "cameras + GNC"
    if name.startswith("EEC_"):
        return "gripper controllers (2)"
    return {"RWC": "reaction-wheel controller", "planner": "planner", "plant": "plant step (physics)",
            "recorder": "recorder"}.get(name, name)


def timed_run(cfg: RunConfig) -> tuple[dict[str, Any], dict[str, float], dict[str, int], float]:
    """One run with every part timed: (summary, ns per part, calls per part, ns inside mujoco.mj_step)."""
    spent: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)

    def wrap(part: str, fn: Callable[..., Any]) -> Callable[..., Any]:
        clock = time.perf_counter_ns

        def timed(*args: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args)
            finally:
                spent[part] += clock() - t0
                calls[part] += 1
        return timed

    original_add, original_latch, original_run = (lockstep_mod.LockstepExecutor.add,
                                                  lockstep_mod.LockstepExecutor.add_latch,
                                                  lockstep_mod.LockstepExecutor.run_until)

    def add(self: Any, component: Any, **kw: Any) -> None:
        component.step = wrap(_group(component.name), component.step)
        original_add(self, component, **kw)

    def add_latch(self: Any, latch: Any) -> None:
        if callable(getattr(latch, "latch", None)) and not callable(getattr(latch, "commit", None)):
            latch.latch = wrap("plant latch", latch.latch)
        else:
            latch.commit = wrap("latches", latch.commit)
        original_latch(self, latch)

    def run_until(self: Any, t_end_ns: int, **kw: Any) -> Any:
        ch = self.channel
        for method in ("submit", "settle_before", "advance_to", "next_event_ns", "take_rx"):
            setattr(ch, method, wrap("channel (bus model)", getattr(ch, method)))
        if kw.get("stop") is not None:
            kw["stop"] = wrap("stop test", kw["stop"])
        return original_run(self, t_end_ns, **kw)

    mj_ns = [0]
    original_step = mujoco.mj_step

    def mj_step(*args: Any) -> None:
        t0 = time.perf_counter_ns()
        original_step(*args)
        mj_ns[0] += time.perf_counter_ns() - t0

    lockstep_mod.LockstepExecutor.add = add  # type: ignore[method-assign]
    lockstep_mod.LockstepExecutor.add_latch = add_latch  # type: ignore[method-assign]
    lockstep_mod.LockstepExecutor.run_until = run_until  # type: ignore[method-assign]
    mujoco.mj_step = mj_step
    try:
        summary = run_capture(cfg, plots=False).summary
    finally:
        lockstep_mod.LockstepExecutor.add = original_add  # type: ignore[method-assign]
        lockstep_mod.LockstepExecutor.add_latch = original_latch  # type: ignore[method-assign]
        lockstep_mod.LockstepExecutor.run_until = original_run  # type: ignore[method-assign]
        mujoco.mj_step = original_step
    return summary, dict(spent), dict(calls), float(mj_ns[0])


def breakdown(cfg: RunConfig) -> None:
    """Print the table of one case: ms of wall time per simulated second, part by part."""
    plain = run_capture(cfg, plots=False).summary
    mj = mj_step_us(cfg)
    summary, spent, calls, mj_in_run = timed_run(cfg)
    sim_s = summary["sim_time_s"]
    wall_ns = summary["wall_time_s"] * 1e9
    print(f"case {cfg.case} / {cfg.method}: {sim_s:.2f} s simulated; plain run {plain['wall_time_s']:.3f} s wall "
          f"(x{plain['real_time_factor']:.1f} real time); timed run {summary['wall_time_s']:.3f} s")
    print(f"  physics-only limit: mj_step alone {mj:.1f} µs = {mj:.1f} ms per simulated second "
          f"(x{1e3 / mj:.0f} real time); ratio physics-only / plain run = "
          f"{mj * 1e-3 * sim_s / plain['wall_time_s']:.2f}")
    print(f"  {'part':30s} {'ms per sim s':>12s} {'calls per sim s':>16s} {'µs a call':>10s}")
    rows = sorted(spent.items(), key=lambda kv: -kv[1])
    for part, ns in rows:
        n = calls[part]
        print(f"  {part:30s} {ns / 1e6 / sim_s:12.2f} {n / sim_s:16.0f} {ns / n / 1e3:10.2f}")
    rest = wall_ns - sum(spent.values())
    print(f"  {'executor loop (the rest)':30s} {rest / 1e6 / sim_s:12.2f}")
    print(f"  {'total (timed run)':30s} {wall_ns / 1e6 / sim_s:12.2f}")
    print(f"  inside mujoco.mj_step during the run: {mj_in_run / 1e6 / sim_s:.2f} ms per simulated second")


def against_t_max(case: str, t_maxes: tuple[float, ...], repeat: int = 3) -> None:
    """A run's wall time against ``--t-max`` (runs that end at t_max, before the capture), best of ``repeat``, and
    the time it spends outside ``run_until`` (building the system, the summary): the per-run overhead of issue
    #16's item 4."""
    print(f"wall time against t_max (case {case}, best of {repeat}; 'run' is run_until alone, 'whole' the whole "
          "run_capture):")
    for t_max in t_maxes:
        cfg = RunConfig(case=case, t_max_s=t_max)
        best: tuple[float, dict[str, Any]] | None = None
        cpu = float("inf")
        for _ in range(repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            summary = run_capture(cfg, plots=False).summary
            took = time.perf_counter() - t0
            cpu = min(cpu, time.process_time() - c0)
            if best is None or summary["wall_time_s"] < best[1]["wall_time_s"]:
                best = (took, summary)
        assert best is not None
        whole, s = best
        print(f"  t_max {t_max:5.1f} s: sim {s['sim_time_s']:6.2f} s, run {s['wall_time_s']:6.3f} s "
              f"({s['wall_time_s'] / s['sim_time_s'] * 1e3:5.1f} ms per simulated second), whole "
              f"{whole:6.3f} s, outside run_until {(whole - s['wall_time_s']) * 1e3:5.0f} ms | CPU of the whole "
              f"{cpu:6.3f} s ({cpu / s['sim_time_s'] * 1e3:5.1f} ms per simulated second)")
    cfg = RunConfig(case=case)
    for label in ("first", "again"):
        t0 = time.perf_counter()
        build_system(cfg)
        print(f"  build_system ({label} in this process; model, MJCF, 12 JCs, DBC): "
              f"{(time.perf_counter() - t0) * 1e3:.0f} ms")


def _point_run(point: Any) -> dict[str, Any]:
    """A sweep worker's run of one point (`sweep.rows.run_point`), with the worker's peak memory after it."""
    import os
    import resource

    from dualarm_hil.sweep.rows import run_point

    t0 = time.perf_counter()
    row, _ = run_point(point)
    return {"pid": os.getpid(), "whole_s": time.perf_counter() - t0, "run_s": row["wall_time_s"],
            "status": row["status"], "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def sweep_points(case: str, n: int) -> list[Any]:
    """``n`` runs of ``case``, one per seed, as a sweep's grid points."""
    from dualarm_hil.sweep.grid import GridPoint

    return [GridPoint(i, case, "seed", i, i, RunConfig(case=case, seed=i)) for i in range(n)]


def sweep_rate(case: str, n: int, workers: tuple[int, ...]) -> None:
    """Runs per minute of an ``n``-run sweep on a local spawned pool and on a Dask LocalCluster (processes, one
    thread each), pool start included, and each worker's peak memory."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    points = sweep_points(case, n)
    print(f"sweep of {n} runs of case {case} (seeds 0..{n - 1}), pool start included:")
    for backend in ("local", "dask"):
        for w in workers:
            t0 = time.perf_counter()
            if backend == "local":
                ctx = multiprocessing.get_context("spawn")
                with ProcessPoolExecutor(max_workers=w, mp_context=ctx) as pool:
                    results = list(pool.map(_point_run, points))
            else:
                from dask.distributed import Client, LocalCluster

                with LocalCluster(n_workers=w, threads_per_worker=1, processes=True, dashboard_address=":0") as lc, \
                        Client(lc) as client:
                    results = client.gather([client.submit(_point_run, p, pure=False) for p in points])
            wall = time.perf_counter() - t0
            mem: dict[int, float] = {}
            for r in results:
                mem[r["pid"]] = max(mem.get(r["pid"], 0.0), r["maxrss_mb"])
            per_run = [r["whole_s"] for r in results]
            over = [r["whole_s"] - r["run_s"] for r in results]
            print(f"  {backend:5s} {w} worker(s): {wall:6.1f} s = {n / wall * 60:5.1f} runs per minute; a run "
                  f"{min(per_run):.2f}-{max(per_run):.2f} s in its worker, of which outside run_until "
                  f"{min(over) * 1e3:.0f}-{max(over) * 1e3:.0f} ms; peak memory per worker "
                  f"{', '.join(f'{m:.0f}' for m in sorted(mem.values()))} MB; "
                  f"{sum(r['status'] == 'completed' for r in results)}/{n} completed")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=["dual", "balance", "both"], default="both")
    ap.add_argument("--method", choices=["decomposed", "gjm", "both"], default="decomposed")
    ap.add_argument("--scaling", action="store_true",
                    help="instead of the breakdown: wall time against t_max, a sweep's runs per minute against workers")
    ap.add_argument("--runs", type=int, default=6, help="runs of the --scaling sweep (case balance; 0: no sweep)")
    args = ap.parse_args()
    print(f"yardstick: numpy x + x on (2, 6, 3) = {yardstick_us():.2f} µs")
    if args.scaling:
        import os

        print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
        against_t_max("dual", (2.0, 5.0, 10.0, 20.0))
        if args.runs:
            sweep_rate("balance", args.runs, (1, 2))
        return
    cases = ("dual", "balance") if args.case == "both" else (args.case,)
    methods = ("decomposed", "gjm") if args.method == "both" else (args.method,)
    for case in cases:
        for method in methods:
            breakdown(RunConfig(case=case, method=method))


if __name__ == "__main__":
    main()
