"""The sweep engine without real captures: the local pool's worker-failure path and its worker count, and the
per-(case, value) aggregates of runs that captured.

The pool runs ``backends.run_point``; the tests replace it with cheap stand-ins defined here. The pool's
processes are spawned, so a stand-in goes to them by reference (this module, importable there because the
spawned interpreter gets the parent's sys.path, which pytest's default import mode extends with tests/).
"""

from __future__ import annotations

import csv
import json
import math
import os
from pathlib import Path
from typing import Any

import pytest

from dualarm_hil.cli import main
from dualarm_hil.sweep import backends
from dualarm_hil.sweep.backends import Result, run_local
from dualarm_hil.sweep.engine import SweepSpec, run_sweep
from dualarm_hil.sweep.grid import GridPoint, build_grid
from dualarm_hil.sweep.results import aggregate
from dualarm_hil.sweep.rows import COLUMNS, base_row

#: The stand-in run of the point (loss = 0.1, seed = 1) raises in its worker.
FAILING = (0.1, 1)


def stand_in_run(point: GridPoint) -> Result:
    """A run in no time: it "captures" at 10 s + its grid index, and its summary names the point.

    It raises (in the worker, out of the function the pool runs) for the point ``FAILING``.
    """
    if (point.value, point.seed) == FAILING:
        raise RuntimeError(f"stand-in run {point.index} exploded")
    row = base_row(point)
    row.update(status="completed", captured=True, capture_time_s=10.0 + point.index)
    return row, {"stand_in_index": point.index}


def worker_dies(point: GridPoint) -> Result:
    """The worker process ends abruptly (as when the OS kills it) before the run returns."""
    os._exit(70)


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def grid(values: tuple[float, ...], seeds: tuple[int, ...]) -> list[GridPoint]:
    return build_grid(["balance"], "loss", list(values), list(seeds), {"t_max_s": 1.0})


# --- run_local: a run that raises in its worker ---------------------------------------------------------------

