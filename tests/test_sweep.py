"""`dualarm-hil sweep`: the grid from --param/--values, rows per run (failed ones included), sweep.csv
flushed as runs finish and kept on Ctrl-C, sweep.json, the plots, and the CLI's errors."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from interrupts import default_sigint

from dualarm_hil.cli import main
from dualarm_hil.sweep import rows as rows_module
from dualarm_hil.sweep.engine import SweepSpec, run_sweep
from dualarm_hil.sweep.grid import GridError, build_grid, parse_assignment, parse_values, sweepable_fields
from dualarm_hil.sweep.rows import COLUMNS, run_point
from dualarm_hil.system.config import RunConfig


def read_csv(path):
    with path.open() as f:
        return list(csv.DictReader(f))


# --- the grid --------------------------------------------------------------------------------------------------

def test_a_range_includes_its_stop_and_keeps_clean_decimals():
    assert parse_values("loss", "0:0.3:0.1") == [0.0, 0.1, 0.2, 0.3]
    assert parse_values("camera_latency_ms", "100:0:-50") == [100.0, 50.0, 0.0]
    assert parse_values("camera_latency_ms", "0:95:10")[-1] == 90.0


def test_lists_take_the_field_type_and_k_m_suffixes():
    assert parse_values("bitrate", "125k,500000,1M") == [125_000, 500_000, 1_000_000]
    assert parse_values("activation", "on_receipt,next_sync") == ["on_receipt", "next_sync"]
    assert parse_values("compensate_latency", "false,true") == [False, True]
    assert all(type(v) is int for v in parse_values("counter_tolerance", "1:3:1"))


@pytest.mark.parametrize(("name", "text", "message"), [
    ("nope", "1,2", "cannot sweep 'nope'"),
    ("target_velocity", "1", "cannot sweep 'target_velocity'"),
    ("seed", "1,2", "cannot sweep 'seed'"),
    ("bitrate", "125.0005k", "bitrate: '125.0005k' is not a whole number"),
    ("activation", "sometimes", "is not on_receipt or next_sync"),
    ("activation", "a:b:c", "a range is START:STOP:STEP and needs a numeric field"),
    ("loss", "0:1:0", "never reaches STOP"),
    ("loss", "1:0:0.1", "never reaches STOP"),
    ("loss", "x", "loss: 'x' is not a number"),
])
def test_bad_names_and_values_are_grid_errors(name, text, message):
    with pytest.raises(GridError, match=message):
        parse_values(name, text)


def test_an_unknown_name_lists_the_valid_ones():
    with pytest.raises(GridError) as exc:
        parse_values("camera_latency", "1")
    for name in ("camera_latency_ms", "cycle_hz", "bitrate", "jitter_us", "loss", "jc_drift_ppm", "activation"):
        assert name in str(exc.value)


def test_sweepable_fields_are_numbers_and_choices_of_runconfig():
    fields = sweepable_fields()
    assert fields["cycle_hz"].kind == "float" and fields["bitrate"].kind == "int"
    assert fields["queue_policy"].choices == ("priority", "fifo") and fields["bus"].choices == ("model", "ideal")
    assert "case" not in fields and "extra" not in fields


def test_the_grid_is_cases_by_values_by_seeds_and_invalid_values_become_error_points():
    points = build_grid(["dual", "balance"], "cycle_hz", [4.0, 3.0], [0, 1], {"t_max_s": 2.0})
    assert [(p.case, p.value, p.seed) for p in points][:4] == [("dual", 4.0, 0), ("dual", 4.0, 1),
                                                                ("dual", 3.0, 0), ("dual", 3.0, 1)]
    assert len(points) == 8 and [p.index for p in points] == list(range(8))
    bad = [p for p in points if p.value == 3.0]
    assert all(p.config is None and "whole number of milliseconds" in p.error for p in bad)
    good = [p for p in points if p.value == 4.0]
    assert all(p.config.t_max_s == 2.0 and p.config.case == p.case and p.config.seed == p.seed for p in good)


def test_fixed_settings_parse_like_values_and_cannot_be_swept_too():
    assert parse_assignment("compensate_latency=yes") == ("compensate_latency", True)
    assert parse_assignment("t-max-s=3") == ("t_max_s", 3.0)
    with pytest.raises(GridError, match="both swept"):
        build_grid(["dual"], "loss", [0.1], [0], {"loss": 0.2})
    with pytest.raises(GridError, match="NAME=VALUE"):
        parse_assignment("loss")


def test_one_component_of_the_target_velocity_is_swept_and_set_as_a_number():
    """Eq. (86)'s target velocity is a triple: ``target_velocity_y`` sweeps its y component, the rest kept."""
    assert sweepable_fields()["target_velocity_y"].kind == "float"
    points = build_grid(["balance"], "target_velocity_y", parse_values("target_velocity_y", "0:0.01:0.005"), [0],
                        {"target_velocity_x": 0.02})
    default = RunConfig().target_velocity
    assert [p.config.target_velocity for p in points] == [(0.02, y, default[2]) for y in (0.0, 0.005, 0.01)]
    points = build_grid(["dual"], "target_angular_velocity_deg_z", [2.0], [0])
    assert points[0].config.target_angular_velocity_deg[2] == 2.0


