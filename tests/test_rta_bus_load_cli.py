"""The `dualarm-hil bus-load` subcommand: table, load, WCRT and measured response times, clear errors."""

from __future__ import annotations

import json

import pytest

from dualarm_hil.cli import main


def run_json(capsys, *args: str) -> dict:
    assert main(["bus-load", "--json", *args]) == 0
    return json.loads(capsys.readouterr().out)


def test_nominal_schedule_loads_the_bus_under_5_percent_and_measured_stays_within_wcrt(capsys) -> None:
    out = run_json(capsys, "--bitrate", "1000000", "--cycle-hz", "4", "--simulate", "3")
    assert out["bitrate"] == 1_000_000 and out["cycle_hz"] == 4.0
    assert 0.0 < out["load_pct"] < 5.0 and 0.0 < out["simulated_load_pct"] < out["load_pct"]
    frames = out["frames"]
    assert len(frames) > 20 and all(f["schedulable"] for f in frames)
    measured = [f for f in frames if f["measured_max_us"] is not None]
    assert len(measured) == sum(f["period_ms"] is not None for f in frames)
    assert all(f["measured_max_us"] <= f["wcrt_us"] for f in measured)


def test_cycle_rate_and_bitrate_change_the_load(capsys) -> None:
    base = run_json(capsys, "--simulate", "0")["load_pct"]
    faster = run_json(capsys, "--simulate", "0", "--cycle-hz", "8")["load_pct"]
    slower_bus = run_json(capsys, "--simulate", "0", "--bitrate", "500000")["load_pct"]
    assert base < faster < 2 * base and slower_bus == pytest.approx(2 * base)


def test_table_output_names_the_columns(capsys, monkeypatch) -> None:
    monkeypatch.setenv("COLUMNS", "250")
    assert main(["bus-load", "--simulate", "1"]) == 0
    text = capsys.readouterr().out
    assert "WCRT us" in text and "measured max us (1 s)" in text and "worst-case bus load" in text


def exit_code(argv: list[str]) -> int:
    """main's exit status, returned or raised by argparse (a bad option is refused by its parser)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.mark.parametrize(("args", "message"), [
    (["--bitrate", "100000"], "argument --bitrate: must be in 125000..1000000"),
    (["--bitrate", "300007"], "whole-nanosecond"),
    (["--cycle-hz", "-1"], "argument --cycle-hz: must be a finite number in (0, 1000] Hz"),
    (["--dbc", "/nonexistent/x.dbc"], "cannot read the DBC"),
])
def test_bad_options_are_one_clear_error_line(capsys, args, message) -> None:
    assert exit_code(["bus-load", "--simulate", "0", *args]) == 2
    assert message in capsys.readouterr().err


def test_bus_load_into_a_pipe_keeps_every_column_readable():
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "COLUMNS"}
    out = subprocess.run([sys.executable, "-m", "dualarm_hil", "bus-load"], capture_output=True, text=True,
                         env=env, check=True).stdout
    assert "…" not in out  # rich truncates a cell with an ellipsis when the table is squeezed
    assert "JC_CMD_A1" in out and "HB_PLANNER" in out
