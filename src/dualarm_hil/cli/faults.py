"""`dualarm-hil faults`: a fault campaign, every node × kind × onset (× seeds × cases), on a local process pool or
a Dask cluster, with a progress bar, faults.csv, campaign.json, the outcome matrix as a plot and a table."""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

HELP = "run a fault campaign (node × kind × onset) and tabulate, plot and save each run's outcome"


def _names(text: str, allowed: tuple[str, ...] | list[str], what: str) -> tuple[str, ...]:
    from dualarm_hil.cli import UserError

    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    bad = [n for n in names if n not in allowed]
    if not names or bad:
        raise UserError(f"--{what}: {', '.join(bad) if bad else 'empty'} not among {', '.join(allowed)}")
    return names


def _onsets(text: str) -> tuple[float, ...]:
    from dualarm_hil.cli import UserError
    from dualarm_hil.system.fault_spec import MAX_TIME_S

    try:
        values = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise UserError(f"--onsets: expected comma-separated seconds, got {text!r}") from None
    if not values or not all(math.isfinite(v) and 0 <= v <= MAX_TIME_S for v in values):
        raise UserError(f"--onsets: every onset must be a number of seconds in 0..{MAX_TIME_S:g}, got {text!r}")
    return values


def add_parser(p: argparse.ArgumentParser) -> None:
    """Declare the options of `faults`."""
    from dualarm_hil.cli.arguments import integer, output_dir, t_max
    from dualarm_hil.system.fault_spec import KIND_HELP

    p.add_argument("--case", choices=("dual", "balance", "both"), default="both",
                   help="the paper's case, or both [%(default)s]")
    p.add_argument("--nodes", default=None, metavar="LIST",
                   help="comma-separated DBC nodes to fault [every node: PLANNER, JC_A1..JC_B6, CAM_A, CAM_B, GNC, "
                        "RWC, EEC_A, EEC_B]")
    p.add_argument("--kinds", default=None, metavar="LIST",
                   help="comma-separated fault kinds [all: " + ", ".join(KIND_HELP) + "]; babble lasts 5 s, the "
                        "others to the end of the run")
    p.add_argument("--onsets", default="5,10,15", metavar="S,S,...", help="fault onsets in s [%(default)s]")
    p.add_argument("--seeds", type=integer(1, 10_000), default=1, metavar="N",
                   help="seeds 0..N-1 per cell, 1..10000 [%(default)s]")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="fixed",
                   help="a fixed setting of every run (repeatable), e.g. --set fault_reaction=degrade")
    p.add_argument("--t-max", type=t_max, default=None, metavar="S", help="t_max_s of every run, s [60]")
    p.add_argument("--workers", type=integer(1, 1024), default=None, metavar="N",
                   help="local worker processes, 1..1024 [os.cpu_count()]")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run on the Dask distributed cluster at ADDRESS (tcp://host:8786) instead of locally")
    p.add_argument("--out", type=output_dir, default=None, metavar="DIR", help="output folder [faults/<time>]")
    p.add_argument("--no-plots", action="store_true", help="skip the matrix plot")


def spec_from_args(args: argparse.Namespace):
    """The CampaignSpec the options describe; a bad name or value is a one-line user error."""
    from dualarm_hil.bus import load_database
    from dualarm_hil.cli import UserError
    from dualarm_hil.cli.sweep import refuse_invalid
    from dualarm_hil.sweep.campaign import CampaignSpec, campaign_points
    from dualarm_hil.sweep.grid import GridError, parse_assignments
    from dualarm_hil.system.fault_spec import KINDS

    nodes_all = [n.name for n in load_database().nodes]
    nodes = _names(args.nodes, nodes_all, "nodes") if args.nodes is not None else tuple(nodes_all)
    kinds = _names(args.kinds, list(KINDS), "kinds") if args.kinds is not None else KINDS
    try:
        fixed = parse_assignments(args.fixed)
    except GridError as exc:
        raise UserError(str(exc)) from None
    if "faults" in fixed:
        raise UserError("the campaign sets each run's fault itself: drop --set fault=...")
    if args.t_max is not None:
        fixed["t_max_s"] = args.t_max
    if args.scheduler and args.workers is not None:
        raise UserError("--workers is for the local pool; a Dask cluster has its own workers (drop one of them)")
    cases = ("dual", "balance") if args.case == "both" else (args.case,)
    spec = CampaignSpec(cases, nodes, kinds, _onsets(args.onsets), tuple(range(args.seeds)), fixed, args.workers,
                        args.scheduler, not args.no_plots)
    refuse_invalid(campaign_points(spec), "the campaign")
    return spec


def command_line(args: argparse.Namespace) -> list[str]:
    """The campaign's options as a command that repeats it (recorded in campaign.json)."""
    cmd = ["dualarm-hil", "faults", "--case", args.case, "--onsets", args.onsets, "--seeds", str(args.seeds)]
    for flag, value in (("--nodes", args.nodes), ("--kinds", args.kinds), ("--t-max", args.t_max),
                        ("--workers", args.workers), ("--scheduler", args.scheduler)):
        if value is not None:
            cmd += [flag, str(value)]
    for a in args.fixed:
        cmd += ["--set", a]
    return cmd + (["--no-plots"] if args.no_plots else [])


def run(args: argparse.Namespace) -> int:
    """Run the campaign with a progress bar, then print the matrix."""
    from rich.console import Console

    from dualarm_hil.cli import report_console
    from dualarm_hil.cli.arguments import make_out_dir
    from dualarm_hil.cli.batch import closing_line, run_batch, runs_bar
    from dualarm_hil.sweep.campaign import run_campaign, table

    spec = spec_from_args(args)
    out = make_out_dir(args.out or Path("faults") / time.strftime("%Y%m%d-%H%M%S"))
    counts: dict[str, int] = {}
    with runs_bar(Console(stderr=True), "faults") as bar:

        def on_row(row: dict) -> None:
            counts[row["outcome"]] = counts.get(row["outcome"], 0) + 1
            bar.advance(" " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())))

        outcome = run_batch(lambda: run_campaign(spec, out, on_start=bar.start, on_row=on_row,
                                                 command=command_line(args)), scheduler=spec.scheduler, out=out)
    console = report_console()
    for t in table(outcome.rows, spec):
        console.print(t)
    console.print(closing_line(outcome, out, "faults.csv, campaign.json, runs/, fault_matrix.png"))
    return 130 if outcome.interrupted else 0
