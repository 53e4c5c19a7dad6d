"""The dashboard's receive side and loop: replays in log time, no frame dropped, clean Ctrl-C, the command."""

from __future__ import annotations

import io
import threading
import time
from pathlib import Path

import can
import pytest
from rich.console import Console

from dualarm_hil.cli import main
from dualarm_hil.dashboard import Dashboard, DashboardModel, FrameFeed, ReplayFeed, attach
from dualarm_hil.dashboard.app import Dashboard as DashboardClass
from dualarm_hil.dashboard.source import FRAMES, WALL
from dualarm_hil.dashboard.synthetic import SyntheticTraffic, write_log

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops


@pytest.fixture(scope="module")
def log(tmp_path_factory) -> Path:
    """2 s of cycles; JC_B2's telemetry stops after 0.5 s, JC_A3 in SAFE_HOLD with FaultWatchdog."""
    traffic = SyntheticTraffic()
    frames = []
    for k in range(8):
        t = k * 0.25
        frames += traffic.cycle(k, t, tlm={"A3": {"State": "SAFE_HOLD", "FaultWatchdog": 1}},
                                silent=frozenset({"B2"} if t >= 0.5 else set()))
    path = tmp_path_factory.mktemp("feed") / "run.log"
    write_log(path, sorted(frames, key=lambda m: m.timestamp))
    return path


def quiet_console() -> Console:
    return Console(width=120, height=40, file=io.StringIO(), force_terminal=False)


def test_max_speed_replay_absorbs_every_frame_and_ends_with_the_final_state(log: Path) -> None:
    feed = ReplayFeed(log, speed=0).start()
    dash = Dashboard(feed, console=quiet_console(), refresh_hz=50)
    view = dash.run()
    n = sum(1 for _ in can.LogReader(log))
    assert feed.received == n == view.absorbed and feed.queued == 0
    assert view.now == pytest.approx(1.79)  # the last frame's log time, not the wall clock
    out = dash.console.file.getvalue()
    assert f"replay finished: {n} frames from run.log, log time 0.000–1.790 s — final state shown" in out
    feed.close()


def test_paced_replay_keeps_log_time_and_staleness_is_measured_in_it(log: Path) -> None:
    """Load-proof: pacing can only make a replay slower than its log, so only the lower bound on the wall time
    is checked; the cursor is read after the newest queued frame's time, so it can never be behind it."""
    t0 = time.monotonic()
    feed = ReplayFeed(log, speed=8.0).start()  # 1.79 s of log: at least 0.22 s of wall time
    model = DashboardModel()
    dash = Dashboard(feed, model, console=quiet_console(), refresh_hz=50)
    cursors = []
    while not feed.ended:
        time.sleep(0.05)
        latest = feed._latest_t
        now = feed.now()
        if now is not None and latest is not None:
            cursors.append((latest, now))
    wall = time.monotonic() - t0
    view = dash.run()
    feed.close()
    assert wall >= 1.79 / 8.0
    assert cursors and all(latest <= now <= 1.79 for latest, now in cursors)  # between the newest frame and the end
    assert [now for _, now in cursors] == sorted(now for _, now in cursors)  # log time never runs backwards
    b2 = view.joints[7].tlm
    # Last B2 telemetry at 0.255 s, log ends at 1.79 s: 1.535 s of log time (the replay took ~0.22 s of wall).
    assert b2.stale and b2.age == pytest.approx(1.535)


def test_a_fast_producer_loses_no_frame_and_the_queue_depth_is_reported() -> None:
    frames = list(SyntheticTraffic().streaming(2.0))  # 2 s at 2,400 telemetry frames/s, ~5,000 frames
    feed = FrameFeed("test", FRAMES)
    dash = Dashboard(feed, console=quiet_console())

    def produce() -> None:
        for msg in frames:
            feed.push(msg)
        feed.end()

    thread = threading.Thread(target=produce)
    thread.start()
    refreshes = 0
    while not (feed.ended and feed.queued == 0):
        dash.frame()
        refreshes += 1
    thread.join()
    dash.frame()
    assert dash.model.absorbed == feed.received == len(frames)
    assert feed.max_depth >= 1 and refreshes >= 1


def test_a_live_bus_clock_runs_on_between_frames_in_the_bus_time_base() -> None:
    wall = [500.0]  # the host's clock, moved by hand
    feed = FrameFeed("live", WALL, wall=lambda: wall[0])
    feed.push(can.Message(arbitration_id=0x80, data=bytes(8), timestamp=1000.0))  # an adapter's own clock
    assert feed.now() == 1000.0  # the bus's time base: 500 s ahead of the host's
    wall[0] += 0.05
    assert feed.now() == pytest.approx(1000.05, abs=1e-9)  # a silent bus still ages its values
    # a later frame stamped 0.01 s after the wall clock's reading keeps the clock on the bus's time base
    feed.push(can.Message(arbitration_id=0x80, data=bytes(8), timestamp=1000.06))
    wall[0] += 1.0
    assert feed.now() == pytest.approx(1001.06, abs=1e-9)


