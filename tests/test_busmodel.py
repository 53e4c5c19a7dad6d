"""The bit-level bus model: frame timing, arbitration, queue policies, statistics, bus load, determinism."""

from __future__ import annotations

import io

import can
import numpy as np
import pytest

from dualarm_hil.bus.bitlen import frame_bits
from dualarm_hil.bus.busmodel import BusModel, BusModelError, QueuePolicy
from dualarm_hil.bus.busmodel_faults import Injection
from dualarm_hil.executors.lockstep import LockstepExecutor

US = 1_000


def frame(arbitration_id: int, data: bytes = bytes(8)) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def bus_with(*nodes: str, **kwargs) -> BusModel:
    bus = BusModel(**kwargs)
    for n in nodes:
        bus.attach(n)
    return bus


def delivered(bus: BusModel) -> list[tuple[int, int]]:
    return [(r.frame_id, r.t_delivered_ns) for r in sorted(bus.records, key=lambda r: r.t_delivered_ns)
            if r.outcome == "delivered"]


def test_a_frame_takes_its_exact_bit_length_and_is_logged_at_its_last_eof_bit() -> None:
    log = io.StringIO()
    bus = bus_with("a", "b", bitrate=500_000, log=log)
    msg = frame(0x000, bytes(8))  # 127 bits with IFS, 124 through EOF (see test_bitlen)
    bus.submit("a", 1_000 * US, msg)
    assert bus.next_event_ns() == 1_000 * US
    bus.advance_to(1_000 * US)  # arbitration at once: the bus was idle
    assert bus.next_event_ns() == 1_000 * US + 124 * 2 * US
    bus.advance_to(1_300 * US)
    (rx,) = bus.take_rx("b")
    assert rx.timestamp == pytest.approx(1.248e-3) and bus.take_rx("a") == []
    assert log.getvalue() == "(0.001248) vcan0 000#0000000000000000 R\n"
    (rec,) = bus.records
    assert (rec.t_start_ns, rec.t_delivered_ns, rec.bits, rec.transmission_ns) == (1_000_000, 1_248_000, 127, 248_000)
    assert (bus.busy_starts, bus.busy_ends) == ([1_000_000], [1_254_000])  # 3 IFS bits after EOF


def test_worst_case_stuffing_makes_every_8_byte_frame_135_bits() -> None:
    bus = bus_with("a", "b", worst_case_stuffing=True)
    bus.submit("a", 0, frame(0x555, b"\x55" * 8))
    bus.advance_to(1_000 * US)
    assert bus.records[0].bits == 135 and bus.records[0].t_delivered_ns == 132 * US


def test_lowest_identifier_wins_among_frames_pending_when_the_bus_goes_idle() -> None:
    bus = bus_with("a", "b", "c")
    bus.submit("a", 0, frame(0x300))
    bus.submit("b", 0, frame(0x100))
    bus.submit("c", 0, frame(0x200))
    bus.advance_to(1_000 * US)
    ids = [fid for fid, _ in delivered(bus)]
    assert ids == [0x100, 0x200, 0x300]
    # back to back: each starts when the previous one's interframe space ends
    starts = sorted(r.t_start_ns for r in bus.records)
    ends = sorted(bus.busy_ends)
    assert starts[1:] == ends[:-1]


def test_transmission_is_not_preempted_and_late_high_priority_frames_win_the_next_arbitration() -> None:
    bus = bus_with("a", "b", "c")
    bus.submit("a", 0, frame(0x400))  # starts at 0 on an idle bus
    bus.advance_to(10 * US)
    bus.submit("b", 10 * US, frame(0x300))
    bus.advance_to(20 * US)
    bus.submit("c", 20 * US, frame(0x100))
    bus.advance_to(1_000 * US)
    assert [fid for fid, _ in delivered(bus)] == [0x400, 0x100, 0x300]
    rec_100 = next(r for r in bus.records if r.frame_id == 0x100)
    first_end = bus.busy_ends[0]
    assert rec_100.t_start_ns == first_end and rec_100.queueing_delay_ns == first_end - 20 * US


def _queue_policy_run(policy: QueuePolicy) -> list[int]:
    bus = BusModel()
    bus.attach("a", queue_policy=policy)
    bus.attach("b")
    bus.attach("busy")
    bus.submit("busy", 0, frame(0x700))  # occupies the bus while the others queue
    bus.advance_to(0)
    bus.submit("a", 0, frame(0x300))
    bus.submit("a", 0, frame(0x100))
    bus.submit("b", 0, frame(0x200))
    bus.advance_to(2_000 * US)
    return [fid for fid, _ in delivered(bus)]


def test_priority_queue_enters_the_nodes_lowest_identifier_first() -> None:
    assert _queue_policy_run(QueuePolicy.PRIORITY) == [0x700, 0x100, 0x200, 0x300]


def test_fifo_queue_causes_priority_inversion() -> None:
    """Node a queued 0x300 before 0x100: FIFO enters 0x300 into arbitration, which loses to b's 0x200, and
    0x100, the highest priority on the bus, goes last."""
    assert _queue_policy_run(QueuePolicy.FIFO) == [0x700, 0x200, 0x300, 0x100]
    assert _queue_policy_run("fifo") == _queue_policy_run(QueuePolicy.FIFO)


