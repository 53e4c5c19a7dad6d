"""One transport contract, run back to back per interface: python-can 'virtual' (in-process), udp_multicast
(this machine), and SocketCAN vcan0 (vcan-marked: skipped without vcan0, run inside tools/vcan-vm in CI).

What the real-time executor relies on: frames cross intact and in order, acceptance filters pass exactly their
IDs, receive timestamps are the wall clock (and the port turns them into bus time), a port never hands back its
own frames, and a shut-down bus refuses to send.
"""

from __future__ import annotations

import os
import random
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from dualarm_hil.executors.clock import RunClock
from dualarm_hil.realtime.transport import BusPort, BusSpec, resolve_bus

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops

VCAN = "vcan0"
VCAN_REQUIRED = os.environ.get("VCAN_VM") == "1" or os.environ.get("DUALARM_REQUIRE_VCAN") == "1"


def vcan_up() -> bool:
    try:
        return bool(int((Path("/sys/class/net") / VCAN / "flags").read_text(), 16) & 0x1)
    except (OSError, ValueError):
        return False


INTERFACES = [
    pytest.param("virtual", id="virtual"),
    pytest.param("udp_multicast", id="udp_multicast"),
    pytest.param("socketcan", id="socketcan-vcan0", marks=[
        pytest.mark.vcan,
        pytest.mark.skipif(not VCAN_REQUIRED and not vcan_up(),
                           reason="no vcan0 up here: run inside `tools/vcan-vm -- python3 -m pytest -m vcan`")]),
]


def spec_for(interface: str) -> BusSpec:
    if interface == "virtual":
        return resolve_bus("virtual", f"contract-{uuid.uuid4().hex}")
    if interface == "udp_multicast":
        return resolve_bus("udp_multicast", bus_kwargs={"port": random.randint(40000, 60000)})
    if not vcan_up():
        pytest.fail(f"{VCAN} is required here (VCAN_VM or DUALARM_REQUIRE_VCAN is set) but is not up")
    return resolve_bus("socketcan", VCAN)


@pytest.fixture(params=INTERFACES)
def pair(request) -> Iterator[tuple[BusSpec, can.BusABC, can.BusABC]]:
    spec = spec_for(request.param)
    a, b = spec.open(), spec.open()
    for bus in (a, b):
        while bus.recv(0.05) is not None:
            pass
    try:
        yield spec, a, b
    finally:
        a.shutdown()
        b.shutdown()


def frame(fid: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False)


def poll_until(port: BusPort, n: int, timeout: float = 60.0) -> list[int]:
    """The IDs a port hands over until ``n`` have come, then whatever follows within 0.2 s. Load can only slow
    the first part (the 60 s bound keeps a broken bus from hanging the suite); the second is where a frame that
    should not have passed shows up."""
    got: list[int] = []
    deadline = time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        got += [m.arbitration_id for m in port.poll()]
        time.sleep(0.005)
    time.sleep(0.2)
    return got + [m.arbitration_id for m in port.poll()]


def recv_all(bus: can.BusABC, n: int, timeout: float = 30.0) -> list[can.Message]:
    out, deadline = [], time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline:
        msg = bus.recv(0.1)
        if msg is not None:
            out.append(msg)
    return out


def test_frames_cross_intact(pair):
    _, a, b = pair
    sent = [frame(0x123, bytes(range(1, 9))), frame(0x7FF), frame(0x001, b"\xff\x00")]
    for m in sent:
        a.send(m)
    got = recv_all(b, 3)
    assert [(m.arbitration_id, bytes(m.data), m.dlc, m.is_extended_id) for m in got] == \
        [(m.arbitration_id, bytes(m.data), m.dlc, False) for m in sent]


def test_frames_arrive_in_the_order_they_were_sent(pair):
    _, a, b = pair
    for k in range(100):
        a.send(frame(0x100 + k % 8, k.to_bytes(2, "little")))
    got = recv_all(b, 100)
    assert [int.from_bytes(m.data, "little") for m in got] == list(range(100))


def test_acceptance_filters_pass_exactly_their_ids(pair):
    _, a, b = pair
    b.set_filters([{"can_id": 0x200, "can_mask": 0x7FF, "extended": False}])
    for fid in (0x201, 0x200, 0x300, 0x200):
        a.send(frame(fid, b"\x01"))
    got = recv_all(b, 2)
    assert [m.arbitration_id for m in got] == [0x200, 0x200]
    assert b.recv(0.2) is None


def test_receive_timestamps_are_the_wall_clock_and_the_port_makes_them_bus_time(pair):
    _, a, b = pair
    clock = RunClock(time.time_ns() - 1_000_000_000)  # the run started 1 s ago
    port = BusPort(b, clock)
    t0 = time.time()
    a.send(frame(0x155, b"\x01"))
    a.send(frame(0x156, b"\x02"))
    got: list[can.Message] = []
    deadline = time.monotonic() + 2.0
    while len(got) < 2 and time.monotonic() < deadline:
        got += port.poll()
        time.sleep(0.005)
    assert [m.arbitration_id for m in got] == [0x155, 0x156]
    for m in got:
        assert 1.0 <= m.timestamp <= 1.0 + (time.time() - t0) + 0.05, m.timestamp
    assert got[0].timestamp <= got[1].timestamp


def test_a_port_never_hands_back_its_own_frames(pair):
    _, a, b = pair
    clock = RunClock(time.time_ns())
    mine = BusPort(a, clock, own_ids={0x301})
    theirs = BusPort(b, clock, own_ids={0x080})
    mine.send(frame(0x301, b"\x01"))
    theirs.send(frame(0x080, b"\x02"))
    assert poll_until(mine, 1) == [0x080]
    assert poll_until(theirs, 1) == [0x301]
    assert mine.foreign_own_ids == 0 and theirs.foreign_own_ids == 0


def test_a_port_keeps_only_the_ids_its_nodes_accept(pair):
    _, a, b = pair
    port = BusPort(b, RunClock(time.time_ns()), accept_ids={0x080, 0x101})
    for fid in (0x101, 0x102, 0x080, 0x700, 0x101):  # the last one accepted: the rest have come before it
        a.send(frame(fid, b"\x00"))
    assert poll_until(port, 3) == [0x101, 0x080, 0x101]


def test_a_closed_port_refuses_to_send_and_a_second_close_is_harmless(pair):
    from dualarm_hil.realtime.transport import BusError

    spec, _, _ = pair
    port = BusPort(spec.open(), RunClock(time.time_ns()))
    port.send(frame(0x123, b"\x01"))
    port.close()
    with pytest.raises(BusError, match="closed port"):
        port.send(frame(0x123, b"\x01"))
    port.close()
    bare = spec.open()
    bare.shutdown()
    with pytest.raises(BusError, match="failed"):  # whatever the driver raises (CanError, or ValueError on SocketCAN)
        BusPort(bare, RunClock(time.time_ns())).send(frame(0x124, b"\x02"))
    bare.shutdown()
