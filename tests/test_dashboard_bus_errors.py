"""The dashboard's view of bus errors: the error frames it sees (python-can's ``is_error_frame``, the only bus
error a listener can see: TEC and REC stay in the controllers), counted since the start and per second over
the window, in the model and on the bus panel; from a live frame stream and from the bus model's own log."""

from __future__ import annotations

import io
from pathlib import Path

import can
from rich.console import Console

from dualarm_hil.bus.busmodel import BusModel
from dualarm_hil.bus.busmodel_faults import Injection
from dualarm_hil.dashboard import DashboardModel
from dualarm_hil.dashboard.render import render
from dualarm_hil.dashboard.synthetic import SyntheticTraffic

MS = 1_000_000


def screen(model: DashboardModel) -> str:
    console = Console(width=120, height=40, record=True, force_terminal=True, file=io.StringIO())
    console.print(render(model.view()))
    return console.export_text()


def test_error_frames_are_counted_since_the_start_and_their_rate_over_the_window() -> None:
    model = DashboardModel(window_s=1.0)
    for t in (0.1, 0.2, 1.5, 1.6, 1.7):
        model.absorb(can.Message(is_error_frame=True, timestamp=t))
    model.absorb(can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False, timestamp=2.0))
    bus = model.view().bus
    assert bus.error_frames == 5  # all of them, also those that left the 1 s window
    assert bus.error_frames_per_s == 3.0  # 1.5, 1.6, 1.7 in (1.0, 2.0]


def test_the_bus_panel_shows_the_error_frames_only_once_there_are_some() -> None:
    model = DashboardModel()
    model.absorb_all(SyntheticTraffic().cycles(2.0))
    assert "error frames" not in screen(model)
    for k in range(4):
        model.absorb(can.Message(is_error_frame=True, timestamp=1.5 + 0.1 * k))
    text = screen(model)
    assert "error frames 4 · 4/s" in text and len(text.splitlines()) <= 40


def test_the_dashboard_counts_every_error_frame_of_a_bus_model_log(tmp_path: Path) -> None:
    """A node whose frames are always destroyed goes bus-off after 32 error frames, all in the log."""
    log = tmp_path / "bus.log"
    bus = BusModel(log=str(log), injections=[Injection(node="JC_A3", corrupt=1.0)])
    for node in ("JC_A3", "PLANNER"):
        bus.attach(node)
    bus.submit("JC_A3", 0, can.Message(arbitration_id=0x183, data=bytes(8), is_extended_id=False))
    bus.submit("PLANNER", 0, can.Message(arbitration_id=0x300, data=bytes(8), is_extended_id=False))
    bus.advance_to(20 * MS)
    bus.close()
    model = DashboardModel()
    model.absorb_all(can.LogReader(log))
    assert bus.error_frames == 32 and model.view().bus.error_frames == 32