# --- rows ------------------------------------------------------------------------------------------------------

def test_a_run_that_raises_is_a_row_with_its_error(monkeypatch):
    def broken(*_a, **_k):
        raise RuntimeError("plant exploded")

    monkeypatch.setattr("dualarm_hil.system.lockstep_run.run_capture", broken)
    point = build_grid(["dual"], "loss", [0.0], [0], {"t_max_s": 1.0})[0]
    row, summary = run_point(point)
    assert summary is None and row["status"] == "failed" and row["captured"] is False
    assert row["error"] == "RuntimeError: plant exploded"
    assert (row["case"], row["param"], row["value"], row["seed"]) == ("dual", "loss", 0.0, 0)


def test_a_row_holds_the_summary_figures():
    point = build_grid(["balance"], "jitter_us", [100.0], [2], {"t_max_s": 1.0})[0]
    row, summary = run_point(point)
    assert set(row) == set(COLUMNS)
    assert row["status"] == "completed" and row["captured"] is False and row["capture_time_s"] is None
    assert row["sim_time_s"] == pytest.approx(1.0) and row["error"] is None
    assert row["final_position_error_a_m"] == summary["final_errors"]["a"]["position_m"]
    assert row["final_position_error_b_m"] is None  # case balance: arm-b does not capture
    assert row["rw_torque_min_nm"] == summary["rw_torque_nm"][0]
    assert row["bus_within_wcrt"] is True and row["bus_load_pct"] > 0


# --- whole sweeps on the local pool ---------------------------------------------------------------------------

@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("sweep")
    spec = SweepSpec(("dual",), "cycle_hz", (4.0, 3.0, 5.0), (0,), {"t_max_s": 1.5}, workers=2)
    seen = []
    outcome = run_sweep(spec, out, on_row=seen.append, command=["dualarm-hil", "sweep"])
    return outcome, out, seen


def test_local_sweep_writes_one_row_per_run_with_the_required_columns(local_sweep):
    outcome, out, seen = local_sweep
    rows = read_csv(out / "sweep.csv")
    assert len(rows) == 3 == len(seen) == len(outcome.rows) and not outcome.interrupted
    for key in ("case", "param", "value", "seed", "captured", "capture_time_s", "error"):
        assert key in rows[0]
    by_value = {r["value"]: r for r in rows}
    assert set(by_value) == {"4", "3", "5"} and all(r["param"] == "cycle_hz" for r in rows)
    assert by_value["3"]["status"] == "invalid" and "whole number of milliseconds" in by_value["3"]["error"]
    for v in ("4", "5"):
        assert by_value[v]["status"] == "completed" and by_value[v]["error"] == ""
        assert float(by_value[v]["sim_time_s"]) == pytest.approx(1.5)
    # the cycle rate reached the runs: a 5 Hz planner sends more frames in the same 1.5 s than a 4 Hz one
    assert int(by_value["5"]["frames_sent"]) > int(by_value["4"]["frames_sent"])


