"""The Channel contract, checked on every lockstep channel: the ideal one and the bit-level bus model.

The executor relies on exactly these rules (docs/executors.md); each channel kind must keep them, whatever its
timing: a frame reaches every other node once and never its sender (unless asked), never before it was sent, in
delivery order stamped with its delivery time, and ``next_event_ns``/``settle_before`` say when that happens.
"""

from __future__ import annotations

from collections.abc import Callable

import can
import pytest

from dualarm_hil.bus.busmodel import BusModel
from dualarm_hil.bus.channel import Channel, IdealChannel

MS = 1_000_000
CHANNELS: dict[str, Callable[[], Channel]] = {
    "ideal": lambda: IdealChannel(),
    "ideal-latency": lambda: IdealChannel(latency_ns=3 * MS),
    "bus-model": lambda: BusModel(bitrate=500_000),
}


def frame(arbitration_id: int, data: bytes = b"\x01") -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


@pytest.fixture(params=sorted(CHANNELS))
def channel(request) -> Channel:
    ch = CHANNELS[request.param]()
    for node in ("a", "b", "c"):
        ch.attach(node)
    ch.attach("echo", receive_own=True)
    return ch


def run_until_idle(ch: Channel) -> None:
    while (t := ch.next_event_ns()) is not None:
        ch.advance_to(t)


def test_a_frame_reaches_every_other_node_once_and_not_its_sender(channel: Channel) -> None:
    assert channel.next_event_ns() is None  # idle before anything is sent
    channel.submit("a", 10 * MS, frame(0x123))
    assert channel.next_event_ns() is not None
    run_until_idle(channel)
    got = {n: [m.arbitration_id for m in channel.take_rx(n)] for n in ("a", "b", "c", "echo")}
    assert got == {"a": [], "b": [0x123], "c": [0x123], "echo": [0x123]}
    assert all(channel.take_rx(n) == [] for n in ("a", "b", "c", "echo"))  # taken once


def test_a_node_that_asked_for_its_own_frames_gets_them(channel: Channel) -> None:
    channel.submit("echo", 0, frame(0x200))
    run_until_idle(channel)
    assert [m.arbitration_id for m in channel.take_rx("echo")] == [0x200]


def test_frames_arrive_in_delivery_order_stamped_no_earlier_than_sent(channel: Channel) -> None:
    sent = {0x300: 5 * MS, 0x100: 5 * MS, 0x200: 7 * MS}
    for fid, t in sent.items():
        channel.submit("a", t, frame(fid))
    run_until_idle(channel)
    rx = channel.take_rx("b")
    assert sorted(m.arbitration_id for m in rx) == sorted(sent)
    stamps = [m.timestamp for m in rx]
    assert stamps == sorted(stamps)
    assert all(m.timestamp * 1e9 >= sent[m.arbitration_id] - 1 for m in rx)  # float seconds: 1 ns slack


@pytest.mark.parametrize("kind", sorted(CHANNELS))
def test_settle_before_an_instant_delivers_what_arrives_at_it_and_nothing_later(kind: str) -> None:
    def fresh() -> Channel:
        ch = CHANNELS[kind]()
        ch.attach("a")
        ch.attach("b")
        ch.submit("a", 2 * MS, frame(0x123))
        return ch

    ch = fresh()
    run_until_idle(ch)
    (msg,) = ch.take_rx("b")
    arrival = round(msg.timestamp * 1e9)  # when this channel delivers it
    assert arrival >= 2 * MS
    early = fresh()
    early.settle_before(arrival - 1)
    assert early.take_rx("b") == []
    on_time = fresh()
    on_time.settle_before(arrival)
    assert [m.arbitration_id for m in on_time.take_rx("b")] == [0x123]
