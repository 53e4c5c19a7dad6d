"""``dualarm-hil run --realtime``: the options it adds to `run` and what it does with them.

`dualarm_hil.cli.run` only declares ``add_realtime_arguments(parser)`` and hands over to
``run_realtime_command(args, cfg)``, which runs `dualarm_hil.realtime.launcher.run_realtime`. The bus flags are
python-can's long ones (``--interface``, ``--channel``, ``--bus-kwargs``, ``--can-config``; ``run``'s own
``--bitrate`` is the bitrate of the real bus too).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import can

from dualarm_hil.cli.arguments import integer, number
from dualarm_hil.realtime.transport import BusError

#: The largest --time-scale: a 60 s capture then takes 17 hours of wall time.
MAX_TIME_SCALE = 1_000.0

#: RunConfig knobs of the lockstep bus model, which a real bus does not have.
MODEL_ONLY = ("bus", "queue_policy", "worst_case_stuffing", "jitter_us", "node_jitter_us", "loss",
              "channel_latency_us")


def _bus_kwarg(text: str) -> tuple[str, Any]:
    from can.util import cast_from_string

    name, sep, value = text.partition("=")
    if not sep or not name.isidentifier():
        raise argparse.ArgumentTypeError(f"expected NAME=VALUE, got {text!r}")
    return name, cast_from_string(value)


def rt_priority_choice(text: str) -> int | str | None:
    """``--rt-priority``: ``auto``, ``off`` (or ``none``) or a SCHED_FIFO priority."""
    low = text.strip().lower()
    if low == "auto":
        return "auto"
    if low in ("off", "none"):
        return None
    from dualarm_hil.realtime.launcher import RT_PRIORITY_OFFSETS
    from dualarm_hil.realtime.process import RT_PRIORITY_MAX, RT_PRIORITY_MIN

    top = RT_PRIORITY_MAX - max(RT_PRIORITY_OFFSETS.values())  # its processes run up to 3 above it
    try:
        value = int(low)
    except ValueError:
        value = None
    if value is None or not RT_PRIORITY_MIN <= value <= top:
        raise argparse.ArgumentTypeError(f"expected auto, off or a priority {RT_PRIORITY_MIN}..{top}, got {text!r}")
    return value


def add_realtime_arguments(p: argparse.ArgumentParser) -> None:
    """The --realtime group of `run`."""
    g = p.add_argument_group("real time (docs/realtime.md): the nodes as OS processes on a python-can bus")
    g.add_argument("--realtime", action="store_true",
                   help="run the capture in real time: plant, planner, sensors and 12 JC processes on a real bus")
    g.add_argument("--interface", choices=sorted(can.VALID_INTERFACES), default=None,
                   help="python-can interface (default: CAN_INTERFACE / python-can config, else socketcan vcan0 "
                        "if it exists, else udp_multicast)")
    g.add_argument("--channel", default=None, help="python-can channel, e.g. vcan0, can0, a multicast group")
    g.add_argument("--bus-kwargs", type=_bus_kwarg, nargs="+", default=None, metavar="NAME=VALUE",
                   help="more python-can bus arguments, e.g. port=43113 for udp_multicast")
    g.add_argument("--can-config", default=None, metavar="FILE", help="python-can configuration file")
    g.add_argument("--time-scale", type=number(1.0, MAX_TIME_SCALE), default=1.0, metavar="F",
                   help="slow every clock by F in [1, 1000], for machines that cannot keep real time [%(default)s]")
    g.add_argument("--layout", choices=("per-node", "grouped", "compact"), default="per-node",
                   help="per-node: 15 node processes; grouped: the 12 JCs in one firmware process; compact: also "
                        "planner and sensors in one process (the plant stays alone) [%(default)s]")
    g.add_argument("--rt-priority", type=rt_priority_choice, default="auto", metavar="auto|off|P",
                   help="run the loops SCHED_FIFO from priority P up (needs root or CAP_SYS_NICE); auto: from "
                        "10 where permitted, else normal scheduling; off: normal scheduling [%(default)s]")
    g.add_argument("--blf", action="store_true", help="also log the bus as bus.blf")
    g.add_argument("--probe", action="store_true",
                   help="pin a sleeper on each CPU at SCHED_FIFO 98, above every loop, and judge the loop targets "
                        "outside the holds it sees, the host's (needs SCHED_FIFO; costs 1000 wake-ups a second "
                        "per CPU)")
    g.add_argument("--external", default=None, metavar="NODE,...",
                   help="nodes real hardware provides on the bus (planner, sensors, joints such as A1): not "
                        "started; a joint's plant joint then follows its board's JC_TLM (docs/real-hardware.md)")
    if "--bitrate" not in p._option_string_actions:  # run declares it for the bus model; a real bus uses it too
        g.add_argument("--bitrate", type=integer(1, 10_000_000), default=None, metavar="N",
                       help="bus bitrate in bit/s")


def _external(text: str | None) -> tuple[str, ...]:
    """``planner,A1`` as node names (joints upper-cased)."""
    if not text:
        return ()
    return tuple(t.strip() if t.strip() in ("planner", "sensors") else t.strip().upper()
                 for t in text.split(",") if t.strip())


def _outside_them(outside: dict[str, Any]) -> str:
    """The loop figures on the cycles outside some windows (the machine's stalls, or the probes' holds)."""
    return (f"outside them: JC p99 {outside['jc_lateness_p99_us']:.0f} µs, overruns {outside['jc_overrun_pct']:.3f} %, "
            f"planner deadlines missed {outside['planner_missed']}")


def print_timing(summary: dict[str, Any], console: Any) -> None:
    """The per-node loop timing of a real-time run as a table."""
    from rich.table import Table

    from dualarm_hil.realtime.diagnostics.hints import missed_targets, targets_hint

    timing = summary["timing"]
    bus = summary.get("bus", {})
    logs = ", ".join(bus.get("logs", []))
    console.print(f"bus: python-can {bus.get('interface')} {bus.get('channel')} ({bus.get('reason')}), "
                  + (f"{bus.get('frames_logged')} frames logged to {logs}" if logs else "no bus log (the bus was "
                     "never opened)"), markup=False)
    if not timing["nodes"]:
        console.print("real-time loops: none ran (the run ended before its processes started)", markup=False)
        return
    t = Table(title=f"real-time loops (time scale {timing['time_scale']:g}, layout {timing['layout']}; wall µs)")
    for col in ("node", "period ms", "cycles", "lateness p50", "p99", "max", "overruns"):
        t.add_column(col, justify="right" if col != "node" else "left")
    for name, n in timing["nodes"].items():
        lat = n["lateness_us"]
        t.add_row(name, f"{n['period_ms']:g}", str(n["cycles"]), f"{lat['p50']:.0f}", f"{lat['p99']:.0f}",
                  f"{lat['max']:.0f}", f"{n['overruns']} ({n['overrun_pct']:.2f} %)")
    console.print(t)
    pd = timing["planner_deadlines"]
    if pd.get("cycles"):
        cmd = pd["commands_sent_after_release_us"]
        step = pd.get("planning_step_us") or {}
        console.print(f"planner: {pd['missed']} of {pd['cycles']} cycles missed a deadline (SYNC within "
                      f"{pd['sync_deadline_us']:g} µs, commands within {pd['command_deadline_us']:g} µs); commands "
                      f"left {cmd['p50']:.0f} µs (p50), {cmd['max']:.0f} µs (max) after the planning release"
                      + (f", the planning step itself {step['p50']:.0f} µs (p50)" if "p50" in step else ""))
    targets = timing.get("targets") or {}
    stalls = timing.get("stalls") or {}
    if stalls.get("count"):
        first = stalls["windows"][0][0]
        outside = stalls["outside"]
        console.print(f"machine stalls: {stalls['count']} windows ({stalls['total_ms']:.0f} ms in all, the longest "
                      f"{stalls['longest_ms']:.0f} ms, the first at {first:.2f} s bus time) in which every process "
                      f"waited over {stalls['lateness_threshold_us'] / 1e3:g} ms at once; {_outside_them(outside)}",
                      markup=False)
    holds = timing.get("host_holds") or {}
    if holds.get("cpus"):
        outside = holds["outside"]
        per_cpu = ", ".join(f"cpu{cpu} {h['count']} (the longest {h['longest_ms']:.1f} ms, probe p99 "
                            f"{h.get('lateness_p99_us') or 0:.0f} µs)" for cpu, h in holds["cpus"].items())
        console.print(f"host holds (a probe on each CPU at SCHED_FIFO {holds['priority']}, above every loop, late "
                      f"over {holds['hold_threshold_us'] / 1e3:g} ms): {per_cpu}; {_outside_them(outside)}",
                      markup=False)
    elif holds.get("error"):
        console.print(f"host holds: not measured ({holds['error']})", markup=False)
    missed = missed_targets(timing)
    if missed:
        hint = targets_hint(timing)
        console.print(f"loop targets not held: {', '.join(missed)}; {hint} (docs/realtime.md).", markup=False)
    elif targets and all(v is not None for v in targets.values()):
        console.print("loop targets held: JC lateness p99 ≤ 1 ms, JC overruns ≤ 0.1 %, no missed planner deadline")


def run_realtime_command(args: argparse.Namespace, cfg: Any) -> int:
    """Run, show progress, print the summary and the loop timing, write the run folder; the exit status."""
    from rich.console import Console

    from dualarm_hil.cli import UserError, report_console
    from dualarm_hil.cli.arguments import make_out_dir
    from dualarm_hil.cli.run_progress import RunProgress
    from dualarm_hil.realtime.launcher import RealtimeOptions, run_realtime
    from dualarm_hil.system.config import RunConfig

    defaults = RunConfig()
    ignored = [k for k in MODEL_ONLY if getattr(cfg, k) != getattr(defaults, k)]
    err = Console(stderr=True)
    if ignored:
        err.print(f"note: {', '.join(ignored)} are lockstep bus-model knobs; a real bus has its own timing")
    out = make_out_dir(args.out or Path("runs") / f"realtime-{cfg.case}-seed{cfg.seed}-"
                                               f"{time.strftime('%Y%m%d-%H%M%S')}")
    dash = None
    if args.dashboard:
        from dualarm_hil.dashboard.app import attach

        dash = attach()  # fed by the bus logger: it sees every frame of the real bus
    try:
        with RunProgress(err, f"case {cfg.case}, real time", cfg.t_max_s, unit="bus s",
                         disable=dash is not None) as bar:
            options = RealtimeOptions(interface=args.interface, channel=args.channel,
                                      bitrate=getattr(args, "bitrate", None),
                                      bus_kwargs=dict(args.bus_kwargs) if args.bus_kwargs else None,
                                      can_config=args.can_config, time_scale=args.time_scale, out_dir=out,
                                      layout=args.layout, blf=args.blf, rt_priority=args.rt_priority,
                                      exclude=_external(args.external), plots=not args.no_plots,
                                      render=not args.no_render, probe=args.probe)
            result = run_realtime(cfg, options, progress=bar.time,
                                  say=lambda line: err.print(line, markup=False, highlight=False),
                                  listeners=[dash.listener] if dash is not None else [],
                                  render_progress=bar.pictures)
    except (BusError, ValueError) as exc:
        raise UserError(str(exc)) from None
    finally:
        if dash is not None:
            dash.stop()
    from dualarm_hil.cli.summary_table import exit_status

    summary = result.summary
    if args.json:
        print(json.dumps(summary))
    else:
        from dualarm_hil.cli.summary_table import print_summary

        console = report_console()
        print_summary({**summary, "bus": {}}, out, console)  # its bus rows describe the lockstep bus model
        print_timing(summary, console)
    return exit_status(summary)