def test_local_sweep_writes_its_config_summaries_and_plots(local_sweep):
    outcome, out, _ = local_sweep
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["spec"]["param"] == "cycle_hz" and meta["spec"]["values"] == [4.0, 3.0, 5.0]
    assert meta["runs"] == 3 and meta["completed"] == 3 and meta["interrupted"] is False
    assert meta["configs"]["dual"]["t_max_s"] == 1.5
    assert len(meta["aggregates"]) == 3 and meta["aggregates"][1]["failed"] == 1
    assert len(list((out / "runs").glob("*.json"))) == 2
    for name in ("capture_time.png", "success_rate.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_an_interrupted_sweep_keeps_the_rows_that_finished(tmp_path):
    spec = SweepSpec(("dual",), "camera_latency_ms", (0.0, 10.0, 20.0, 30.0), (0,), {"t_max_s": 1.0}, workers=1,
                     plots=False)

    def interrupt_after_first(_row):
        raise KeyboardInterrupt

    outcome = run_sweep(spec, tmp_path, on_row=interrupt_after_first)
    assert outcome.interrupted and len(outcome.rows) == 1
    assert len(read_csv(tmp_path / "sweep.csv")) == 1
    meta = json.loads((tmp_path / "sweep.json").read_text())
    assert meta["interrupted"] is True and meta["completed"] == 1 and meta["runs"] == 4


def test_csv_rows_are_on_disk_before_the_sweep_ends(tmp_path):
    spec = SweepSpec(("balance",), "loss", (0.0, 0.1), (0,), {"t_max_s": 1.0}, workers=1, plots=False)
    on_disk = []
    outcome = run_sweep(spec, tmp_path, on_row=lambda _r: on_disk.append(len(read_csv(tmp_path / "sweep.csv"))))
    assert on_disk == [1, 2] and len(outcome.rows) == 2


STAND_IN = """# Runs that never end, for the sweep's Ctrl-C test: each says it started, then sleeps.
import dataclasses, os, time
from pathlib import Path

from dualarm_hil.sweep.rows import run_point


def endless_run(point):
    if point.value == 2.0:  # its row soon: a real run of 0.1 s
        return run_point(dataclasses.replace(point, config=dataclasses.replace(point.config, t_max_s=0.1)))
    Path(os.environ["SWEEP_STAND_IN_DIR"], f"started-{os.getpid()}").write_text(str(point.index))
    time.sleep(3600)
"""

SWEEP_WITH_ENDLESS_RUNS = """import sys
sys.path.insert(0, sys.argv[1])
import stand_in
from dualarm_hil.sweep import backends
backends.run_point = stand_in.endless_run  # the workers get it by reference: they import stand_in too
from dualarm_hil.cli import main
sys.exit(main(sys.argv[2:]))
"""


def alive(pid: int) -> bool:
    """True while the process exists and has not ended (a zombie has)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.timing
def test_ctrl_c_ends_the_sweep_and_its_workers_and_keeps_the_finished_rows(tmp_path):
    """The run at cycle_hz 2 ends at once (its row is written); the runs at 4 and 5 Hz never end (a stand-in run
    that sleeps for an hour) and are cut short. Load-proof: the test waits for both workers to say they started,
    and a sweep that waited for its runs instead of ending them could not end within the 240 s given."""
    (tmp_path / "stand_in.py").write_text(STAND_IN)
    started = tmp_path / "started"
    started.mkdir()
    out = tmp_path / "sweep"
    argv = ["sweep", "--param", "cycle_hz", "--values", "2,4,5", "--workers", "2", "--no-plots", "--out", str(out)]
    proc = subprocess.Popen([sys.executable, "-c", SWEEP_WITH_ENDLESS_RUNS, str(tmp_path), *argv],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "SWEEP_STAND_IN_DIR": str(started)}, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 240  # only so that a broken sweep cannot hang the suite
        while time.monotonic() < deadline and not (
                len(list(started.iterdir())) == 2 and (out / "sweep.csv").exists()
                and len(read_csv(out / "sweep.csv")) >= 1):
            time.sleep(0.05)
        workers = [int(f.name.split("-")[1]) for f in started.iterdir()]
        assert len(workers) == 2 and all(alive(pid) for pid in workers), workers
        proc.send_signal(signal.SIGINT)
        stdout, _ = proc.communicate(timeout=240)
    finally:
        proc.kill()
        proc.wait()
        # the workers still alive once the sweep has ended (checked below), then killed: a sweep that fails the
        # test leaves no worker sleeping for an hour
        survivors = [pid for pid in (int(f.name.split("-")[1]) for f in started.iterdir()) if alive(pid)]
        for pid in survivors:
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 130, stdout
    assert "interrupted after 1/3 runs" in stdout
    kept = read_csv(out / "sweep.csv")
    assert [r["value"] for r in kept] == ["2"] and kept[0]["status"] == "completed"
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["interrupted"] is True and meta["completed"] == 1
    assert survivors == []  # ended with the sweep: none outlives it


# --- the CLI ----------------------------------------------------------------------------------------------------

def exit_code(argv: list[str]) -> int:
    """main's exit status, returned or raised by argparse (a bad option is refused by its parser)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.mark.parametrize(("argv", "message"), [
    (["--param", "nope", "--values", "1"], "cannot sweep 'nope'"),
    (["--param", "loss", "--values", "a,b"], "loss: 'a' is not a number"),
    (["--param", "loss", "--values", "0.1", "--seeds", "0"], "argument --seeds: must be in 1..10000"),
    (["--param", "loss", "--values", "0.1", "--set", "loss=0.2"], "both swept"),
    (["--param", "loss", "--values", "0.1", "--workers", "2", "--scheduler", "tcp://x:1"], "--workers is for"),
])
def test_cli_errors_are_one_line(argv, message, capsys, tmp_path):
    assert exit_code(["sweep", "--out", str(tmp_path), *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_cli_sweep_prints_the_table_and_writes_the_folder(tmp_path, capsys):
    code = main(["sweep", "--case", "balance", "--param", "jitter_us", "--values", "0,200", "--t-max", "1",
                 "--workers", "1", "--no-plots", "--out", str(tmp_path)])
    assert code == 0
    out = capsys.readouterr().out
    assert "sweep of jitter_us" in out and "finished 2/2 runs" in out
    rows = read_csv(tmp_path / "sweep.csv")
    assert sorted(r["value"] for r in rows) == ["0", "200"]
    assert json.loads((tmp_path / "sweep.json").read_text())["command"] == [
        "dualarm-hil", "sweep", "--case", "balance", "--param", "jitter_us", "--values", "0,200", "--seeds", "1",
        "--t-max", "1.0", "--workers", "1", "--no-plots"]


def test_row_columns_start_with_what_the_issue_asks():
    assert COLUMNS[1:5] == ("case", "param", "value", "seed")
    assert {"captured", "capture_time_s", "error"} <= set(COLUMNS)
    assert rows_module.COLUMNS is COLUMNS and RunConfig().t_max_s == 60.0


def test_sweep_plots_carry_a_title_naming_the_parameter_and_the_seeds(tmp_path, monkeypatch):
    import matplotlib.figure

    from dualarm_hil.sweep.plots import write_plots

    titles = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda fig, path, **kw: titles.append((path.name, fig.axes[0].get_title())))
    aggregates = [{"case": "dual", "value": v, "capture_time_mean_s": 20.0 + v, "capture_time_sd_s": 0.1,
                   "success_rate": 1.0} for v in (0.0, 1.0)]
    rows = [{"case": "dual", "value": v, "seed": s, "captured": True, "capture_time_s": 20.0 + v}
            for v in (0.0, 1.0) for s in (0, 1)]
    write_plots(tmp_path, "jitter_us", aggregates, rows)
    assert [name for name, _ in titles] == ["capture_time.png", "success_rate.png"]
    assert all("jitter_us" in t and "2 seed(s)" in t for _, t in titles)
