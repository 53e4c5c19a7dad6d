"""`cli.batch`: what `sweep` and `faults` share — the runs bar, a pool's errors as one line, the closing line."""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from rich.console import Console

from dualarm_hil.cli import UserError
from dualarm_hil.cli.batch import closing_line, run_batch, runs_bar


@dataclass
class Outcome:
    rows: list[dict[str, Any]] = field(default_factory=lambda: [{}, {}])
    points: list[Any] = field(default_factory=lambda: [1, 2, 3])
    wall_time_s: float = 12.34
    interrupted: bool = False


def test_closing_line_says_finished_or_interrupted_with_counts_and_files() -> None:
    out = Path("sweeps/x")
    assert closing_line(Outcome(), out, "sweep.csv") == "finished 2/3 runs in 12.3 s; results in sweeps/x/ (sweep.csv)"
    assert closing_line(Outcome(interrupted=True), out, "a").startswith("[yellow]interrupted[/yellow] after 2/3 runs")


def test_a_missing_scheduler_or_an_os_error_is_one_user_error_naming_it() -> None:
    def no_dask() -> Outcome:
        raise RuntimeError("no Dask scheduler at tcp://nowhere:8786")

    def disk() -> Outcome:
        raise OSError("No space left on device")

    with pytest.raises(UserError, match="no Dask scheduler at tcp://nowhere:8786"):
        run_batch(no_dask, scheduler="tcp://nowhere:8786", out=Path("o"))
    with pytest.raises(UserError, match="^o: No space left on device$"):
        run_batch(disk, scheduler=None, out=Path("o"))
    assert run_batch(Outcome, scheduler=None, out=Path("o")).wall_time_s == 12.34


def test_runs_bar_counts_runs_and_shows_the_tally() -> None:
    buf = io.StringIO()
    with runs_bar(Console(file=buf, force_terminal=True, width=120), "faults") as bar:
        bar.start(4)
        bar.advance(" 1 fault_stop")
        bar.advance(" 1 captured, 1 fault_stop")
        bar._bar.refresh()
        assert "2/4" in buf.getvalue() and "runs 1 captured, 1 fault_stop" in buf.getvalue()
