"""Fault confinement on the bus model (ISO 11898-1): TEC and REC arithmetic, error-passive and its suspend
transmission, bus-off at TEC > 255, recovery after 128 × 11 recessive bits on an idle and on a busy bus, and
no recovery when it is switched off.

At 1 Mbit/s a bit is 1 µs. A destroyed attempt of an 8-byte frame lasts ``through_ack_delimiter`` bits, then
the error flag (6 dominant bits), its delimiter (8) and the intermission (3) follow: 17 bits, the last 11 of
them recessive.
"""

from __future__ import annotations

import io

import can

from dualarm_hil.bus.bitlen import ERROR_FRAME_BITS, IFS_BITS, frame_bits
from dualarm_hil.bus.busmodel import BusModel
from dualarm_hil.bus.busmodel_errors import ErrorState, FaultConfinement
from dualarm_hil.bus.busmodel_faults import Babbler, Injection

BIT = 1_000  # ns at 1 Mbit/s
MS = 1_000_000
ERROR_FLAG_BITS = 6


def frame(arbitration_id: int) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=bytes(8), is_extended_id=False)


def make_bus(*nodes: str, **kwargs) -> BusModel:
    bus = BusModel(**kwargs)
    for n in nodes:
        bus.attach(n)
    return bus


def error_times_ns(log: io.StringIO) -> list[int]:
    """The error frames' flag starts, from the candump log (µs resolution is exact at 1 Mbit/s)."""
    return [round(float(line.split(")")[0][1:]) * 1e9) for line in log.getvalue().splitlines()
            if "20000080#" in line]


# --- the counters ---------------------------------------------------------------------------------------------

def test_tec_rises_8_per_error_and_falls_1_per_success_and_receivers_count_1_each_way() -> None:
    """a's 0x050 is destroyed on its first three attempts (window of 3 attempts): TEC 24 then 23 after the
    delivery; b and c flagged three CRC errors (REC 3) and then received it (REC 2). b's own frame next: a and
    c receive it (c: 1; a never had a receive error), b's REC stays 2 (a transmitter does not count receptions)."""
    attempt = frame_bits(0x050, bytes(8)).through_ack_delimiter + ERROR_FRAME_BITS + IFS_BITS
    bus = make_bus("a", "b", "c", injections=[Injection(node="a", corrupt=1.0, stop_ns=2 * attempt * BIT + 1)])
    bus.submit("a", 0, frame(0x050))
    bus.advance_to(5 * MS)
    assert bus.error_frames == 3
    assert (bus.tec("a"), bus.rec("a"), bus.rec("b"), bus.rec("c")) == (3 * 8 - 1, 0, 3 - 1, 3 - 1)
    bus.submit("b", 5 * MS, frame(0x100))
    bus.advance_to(10 * MS)
    assert (bus.tec("a"), bus.tec("b"), bus.rec("a"), bus.rec("b"), bus.rec("c")) == (23, 0, 0, 2, 1)
    reports = bus.error_reports()
    assert (reports["a"].tec_max, reports["a"].tx_errors, reports["b"].rec_max, reports["b"].rx_errors) == (24, 3, 3, 3)
    assert all(r.state is ErrorState.ACTIVE for r in reports.values())


def test_a_healthy_bus_leaves_every_counter_at_zero_and_every_report_uneventful() -> None:
    bus = make_bus("a", "b")
    for k in range(20):
        bus.submit("a" if k % 2 else "b", k * MS, frame(0x100 + k % 2))
        bus.advance_to(k * MS)
    bus.advance_to(30 * MS)
    assert not any(r.eventful for r in bus.error_reports().values())


