"""What a sweep writes and prints: sweep.csv row by row, per-(case, value) aggregates, the rich table."""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from dualarm_hil.sweep.rows import COLUMNS


class CsvRows:
    """sweep.csv, one row per finished run, flushed as each is written (an interrupted sweep keeps them)."""

    def __init__(self, path: Path, columns: Sequence[str] = COLUMNS) -> None:
        self.path = path
        self.columns = tuple(columns)
        self._file: IO[str] = path.open("w", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=list(self.columns), extrasaction="ignore")
        self._writer.writeheader()
        self._file.flush()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow({k: _cell(row.get(k)) for k in self.columns})
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> CsvRows:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _cell(v: Any) -> Any:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.9g}"
    if isinstance(v, str):
        return " ".join(v.split())  # one line per row
    return v


def _mean_sd(xs: Sequence[float]) -> tuple[float | None, float | None]:
    if not xs:
        return None, None
    a = np.asarray(xs, dtype=float)
    return float(a.mean()), float(a.std(ddof=1)) if len(a) > 1 else 0.0


def _finite(rows: Sequence[dict[str, Any]], key: str) -> list[float]:
    out = []
    for r in rows:
        v = r.get(key)
        if isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v):
            out.append(float(v))
    return out


def _worst_arm(r: dict[str, Any], what: str, unit: str) -> float | None:
    """The larger of the two arms' final errors (``final_<what>_<arm>_<unit>``), None if neither has one."""
    vals = [r[key] for key in (f"final_{what}_{k}_{unit}" for k in ("a", "b")) if r.get(key) is not None]
    return max(vals) if vals else None


def aggregate(rows: Sequence[dict[str, Any]], order: Sequence[tuple[str, Any]]) -> list[dict[str, Any]]:
    """Per (case, value), in ``order``: runs, successes, capture time mean ± sd, final errors, base disturbance.

    The success rate counts every run, failed ones included; the capture time is over the runs that
    captured; final errors (the worse arm's) and base disturbance over the runs that ran.
    """
    out = []
    for case, value in order:
        group = [r for r in rows if r["case"] == case and r["value"] == value]
        ran = [r for r in group if r.get("status") not in ("failed", "invalid", None)]
        captured = [r for r in group if r.get("captured") is True]
        t_mean, t_sd = _mean_sd(_finite(captured, "capture_time_s"))
        pos = [v for v in (_worst_arm(r, "position_error", "m") for r in ran) if v is not None]
        ori = [v for v in (_worst_arm(r, "orientation_error", "deg") for r in ran) if v is not None]
        out.append({
            "case": case, "value": value, "runs": len(group), "ran": len(ran), "captured": len(captured),
            "success_rate": len(captured) / len(group) if group else None,
            "failed": len(group) - len(ran),
            "errors": sorted({str(r["error"]) for r in group if r.get("error")}),
            "capture_time_mean_s": t_mean, "capture_time_sd_s": t_sd,
            "final_position_error_mean_m": _mean_sd(pos)[0], "final_orientation_error_mean_deg": _mean_sd(ori)[0],
            "max_base_attitude_deviation_mean_deg": _mean_sd(_finite(ran, "max_base_attitude_deviation_deg"))[0],
            "max_base_position_deviation_mean_m": _mean_sd(_finite(ran, "max_base_position_deviation_m"))[0],
        })
    return out


def write_json(path: Path, data: dict[str, Any]) -> None:
    """Write ``data`` atomically (`dualarm_hil.system.atomic`: write beside it, then rename)."""
    from dualarm_hil.system.atomic import write_text_atomically

    write_text_atomically(path, json.dumps(data, indent=2, default=str) + "\n")


def _f(v: float | None, fmt: str) -> str:
    return "—" if v is None else fmt.format(v)


def table(param: str, aggregates: Sequence[dict[str, Any]]):
    """The rich table of a sweep's aggregates."""
    from rich.table import Table

    t = Table(title=f"sweep of {param} (means over seeds)",
              caption="capture time over the runs that captured (± sd); final pose error of the worse arm; "
                      "largest base attitude and CM deviation; failed runs in red")
    for col in ("case", "value", "captured", "capture s", "err mm", "err °", "base °", "base mm"):
        t.add_column(col, justify="left" if col == "case" else "right")
    for a in aggregates:
        if not a["runs"]:
            continue  # not run (an interrupted sweep)
        rate = a["success_rate"]
        colour = "green" if rate == 1 else "red" if not rate else "yellow"
        captured = f"[{colour}]{a['captured']}/{a['runs']}[/{colour}]"
        if a["failed"]:
            captured += f" [red]{a['failed']} failed[/red]"
        ct = "—" if a["capture_time_mean_s"] is None else \
            f"{a['capture_time_mean_s']:.2f}±{a['capture_time_sd_s']:.2f}"
        pos_m, base_m = a["final_position_error_mean_m"], a["max_base_position_deviation_mean_m"]
        t.add_row(a["case"], str(a["value"]), captured, ct, _f(None if pos_m is None else pos_m * 1e3, "{:.1f}"),
                  _f(a["final_orientation_error_mean_deg"], "{:.2f}"),
                  _f(a["max_base_attitude_deviation_mean_deg"], "{:.3f}"),
                  _f(None if base_m is None else base_m * 1e3, "{:.2f}"))
    return t
