"""What the `sweep` and `faults` commands share: the progress bar over runs, the errors of a pool or cluster as
one line, and the closing line.

Both run many captures through `sweep.backends.run_points` and report each finished run (`on_start(n)`,
`on_row(row)`); only the tally each one keeps differs.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Protocol

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from dualarm_hil.cli import UserError


class BatchOutcome(Protocol):
    """What a sweep's or a campaign's outcome has in common."""

    rows: list[dict[str, Any]]
    points: list[Any]
    wall_time_s: float
    interrupted: bool


class RunsBar:
    """A transient bar over a batch's runs: ``start(n)`` once the runs are known, ``advance(tally)`` per run."""

    def __init__(self, bar: Progress, task: TaskID) -> None:
        self._bar, self._task = bar, task

    def start(self, n: int) -> None:
        """``n`` runs to go."""
        self._bar.update(self._task, total=n)

    def advance(self, tally: str) -> None:
        """One more run finished; ``tally`` says what the finished ones came to."""
        self._bar.update(self._task, advance=1, tally=tally)


@contextmanager
def runs_bar(console: Console, title: str) -> Iterator[RunsBar]:
    """The bar, titled ``title``, drawn on ``console`` (stderr) and gone when the batch ends."""
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("runs{task.fields[tally]}"), TimeElapsedColumn(), TimeRemainingColumn(),
                  console=console, transient=True) as bar:
        yield RunsBar(bar, bar.add_task(title, total=None, tally=""))


def run_batch(start: Callable[[], BatchOutcome], *, scheduler: str | None, out: Path) -> BatchOutcome:
    """``start()``, with a missing Dask or an unreachable scheduler (RuntimeError) and an OS error as one line."""
    try:
        return start()
    except RuntimeError as exc:
        raise UserError(str(exc)) from None
    except OSError as exc:
        raise UserError(f"{scheduler or out}: {exc}") from None


def closing_line(outcome: BatchOutcome, out: Path, files: str) -> str:
    """``finished 12/12 runs in 40.1 s; results in OUT/ (FILES)``, or ``interrupted after`` for a Ctrl-C."""
    state = "[yellow]interrupted[/yellow] after" if outcome.interrupted else "finished"
    return (f"{state} {len(outcome.rows)}/{len(outcome.points)} runs in {outcome.wall_time_s:.1f} s; "
            f"results in {out}/ ({files})")
