"""`dualarm-hil sweep`: capture runs over a grid of one RunConfig parameter × seeds × cases, on a local
process pool or a Dask cluster, with a progress bar, a table, sweep.csv, sweep.json and plots."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from dualarm_hil.cli.arguments import integer, output_dir, seed, t_max

#: The most seeds per value (the grid's own limit is 10000 points) and local workers.
MAX_SEEDS = 10_000
MAX_WORKERS = 1_024

HELP = "run capture runs over a grid of one parameter (× seeds × cases) and tabulate, plot and save the results"


def add_parser(p: argparse.ArgumentParser) -> None:
    """Declare the options of `sweep`."""
    p.add_argument("--case", choices=("dual", "balance", "both"), default="dual",
                   help="the paper's case to sweep, or both (the grid is run once per case) [%(default)s]")
    p.add_argument("--param", required=True, metavar="NAME",
                   help="the RunConfig field to sweep (e.g. camera_latency_ms, cycle_hz, bitrate, jitter_us, loss, "
                        "jc_drift_ppm, activation); a wrong name lists the valid ones")
    p.add_argument("--values", required=True, metavar="LIST|START:STOP:STEP",
                   help="comma-separated values (numbers may end in k or M), or an inclusive numeric range")
    p.add_argument("--seeds", type=integer(1, MAX_SEEDS), default=1, metavar="N",
                   help="seeds 0..N-1 per value, N in 1..10000 [%(default)s]")
    p.add_argument("--first-seed", type=seed, default=0, metavar="S",
                   help="start the seeds at S, 0..2**32-1 [%(default)s]")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="fixed",
                   help="a fixed setting of every run (repeatable), e.g. --set compensate_latency=true; "
                        "--set fault=JC_A3:silent@10 injects that fault into every run (docs/faults.md)")
    p.add_argument("--t-max", type=t_max, default=None, metavar="S",
                   help="t_max_s of every run, (0, 86400] (the same as --set t_max_s=S) [RunConfig's 60 s]")
    p.add_argument("--workers", type=integer(1, MAX_WORKERS), default=None, metavar="N",
                   help="local worker processes, 1..1024 [os.cpu_count()]")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on the Dask distributed cluster at ADDRESS (tcp://host:8786) instead of locally; "
                        "needs pip install 'dualarm-hil[dask]' here and dualarm-hil on the workers")
    p.add_argument("--out", type=output_dir, default=None, metavar="DIR",
                   help="output folder, a folder or a new path under a writable folder (default: "
                        "sweeps/<param>-<time>)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def spec_from_args(args: argparse.Namespace):
    """The SweepSpec the options describe; a bad name or value is a one-line user error."""
    from dualarm_hil.cli import UserError
    from dualarm_hil.cli.arguments import MAX_SEED
    from dualarm_hil.sweep.engine import SweepSpec
    from dualarm_hil.sweep.grid import GridError, build_grid, field_kind, parse_assignments, parse_values

    try:
        param = args.param.replace("-", "_")
        field_kind(param)
        values = parse_values(param, args.values)
        fixed = parse_assignments(args.fixed)
        if args.t_max is not None:
            fixed["t_max_s"] = args.t_max
    except GridError as exc:
        raise UserError(str(exc)) from None
    if param in fixed:
        raise UserError(f"{param} is both swept (--param) and fixed (--set/--t-max)")
    if args.first_seed + args.seeds - 1 > MAX_SEED:
        raise UserError(f"--first-seed {args.first_seed} with --seeds {args.seeds} goes past the last seed, "
                        f"{MAX_SEED}")
    if args.scheduler and args.workers is not None:
        raise UserError("--workers is for the local pool; a Dask cluster has its own workers (drop one of them)")
    cases = ("dual", "balance") if args.case == "both" else (args.case,)
    seeds = tuple(range(args.first_seed, args.first_seed + args.seeds))
    try:
        points = build_grid(list(cases), param, values, list(seeds), fixed)
    except GridError as exc:
        raise UserError(str(exc)) from None
    refuse_invalid(points, f"--param {param} --values {args.values}")
    return SweepSpec(cases, param, tuple(values), seeds, fixed, args.workers, args.scheduler, not args.no_plots)


def refuse_invalid(points: list, what: str) -> None:
    """One line naming the first run RunConfig refuses, before any run starts: a sweep or a campaign checks its
    values as `run` does, instead of recording invalid rows and ending 0."""
    from dualarm_hil.cli import UserError

    bad = [p for p in points if p.error]
    if bad:
        first = bad[0]
        why = first.error.removeprefix("invalid config: ")
        raise UserError(f"{what}: {len(bad)} of {len(points)} runs invalid, nothing was run; the first "
                        f"({first.case}, {first.param}={first.value!r}): {why}")


def command_line(args: argparse.Namespace) -> list[str]:
    """The sweep's options as a command that repeats it (recorded in sweep.json)."""
    cmd = ["dualarm-hil", "sweep", "--case", args.case, "--param", args.param, "--values", args.values,
           "--seeds", str(args.seeds)]
    if args.first_seed:
        cmd += ["--first-seed", str(args.first_seed)]
    for a in args.fixed:
        cmd += ["--set", a]
    for flag, value in (("--t-max", args.t_max), ("--workers", args.workers), ("--scheduler", args.scheduler)):
        if value is not None:
            cmd += [flag, str(value)]
    return cmd + (["--no-plots"] if args.no_plots else [])


def run(args: argparse.Namespace) -> int:
    """Run the sweep with a progress bar over runs, then print the table."""
    from rich.console import Console

    from dualarm_hil.cli import report_console
    from dualarm_hil.cli.arguments import make_out_dir
    from dualarm_hil.cli.batch import closing_line, run_batch, runs_bar
    from dualarm_hil.sweep.engine import run_sweep
    from dualarm_hil.sweep.results import table

    spec = spec_from_args(args)
    out = make_out_dir(args.out or Path("sweeps") / f"{spec.param}-{time.strftime('%Y%m%d-%H%M%S')}")
    where = f"Dask at {spec.scheduler}" if spec.scheduler else f"{spec.workers or 'cpu_count'} local workers"
    counts = {"captured": 0, "failed": 0}
    with runs_bar(Console(stderr=True), f"sweep {spec.param} ({where})") as bar:

        def on_row(row: dict) -> None:
            counts["captured"] += row.get("captured") is True
            counts["failed"] += row.get("status") in ("failed", "invalid")
            bar.advance(f", {counts['captured']} captured, {counts['failed']} failed")

        outcome = run_batch(lambda: run_sweep(spec, out, on_start=bar.start, on_row=on_row,
                                              command=command_line(args)), scheduler=spec.scheduler, out=out)
    console = report_console()
    console.print(table(spec.param, outcome.aggregates))
    errors = sorted({e for a in outcome.aggregates for e in a["errors"]})
    for e in errors[:5]:
        console.print(f"[red]error:[/red] {e}")
    console.print(closing_line(outcome, out, "sweep.csv, sweep.json, runs/, plots"))
    return 130 if outcome.interrupted else 0
