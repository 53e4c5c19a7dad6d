"""A real-time run whose node process fails before the start says which process, why, and what to do."""

from __future__ import annotations

import os
import sys

import pytest

from dualarm_hil.realtime.launcher import _Launch, _Proc
from dualarm_hil.realtime.transport import BusSpec

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops

FAIL = "import sys; print('dualarm-hil node: error: BusError: cannot open {iface} 0: channel in use'); sys.exit(1)"


def failing_start(tmp_path, iface: str) -> str:
    spec = BusSpec(iface, 0, 1_000_000, reason="from --interface")
    run = _Launch(cfg=None, spec=spec, out=tmp_path, time_scale=1.0, say=lambda _line: None)
    (tmp_path / "logs").mkdir()
    proc = _Proc("jc-A1", [sys.executable, "-c", FAIL.format(iface=iface)], tmp_path / "jc-A1.json",
                 tmp_path / "logs" / "jc-A1.log")
    ready_r, ready_w = os.pipe()
    try:
        run.spawn([proc], ready_w)
        os.close(ready_w)
        with pytest.raises(RuntimeError) as err:
            run.wait_ready(ready_r, timeout_s=30)
    finally:
        os.close(ready_r)
        run.terminate()
    return str(err.value)


def test_a_process_that_cannot_open_a_one_handle_adapter_is_named_with_the_way_out(tmp_path):
    why = failing_start(tmp_path, "gs_usb")
    assert why.startswith("process jc-A1 exited with code 1: ")
    assert "cannot open gs_usb 0: channel in use (before the start)" in why
    assert "own handle on gs_usb 0" in why and "SocketCAN driver" in why and "can.bridge" in why


def test_socketcan_which_shares_a_channel_gets_no_handle_hint(tmp_path):
    why = failing_start(tmp_path, "socketcan")
    assert "cannot open socketcan 0" in why and "handle" not in why


IGNORE_TERM = ("import signal, time; signal.signal(signal.SIGTERM, signal.SIG_IGN); print('up', flush=True); "
               "time.sleep(60)")


def test_terminate_stops_the_nodes_and_the_probes_and_kills_what_ignores_sigterm(tmp_path, monkeypatch):
    import subprocess

    import dualarm_hil.realtime.launcher as launcher

    monkeypatch.setattr(launcher, "STOP_GRACE_S", 1.0)
    run = _Launch(cfg=None, spec=BusSpec("socketcan", "vcan0"), out=tmp_path, time_scale=1.0, say=lambda _l: None)
    stubborn = _Proc("jc-A1", [], tmp_path / "a.json", tmp_path / "a.log")
    stubborn.popen = subprocess.Popen([sys.executable, "-c", IGNORE_TERM], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True)
    polite = _Proc("plant", [], tmp_path / "p.json", tmp_path / "p.log")
    polite.popen = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], stdin=subprocess.PIPE)
    probe = subprocess.Popen([sys.executable, "-c", IGNORE_TERM], stdout=subprocess.PIPE, text=True)
    for p in (stubborn.popen, probe):
        assert p.stdout is not None and p.stdout.readline() == "up\n"  # SIGTERM is ignored from here on
    run.procs, run.probes = [stubborn, polite], [probe]
    run.terminate()
    assert stubborn.popen.returncode == -9 and stubborn.killed
    assert polite.popen.returncode == -15 and not polite.killed
    assert probe.returncode == -9
    assert run.notes == ["jc-A1 did not stop within 1 s and was killed",
                         f"probe pid {probe.pid} did not stop within 1 s and was killed"]


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"layout": "flat"}, "layout must be one of"), ({"exclude": ("A7",)}, "cannot exclude A7"),
    ({"time_scale": 0.5}, "time scale must be"), ({"startup_timeout_s": 0.0}, "startup timeout must be > 0"),
])
def test_real_time_options_refuse_a_bad_value_when_made(kwargs, message):
    """Checked before any process, bus or folder exists."""
    from dualarm_hil.realtime.launcher import RealtimeOptions

    with pytest.raises(ValueError, match=message):
        RealtimeOptions(**kwargs)
