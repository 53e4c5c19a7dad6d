"""The launcher's bus logger: python-can writers (candump .log and .blf), flushed on stop, and the CLOSE watch."""

from __future__ import annotations

import time
import uuid

import can
import pytest

from dualarm_hil.bus import Codec, E2ESender
from dualarm_hil.realtime.bus_logger import BusLogger
from dualarm_hil.realtime.transport import resolve_bus

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops


def test_logger_writes_every_frame_to_log_and_blf_and_sees_the_gripper_close(tmp_path):
    # a channel name ending in a large number: python-can's BLF writer would make it an out-of-range channel
    spec = resolve_bus("virtual", f"logger-{uuid.uuid4().hex}-9876543")
    logger = BusLogger(spec, [tmp_path / "bus.log", tmp_path / "bus.blf"]).start()
    planner = Codec(node="PLANNER")
    grip_b = E2ESender(planner, "GRIPPER_CMD_B")
    with spec.open() as sender:
        sender.send(planner.encode("SYNC", {"CycleCounter": 1, "PlannerTime": 0.25}))
        sender.send(grip_b.encode({"Command": "OPEN", "ForceLimit": 10.0}))
        t_close = time.time()
        sender.send(grip_b.encode({"Command": "CLOSE", "ForceLimit": 50.0}))
        for k in range(20):
            sender.send(can.Message(arbitration_id=0x700 + k % 8, data=bytes([k]), is_extended_id=False))
        time.sleep(0.2)
        logger.stop()
    assert logger.error is None and logger.frames == 23
    assert list(logger.close_seen) == ["b"] and abs(logger.close_seen["b"] - t_close) < 0.5
    for name in ("bus.log", "bus.blf"):
        frames = list(can.LogReader(str(tmp_path / name)))
        assert len(frames) == 23, name
        assert frames[0].arbitration_id == 0x080 and bytes(frames[-1].data) == bytes([19])
    # the channel column: the frame's channel as the driver reports it (vcan0 on SocketCAN), else the interface
    assert (tmp_path / "bus.log").read_text().splitlines()[0].split()[1] == spec.channel