def test_the_error_passive_threshold_is_tec_or_rec_above_127() -> None:
    fc = FaultConfinement()
    for k in range(15):
        fc.transmit_error("a", k)
    assert (fc.tec("a"), fc.state("a")) == (120, ErrorState.ACTIVE)
    fc.transmit_error("a", 100)
    assert (fc.tec("a"), fc.state("a")) == (128, ErrorState.PASSIVE)
    fc.transmit_ok("a", 130)
    assert (fc.tec("a"), fc.state("a")) == (127, ErrorState.ACTIVE)
    for k in range(127):
        fc.receive_error(["b"], k)
    assert (fc.rec("b"), fc.state("b")) == (127, ErrorState.ACTIVE)
    fc.receive_error(["b"], 200)
    fc.receive_error(["b"], 210)
    assert (fc.rec("b"), fc.state("b")) == (129, ErrorState.PASSIVE)
    fc.receive_ok("a", 250)  # above 127 a success sets the REC to 119 (the standard: 119..127): error-active
    assert (fc.rec("b"), fc.state("b")) == (119, ErrorState.ACTIVE)
    a, b = fc.report("a", 1000), fc.report("b", 1000)
    assert (a.error_passive_entries, a.error_passive_ns) == (1, 130 - 100)
    assert (b.error_passive_entries, b.error_passive_ns) == (1, 250 - 200)


def test_an_error_passive_transmitter_waits_8_more_bits_after_each_of_its_frames() -> None:
    """a's frames always fail: after its 16th error (TEC 128) it is error-passive, and every retransmission
    from then on starts 8 bit times (suspend transmission) later than the ones before."""
    log = io.StringIO()
    bus = make_bus("a", "b", log=log, injections=[Injection(node="a", corrupt=1.0)], bus_off_recovery=False)
    bus.submit("a", 0, frame(0x050))
    bus.advance_to(20 * MS)
    gaps = [b - a for a, b in zip(error_times_ns(log), error_times_ns(log)[1:], strict=False)]
    base = (frame_bits(0x050, bytes(8)).through_ack_delimiter + ERROR_FRAME_BITS + IFS_BITS) * BIT
    assert gaps == [base] * 15 + [base + 8 * BIT] * 16
    assert bus.error_reports()["a"].error_passive_entries == 1


def test_another_node_takes_the_bus_while_the_error_passive_node_is_suspended() -> None:
    """b's 0x300 loses every arbitration to a's retransmitted 0x050 until a is error-passive: then a must wait
    8 bits after the intermission, and b starts right when the intermission after a's 16th error ends."""
    log = io.StringIO()
    bus = make_bus("a", "b", "c", log=log, injections=[Injection(node="a", corrupt=1.0)], bus_off_recovery=False)
    bus.submit("a", 0, frame(0x050))
    bus.submit("b", 0, frame(0x300))
    bus.advance_to(20 * MS)
    (b_rec,) = [r for r in bus.records if r.node == "b"]
    sixteenth = error_times_ns(log)[15]
    assert b_rec.t_start_ns == sixteenth + (ERROR_FRAME_BITS + IFS_BITS) * BIT
    assert b_rec.attempts == 1 and b_rec.outcome == "delivered"


# --- bus-off and recovery -------------------------------------------------------------------------------------

def test_bus_off_comes_with_the_32nd_consecutive_error_from_zero() -> None:
    log = io.StringIO()
    bus = make_bus("a", "b", log=log, injections=[Injection(node="a", corrupt=1.0)], bus_off_recovery=False)
    bus.submit("a", 0, frame(0x050))
    bus.advance_to(20 * MS)
    errors = error_times_ns(log)
    report = bus.error_reports()["a"]
    assert len(errors) == 32 and bus.tec("a") == 256 and report.state is ErrorState.BUS_OFF
    assert report.bus_off_ns == (errors[31],) and report.recovered_ns == ()
    assert bus.rec("b") == 32 and bus.error_reports()["b"].state is ErrorState.ACTIVE


def test_a_bus_off_node_on_an_idle_bus_recovers_after_128_times_11_recessive_bits() -> None:
    """The recessive bits start after the 32nd error flag (its delimiter and the intermission, then idle):
    the node is error-active again, TEC = REC = 0, 6 + 128 × 11 bits after that flag began, and sends again.
    A frame it sent while bus-off vanished and is counted."""
    bus = make_bus("a", "b", injections=[Injection(node="a", corrupt=1.0, stop_ns=5 * MS)])
    bus.submit("a", 0, frame(0x050))
    bus.advance_to(5 * MS)
    (t_off,) = bus.error_reports()["a"].bus_off_ns
    t_rec = t_off + (ERROR_FLAG_BITS + 128 * 11) * BIT
    bus.submit("a", t_rec - 1, frame(0x051))  # still bus-off: vanishes
    bus.advance_to(t_rec - 1)
    assert bus.is_bus_off("a")
    bus.advance_to(t_rec)
    report = bus.error_reports()["a"]
    assert not bus.is_bus_off("a") and (bus.tec("a"), bus.rec("a")) == (0, 0)
    assert report.recovered_ns == (t_rec,) and report.state is ErrorState.ACTIVE and report.frames_dropped == 2
    bus.submit("a", 10 * MS, frame(0x052))
    bus.advance_to(11 * MS)
    assert [r.outcome for r in bus.records] == ["bus-off", "bus-off", "delivered"]
    assert [m.arbitration_id for m in bus.take_rx("b")] == [0x052]


