"""Fault and latency injection on the bus model: delay, jitter, loss, corruption and retransmission,
bus-off, a babbling node."""

from __future__ import annotations

import io

import can
import numpy as np
import pytest

from dualarm_hil.bus.bitlen import ERROR_FRAME_BITS, IFS_BITS, frame_bits
from dualarm_hil.bus.busmodel import BusModel
from dualarm_hil.bus.busmodel_faults import Babbler, Injection

US = 1_000
MS = 1_000_000


def frame(arbitration_id: int, data: bytes = bytes(8)) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


def make_bus(*nodes: str, **kwargs) -> BusModel:
    bus = BusModel(**kwargs)
    for n in nodes:
        bus.attach(n)
    return bus


def send_spaced(bus: BusModel, node: str, frame_id: int, n: int, spacing_ns: int, start_ns: int = 0) -> None:
    """``n`` frames ``spacing_ns`` apart (long enough for each to finish), advancing the bus as we go."""
    for k in range(n):
        t = start_ns + k * spacing_ns
        bus.advance_to(t)
        bus.submit(node, t, frame(frame_id))
    bus.advance_to(start_ns + n * spacing_ns + 10 * MS)


def test_fixed_delay_by_node_applies_to_that_node_only() -> None:
    bus = make_bus("a", "b", "c", injections=[Injection(node="a", delay_ns=300 * US)])
    bus.submit("a", 0, frame(0x100))
    bus.advance_to(1 * MS)
    bus.submit("b", 1 * MS, frame(0x101))
    bus.advance_to(5 * MS)
    a, b = bus.records
    assert (a.t_queued_ns, a.t_start_ns) == (300 * US, 300 * US)
    assert (b.t_queued_ns, b.t_start_ns) == (1 * MS, 1 * MS)


def test_fixed_delay_by_frame_id_applies_to_that_id_only_and_rules_add_up() -> None:
    bus = make_bus("a", "b", injections=[
        Injection(frame_id=0x200, delay_ns=100 * US), Injection(node="a", frame_id=0x200, delay_ns=20 * US),
    ])
    bus.submit("a", 0, frame(0x200))
    bus.submit("a", 0, frame(0x201))
    bus.advance_to(5 * MS)
    by_id = {r.frame_id: r for r in bus.records}
    assert by_id[0x200].t_queued_ns == 120 * US and by_id[0x201].t_queued_ns == 0


def test_injection_window_limits_a_rule_in_time() -> None:
    bus = make_bus("a", "b", injections=[Injection(delay_ns=50 * US, start_ns=1 * MS, stop_ns=2 * MS)])
    send_spaced(bus, "a", 0x100, 3, 1 * MS)
    assert [r.t_queued_ns - r.t_submit_ns for r in bus.records] == [0, 50 * US, 0]


def test_jitter_is_uniform_in_range_and_reproducible_from_the_seed() -> None:
    def delays(seed: int) -> list[int]:
        bus = make_bus("a", "b", rng=np.random.default_rng(seed), injections=[Injection(jitter_ns=400 * US)])
        send_spaced(bus, "a", 0x100, 300, 1 * MS)
        return [r.t_queued_ns - r.t_submit_ns for r in bus.records]

    d = delays(1)
    assert min(d) >= 0 and max(d) <= 400 * US
    assert 150 * US < np.mean(d) < 250 * US and len(set(d)) > 250
    assert delays(1) == d and delays(2) != d


def test_random_injection_without_a_generator_is_refused() -> None:
    with pytest.raises(ValueError, match="pass rng=np.random.default_rng"):
        BusModel(injections=[Injection(jitter_ns=10)])


def test_certain_loss_drops_the_frame_before_the_queue_and_logs_nothing() -> None:
    log = io.StringIO()
    bus = make_bus("a", "b", log=log, injections=[Injection(frame_id=0x100, loss=1.0)])
    bus.submit("a", 0, frame(0x100))
    bus.submit("a", 0, frame(0x101))
    bus.advance_to(5 * MS)
    assert [r.outcome for r in bus.records] == ["lost", "delivered"]
    assert [m.arbitration_id for m in bus.take_rx("b")] == [0x101]
    assert "100#" not in log.getvalue()
    assert bus.stats()[0x100].lost == 1


def test_random_loss_rate_matches_its_probability() -> None:
    bus = make_bus("a", "b", rng=np.random.default_rng(0), injections=[Injection(node="a", loss=0.25)])
    send_spaced(bus, "a", 0x100, 2000, 200 * US)
    lost = sum(r.outcome == "lost" for r in bus.records)
    assert 420 < lost < 580  # binomial(2000, 0.25): mean 500, sd 19


