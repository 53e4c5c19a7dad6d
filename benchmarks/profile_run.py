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


def mj_step_us(cfg: RunConfig, *, repeat: int = 5, number: int = 2000) -> float:
    """One ``mj_step`` of the run's plant model, alone [µs], best of ``repeat`` batches of ``number`` single steps.

    The plant starts as the run does (no weld active, so the constraint stage is off); each batch starts from the
    same state so that the batches are alike."""
    plant = build_system(cfg).plant
    m, d = plant.model, plant.data
    qpos, qvel = d.qpos.copy(), d.qvel.copy()
    best = float("inf")
    for _ in range(repeat):
        d.qpos[:], d.qvel[:] = qpos, qvel
        step = mujoco.mj_step
        t0 = time.perf_counter_ns()
        for _ in range(number):
            step(m, d)
        best = min(best, (time.perf_counter_ns() - t0) / number / 1e3)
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=["dual", "balance", "both"], default="both")
    ap.add_argument("--method", choices=["decomposed", "gjm", "both"], default="decomposed")
    args = ap.parse_args()
    print(f"yardstick: numpy x + x on (2, 6, 3) = {yardstick_us():.2f} µs")
    cases = ("dual", "balance") if args.case == "both" else (args.case,)
    methods = ("decomposed", "gjm") if args.method == "both" else (args.method,)
    for case in cases:
        for method in methods:
            breakdown(RunConfig(case=case, method=method))


if __name__ == "__main__":
    main()
