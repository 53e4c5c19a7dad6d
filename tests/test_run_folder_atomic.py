"""A run interrupted while its folder is written still leaves it whole (issue 23, item 6): trajectories.csv and
summary.json are written atomically with SIGINT and SIGTERM held until both are, then the signal ends the run."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from dualarm_hil.system import run_summary
from dualarm_hil.system.atomic import deferred_interrupts, replace_atomically, write_text_atomically
from dualarm_hil.system.recorder import COLUMNS


def table(rows: int = 500) -> np.ndarray:
    t = np.zeros((rows, len(COLUMNS)))
    t[:, 0] = np.arange(rows) * 0.05
    return t


def summary() -> dict:
    return {"case": "dual", "capture_time_by_arm_s": {"a": None, "b": None}, "status": "completed"}


def test_a_sigint_during_the_trajectories_is_held_until_the_summary_is_written(tmp_path: Path, monkeypatch) -> None:
    real = np.savetxt

    def savetxt_then_interrupted(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGINT)  # arrives while the file is being written
        real(*args, **kwargs)

    monkeypatch.setattr(np, "savetxt", savetxt_then_interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_summary.write_run_folder(tmp_path, summary(), table(), plots=True)
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "completed"
    assert len((tmp_path / "trajectories.csv").read_text().splitlines()) == 1 + 500
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob("*.png"))  # the plots were never begun


def test_a_sigint_during_the_plots_leaves_the_summary_saying_so(tmp_path: Path, monkeypatch) -> None:
    import dualarm_hil.system.plots as plots

    def interrupted(*_a, **_k):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "write_plots", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_summary.write_run_folder(tmp_path, summary(), table(), plots=True)
    notes = json.loads((tmp_path / "summary.json").read_text())["notes"]
    assert notes == ["interrupted while the plots and pictures were written: some are missing"]


def test_a_failed_plot_is_a_note_and_the_folder_is_whole(tmp_path: Path, monkeypatch) -> None:
    import dualarm_hil.system.plots as plots

    def broken(*_a, **_k):
        raise RuntimeError("no backend")

    monkeypatch.setattr(plots, "write_plots", broken)
    files = run_summary.write_run_folder(tmp_path, summary(), table(), plots=True)
    assert [f.name for f in files] == ["trajectories.csv", "summary.json"]
    assert json.loads((tmp_path / "summary.json").read_text())["notes"] == ["plots failed: RuntimeError: no backend"]


def test_a_signal_held_is_raised_again_after_the_block_and_none_before(tmp_path: Path) -> None:
    order = []
    with pytest.raises(KeyboardInterrupt):
        with deferred_interrupts() as held:
            os.kill(os.getpid(), signal.SIGINT)
            order.append(("inside", list(held)))
            write_text_atomically(tmp_path / "a.txt", "whole")
    assert order == [("inside", [signal.SIGINT])] and (tmp_path / "a.txt").read_text() == "whole"


def test_sigterm_is_held_and_then_given_to_the_handler_in_place() -> None:
    got = []
    before = signal.signal(signal.SIGTERM, lambda s, _f: got.append(s))
    try:
        with deferred_interrupts():
            os.kill(os.getpid(), signal.SIGTERM)
            assert got == []
        assert got == [signal.SIGTERM]
    finally:
        signal.signal(signal.SIGTERM, before)


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    path.write_text("old")

    def half_then_fail(tmp: Path) -> None:
        tmp.write_text("ha")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        replace_atomically(path, half_then_fail)
    assert path.read_text() == "old" and not list(tmp_path.glob("*.tmp"))
