"""Real-time loop timing of the whole HIL on this machine: every JC's lateness and overruns, the planner's deadlines.

    python benchmarks/bench_realtime.py [--layout per-node|grouped|compact] [--rt-priority auto|off|P] [--repeat N]
                                        [--t-max S] [--time-scale F] [--interface I --channel C] [--probe]

Runs the case-dual capture in real time (default udp_multicast on a port of its own) and prints, per run, the
worst JC loop (lateness p99 and max, overrun share), the plant and the planner, the planner's missed deadlines,
and whether the targets hold: every 200 Hz JC loop p99 lateness <= 1 ms and overruns <= 0.1 %, no missed
planner deadline. It also prints the machine's load, because the cores are shared (docs/realtime.md).

With --probe a lone sleeper (bench_wakeup.py) runs pinned on each CPU at SCHED_FIFO 98, above every loop of the
run, for the whole run: whatever holds a probe past 1 ms is the kernel's or the hypervisor's, not the run's
schedule. The targets are then judged again on the cycles outside the probes' holds.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dualarm_hil.planner.node import PlannerConfig
from dualarm_hil.realtime.command import rt_priority_choice
from dualarm_hil.realtime.launcher import LAYOUTS, run_realtime
from dualarm_hil.realtime.stalls import hold_windows, judge_outside, load_traces
from dualarm_hil.realtime.summary import nodes_of
from dualarm_hil.system.config import RunConfig

PROBE = Path(__file__).with_name("bench_wakeup.py")
#: The probes' SCHED_FIFO priority: above every loop of a run (base + 3), below the kernel's migration threads.
PROBE_PRIORITY = 98
#: A probe cycle later than this is a hold of its CPU.
PROBE_HOLD_NS = 1_000_000


def cpu_seconds_stolen() -> float:
    """Steal time so far (s) from /proc/stat: time the hypervisor ran something else on our vCPUs."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def start_probes(out: Path, seconds: float) -> list[tuple[int, Path, subprocess.Popen]]:
    """One pinned top-priority sleeper per CPU this process may use, each tracing to ``out/probe-cpuN.npz``."""
    probes = []
    for cpu in sorted(os.sched_getaffinity(0)):
        trace = out / f"probe-cpu{cpu}.npz"
        with open(out / f"probe-cpu{cpu}.log", "wb") as log:
            proc = subprocess.Popen([sys.executable, str(PROBE), "--cpu", str(cpu), "--rt-priority",
                                     str(PROBE_PRIORITY), "--seconds", repr(seconds), "--trace", str(trace)],
                                    stdout=log, stderr=subprocess.STDOUT)
        probes.append((cpu, trace, proc))
    return probes


def stop_probes(probes: list[tuple[int, Path, subprocess.Popen]]) -> None:
    for _cpu, _trace, proc in probes:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
    for _cpu, _trace, proc in probes:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def probe_verdict(s: dict, probes: list[tuple[int, Path, subprocess.Popen]]) -> dict:
    """The probes' holds during the run, and the loop targets judged on the cycles outside them."""
    timing, out = s["timing"], s["_out"]
    epoch, scale = timing["epoch_wall_ns"], timing["time_scale"]
    holds: dict[int, list[tuple[int, int]]] = {}
    for cpu, trace, _proc in probes:
        with np.load(trace) as z:
            release, late = z["release_wall_ns"] - epoch, z["lateness_ns"]
        during = (release >= 0) & (release <= int(s["sim_time_s"] * 1e9 * scale))
        holds[cpu] = hold_windows(release[during], late[during], PROBE_HOLD_NS)
    reports = {f.stem: json.loads(f.read_text()) for f in (out / "nodes").glob("*.json")}
    cfg = PlannerConfig()
    windows = sorted(w for ws in holds.values() for w in ws)
    judged = judge_outside(load_traces(out / "nodes", scale), windows, nodes_of(reports).get("PLANNER"),
                           cfg.cycle_ns, cfg.compute_ns, scale)
    return {"holds": holds, **judged}


def one_run(args: argparse.Namespace, k: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"bench-realtime-{k}-"))
    kwargs = {"interface": args.interface, "channel": args.channel}
    if args.interface == "udp_multicast":
        kwargs["bus_kwargs"] = {"port": random.randint(40000, 60000)}
        if args.hop_limit is not None:
            kwargs["bus_kwargs"]["hop_limit"] = args.hop_limit
    load0, steal0 = os.getloadavg()[0], cpu_seconds_stolen()
    probes = start_probes(out, args.t_max * args.time_scale + 600) if args.probe else []
    try:
        result = run_realtime(RunConfig(case="dual", t_max_s=args.t_max), out_dir=out, plots=False,
                              layout=args.layout, rt_priority=args.rt_priority, time_scale=args.time_scale,
                              say=lambda _line: None, **kwargs)
    finally:
        stop_probes(probes)
    s = result.summary
    s["_load"] = (load0, os.getloadavg()[0])
    s["_steal_s"] = cpu_seconds_stolen() - steal0
    s["_out"] = out
    if probes:
        s["_probe"] = probe_verdict(s, probes)
    return s


