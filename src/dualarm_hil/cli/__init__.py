"""The `dualarm-hil` console script: one module per subcommand, each exposing `add_parser` and `run`."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

#: Subcommand name -> module under dualarm_hil.cli that implements it.
SUBCOMMANDS: dict[str, str] = {
    "model": "model",
    "run": "run",
    "bus-load": "bus_load",
    "node": "node",
    "dashboard": "dashboard",
    "sweep": "sweep",
    "faults": "faults",
    "render": "render",
}


def build_parser() -> argparse.ArgumentParser:
    """Build the top-level parser, letting each subcommand module declare its own options (a usage error is one
    line: `dualarm_hil.cli.arguments.OneLineParser`)."""
    from dualarm_hil import __version__
    from dualarm_hil.cli.arguments import OneLineParser

    parser = OneLineParser(
        prog="dualarm-hil",
        description="CAN-bus HIL emulator of a dual-arm free-floating space robot capturing a moving target.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, module_name in SUBCOMMANDS.items():
        module = importlib.import_module(f"dualarm_hil.cli.{module_name}")
        sp = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_parser(sp)
        sp.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: parse, dispatch, and turn user errors into one clear line and exit code 2."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except UserError as exc:
        print(f"dualarm-hil {args.command}: error: {exc}", file=sys.stderr)
        return 2


class UserError(Exception):
    """A problem with what the user asked for (bad value, missing file): reported as one line, exit 2."""


#: Width of a report written to a pipe or file: rich's 80-column default truncates the wide tables.
REPORT_WIDTH = 160


def report_console(width: int = REPORT_WIDTH):  # -> rich.console.Console (rich is imported lazily)
    """The console for a subcommand's output on stdout: the terminal's width, or ``width`` into a pipe or file
    (unless COLUMNS says otherwise), so that `dualarm-hil bus-load > table.txt` keeps every column readable."""
    import os

    from rich.console import Console

    console = Console()
    if not console.is_terminal and "COLUMNS" not in os.environ:
        console = Console(width=width)
    return console


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