def test_frames_pushed_by_a_run_through_the_listener_are_shown_in_their_own_time() -> None:
    feed = FrameFeed("run", FRAMES)
    dash = Dashboard(feed, console=quiet_console())
    for msg in SyntheticTraffic().cycles(1.0):
        dash.listener.on_message_received(msg)
    _, view = dash.frame()
    assert view.now == pytest.approx(0.79) and view.absorbed == feed.received > 100


def test_ctrl_c_leaves_the_live_display_restoring_the_cursor(log: Path) -> None:
    feed = ReplayFeed(log, speed=1.0).start()
    out = io.StringIO()
    dash = Dashboard(feed, console=Console(width=120, height=40, file=out, force_terminal=True), refresh_hz=20)
    real_frame = dash.frame
    calls = []

    def frame(footer=None):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real_frame(footer)

    dash.frame = frame  # type: ignore[method-assign]
    with pytest.raises(KeyboardInterrupt):
        dash.run()
    feed.close()
    text = out.getvalue()
    restored = max(text.rfind("\x1b[?1049l"), 0)  # alternate screen left, cursor shown again
    assert restored and "\x1b[?25h" in text[restored - 20:]
    assert "interrupted (Ctrl-C) — last state shown" in text[restored:]  # the last state stays on the screen
    assert not feed._thread.is_alive()


def test_the_command_replays_a_log_and_prints_the_final_screen(log: Path, capsys) -> None:
    assert main(["dashboard", "--replay", str(log), "--speed", "max", "--refresh-hz", "50"]) == 0
    out = capsys.readouterr().out
    assert "replay finished" in out and "SAFE_HOLD" in out and "Watchdog" in out and "STALE 1.5s" in out
    assert max(len(ln) for ln in out.splitlines()) <= 120


def test_the_command_on_a_bus_shuts_the_bus_down_on_ctrl_c(monkeypatch) -> None:
    buses: list[can.BusABC] = []
    real_bus = can.Bus

    def make_bus(**config):
        bus = real_bus(**config)
        buses.append(bus)
        return bus

    def interrupted_run(self):
        self.frame()
        raise KeyboardInterrupt

    monkeypatch.setattr(can, "Bus", make_bus)
    monkeypatch.setattr(DashboardClass, "run", interrupted_run)
    assert main(["dashboard", "-i", "virtual", "-c", "dash-ctrl-c"]) == 130
    assert len(buses) == 1 and buses[0]._is_shutdown
    assert not [t for t in threading.enumerate() if "dash-ctrl-c" in t.name]


def test_attach_shows_a_live_bus_from_inside_another_program() -> None:
    rx = can.Bus(interface="virtual", channel="dash-attach")
    tx = can.Bus(interface="virtual", channel="dash-attach")
    try:
        dash = attach(rx, console=quiet_console(), refresh_hz=50)
        sent = SyntheticTraffic().cycle(0, 0.0)
        for msg in sent:
            tx.send(msg)
        # every frame sent is received, however long the Notifier thread is held off the CPU (the 60 s bound only
        # keeps a broken receiver from hanging the suite)
        deadline = time.monotonic() + 60.0
        while dash.feed.received < len(sent) and time.monotonic() < deadline:
            time.sleep(0.01)
        dash.stop()  # closes the feed first: the final refresh absorbs everything it queued
        assert dash.finished and dash.model.absorbed == dash.feed.received == len(sent)
        assert dash.model.view().joints[0].tlm is not None
    finally:
        tx.shutdown()
        rx.shutdown()


def exit_code(argv: list[str]) -> int:
    """main's exit status, returned or raised by argparse (a bad option is refused by its parser)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)


@pytest.mark.parametrize(("args", "message"), [
    (["--replay", "/nonexistent/x.log"], "no such log file"),
    (["--replay", "{log}", "-i", "virtual"], "bus options --interface do not apply"),
    (["--replay", "{log}", "--refresh-hz", "0"], "argument --refresh-hz: must be a finite number in [0.1, 100]"),
    (["--replay", "{log}", "--stale-factor", "-1"], "argument --stale-factor: must be a finite number in (0, 1000]"),
    (["--replay", "{bad}"], "cannot read"),
    (["--replay", "{log}", "--dbc", "/nonexistent/x.dbc"], "cannot read the DBC"),
])
def test_bad_options_are_one_clear_error_line(args, message, log: Path, tmp_path: Path, capsys) -> None:
    bad = tmp_path / "frames.xyz"
    bad.write_text("nothing")
    args = [a.format(log=log, bad=bad) for a in args]
    assert exit_code(["dashboard", *args]) == 2
    assert message in capsys.readouterr().err


def test_a_bad_speed_is_refused_by_the_parser(capsys) -> None:
    with pytest.raises(SystemExit):
        main(["dashboard", "--replay", "x.log", "--speed", "-2"])
    assert "expected a factor >= 0 or 'max'" in capsys.readouterr().err
