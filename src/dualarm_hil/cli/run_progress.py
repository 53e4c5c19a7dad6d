"""The `run` command's progress display: simulated (or bus) seconds while the run goes, then the pictures.

One rich `Progress` for both, so the terminal shows one bar at a time and nothing is left behind when the run
ends (transient); it is switched off where stderr is no terminal or the live dashboard owns the screen.
"""

from __future__ import annotations

from rich.console import Console
from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn


class RunProgress:
    """Call ``time(t_s, total_s)`` as the run goes and ``pictures(done, total)`` as its frames are drawn."""

    def __init__(self, console: Console, description: str, total_s: float, *, unit: str = "simulated s",
                 disable: bool = False) -> None:
        self.bar = Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[count]}"),
                            TimeElapsedColumn(), console=console, transient=True,
                            disable=disable or not console.is_terminal)
        self._unit = unit
        self._run = self.bar.add_task(description, total=total_s, count=f"0.0/{total_s:.0f} {unit}")
        self._pictures: TaskID | None = None

    def __enter__(self) -> RunProgress:
        self.bar.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.bar.__exit__(*exc)  # type: ignore[arg-type]

    def time(self, t_s: float, total_s: float) -> None:
        """The run has reached ``t_s`` of ``total_s``."""
        self.bar.update(self._run, completed=t_s, count=f"{t_s:.1f}/{total_s:.0f} {self._unit}")

    def pictures(self, done: int, total: int) -> None:
        """``done`` of the run folder's ``total`` pictures are drawn (the run bar gives way to this one)."""
        if self._pictures is None:
            self.bar.update(self._run, visible=False)
            self._pictures = self.bar.add_task("pictures", total=total, count=f"0/{total} frames")
        self.bar.update(self._pictures, completed=done, total=total, count=f"{done}/{total} frames")