def test_corruption_gives_an_error_frame_then_automatic_retransmission() -> None:
    """The first attempt (inside the rule's window) is destroyed after its ACK delimiter: error flag and
    delimiter (14 bits), IFS (3), then the frame wins the next arbitration and gets through."""
    log = io.StringIO()
    bus = make_bus("a", "b", log=log, injections=[Injection(node="a", corrupt=1.0, stop_ns=1)])
    bus.submit("a", 0, frame(0x0F0))
    bus.advance_to(5 * MS)
    fb = frame_bits(0x0F0, bytes(8))
    t_error = fb.through_ack_delimiter * US
    t_retry = t_error + (ERROR_FRAME_BITS + IFS_BITS) * US
    (rec,) = bus.records
    assert (rec.attempts, rec.t_first_start_ns, rec.t_start_ns) == (2, 0, t_retry)
    assert rec.t_delivered_ns == t_retry + fb.through_eof * US
    assert log.getvalue().splitlines() == [
        f"({t_error / 1e9:f}) vcan0 20000080#",
        f"({rec.t_delivered_ns / 1e9:f}) vcan0 0F0#0000000000000000 R",
    ]
    assert bus.error_frames == 1 and bus.tec("a") == 8 - 1
    assert len(bus.take_rx("b")) == 1  # delivered once, not twice
    assert bus.stats()[0x0F0].retransmissions == 1


def test_a_node_whose_frames_always_fail_goes_bus_off_after_32_errors_and_stays_off_without_recovery() -> None:
    bus = make_bus("bad", "good", "sink", injections=[Injection(node="bad", corrupt=1.0)], bus_off_recovery=False)
    bus.submit("bad", 0, frame(0x050))
    bus.submit("bad", 0, frame(0x051))
    bus.advance_to(100 * MS)
    bus.submit("good", 100 * MS, frame(0x300))
    bus.submit("bad", 100 * MS, frame(0x052))
    bus.advance_to(110 * MS)
    assert bus.is_bus_off("bad") and bus.error_frames == 32 and bus.tec("bad") == 256
    assert [r.outcome for r in bus.records] == ["bus-off", "bus-off", "delivered", "bus-off"]
    assert [m.arbitration_id for m in bus.take_rx("sink")] == [0x300]


def test_random_corruption_retransmits_until_every_frame_is_delivered_once() -> None:
    bus = make_bus("a", "b", rng=np.random.default_rng(3), injections=[Injection(frame_id=0x100, corrupt=0.05)])
    send_spaced(bus, "a", 0x100, 400, 1 * MS)
    retries = sum(r.attempts - 1 for r in bus.records)
    assert all(r.outcome == "delivered" for r in bus.records) and len(bus.take_rx("b")) == 400
    assert bus.error_frames == retries
    assert 8 < retries < 40  # geometric: 400 * 0.05 / 0.95 = 21 expected, sd 4.7


def test_frequent_corruption_drives_the_error_counter_to_bus_off() -> None:
    """At 30 % corrupted attempts the counter gains 8 * 0.3 - 0.7 = 1.7 an attempt on average."""
    bus = make_bus("a", "b", rng=np.random.default_rng(3), injections=[Injection(frame_id=0x100, corrupt=0.3)],
                   bus_off_recovery=False)
    send_spaced(bus, "a", 0x100, 400, 1 * MS)
    assert bus.is_bus_off("a") and bus.records[-1].outcome == "bus-off"


def test_back_to_back_babbler_with_a_top_priority_id_starves_the_bus_during_its_window() -> None:
    bus = make_bus("victim", "sink", babblers=[Babbler("idiot", 0x000, start_ns=2 * MS, stop_ns=6 * MS)])
    for k in range(20):  # one frame every 0.5 ms
        bus.advance_to(k * 500 * US)
        bus.submit("victim", k * 500 * US, frame(0x100))
    bus.advance_to(20 * MS)
    victim = [r for r in bus.records if not r.babble]
    during = [r for r in victim if 2 * MS + 200 * US < r.t_delivered_ns < 6 * MS]
    assert during == []  # nothing but babble between the first babble frame and the end of the window
    assert all(r.outcome == "delivered" for r in victim)  # all got through afterwards
    load = bus.bus_load(1 * MS, 10 * MS)
    assert np.all(load[3:6] == 1.0) and load[0] < 0.5
    babble = [r for r in bus.records if r.babble and r.outcome == "delivered"]
    assert len(babble) > 25 and all(r.t_submit_ns < 6 * MS for r in babble)
    rx_ids = {m.arbitration_id for m in bus.take_rx("sink")}
    assert rx_ids == {0x000, 0x100}  # babble reaches every node like any frame


def test_periodic_babbler_sends_one_frame_per_period() -> None:
    bus = make_bus("sink", babblers=[Babbler("noisy", 0x7F0, start_ns=0, stop_ns=10 * MS, period_ns=1 * MS)])
    bus.advance_to(20 * MS)
    starts = [r.t_start_ns for r in bus.records]
    assert starts == [k * MS for k in range(10)]