def test_a_run_that_raises_in_its_pool_worker_is_a_failed_row_naming_the_error_and_the_others_complete(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(backends, "run_point", stand_in_run)
    points = grid((0.0, 0.1), (0, 1))  # indices 0..3: (0.0, 0), (0.0, 1), (0.1, 0), (0.1, 1) = FAILING
    results = list(run_local(points, 2))
    assert sorted(row["index"] for row, _ in results) == [0, 1, 2, 3]  # one result per point, none lost
    by_index = {row["index"]: (row, summary) for row, summary in results}
    row, summary = by_index[3]
    assert summary is None and set(row) == set(COLUMNS)
    assert (row["status"], row["captured"]) == ("failed", False)
    assert row["error"] == "worker: RuntimeError: stand-in run 3 exploded"
    assert (row["case"], row["param"], row["value"], row["seed"]) == ("balance", "loss", 0.1, 1)
    for i in (0, 1, 2):
        row, summary = by_index[i]
        assert row["status"] == "completed" and row["error"] is None and summary == {"stand_in_index": i}
    # 10 s + index: the rows are the stand-in's own, each for its own point
    assert [by_index[i][0]["capture_time_s"] for i in (0, 1, 2)] == [10.0, 11.0, 12.0]


def test_a_sweep_records_a_worker_failure_in_its_csv_aggregates_and_json_and_runs_the_rest(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(backends, "run_point", stand_in_run)
    spec = SweepSpec(("balance",), "loss", (0.0, 0.1), (0, 1), {"t_max_s": 1.0}, workers=2, plots=False)
    outcome = run_sweep(spec, tmp_path)

    assert not outcome.interrupted and len(outcome.rows) == 4
    rows = {(r["value"], r["seed"]): r for r in read_csv(tmp_path / "sweep.csv")}  # floats written as %.9g
    assert set(rows) == {("0", "0"), ("0", "1"), ("0.1", "0"), ("0.1", "1")}
    failed = rows[("0.1", "1")]
    assert (failed["status"], failed["captured"], failed["capture_time_s"]) == ("failed", "False", "")
    assert failed["error"] == "worker: RuntimeError: stand-in run 3 exploded"
    for key in (("0", "0"), ("0", "1"), ("0.1", "0")):
        assert rows[key]["status"] == "completed" and rows[key]["error"] == ""
    # a summary file for each run that returned one, none for the failed run
    summaries = sorted(json.loads(p.read_text())["stand_in_index"] for p in (tmp_path / "runs").glob("*.json"))
    assert summaries == [0, 1, 2]
    # loss 0.0: 2 runs, both captured (10 s, 11 s); loss 0.1: 2 runs, 1 failed, 1 captured (index 2: 12 s)
    first, second = outcome.aggregates
    assert (first["value"], first["runs"], first["captured"], first["failed"], first["errors"]) == (0.0, 2, 2, 0, [])
    assert (second["value"], second["runs"], second["ran"], second["captured"], second["failed"]) == (0.1, 2, 1, 1, 1)
    assert second["success_rate"] == 0.5 and second["errors"] == ["worker: RuntimeError: stand-in run 3 exploded"]
    assert (second["capture_time_mean_s"], second["capture_time_sd_s"]) == (12.0, 0.0)
    meta = json.loads((tmp_path / "sweep.json").read_text())
    assert (meta["runs"], meta["completed"], meta["interrupted"]) == (4, 4, False)
    assert meta["aggregates"][1]["errors"] == ["worker: RuntimeError: stand-in run 3 exploded"]


def test_a_run_whose_worker_process_dies_is_a_failed_row_naming_the_broken_pool(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(backends, "run_point", worker_dies)
    (point,) = grid((0.2,), (0,))
    ((row, summary),) = list(run_local([point], 1))
    assert summary is None and (row["status"], row["captured"], row["value"]) == ("failed", False, 0.2)
    assert row["error"].startswith("worker: BrokenProcessPool: ")


# --- run_local: the number of workers ------------------------------------------------------------------------

@pytest.mark.parametrize("workers", [0, -1])
def test_run_local_refuses_fewer_than_one_worker_before_starting_a_pool(
        workers: int, monkeypatch: pytest.MonkeyPatch) -> None:
    pools: list[Any] = []
    monkeypatch.setattr(backends, "ProcessPoolExecutor", lambda *a, **k: pools.append((a, k)))
    results = run_local(grid((0.0,), (0,)), workers)
    with pytest.raises(ValueError, match=rf"^workers must be >= 1, got {workers}$"):
        next(results)
    assert pools == []


@pytest.mark.parametrize("workers", ["0", "-3"])
def test_cli_sweep_refuses_fewer_than_one_worker_in_one_line(
        workers: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sweep"
    with pytest.raises(SystemExit) as exc:  # refused by its parser
        main(["sweep", "--param", "loss", "--values", "0", "--workers", workers, "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err == (f"dualarm-hil sweep: error: argument --workers: must be in 1..1024, got '{workers}' "
                   "(see dualarm-hil sweep --help)\n")
    assert not out.exists()  # refused before anything ran or was written


# --- aggregate() on runs that captured ----------------------------------------------------------------------

def hand_row(case: str, value: float, status: str, captured: bool, capture_time_s: float | None = None,
             **extra: Any) -> dict[str, Any]:
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(case=case, param="loss", value=value, seed=0, status=status, captured=captured,
               capture_time_s=capture_time_s, **extra)
    return row


def _errors(a: float | None, b: float | None) -> dict[str, float | None]:
    return {"final_position_error_a_m": a, "final_position_error_b_m": b}


#: dual, loss 0.1: three captures (10, 12, 17 s), one run that ran to t_max without capturing, one failed run
#: (an error and, as a decoy, figures that must not count: it did not run). dual, loss 0.2: one capture, one
#: invalid config, two failures with the same error. dual, loss 0.3: ran, never captured. balance, loss 0.1:
#: no rows (not run).
ROWS: list[dict[str, Any]] = [
    hand_row("dual", 0.1, "completed", True, 10.0, **_errors(0.002, 0.005), final_orientation_error_a_deg=1.0,
             final_orientation_error_b_deg=0.5, max_base_attitude_deviation_deg=1.0,
             max_base_position_deviation_m=0.010),
    hand_row("dual", 0.2, "completed", True, 30.0, **_errors(0.007, None), max_base_attitude_deviation_deg=4.0),
    hand_row("dual", 0.1, "completed", True, 12.0, **_errors(0.004, None), final_orientation_error_a_deg=2.0,
             max_base_attitude_deviation_deg=2.0, max_base_position_deviation_m=0.020),
    hand_row("dual", 0.1, "failed", False, error="RuntimeError: plant exploded",
             max_base_attitude_deviation_deg=100.0, final_position_error_a_m=9.0),
    hand_row("dual", 0.1, "completed", True, 17.0, **_errors(0.001, 0.003), final_orientation_error_b_deg=4.0,
             max_base_attitude_deviation_deg=math.nan, max_base_position_deviation_m=0.030),
    hand_row("dual", 0.1, "completed", False, None, **_errors(0.010, 0.020), final_orientation_error_a_deg=6.0,
             final_orientation_error_b_deg=3.0, max_base_attitude_deviation_deg=3.0,
             max_base_position_deviation_m=0.040),
    hand_row("dual", 0.2, "failed", False, error="worker: MemoryError: out of memory"),
    hand_row("dual", 0.3, "completed", False, None, **_errors(0.050, 0.060)),
    hand_row("dual", 0.2, "failed", False, error="worker: MemoryError: out of memory"),
    hand_row("dual", 0.2, "invalid", False, error="invalid config: loss out of range"),
]
ORDER = [("dual", 0.1), ("dual", 0.2), ("dual", 0.3), ("balance", 0.1)]


Aggregates = dict[tuple[str, float], dict[str, Any]]


@pytest.fixture(scope="module")
def aggregates() -> Aggregates:
    out = aggregate(ROWS, ORDER)
    assert [(a["case"], a["value"]) for a in out] == ORDER  # in the order asked, not the rows' order
    return {(a["case"], a["value"]): a for a in out}


def test_success_rate_counts_every_run_of_the_group_failed_ones_included(aggregates: Aggregates) -> None:
    """dual 0.1: 5 runs, 4 ran, 3 captured -> 3/5. dual 0.2: 4 runs (2 failed, 1 invalid), 1 ran and captured
    -> 1/4."""
    a = aggregates[("dual", 0.1)]
    assert (a["runs"], a["ran"], a["captured"], a["failed"], a["success_rate"]) == (5, 4, 3, 1, 0.6)
    b = aggregates[("dual", 0.2)]
    assert (b["runs"], b["ran"], b["captured"], b["failed"], b["success_rate"]) == (4, 1, 1, 3, 0.25)


def test_capture_time_mean_and_sample_sd_are_over_the_runs_that_captured(aggregates: Aggregates) -> None:
    """10, 12, 17 s: mean 13 s; deviations -3, -1, 4, squares 9 + 1 + 16 = 26 over n - 1 = 2: sd sqrt(13)."""
    a = aggregates[("dual", 0.1)]
    assert a["capture_time_mean_s"] == pytest.approx(13.0)
    assert a["capture_time_sd_s"] == pytest.approx(math.sqrt(13.0))


def test_one_capture_has_sd_zero_and_none_gives_no_capture_time(aggregates: Aggregates) -> None:
    b = aggregates[("dual", 0.2)]
    assert (b["capture_time_mean_s"], b["capture_time_sd_s"]) == (30.0, 0.0)
    c = aggregates[("dual", 0.3)]
    assert (c["runs"], c["captured"], c["success_rate"]) == (1, 0, 0.0)
    assert (c["capture_time_mean_s"], c["capture_time_sd_s"]) == (None, None)


def test_final_errors_are_the_worse_arms_mean_over_the_runs_that_ran(aggregates: Aggregates) -> None:
    """Position, worse arm of each run that ran: 0.005, 0.004 (arm a only), 0.003, 0.020 -> 0.032 / 4 = 0.008 m
    (the failed run's 9 m does not count). Orientation: 1.0, 2.0, 4.0 (arm b only), 6.0 -> 13 / 4 = 3.25 deg."""
    a = aggregates[("dual", 0.1)]
    assert a["final_position_error_mean_m"] == pytest.approx(0.008)
    assert a["final_orientation_error_mean_deg"] == pytest.approx(3.25)
    c = aggregates[("dual", 0.3)]  # ran without capturing: its errors still count (worse arm 0.060)
    assert c["final_position_error_mean_m"] == pytest.approx(0.060) and c["final_orientation_error_mean_deg"] is None


def test_base_disturbance_means_skip_failed_runs_and_non_finite_values(aggregates: Aggregates) -> None:
    """Attitude over the runs that ran: 1, 2, NaN (skipped), 3 -> 2 deg (the failed run's 100 does not count).
    CM deviation: 0.010, 0.020, 0.030, 0.040 -> 0.025 m."""
    a = aggregates[("dual", 0.1)]
    assert a["max_base_attitude_deviation_mean_deg"] == pytest.approx(2.0)
    assert a["max_base_position_deviation_mean_m"] == pytest.approx(0.025)
    assert aggregates[("dual", 0.2)]["max_base_attitude_deviation_mean_deg"] == pytest.approx(4.0)


def test_errors_are_listed_once_each_sorted(aggregates: Aggregates) -> None:
    assert aggregates[("dual", 0.1)]["errors"] == ["RuntimeError: plant exploded"]
    # first seen: the worker's error, then the invalid config's; listed sorted, the repeated one once
    assert aggregates[("dual", 0.2)]["errors"] == ["invalid config: loss out of range",
                                                   "worker: MemoryError: out of memory"]
    assert aggregates[("dual", 0.3)]["errors"] == []


def test_a_group_without_rows_has_no_rate_and_no_figures(aggregates: Aggregates) -> None:
    d = aggregates[("balance", 0.1)]
    assert (d["runs"], d["ran"], d["captured"], d["failed"], d["success_rate"]) == (0, 0, 0, 0, None)
    for key in ("capture_time_mean_s", "capture_time_sd_s", "final_position_error_mean_m",
                "final_orientation_error_mean_deg", "max_base_attitude_deviation_mean_deg",
                "max_base_position_deviation_mean_m"):
        assert d[key] is None, key