def test_same_identifier_from_two_nodes_in_one_arbitration_is_an_error() -> None:
    bus = bus_with("a", "b")
    bus.submit("a", 0, frame(0x123))
    bus.submit("b", 0, frame(0x123))
    with pytest.raises(BusModelError, match="'a' and 'b' both entered ID 0x123"):
        bus.advance_to(0)


def test_record_times_give_queueing_transmission_and_end_to_end_latency() -> None:
    bus = bus_with("a", "b", injections=[Injection(node="b", delay_ns=50 * US)])
    blocker, late = frame(0x700, bytes(8)), frame(0x010, bytes(8))
    bus.submit("a", 0, blocker)
    bus.submit("b", 0, late)  # queued at 50 us, while the blocker is on the bus
    bus.advance_to(1_000 * US)
    b_bits = frame_bits(0x700, bytes(8))
    l_bits = frame_bits(0x010, bytes(8))
    rec = next(r for r in bus.records if r.frame_id == 0x010)
    assert rec.t_queued_ns == 50 * US
    assert rec.t_start_ns == b_bits.total * US
    assert rec.queueing_delay_ns == (b_bits.total - 50) * US
    assert rec.transmission_ns == l_bits.through_eof * US
    assert rec.latency_ns == (b_bits.total + l_bits.through_eof) * US
    assert rec.response_ns == rec.latency_ns - 50 * US
    stats = bus.stats()[0x010]
    assert (stats.sent, stats.delivered, stats.max_latency_ns) == (1, 1, rec.latency_ns)


def test_bus_load_per_window_is_the_busy_fraction_of_each_window() -> None:
    bus = bus_with("a", "b", bitrate=1_000_000, worst_case_stuffing=True)
    for k in range(4):  # one 135 us frame at the start of each 1 ms window, none in the fifth
        bus.submit("a", k * 1_000 * US, frame(0x100))
        bus.advance_to(k * 1_000 * US)
    bus.advance_to(5_000 * US)
    np.testing.assert_allclose(bus.bus_load(1_000 * US), [0.135, 0.135, 0.135, 0.135, 0.0])
    np.testing.assert_allclose(bus.bus_load(2_000 * US, 4_000 * US), [0.135, 0.135])
    np.testing.assert_allclose(bus.bus_load(100 * US, 300 * US), [1.0, 0.35, 0.0])


def test_extended_and_fd_frames_are_rejected_at_submit() -> None:
    bus = bus_with("a")
    with pytest.raises(ValueError, match="not a classic CAN 2.0A"):
        bus.submit("a", 0, can.Message(arbitration_id=0x123, is_extended_id=True))
    with pytest.raises(ValueError, match="not a classic CAN 2.0A"):
        bus.submit("a", 0, can.Message(arbitration_id=0x123, is_extended_id=False, is_fd=True))


class Periodic:
    def __init__(self, name: str, period_ns: int, ids: list[int], rng: np.random.Generator) -> None:
        self.name, self.period_ns, self.phase_ns = name, period_ns, 0
        self.ids, self.rng = ids, rng

    def step(self, t_ns, rx):
        return [frame(i, self.rng.bytes(8)) for i in self.ids]


def _seeded_run(seed: int) -> str:
    root = np.random.default_rng(seed)
    bus_rng, *node_rngs = root.spawn(4)
    log = io.StringIO()
    bus = BusModel(250_000, rng=bus_rng, log=log, injections=[
        Injection(jitter_ns=200 * US), Injection(frame_id=0x120, loss=0.2), Injection(node="n2", corrupt=0.1),
    ])
    ex = LockstepExecutor(bus)
    for i, rng in enumerate(node_rngs):
        ex.add(Periodic(f"n{i}", (i + 2) * 1_000 * US, [0x100 + 0x10 * i, 0x400 + i], rng))
    ex.run_until(300_000 * US)
    return log.getvalue()


def test_same_seed_gives_byte_identical_log_with_jitter_loss_and_corruption() -> None:
    first, second, other = _seeded_run(3), _seeded_run(3), _seeded_run(4)
    assert first == second and first != other
    assert "20000080#" in first  # error frames were logged


def test_frame_sent_at_the_instant_the_bus_goes_idle_joins_that_arbitration() -> None:
    bus = bus_with("a", "b", "c", worst_case_stuffing=True)
    bus.submit("a", 0, frame(0x700))
    bus.advance_to(0)
    bus.advance_to(50 * US)
    bus.submit("b", 50 * US, frame(0x600))  # waits for the bus
    free = 135 * US
    bus.settle_before(free)  # what an executor does before stepping the components due at `free`
    assert bus.next_event_ns() == free  # arbitration pending, not yet decided
    bus.submit("c", free, frame(0x100))
    bus.advance_to(2_000 * US)
    assert [fid for fid, _ in delivered(bus)] == [0x700, 0x100, 0x600]
    assert next(r for r in bus.records if r.frame_id == 0x100).t_start_ns == free