def test_on_a_busy_bus_each_frame_end_is_one_sequence_of_11_recessive_bits() -> None:
    """b babbles back to back: between its frames the bus is recessive for exactly ACK delimiter + EOF +
    intermission = 11 bits. After a goes bus-off, the end of its error frame is sequence 1 and b's k-th frame
    end sequence k + 1: a recovers when the intermission after b's 127th frame ends."""
    bus = make_bus("a", "b", "c", injections=[Injection(node="a", corrupt=1.0)],
                   babblers=[Babbler(node="b", frame_id=0x300, stop_ns=100 * MS)])
    bus.submit("a", 0, frame(0x050))
    bus.advance_to(60 * MS)
    report = bus.error_reports()["a"]
    t_off = report.bus_off_ns[0]
    after = sorted(r.t_delivered_ns for r in bus.records if r.node == "b" and r.t_start_ns > t_off)
    assert report.recovered_ns[0] == after[126] + IFS_BITS * BIT
    assert report.recovered_ns[0] - t_off > 10 * (ERROR_FLAG_BITS + 128 * 11) * BIT  # far slower than idle


def test_with_recovery_switched_off_a_bus_off_node_stays_off_and_its_frames_vanish() -> None:
    bus = make_bus("a", "b", injections=[Injection(node="a", corrupt=1.0, stop_ns=5 * MS)],
                   bus_off_recovery=False)
    bus.submit("a", 0, frame(0x050))
    bus.advance_to(500 * MS)
    bus.submit("a", 500 * MS, frame(0x052))
    bus.advance_to(1000 * MS)
    report = bus.error_reports()["a"]
    assert bus.is_bus_off("a") and report.recovered_ns == () and report.frames_dropped == 2
    assert bus.take_rx("b") == []


def test_a_node_that_keeps_failing_goes_bus_off_again_after_each_recovery() -> None:
    bus = make_bus("a", "b", injections=[Injection(node="a", corrupt=1.0)])
    for k in range(3):
        bus.submit("a", k * 50 * MS, frame(0x050))
        bus.advance_to(k * 50 * MS + 40 * MS)
    report = bus.error_reports()["a"]
    assert report.bus_off_count == 3 and len(report.recovered_ns) == 3 and bus.error_frames == 96
    assert all(r < b for r, b in zip(report.recovered_ns, report.bus_off_ns[1:], strict=False))


# --- the rules one by one, at their edges (FaultConfinement alone) -----------------------------------------------

def errors(fc: FaultConfinement, node: str, n: int, t_ns: int = 0) -> None:
    for _ in range(n):
        fc.transmit_error(node, t_ns)


def test_a_node_never_seen_is_error_active_with_both_counters_at_zero() -> None:
    fc = FaultConfinement()
    assert (fc.tec("x"), fc.rec("x"), fc.state("x"), fc.touched) == (0, 0, ErrorState.ACTIVE, False)
    report = fc.report("x", 10)
    assert (report.node, report.state, report.tec, report.rec, report.error_passive_ns) == ("x", ErrorState.ACTIVE,
                                                                                          0, 0, 0)
    assert not report.eventful


def test_tec_255_is_error_passive_and_256_is_bus_off() -> None:
    fc = FaultConfinement()
    errors(fc, "a", 31)  # 248
    fc.transmit_ok("a", 1)  # 247
    assert fc.transmit_error("a", 2) is False  # 255: the highest error-passive count
    assert (fc.tec("a"), fc.state("a")) == (255, ErrorState.PASSIVE)
    assert fc.transmit_error("a", 3) is True  # 263
    fc2 = FaultConfinement()
    errors(fc2, "b", 31)  # 248
    assert fc2.transmit_error("b", 5) is True  # 256
    assert (fc2.tec("b"), fc2.state("b"), fc2.report("b", 6).bus_off_ns) == (256, ErrorState.BUS_OFF, (5,))


