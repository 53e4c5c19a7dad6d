"""Typed argparse ``type=`` validators shared by every subcommand, and a parser whose errors are one line.

Why: a numeric option read with plain ``type=float`` lets ``nan``, ``inf`` and ``1e400`` through, and they end
deep in a run as an ``OverflowError`` traceback (``int(round(inf * 1e9))``) or as a run that never ends. Each
validator here turns the text into a value inside the option's range or raises `argparse.ArgumentTypeError`,
which argparse reports as ``<prog>: error: argument --cycle-hz: <what was wrong>``, exit 2, before any work.
`OneLineParser` drops argparse's usage block from such errors, so a bad input gets exactly one line on stderr.
"""

from __future__ import annotations

import argparse
import math
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

#: Seeds every random stream takes (numpy accepts any non-negative int; 32 bits is the usual, portable range).
MAX_SEED = 2**32 - 1


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser that reports a usage error as one line (``<prog>: error: ...``) and exits 2."""

    def error(self, message: str) -> NoReturn:
        """One line instead of the usage block and the message; a hint where a value begins with '-'."""
        match = re.fullmatch(r"argument (\S+?)(?:/\S+)?: expected one argument", message)
        if match:
            message += f" (a value that begins with '-' goes as {match.group(1)}=VALUE)"
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def fmt(x: float) -> str:
    """``1e6`` rather than ``1e+06``."""
    return f"{x:g}".replace("e+0", "e").replace("e+", "e").replace("e-0", "e-")


def _interval(low: float | None, high: float | None, low_open: bool, high_open: bool) -> str:
    """``(0, 1000]``, ``[0, 1]``, ``>= 0``, ``> 0``; ``(-inf, inf)`` with neither bound."""
    if low is None and high is None:
        return "(-inf, inf)"
    if high is None:
        return f"> {fmt(low)}" if low_open else f">= {fmt(low)}"
    if low is None:
        return f"< {fmt(high)}" if high_open else f"<= {fmt(high)}"
    return f"{'(' if low_open else '['}{fmt(low)}, {fmt(high)}{')' if high_open else ']'}"


def number(low: float | None = None, high: float | None = None, *, low_open: bool = False,
           high_open: bool = False, unit: str = "") -> Callable[[str], float]:
    """A finite float in the interval (``low_open``/``high_open``: the end itself is excluded); NaN, ±inf and
    anything that overflows to inf (``1e400``) are refused."""
    where = _interval(low, high, low_open, high_open) + (f" {unit}" if unit else "")

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number in {where}, got {text!r}") from None
        inside = math.isfinite(value)
        if inside and low is not None:
            inside = value > low if low_open else value >= low
        if inside and high is not None:
            inside = value < high if high_open else value <= high
        if not inside:
            raise argparse.ArgumentTypeError(f"must be a finite number in {where}, got {text!r}")
        return value

    parse.__name__ = "number"  # argparse names the type in its own messages
    return parse


def integer(low: int, high: int, *, unit: str = "") -> Callable[[str], int]:
    """A whole number in ``low..high`` (a huge one included in what is refused)."""
    where = f"{low}..{high}" + (f" {unit}" if unit else "")

    def parse(text: str) -> int:
        try:
            value = int(text.strip())  # base 10: no 0x, 0o or 0b
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a whole number in {where}, got {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in {where}, got {text!r}")
        return value

    parse.__name__ = "integer"
    return parse


#: The longest run, in simulated seconds (``--t-max`` of run and sweep): a day, RunConfig's own bound (written
#: out here so that the parsers import no numpy; tests/test_cli_arguments.py pins the two equal).
MAX_T_MAX_S = 86_400.0
#: ``--t-max``.
t_max = number(0.0, MAX_T_MAX_S, low_open=True, unit="s")
#: A probability: ``--loss``.
probability = number(0.0, 1.0)
#: A seed of the random streams.
seed = integer(0, MAX_SEED)


def output_dir(text: str) -> Path:
    """A folder a run may write into: it exists as a folder, or can be made under the nearest folder that does,
    and that folder is writable. Refused: an empty name, a file, a path under a file, an unwritable place."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a folder, got ''")
    if "\0" in text:  # pathlib calls such a path absent instead of refusing it; mkdir would raise ValueError
        raise argparse.ArgumentTypeError(f"cannot use {text!r} as a folder: it holds a NUL byte")
    path = Path(text)
    try:
        if path.exists() and not path.is_dir():
            raise argparse.ArgumentTypeError(f"{text!r} is a file, not a folder")
        existing = path
        while not existing.exists():  # the nearest ancestor that exists (the cwd, '.', at worst)
            existing = existing.parent
    except OSError as exc:  # a name too long
        raise argparse.ArgumentTypeError(f"cannot use {text!r} as a folder: {exc}") from None
    if not existing.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is under the file {str(existing)!r}, not under a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise argparse.ArgumentTypeError(f"cannot write in {str(existing)!r} (permission denied)")
    return path


def make_out_dir(out: Path) -> Path:
    """Make the run folder before any work, so that a place the parser could not judge (``/proc/x``, a full or
    read-only disk) is one line, not a traceback after the model is built."""
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        from dualarm_hil.cli import UserError

        raise UserError(f"--out {str(out)!r}: cannot make the folder: {exc.strerror or exc}") from None
    return out


def retype(parser: argparse.ArgumentParser, option: str, parse: Callable[[str], object]) -> None:
    """Give an option another parser declared it (``dualarm_hil.realtime.node_main``) a validating ``type``."""
    parser._option_string_actions[option].type = parse  # noqa: SLF001 - argparse has no public way to do this
