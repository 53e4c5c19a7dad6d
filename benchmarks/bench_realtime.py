"""Real-time loop timing of the whole HIL on this machine: every JC's lateness and overruns, the planner's deadlines.

    python benchmarks/bench_realtime.py [--layout per-node|grouped|compact] [--rt-priority auto|off|P] [--repeat N]
                                        [--t-max S] [--time-scale F] [--interface I --channel C] [--probe]

Runs the case-dual capture in real time (default udp_multicast on a port of its own) and prints, per run, the
worst JC loop (lateness p99 and max, overrun share), the plant and the planner, the planner's missed deadlines,
and whether the targets hold: every 200 Hz JC loop p99 lateness <= 1 ms and overruns <= 0.1 %, no missed
planner deadline. It also prints the machine's load, because the cores are shared (docs/realtime.md).

With --probe (`run --realtime --probe`) a sleeper runs pinned on each CPU at SCHED_FIFO 98, above every loop of
the run, for the whole run: whatever holds a probe past 1 ms is the kernel's or the hypervisor's, not the run's
schedule. The targets are then judged again on the cycles outside the probes' holds.
"""

from __future__ import annotations

import argparse
import os
import random
import tempfile
import time
from pathlib import Path

from dualarm_hil.cli.run_realtime import rt_priority_choice
from dualarm_hil.realtime.diagnostics.probe import PROBE_PRIORITY
from dualarm_hil.realtime.launcher import LAYOUTS, RealtimeOptions, run_realtime
from dualarm_hil.system.config import RunConfig


def cpu_seconds_stolen() -> float:
    """Steal time so far (s) from /proc/stat: time the hypervisor ran something else on our vCPUs."""
    try:
        fields = Path("/proc/stat").read_text().splitlines()[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return float("nan")


def one_run(args: argparse.Namespace, k: int) -> dict:
    out = Path(tempfile.mkdtemp(prefix=f"bench-realtime-{k}-"))
    kwargs = {"interface": args.interface, "channel": args.channel}
    if args.interface == "udp_multicast":
        kwargs["bus_kwargs"] = {"port": random.randint(40000, 60000)}
        if args.hop_limit is not None:
            kwargs["bus_kwargs"]["hop_limit"] = args.hop_limit
    load0, steal0 = os.getloadavg()[0], cpu_seconds_stolen()
    options = RealtimeOptions(out_dir=out, plots=False, layout=args.layout, rt_priority=args.rt_priority,
                              time_scale=args.time_scale, probe=args.probe, **kwargs)
    result = run_realtime(RunConfig(case="dual", t_max_s=args.t_max), options, say=lambda _line: None)
    s = result.summary
    s["_load"] = (load0, os.getloadavg()[0])
    s["_steal_s"] = cpu_seconds_stolen() - steal0
    s["_out"] = out
    return s


def outside_them(outside: dict, targets: dict) -> str:
    """The targets judged on the cycles outside some windows (the stalls, or the probes' holds)."""
    return (f"outside them: JC p99 {outside['jc_lateness_p99_us']:.0f} us, overruns {outside['jc_overrun_pct']:.3f} %, "
            f"planner missed {outside['planner_missed']}: targets "
            + ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in targets.items()))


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
        print(f"  machine stalls: {stalls['count']} ({stalls['total_ms']:.1f} ms in all, longest "
              f"{stalls['longest_ms']:.1f} ms); " + outside_them(stalls["outside"], stalls["targets_outside_stalls"]))
    held = all(verdict.values())
    probe = timing.get("host_holds")
    if probe is None:
        return held, None
    if "error" in probe:
        print(f"  probe holds: not measured ({probe['error']})")
        return held, False
    ok = probe["targets_outside_host_holds"]
    print("  probe holds over 1 ms: " + ", ".join(
        f"cpu{cpu} {h['count']} (longest {h['longest_ms']:.1f} ms, p99 {h['lateness_p99_us']:.0f} us)"
        for cpu, h in probe["cpus"].items()) + "; " + outside_them(probe["outside"], ok))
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
    if args.probe and args.rt_priority is None:
        p.error("--probe needs SCHED_FIFO loops: its probes must outrank them (drop --rt-priority off)")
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
