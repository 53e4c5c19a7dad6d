"""`dualarm-hil bus-load`: the planner cycle's frame table with bit times, bus load and worst-case response
times (Davis et al. 2007), and the response times measured in a lockstep run on the bit-level bus model."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from dualarm_hil.cli.arguments import MAX_T_MAX_S, integer, number, seed

#: The largest --jitter-us and --sync-tick-us: a second.
MAX_US = 1e6

HELP = "print the bus schedule: each frame's bit time, the bus load, worst-case and measured response times"


def add_parser(p: argparse.ArgumentParser) -> None:
    """Declare the options of `bus-load`."""
    from dualarm_hil.system.config import MAX_BITRATE, MIN_BITRATE

    p.add_argument("--bitrate", type=integer(MIN_BITRATE, MAX_BITRATE, unit="bit/s"), default=None, metavar="N",
                   help="bus bitrate in bit/s, 125000..1000000 (default: the DBC's Baudrate attribute)")
    p.add_argument("--cycle-hz", type=number(0.0, 1_000.0, low_open=True, unit="Hz"), default=None, metavar="HZ",
                   help="planner cycle rate in Hz, (0, 1000] (default: the DBC's SYNC cycle time, 4 Hz)")
    p.add_argument("--dbc", type=Path, default=None, help="DBC file (default: dbc/dualarm.dbc)")
    p.add_argument("--stream", action="store_true",
                   help="send frames that have GenMsgCycleTimeFast (JC telemetry) at that rate")
    p.add_argument("--jitter-us", type=number(0.0, MAX_US, unit="µs"), default=0.0, metavar="US",
                   help="queuing jitter on every frame [us], [0, 1e6]: in the analysis and injected in the "
                        "simulation")
    p.add_argument("--sync-tick-us", type=number(0.0, MAX_US, low_open=True, unit="µs"), default=5000.0,
                   metavar="US",
                   help="how often a node looks for the SYNC before sending its OnSync frames [us] (JC loop), "
                        "(0, 1e6]")
    p.add_argument("--simulate", type=number(0.0, MAX_T_MAX_S, unit="s"), default=10.0, metavar="SECONDS",
                   help="simulated seconds of a lockstep run to measure response times, [0, 86400] (0: analysis "
                        "only)")
    p.add_argument("--seed", type=seed, default=0, metavar="N",
                   help="seed of the simulated run (payloads, jitter), 0..2**32-1")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of the table")


def run(args: argparse.Namespace) -> int:
    """Build the schedule from the DBC, analyse it, optionally simulate it, and print the table."""
    from dualarm_hil.bus.bitlen import bit_time_ns, worst_case_bits
    from dualarm_hil.bus.schedule import ON_SYNC, schedule_from_database
    from dualarm_hil.cli import UserError
    from dualarm_hil.cli.inputs import read_dbc

    db = read_dbc(args.dbc)
    bitrate = args.bitrate
    if bitrate is None:
        attr = db.dbc.attributes.get("Baudrate") if db.dbc is not None else None
        bitrate = int(attr.value) if attr is not None else 1_000_000
    if not 125_000 <= bitrate <= 1_000_000:
        raise UserError(f"--bitrate must be 125000..1000000 bit/s, got {bitrate}")
    try:
        bit_time_ns(bitrate)
        schedule = schedule_from_database(db, cycle_hz=args.cycle_hz, stream=args.stream)
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    jitter_ns, tick_ns = int(round(args.jitter_us * 1e3)), int(round(args.sync_tick_us * 1e3))
    results = {r.frame.name: r for r in schedule.analyse(bitrate, jitter_ns=jitter_ns, sync_tick_ns=tick_ns)}
    measured, sim_load = {}, None
    if args.simulate > 0:
        measured, sim_load = _simulate(schedule, bitrate, args, jitter_ns, tick_ns)

    rows = []
    for f in schedule.frames:
        r = results[f.name]
        c_ns = f.worst_case_ns(bitrate)
        m = measured.get(f.name)
        rows.append({
            "id": f.frame_id, "name": f.name, "sender": f.sender, "send_type": f.send_type,
            "period_ms": f.period_ns / 1e6 if f.period_ns else None,
            "offset": "SYNC" if f.send_type == ON_SYNC else f.offset_ns / 1e6, "dlc": f.dlc,
            "bits": worst_case_bits(f.dlc), "c_us": c_ns / 1e3,
            "load_pct": 100.0 * c_ns / f.period_ns if f.period_ns else None,
            "jitter_us": r.frame.jitter_ns / 1e3,
            "wcrt_us": r.wcrt_ns / 1e3 if r.wcrt_ns is not None else None,
            "deadline_us": r.frame.deadline / 1e3, "schedulable": r.schedulable,
            "measured_max_us": m.max_response_ns / 1e3 if m else None, "measured_count": m.count if m else 0,
        })
    summary = {"bitrate": bitrate, "cycle_hz": 1e9 / schedule.cycle_ns, "load_pct": 100.0 * schedule.load(bitrate),
               "simulated_s": args.simulate, "simulated_load_pct": None if sim_load is None else 100.0 * sim_load,
               "frames": rows}
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        _print_table(summary)
    return 0


def _simulate(schedule, bitrate: int, args: argparse.Namespace, jitter_ns: int, tick_ns: int):
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    from dualarm_hil.system.schedule_sim import simulate_schedule

    duration_ns = int(round(args.simulate * 1e9))
    with Progress(TextColumn("lockstep run"), BarColumn(), TextColumn("{task.fields[t]:.1f} s simulated"),
                  TimeRemainingColumn(), transient=True, disable=args.json) as bar:
        task = bar.add_task("run", total=duration_ns, t=0.0)

        def progress(t_ns: int) -> None:
            bar.update(task, completed=t_ns, t=t_ns / 1e9)

        run = simulate_schedule(schedule, bitrate, duration_ns, seed=args.seed, jitter_ns=jitter_ns,
                                sync_tick_ns=tick_ns, progress=progress)
    return run.measured, run.mean_load()


def _fmt(value: float | None, fmt: str = "{:.1f}") -> str:
    return "—" if value is None else fmt.format(value)


def _print_table(summary: dict) -> None:
    from rich.table import Table

    from dualarm_hil.cli import report_console

    console = report_console()
    sim = summary["simulated_s"]
    table = Table(title=f"bus schedule at {summary['bitrate'] / 1e3:g} kbit/s, planner at {summary['cycle_hz']:g} Hz")
    for col, justify in (("ID", "right"), ("frame", "left"), ("sender", "left"), ("send", "left"),
                         ("period ms", "right"), ("offset ms", "right"), ("DLC", "right"), ("bits", "right"),
                         ("C us", "right"), ("load %", "right"), ("J us", "right"), ("WCRT us", "right"),
                         (f"measured max us ({sim:g} s)" if sim else "measured", "right")):
        table.add_column(col, justify=justify)  # type: ignore[arg-type]
    for r in summary["frames"]:
        wcrt = _fmt(r["wcrt_us"])
        if not r["schedulable"]:
            wcrt = f"[red]{wcrt}[/red]"
        measured = _fmt(r["measured_max_us"])
        if r["measured_max_us"] is not None and r["wcrt_us"] is not None and r["measured_max_us"] > r["wcrt_us"]:
            measured = f"[red]{measured}[/red]"
        offset = r["offset"] if isinstance(r["offset"], str) else f"{r['offset']:g}"
        table.add_row(f"0x{r['id']:03X}", r["name"], r["sender"], r["send_type"], _fmt(r["period_ms"], "{:g}"),
                      offset, str(r["dlc"]), str(r["bits"]), f"{r['c_us']:g}", _fmt(r["load_pct"], "{:.3f}"),
                      f"{r['jitter_us']:g}", wcrt, measured)
    console.print(table)
    line = f"worst-case bus load: [bold]{summary['load_pct']:.2f} %[/bold]"
    if summary["simulated_load_pct"] is not None:
        line += f"   measured (exact stuffing, {sim:g} s): {summary['simulated_load_pct']:.2f} %"
    console.print(line)
    bad = [r["name"] for r in summary["frames"] if not r["schedulable"]]
    if bad:
        console.print(f"[red]not schedulable (WCRT > period): {', '.join(bad)}[/red]")
    console.print("WCRT: Davis, Burns, Bril, Lukkien (2007), priority queues, worst-case stuffing, no errors; "
                  "OnSync frames from the cycle start; event frames as one per cycle.")
