"""A sweep from start to end: build the grid, run it, write sweep.csv as runs finish, then the aggregates,
sweep.json and the plots. An interrupted sweep (Ctrl-C) keeps every row that finished."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dualarm_hil.sweep.backends import Result, run_points
from dualarm_hil.sweep.grid import GridPoint, build_grid
from dualarm_hil.sweep.results import CsvRows, aggregate, write_json
from dualarm_hil.sweep.rows import run_point


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep and where to run it."""

    cases: tuple[str, ...]
    param: str
    values: tuple[Any, ...]
    seeds: tuple[int, ...] = (0,)
    fixed: dict[str, Any] = field(default_factory=dict)
    workers: int | None = None
    scheduler: str | None = None
    plots: bool = True

    def as_dict(self) -> dict[str, Any]:
        return {"cases": list(self.cases), "param": self.param, "values": list(self.values),
                "seeds": list(self.seeds), "fixed": dict(self.fixed), "workers": self.workers,
                "scheduler": self.scheduler}


@dataclass
class SweepOutcome:
    """Every row (completion order), the aggregates (grid order), whether it was interrupted, files written."""

    points: list[GridPoint]
    rows: list[dict[str, Any]]
    aggregates: list[dict[str, Any]]
    interrupted: bool
    wall_time_s: float
    files: list[Path]


def _summary_name(p: GridPoint) -> str:
    value = str(p.value).replace("/", "_")
    return f"{p.index:04d}-{p.case}-{p.param}={value}-seed{p.seed}.json"


def run_sweep(spec: SweepSpec, out: Path, *, on_start: Callable[[int], None] | None = None,
              on_row: Callable[[dict[str, Any]], None] | None = None, command: list[str] | None = None
              ) -> SweepOutcome:
    """Run ``spec`` into the folder ``out``: sweep.csv, sweep.json, runs/*.json, capture_time.png, success_rate.png.

    ``on_start(n)`` is told the number of runs, ``on_row(row)`` each row as it is written.
    """
    out.mkdir(parents=True, exist_ok=True)
    (out / "runs").mkdir(exist_ok=True)
    points = build_grid(list(spec.cases), spec.param, list(spec.values), list(spec.seeds), spec.fixed)
    meta: dict[str, Any] = {"spec": spec.as_dict(), "command": command, "runs": len(points),
                            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "completed": 0,
                            "interrupted": None, "wall_time_s": None,
                            "configs": {p.case: p.config.as_dict() for p in points if p.config is not None}}
    write_json(out / "sweep.json", meta)
    if on_start is not None:
        on_start(len(points))
    rows: list[dict[str, Any]] = []
    interrupted = False
    t0 = time.perf_counter()
    with CsvRows(out / "sweep.csv") as csv_rows:

        def take(result: Result, point_of: dict[int, GridPoint]) -> None:
            row, summary = result
            csv_rows.write(row)
            rows.append(row)
            if summary is not None:
                path = out / "runs" / _summary_name(point_of[row["index"]])
                path.write_text(json.dumps(summary, indent=2) + "\n")
            if on_row is not None:
                on_row(row)

        by_index = {p.index: p for p in points}
        for p in points:
            if p.config is None:
                take(run_point(p), by_index)
        results = run_points([p for p in points if p.config is not None], spec.workers, spec.scheduler)
        try:
            for result in results:
                take(result, by_index)
        except KeyboardInterrupt:
            interrupted = True
        finally:
            close = getattr(results, "close", None)
            if close is not None:
                close()
    wall = time.perf_counter() - t0
    order = list(dict.fromkeys((p.case, p.value) for p in points))
    aggregates = aggregate(rows, order)
    files = [out / "sweep.csv", out / "sweep.json"]
    if spec.plots and rows:
        from dualarm_hil.sweep.plots import write_plots

        files += write_plots(out, spec.param, aggregates, rows)
    meta.update(completed=len(rows), interrupted=interrupted, wall_time_s=wall,
                finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"), aggregates=aggregates)
    write_json(out / "sweep.json", meta)
    return SweepOutcome(points, rows, aggregates, interrupted, wall, files)
