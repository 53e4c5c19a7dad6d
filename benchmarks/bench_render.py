#!/usr/bin/env python3
"""Benchmark of the run folder's pictures (issue #15): render a 25 s run at 10 frames/s, target ≤ 30 s.

The 25 s table is case dual's run to its capture (22.56 s) held at its last state to 25 s, so there are 251
frames (the cost of a frame does not depend on what it shows). Prints the wall time of `render_run` (initial.png,
final.png and capture.gif, or capture.mp4 with ``--format mp4``, at 640x480, worker start and GL setup
included) and the run's own lockstep time (the summary's ``wall_time_s``) with and without the pictures: they
are drawn after the run's clock stops, so ``--no-render`` changes nothing there.
Run: python3 benchmarks/bench_render.py [--repeat N] [--runs N] [--size WxH] [--format gif|mp4]
"""

from __future__ import annotations

import argparse
import os
import resource
import tempfile
import time
from pathlib import Path

import numpy as np

from dualarm_hil.render.launch import RenderOptions, render_run
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture
from dualarm_hil.system.recorder import COLUMNS


def held_to(folder: Path, t_end: float, hz: float = 20.0) -> None:
    """Extend the folder's trajectories.csv to ``t_end`` with its last row held."""
    path = folder / "trajectories.csv"
    table = np.loadtxt(path, delimiter=",", skiprows=1)
    extra = np.arange(table[-1, 0] + 1 / hz, t_end + 1e-9, 1 / hz)
    tail = np.repeat(table[-1:], len(extra), axis=0)
    tail[:, 0] = extra
    np.savetxt(path, np.vstack([table, tail]), delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")


def _children_cpu_s() -> float:
    """CPU time of the finished child processes (the render workers): what the machine's load does not inflate."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=3)
    p.add_argument("--size", default="640x480")
    p.add_argument("--runs", type=int, default=None, help="lockstep runs with and without pictures [--repeat]")
    p.add_argument("--format", choices=("gif", "mp4"), default="gif", help="the animation's format [gif]")
    args = p.parse_args()
    w, h = (int(v) for v in args.size.split("x"))
    print(f"load average {os.getloadavg()[0]:.1f}")
    with tempfile.TemporaryDirectory(prefix="bench-render-") as tmp:
        walls = {False: [], True: []}
        for i in range(max(1, args.repeat if args.runs is None else args.runs)):
            for render in (False, True):
                out = Path(tmp) / f"run-{i}-{render}"
                t0 = time.perf_counter()
                s = run_capture(RunConfig(case="dual"), out_dir=out, plots=False, render=render).summary
                total = time.perf_counter() - t0
                walls[render].append(s["wall_time_s"])
                print(f"run {i} render={render!s:<5}: lockstep {s['wall_time_s']:.2f} s, whole call {total:.2f} s")
        for render, values in walls.items():
            print(f"lockstep wall_time_s, render={render}: best {min(values):.2f} s, median {np.median(values):.2f} s")
        folder = Path(tmp) / "run-0-False"
        held_to(folder, 25.0)
        for i in range(args.repeat):
            t0, cpu0 = time.perf_counter(), _children_cpu_s()
            outcome = render_run(folder, RenderOptions(width=w, height=h, fps=10.0, format=args.format))
            took, cpu = time.perf_counter() - t0, _children_cpu_s() - cpu0
            anim = folder / f"capture.{args.format}"
            print(f"render {i}: {took:.1f} s wall, {cpu:.1f} s CPU (the worker's user + system) for 25 s at 10 "
                  f"frames/s ({outcome.backend}, {w}x{h}, "
                  f"{anim.name} {anim.stat().st_size / 1e6:.1f} MB){'; ' + outcome.note if outcome.note else ''}")
    print(f"load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
