"""`dualarm-hil run --dashboard`: the lockstep run feeds the live dashboard every frame it puts on the bus."""

from __future__ import annotations

import time

import can
import pytest

from dualarm_hil.cli import main
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops


class Probe(can.Listener):
    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.frames.append(msg)


def test_listeners_see_every_logged_frame_in_order(tmp_path):
    probe = Probe()
    run_capture(RunConfig(case="dual", t_max_s=1.0), out_dir=tmp_path, plots=False, listeners=[probe])
    logged = [line for line in (tmp_path / "bus.log").read_text().splitlines() if line]
    assert len(probe.frames) == len(logged) > 100
    first = logged[0].split()
    assert f"{probe.frames[0].arbitration_id:03X}#" in first[2]
    assert [m.timestamp for m in probe.frames] == sorted(m.timestamp for m in probe.frames)


def test_run_with_dashboard_shows_the_final_screen(tmp_path, capsys):
    assert main(["run", "--t-max", "1", "--dashboard", "--no-plots", "--out", str(tmp_path)]) == 3  # no capture
    out = capsys.readouterr().out
    assert "dualarm-hil dashboard" in out and "OPERATIONAL" in out
    assert "capture run" in out


def test_pace_holds_the_run_to_the_asked_speed(tmp_path):
    t0 = time.monotonic()
    assert main(["run", "--t-max", "0.5", "--pace", "2", "--no-plots", "--json", "--out", str(tmp_path)]) == 3
    assert time.monotonic() - t0 >= 0.25  # 0.5 simulated s at 2x real time cannot take less than 0.25 s


def test_pace_must_be_positive(capsys):
    with pytest.raises(SystemExit) as exc:  # refused by its parser, before any work
        main(["run", "--pace", "0"])
    assert exc.value.code == 2
    assert "argument --pace: must be a finite number in (0, 1e6]" in capsys.readouterr().err
