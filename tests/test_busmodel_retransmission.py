"""Retransmission after an error frame on the bit-level bus model: it re-arbitrates against what was queued
meanwhile, a FIFO node keeps its failed frame at the head of its queue, and the error frame is bus load.

Every instant is derived by hand from the bit timing at 1 Mbit/s (one bit = 1 us): a frame's bit lengths come
from ``bitlen.frame_bits`` (exact stuffing) or the worst-case formula, the error frame's from the model's
constants, pinned to their ISO 11898-1 values below.
"""

from __future__ import annotations

import can
import numpy as np
import pytest

# The helpers of the bus model's own tests (tests/ is on sys.path: pytest's default "prepend" import mode).
from test_busmodel import US, bus_with, delivered, frame

from dualarm_hil.bus.bitlen import ERROR_FRAME_BITS, IFS_BITS, frame_bits
from dualarm_hil.bus.busmodel import BusModel, QueuePolicy
from dualarm_hil.bus.busmodel_faults import Injection
from dualarm_hil.bus.busmodel_stats import FrameRecord
from dualarm_hil.system.schedule_sim import ScheduleRun

#: Error frame after a CRC error, ISO 11898-1 (error-active nodes): a 6-bit error flag (the receivers' flags
#: overlap) and an 8-bit recessive delimiter = 14 bits; then the 3-bit intermission before the next SOF.
ISO_ERROR_FRAME_BITS = 6 + 8
ISO_INTERMISSION_BITS = 3
#: From the error flag's first bit to the next arbitration: error frame + intermission = 17 bit times.
AFTER_ERROR_NS = (ISO_ERROR_FRAME_BITS + ISO_INTERMISSION_BITS) * US

# Frames of different lengths, so that the instants also say which frame was on the bus when.
A8 = bytes(8)  # 0x200 / 0x300 senders: 8 data bytes
B1 = b"\x01"  # 1 data byte
C4 = b"\x11\x22\x33\x44"  # 4 data bytes


def first_attempt_fails(node: str, frame_id: int | None = None, until_ns: int = 1) -> Injection:
    """Corrupt every attempt of ``node`` (and ``frame_id``) that starts before ``until_ns`` (default: at 0 only)."""
    return Injection(node=node, frame_id=frame_id, corrupt=1.0, stop_ns=until_ns)


def record(bus: BusModel, frame_id: int) -> FrameRecord:
    (rec,) = [r for r in bus.records if r.frame_id == frame_id]
    return rec


def rx_ids(msgs: list[can.Message]) -> list[int]:
    return [m.arbitration_id for m in msgs]


def test_the_model_uses_the_iso_error_frame_and_intermission_lengths() -> None:
    assert (ERROR_FRAME_BITS, IFS_BITS) == (ISO_ERROR_FRAME_BITS, ISO_INTERMISSION_BITS)


# --- re-arbitration after the error frame ---------------------------------------------------------------------

def test_a_lower_id_queued_during_the_error_frame_wins_over_the_retransmission() -> None:
    """a's 0x200 (8 bytes) starts at 0 on an idle bus and is destroyed: the error flag starts after its ACK
    delimiter (fa.through_ack_delimiter bits). b queues 0x100 two bits into the error flag. When the error
    frame and intermission end, both contend and 0x100 wins; 0x200 goes right after 0x100's IFS."""
    bus = bus_with("a", "b", "sink", injections=[first_attempt_fails("a")])
    fa, fb = frame_bits(0x200, A8), frame_bits(0x100, B1)
    t_error = fa.through_ack_delimiter * US
    free = t_error + AFTER_ERROR_NS
    bus.submit("a", 0, frame(0x200, A8))
    bus.advance_to(t_error + 2 * US)
    assert bus.error_frames == 1
    assert bus.next_event_ns() == free  # nothing may start before the error frame and intermission end
    bus.submit("b", t_error + 2 * US, frame(0x100, B1))
    bus.advance_to(2_000 * US)

    t_retry = free + fb.total * US  # after 0x100 with its interframe space
    assert delivered(bus) == [(0x100, free + fb.through_eof * US), (0x200, t_retry + fa.through_eof * US)]
    rec_b, rec_a = record(bus, 0x100), record(bus, 0x200)
    assert (rec_b.t_start_ns, rec_b.attempts) == (free, 1)
    assert (rec_a.t_first_start_ns, rec_a.t_start_ns, rec_a.attempts) == (0, t_retry, 2)
    assert rx_ids(bus.take_rx("sink")) == [0x100, 0x200]
    assert bus.busy_starts == [0, free, t_retry]
    assert bus.busy_ends == [free, t_retry, t_retry + fa.total * US]


