"""The ideal in-process channel: broadcast, fixed latency, candump logging in virtual time, determinism."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import can
import pytest

from dualarm_hil.bus.channel import IdealChannel

MS = 1_000_000


def frame(arbitration_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def test_frame_reaches_every_other_node_but_not_its_sender() -> None:
    ch = IdealChannel()
    for n in ("a", "b", "c"):
        ch.attach(n)
    ch.submit("a", 0, frame(0x10, b"\x01"))
    ch.advance_to(0)
    assert ch.take_rx("a") == []
    got_b, got_c = ch.take_rx("b"), ch.take_rx("c")
    assert [m.arbitration_id for m in got_b] == [0x10] and got_b == got_c
    assert ch.take_rx("b") == []  # taken once


def test_node_can_ask_to_receive_its_own_frames() -> None:
    ch = IdealChannel()
    ch.attach("a", receive_own=True)
    ch.attach("b")
    ch.submit("a", 0, frame(0x10))
    ch.advance_to(0)
    assert len(ch.take_rx("a")) == 1 and len(ch.take_rx("b")) == 1


def test_fixed_latency_sets_delivery_time_and_stamp_and_leaves_the_sent_frame_alone() -> None:
    ch = IdealChannel(latency_ns=250_000)
    ch.attach("a")
    ch.attach("b")
    sent = frame(0x55, b"\xaa\xbb")
    ch.submit("a", 3 * MS, sent)
    assert ch.next_event_ns() == 3 * MS + 250_000
    ch.advance_to(3 * MS + 249_999)
    assert ch.take_rx("b") == []
    ch.advance_to(3 * MS + 250_000)
    (got,) = ch.take_rx("b")
    assert got.timestamp == pytest.approx(0.00325) and got.channel == "vcan0" and bytes(got.data) == b"\xaa\xbb"
    assert sent.timestamp == 0.0 and sent.channel is None
    assert ch.next_event_ns() is None


def test_same_time_frames_are_delivered_in_submission_order() -> None:
    ch = IdealChannel(latency_ns=10)
    ch.attach("a")
    ch.attach("b")
    for aid in (0x300, 0x100, 0x200):
        ch.submit("a", 0, frame(aid))
    ch.advance_to(10)
    assert [m.arbitration_id for m in ch.take_rx("b")] == [0x300, 0x100, 0x200]


def test_log_is_candump_format_readable_by_python_can(tmp_path: Path) -> None:
    path = tmp_path / "bus.log"
    ch = IdealChannel(latency_ns=1_400, log=path, channel_name="vcan1")
    ch.attach("a")
    ch.submit("a", 2 * MS, frame(0x7FF, bytes(range(8))))
    ch.submit("a", 2 * MS, frame(0x001))
    ch.advance_to(3 * MS)
    ch.close()
    assert path.read_text().splitlines() == [
        "(0.002001) vcan1 7FF#0001020304050607 R",
        "(0.002001) vcan1 001# R",
    ]
    back = list(can.CanutilsLogReader(path))
    assert [(m.arbitration_id, bytes(m.data), m.timestamp) for m in back] == [
        (0x7FF, bytes(range(8)), 0.002001),
        (0x001, b"", 0.002001),
    ]


@pytest.mark.parametrize(
    ("call", "error", "match"),
    [
        (lambda ch: ch.submit("ghost", 0, frame(1)), KeyError, "'ghost' is not attached"),
        (lambda ch: ch.submit("a", 0, b"\x01"), TypeError, "expected can.Message"),
        (lambda ch: ch.submit("a", 0.5, frame(1)), TypeError, "must be int nanoseconds"),
        (lambda ch: ch.attach("a"), ValueError, "'a' is already attached"),
    ],
)
def test_bad_use_is_rejected_with_a_clear_error(call, error, match) -> None:
    ch = IdealChannel()
    ch.attach("a")
    with pytest.raises(error, match=match):
        call(ch)


def test_submitting_in_the_past_is_rejected() -> None:
    ch = IdealChannel()
    ch.attach("a")
    ch.advance_to(5 * MS)
    with pytest.raises(ValueError, match="before the channel's current time"):
        ch.submit("a", 4 * MS, frame(1))


RUN_SCRIPT = textwrap.dedent(
    """
    import sys
    import can
    import numpy as np
    from dualarm_hil.bus.channel import IdealChannel
    from dualarm_hil.executors.lockstep import LockstepExecutor

    class Noisy:
        def __init__(self, i, rng):
            self.name, self.period_ns, self.phase_ns = f"node{i}", (i + 1) * 700_001, i * 13
            self.i, self.rng = i, rng
        def step(self, t_ns, rx):
            n = int(self.rng.integers(0, 3))
            return [can.Message(arbitration_id=0x100 + self.i, is_extended_id=False,
                                data=self.rng.bytes(int(self.rng.integers(0, 9)))) for _ in range(n)]

    seed, path = int(sys.argv[1]), sys.argv[2]
    root = np.random.default_rng(seed)
    with LockstepExecutor(IdealChannel(latency_ns=123_457, log=path)) as ex:
        for i, rng in enumerate(root.spawn(6)):
            ex.add(Noisy(i, rng))
        ex.run_until(500_000_000)
    """
)


def run_logged(tmp_path: Path, seed: int, name: str, hashseed: str) -> bytes:
    path = tmp_path / name
    env = {**os.environ, "PYTHONHASHSEED": hashseed}
    subprocess.run([sys.executable, "-c", RUN_SCRIPT, str(seed), str(path)], check=True, env=env)
    return path.read_bytes()


def test_two_runs_with_the_same_seed_write_byte_identical_logs(tmp_path: Path) -> None:
    """Separate interpreters with different hash seeds: nothing may depend on set/dict hashing or wall time."""
    first = run_logged(tmp_path, 42, "a.log", "1")
    second = run_logged(tmp_path, 42, "b.log", "2")
    other = run_logged(tmp_path, 43, "c.log", "1")
    assert first.count(b"\n") > 1000
    assert first == second
    assert first != other


def test_stamped_copy_sets_every_slot_like_python_cans_constructor() -> None:
    from dualarm_hil.bus.channel_log import stamped_copy

    sent = can.Message(arbitration_id=0x321, data=b"\x01\x02\x03", is_extended_id=False, is_rx=False)
    copy = stamped_copy(sent, 1_234_567, "vcan0")
    reference = can.Message(timestamp=0.001234567, arbitration_id=0x321, data=b"\x01\x02\x03",
                            is_extended_id=False, channel="vcan0", is_rx=True)
    for slot in can.Message.__slots__:
        if slot != "__weakref__":
            assert getattr(copy, slot) == getattr(reference, slot), slot
    assert copy.equals(reference) and isinstance(copy.data, bytearray) and copy.data is not sent.data
