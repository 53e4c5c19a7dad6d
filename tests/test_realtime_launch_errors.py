"""A real-time run whose node process fails before the start says which process, why, and what to do."""

from __future__ import annotations

import os
import sys

import pytest

from dualarm_hil.realtime.launcher import _Launch, _Proc
from dualarm_hil.realtime.transport import BusSpec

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