def test_the_retransmission_wins_over_a_higher_id_queued_during_the_error_frame() -> None:
    """As above with b queueing 0x300: the retransmitted 0x200 has the lower ID, so it goes first, at once."""
    bus = bus_with("a", "b", "sink", injections=[first_attempt_fails("a")])
    fa, fc = frame_bits(0x200, A8), frame_bits(0x300, C4)
    t_error = fa.through_ack_delimiter * US
    free = t_error + AFTER_ERROR_NS
    bus.submit("a", 0, frame(0x200, A8))
    bus.advance_to(t_error + 2 * US)
    bus.submit("b", t_error + 2 * US, frame(0x300, C4))
    bus.advance_to(2_000 * US)

    t_c = free + fa.total * US
    assert delivered(bus) == [(0x200, free + fa.through_eof * US), (0x300, t_c + fc.through_eof * US)]
    assert (record(bus, 0x200).t_start_ns, record(bus, 0x200).attempts) == (free, 2)
    assert record(bus, 0x300).t_start_ns == t_c
    assert rx_ids(bus.take_rx("sink")) == [0x200, 0x300]


@pytest.mark.parametrize(("late_ns", "order"), [(0, [0x100, 0x200]), (1, [0x200, 0x100])])
def test_the_retransmission_arbitrates_exactly_when_the_intermission_after_the_error_frame_ends(
        late_ns: int, order: list[int]) -> None:
    """A frame sent at the instant the bus goes idle after the error frame joins that arbitration (and wins
    with its lower ID); one sent 1 ns later finds the retransmission already on the bus and waits for it."""
    bus = bus_with("a", "b", "sink", injections=[first_attempt_fails("a")])
    fa = frame_bits(0x200, A8)
    free = fa.through_ack_delimiter * US + AFTER_ERROR_NS
    bus.submit("a", 0, frame(0x200, A8))
    t = free + late_ns
    bus.settle_before(t)  # what the lockstep executor does before stepping the nodes due at t
    bus.submit("b", t, frame(0x100, B1))
    bus.advance_to(2_000 * US)
    assert [fid for fid, _ in delivered(bus)] == order
    first = record(bus, order[0])
    assert first.t_start_ns == free


# --- the queue policy decides which of the node's own frames is retransmitted ------------------------------------

@pytest.mark.parametrize(("policy", "order"), [(QueuePolicy.PRIORITY, [0x100, 0x300]),
                                               (QueuePolicy.FIFO, [0x300, 0x100])])
def test_a_failed_frame_goes_back_to_the_front_of_a_fifo_queue_but_a_priority_queue_re_sorts(
        policy: QueuePolicy, order: list[int]) -> None:
    """Node a sends 0x300 (4 bytes) at 0 and queues 0x100 (1 byte) while that attempt is on the bus, so 0x100
    is in the queue when the attempt is destroyed. A FIFO node puts the failed 0x300 back in front of 0x100, so
    it is retransmitted first although 0x100 has the higher priority; a priority queue enters its lowest ID."""
    bus = BusModel()
    bus.attach("a", queue_policy=policy)
    bus.attach("sink")
    bus.inject(first_attempt_fails("a"))
    bits = {0x300: frame_bits(0x300, C4), 0x100: frame_bits(0x100, B1)}
    free = bits[0x300].through_ack_delimiter * US + AFTER_ERROR_NS
    bus.submit("a", 0, frame(0x300, C4))
    bus.advance_to(5 * US)  # 0x300's doomed attempt is on the bus
    bus.submit("a", 5 * US, frame(0x100, B1))
    bus.advance_to(2_000 * US)

    first, second = order
    t_second = free + bits[first].total * US
    assert delivered(bus) == [(first, free + bits[first].through_eof * US),
                              (second, t_second + bits[second].through_eof * US)]
    assert record(bus, 0x300).attempts == 2 and record(bus, 0x100).attempts == 1


def test_a_fifo_head_put_back_after_its_error_still_loses_to_a_lower_id_of_another_node() -> None:
    """a (FIFO) queues 0x300 then 0x100 at 0; only its head 0x300 competes and starts at 0, and is destroyed.
    b queues 0x200 in the intermission after the error frame. At the next arbitration a's head is 0x300 again
    (put back in front of 0x100), which loses to 0x200; then 0x300 is retransmitted; 0x100, the highest
    priority on the bus, goes last."""
    bus = BusModel()
    bus.attach("a", queue_policy=QueuePolicy.FIFO)
    bus.attach("b")
    bus.attach("sink")
    bus.inject(first_attempt_fails("a", 0x300))
    f300, f100, f200 = frame_bits(0x300, C4), frame_bits(0x100, B1), frame_bits(0x200, A8)
    free = f300.through_ack_delimiter * US + AFTER_ERROR_NS
    bus.submit("a", 0, frame(0x300, C4))
    bus.submit("a", 0, frame(0x100, B1))
    bus.advance_to(free - 1 * US)
    bus.submit("b", free - 1 * US, frame(0x200, A8))
    bus.advance_to(2_000 * US)

    t300 = free + f200.total * US
    t100 = t300 + f300.total * US
    assert delivered(bus) == [(0x200, free + f200.through_eof * US), (0x300, t300 + f300.through_eof * US),
                              (0x100, t100 + f100.through_eof * US)]
    assert rx_ids(bus.take_rx("sink")) == [0x200, 0x300, 0x100]