def report(s: dict) -> tuple[bool, bool | None]:
    timing = s["timing"]
    jcs = {n: t for n, t in timing["nodes"].items() if n.startswith("JC_")}
    worst_p99 = max(jcs.items(), key=lambda kv: kv[1]["lateness_us"]["p99"])
    worst_ovr = max(jcs.items(), key=lambda kv: kv[1]["overrun_pct"])
    plant, planner = timing["nodes"]["plant"], timing["planner_deadlines"]
    targets = timing["targets"]
    cmd = planner["commands_sent_after_release_us"]
    step = planner.get("planning_step_us", {"p50": float("nan"), "max": float("nan")})
    print(f"  {timing['scheduling']['reason']}")
    print(f"  status {s['status']}, captured {s['captured']} at {s['capture_time_s']} s, {s['sim_time_s']:.1f} s "
          f"bus time in {s['wall_time_s']:.1f} s wall; load {s['_load'][0]:.2f} -> {s['_load'][1]:.2f}, "
          f"steal {s['_steal_s']:.2f} s")
    print(f"  JC loops ({len(jcs)} x {next(iter(jcs.values()))['cycles']} cycles): worst p99 "
          f"{worst_p99[1]['lateness_us']['p99']:.0f} us ({worst_p99[0]}), worst max "
          f"{max(t['lateness_us']['max'] for t in jcs.values()):.0f} us, worst overruns "
          f"{worst_ovr[1]['overrun_pct']:.3f} % ({worst_ovr[0]}), all JCs {sum(t['overruns'] for t in jcs.values())}")
    print(f"  plant: p99 {plant['lateness_us']['p99']:.0f} us, max {plant['lateness_us']['max']:.0f} us, overruns "
          f"{plant['overrun_pct']:.3f} %")
    print(f"  planner: {planner['missed']} of {planner['cycles']} cycles missed (SYNC p99 "
          f"{planner['sync_lateness_us']['p99']:.0f} us; commands p50 {cmd['p50']:.0f}, max {cmd['max']:.0f} us "
          f"after the planning release; the planning step itself p50 {step['p50']:.0f}, max {step['max']:.0f} us)")
    verdict = {"JC p99 <= 1 ms": targets["jc_p99"], "JC overruns <= 0.1 %": targets["jc_overruns"],
               "no missed planner deadline": targets["planner_deadlines"]}
    print("  targets: " + ", ".join(f"{k}: {'yes' if v else 'NO'}" for k, v in verdict.items()))
    stalls = timing.get("stalls") or {}
    if stalls.get("count") is not None:
        outside = stalls["targets_outside_stalls"]
        print(f"  machine stalls: {stalls['count']} ({stalls['total_ms']:.1f} ms in all, longest "
              f"{stalls['longest_ms']:.1f} ms); outside them: JC p99 {stalls['outside']['jc_lateness_p99_us']:.0f} us, "
              f"overruns {stalls['outside']['jc_overrun_pct']:.3f} %, planner missed "
              f"{stalls['outside']['planner_missed']}: targets "
              + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in outside.items()))
    held = all(verdict.values())
    probe = s.get("_probe")
    if probe is None:
        return held, None
    outside, ok = probe["outside"], probe["targets"]
    print("  probe holds over 1 ms: " + ", ".join(
        f"cpu{cpu} {len(w)} (longest {max((b - a for a, b in w), default=0) / 1e6:.1f} ms)"
        for cpu, w in probe["holds"].items())
        + f"; outside them: JC p99 {outside['jc_lateness_p99_us']:.0f} us, overruns {outside['jc_overrun_pct']:.3f} %, "
          f"planner missed {outside['planner_missed']}: targets "
        + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in ok.items()))
    return held, all(v is not False for v in ok.values())


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--layout", choices=LAYOUTS, default="per-node")
    p.add_argument("--rt-priority", type=rt_priority_choice, default="auto",
                   help="auto (the run's default: SCHED_FIFO 10 where permitted), off, or a base priority [auto]")
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--t-max", type=float, default=60.0, help="bus seconds at most (the run stops at capture)")
    p.add_argument("--time-scale", type=float, default=1.0)
    p.add_argument("--interface", default="udp_multicast")
    p.add_argument("--channel", default=None)
    p.add_argument("--hop-limit", type=int, default=None, help="udp_multicast TTL (default: the run's, 0: host-local)")
    p.add_argument("--probe", action="store_true",
                   help=f"a sleeper pinned on each CPU at SCHED_FIFO {PROBE_PRIORITY} tells the host's holds apart")
    args = p.parse_args()
    print(f"bench_realtime: layout {args.layout}, rt priority {args.rt_priority or 'off'}, {os.cpu_count()} CPUs, "
          f"interface {args.interface}, time scale {args.time_scale:g}, {time.strftime('%Y-%m-%d %H:%M')}")
    held = held_outside = 0
    for k in range(args.repeat):
        print(f"run {k + 1}/{args.repeat}:")
        strict, outside = report(one_run(args, k))
        held += strict
        held_outside += bool(outside)
    print(f"targets held in {held} of {args.repeat} runs"
          + (f"; outside the probes' holds in {held_outside} of {args.repeat}" if args.probe else ""))


if __name__ == "__main__":
    main()
