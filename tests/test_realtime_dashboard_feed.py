"""run --realtime --dashboard: the real-time bus logger hands every frame to extra listeners too."""

from __future__ import annotations

import time

import can
import pytest

from dualarm_hil.realtime.bus_logger import BusLogger
from dualarm_hil.realtime.transport import BusSpec

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops


class Probe(can.Listener):
    def __init__(self) -> None:
        self.ids: list[int] = []

    def on_message_received(self, msg: can.Message) -> None:
        self.ids.append(msg.arbitration_id)


def test_bus_logger_feeds_its_listeners_and_the_log(tmp_path):
    spec = BusSpec("virtual", "rt-dash-test", reason="test")
    probe = Probe()
    logger = BusLogger(spec, [tmp_path / "bus.log"], [probe]).start()
    sender = spec.open()
    try:
        for i in range(20):
            sender.send(can.Message(arbitration_id=0x300 + i, data=bytes(8), is_extended_id=False))
        deadline = time.monotonic() + 60.0  # waits for all 20; the bound only keeps a broken logger from hanging
        while len(probe.ids) < 20 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        sender.shutdown()
        logger.stop()
    assert probe.ids == [0x300 + i for i in range(20)]
    assert len((tmp_path / "bus.log").read_text().splitlines()) == 20