def test_a_fifo_frame_that_fails_twice_stays_at_the_head_and_its_summary_counts_both_retries() -> None:
    """Attempts of 0x300 that start before 1 us after the first error frame are destroyed: the ones at 0 and at
    ``free1``. Each error costs the attempt through the ACK delimiter plus 17 bits; the third attempt gets
    through, and only then 0x100 (queued behind it at 0). TEC: +8, +8, -1 (0x300 delivered), -1 (0x100)."""
    bus = BusModel()
    bus.attach("a", queue_policy="fifo")
    bus.attach("sink")
    f300, f100 = frame_bits(0x300, C4), frame_bits(0x100, B1)
    attempt_ns = f300.through_ack_delimiter * US + AFTER_ERROR_NS
    free1, free2 = attempt_ns, 2 * attempt_ns
    bus.inject(first_attempt_fails("a", 0x300, until_ns=free1 + 1))
    bus.submit("a", 0, frame(0x300, C4))
    bus.submit("a", 0, frame(0x100, B1))
    bus.advance_to(2_000 * US)

    t100 = free2 + f300.total * US
    assert delivered(bus) == [(0x300, free2 + f300.through_eof * US), (0x100, t100 + f100.through_eof * US)]
    rec = record(bus, 0x300)
    assert (rec.attempts, rec.t_first_start_ns, rec.t_start_ns) == (3, 0, free2)
    assert bus.error_frames == 2 and bus.tec("a") == 8 + 8 - 1 - 1
    stats = bus.stats()
    assert (stats[0x300].retransmissions, stats[0x100].retransmissions) == (2, 0)
    assert stats[0x300].max_queueing_ns == free2  # queued at 0, the successful SOF at free2
    assert stats[0x100].max_queueing_ns == t100
    assert bus.busy_starts == [0, free1, free2, t100]


# --- error frames are bus load -------------------------------------------------------------------------------------

def _one_worst_case_frame(*, fails_once: bool) -> BusModel:
    bus = bus_with("a", "b", worst_case_stuffing=True,
                   injections=[first_attempt_fails("a")] if fails_once else [])
    bus.submit("a", 0, frame(0x100, A8))
    bus.advance_to(400 * US)
    return bus


def test_the_failed_attempt_and_its_error_frame_count_as_bus_load() -> None:
    """Worst-case stuffing, 8 data bytes: 34 + 64 = 98 stuffed bits + 24 stuff bits = 122, + CRC delimiter, ACK,
    ACK delimiter = 125 bits to the error flag, + 7 EOF = 132, + 3 IFS = 135 bits for a whole frame.
    Destroyed once: busy [0, 125 + 14 + 3 = 142) us, then the retransmission [142, 142 + 135 = 277) us.
    Load per 100 us window to 400 us: 1, 1, 77/100, 0 (without the error: 1, 35/100, 0, 0)."""
    bus = _one_worst_case_frame(fails_once=True)
    assert (bus.busy_starts, bus.busy_ends) == ([0, 142 * US], [142 * US, 277 * US])
    np.testing.assert_allclose(bus.bus_load(100 * US, 400 * US), [1.0, 1.0, 0.77, 0.0])
    np.testing.assert_allclose(bus.bus_load(400 * US, 400 * US), [277 / 400])
    clean = _one_worst_case_frame(fails_once=False)
    np.testing.assert_allclose(clean.bus_load(100 * US, 400 * US), [1.0, 0.35, 0.0, 0.0])
    # a window edge inside the error frame (at 130 us: the flag started at 125, the intermission ends at 142)
    np.testing.assert_allclose(bus.bus_load(130 * US, 390 * US), [1.0, 1.0, 17 / 130])


def test_a_schedule_runs_mean_load_includes_error_frames() -> None:
    """ScheduleRun.mean_load (the measured load `bus-load` prints) over 400 us: 277 us busy with the error,
    135 us without (the frames of the test above)."""
    assert ScheduleRun({}, _one_worst_case_frame(fails_once=True), 400 * US).mean_load() == pytest.approx(277 / 400)
    assert ScheduleRun({}, _one_worst_case_frame(fails_once=False), 400 * US).mean_load() == pytest.approx(135 / 400)


def test_the_frame_summary_of_a_frame_destroyed_once() -> None:
    """The same worst-case frame destroyed once: one retransmission, queued 142 us (the failed attempt and the
    error frame), transmitted in 132 us (SOF to last EOF bit of the attempt that got through), latency 274 us."""
    bus = _one_worst_case_frame(fails_once=True)
    s = bus.stats()[0x100]
    assert (s.sent, s.delivered, s.retransmissions, bus.error_frames) == (1, 1, 1, 1)
    assert (s.max_queueing_ns, s.max_transmission_ns, s.max_latency_ns) == (142 * US, 132 * US, 274 * US)