def test_a_bus_off_node_stays_bus_off_until_it_recovers_whatever_its_counters_do() -> None:
    fc = FaultConfinement()
    errors(fc, "a", 32, t_ns=7)
    fc.transmit_ok("a", 8)  # the counter moves, the state does not
    fc.receive_error(["a"], 9)
    fc.receive_ok("b", 10)  # a bus-off node receives nothing: its REC stays
    assert (fc.state("a"), fc.tec("a"), fc.rec("a")) == (ErrorState.BUS_OFF, 255, 1)
    fc.recover("a", 11)
    assert (fc.state("a"), fc.tec("a"), fc.rec("a")) == (ErrorState.ACTIVE, 0, 0)
    fc.receive_ok("b", 12)
    assert fc.rec("a") == 0  # recovered to 0, never counted below it
    report = fc.report("a", 13)
    assert (report.bus_off_ns, report.recovered_ns, report.tec_max, report.tx_errors) == ((7,), (11,), 256, 32)


def test_rec_falls_by_one_per_reception_and_never_below_zero() -> None:
    fc = FaultConfinement()
    fc.receive_error(["b", "c"], 1)
    fc.receive_error(["b"], 2)
    assert (fc.rec("b"), fc.rec("c"), fc.touched) == (2, 1, True)
    for t in range(3, 8):
        fc.receive_ok("a", t)
    assert (fc.rec("b"), fc.rec("c")) == (0, 0)
    report = fc.report("b", 8)
    assert (report.rec_max, report.rx_errors, report.eventful) == (2, 2, True)


def test_the_sender_of_a_frame_does_not_count_its_own_reception() -> None:
    fc = FaultConfinement()
    fc.receive_error(["a", "b"], 1)
    fc.receive_ok("a", 2)
    assert (fc.rec("a"), fc.rec("b")) == (1, 0)
    fc.receive_ok("b", 3)
    assert (fc.rec("a"), fc.rec("b")) == (0, 0)


def test_rec_at_127_falls_by_one_and_above_127_falls_to_119() -> None:
    fc = FaultConfinement()
    for t in range(127):
        fc.receive_error(["b"], t)
    fc.receive_ok("a", 200)
    assert fc.rec("b") == 126
    for t in range(2):
        fc.receive_error(["b"], 300 + t)
    assert (fc.rec("b"), fc.state("b")) == (128, ErrorState.PASSIVE)
    fc.receive_ok("a", 400)
    assert (fc.rec("b"), fc.state("b")) == (119, ErrorState.ACTIVE)


def test_tec_does_not_fall_below_zero() -> None:
    fc = FaultConfinement()
    fc.transmit_ok("a", 1)
    errors(fc, "b", 1)
    for t in range(10):
        fc.transmit_ok("b", t)
    assert (fc.tec("a"), fc.tec("b")) == (0, 0)


def test_the_time_spent_error_passive_counts_every_episode_and_the_open_one_up_to_now() -> None:
    fc = FaultConfinement()
    errors(fc, "a", 16, t_ns=0)  # TEC 128 at t = 0: passive from the very start of the run
    assert fc.report("a", 100).error_passive_ns == 100  # open since 0
    fc.transmit_ok("a", 250)  # 127: active again
    assert fc.report("a", 1_000).error_passive_ns == 250
    fc.transmit_error("a", 2_000)  # 135: passive again
    report = fc.report("a", 2_600)
    assert (report.error_passive_ns, report.error_passive_entries) == (250 + 600, 2)
    errors(fc, "a", 16, t_ns=3_000)  # bus-off: the passive episode ends there
    assert fc.report("a", 9_000).error_passive_ns == 250 + 1_000


def test_a_frame_dropped_while_bus_off_is_counted_and_makes_the_report_eventful() -> None:
    fc = FaultConfinement()
    fc.dropped("a")
    fc.dropped("a")
    report = fc.report("a", 1)
    assert report.frames_dropped == 2 and report.eventful and report.tec_max == 0
