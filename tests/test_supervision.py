"""The planner's supervision on its own: lost, frozen, babbling and out-of-limit nodes, from hand-made frames."""

from __future__ import annotations

import math

import pytest

from dualarm_hil.bus import load_database
from dualarm_hil.bus.validate import attribute
from dualarm_hil.planner.supervision import SupervisionConfig, Supervisor

MS = 1_000_000
CYCLE = 250 * MS
RELEASE = 40 * MS  # the planner's compute time: its check runs at t_k + 40 ms
DB = load_database()
#: every frame a node sends once per planner cycle, and the heartbeats (name -> message)
CYCLIC = {m.name: m for m in DB.messages if attribute(m, "FrameClass") in ("Telemetry", "Measurement")
          and m.senders != ["PLANNER"]}
HEARTBEATS = {m.name: m for m in DB.messages if attribute(m, "FrameClass") == "Heartbeat"
              and m.senders != ["PLANNER"]}


class Bus:
    """Feeds a Supervisor what every node sends each cycle, less what a test leaves out or changes."""

    def __init__(self, config: SupervisionConfig | None = None) -> None:
        self.sup = Supervisor(DB, CYCLE, config)
        self.found: list = []

    def send(self, name: str, t_ns: int, **values: float) -> None:
        m = DB.get_message_by_name(name)
        v = {s.name: 0 for s in m.signals}
        v.update(values)
        self.sup.frame(m.frame_id)
        self.sup.decoded(name, v, t_ns)

    def cycle(self, k: int, *, skip: tuple[str, ...] = (), counter: dict[str, int] | None = None,
              extra: dict[str, int] | None = None, angle: dict[str, float] | None = None,
              rate: dict[str, float] | None = None, lost_heartbeats: tuple[str, ...] = ()) -> list:
        """Cycle k: every node's frames (heartbeats each second, less ``lost_heartbeats``), then the release's
        check."""
        t0 = k * CYCLE
        for name in CYCLIC:
            if name in skip or CYCLIC[name].senders[0] in skip:
                continue
            values: dict[str, float] = {"Alive": k % 16, "Seq": k % 16}
            if counter and name in counter:
                values["Alive"] = values["Seq"] = counter[name]
            if name.startswith("JC_TLM_"):
                j = name.removeprefix("JC_TLM_")
                values["Angle"] = (angle or {}).get(j, 0.5)
                values["Rate"] = (rate or {}).get(j, 0.01)
            signals = {s.name for s in CYCLIC[name].signals}
            self.send(name, t0 + 2 * MS, **{s: v for s, v in values.items() if s in signals})
        if k % 4 == 0:
            for name in HEARTBEATS:
                if HEARTBEATS[name].senders[0] not in skip and name not in lost_heartbeats:
                    self.send(name, t0 + 1 * MS)
        for name, n in (extra or {}).items():  # more frames, counting on (a babbler, not a frozen sender)
            signals = {s.name for s in DB.get_message_by_name(name).signals}
            for i in range(n):
                self.send(name, t0 + 3 * MS + i * 10_000,
                          **{s: (k + 1 + i) % 16 for s in ("Alive", "Seq") if s in signals})
        found = self.sup.check(t0 + RELEASE)
        self.found += found
        return found


def test_a_healthy_bus_is_never_faulted() -> None:
    bus = Bus()
    for k in range(40):
        assert bus.cycle(k) == []


def test_a_silent_jc_is_lost_at_the_second_release_after_its_first_missing_frame() -> None:
    bus = Bus()
    for k in range(8):
        bus.cycle(k)
    assert bus.cycle(8, skip=("JC_A3",)) == []  # one window without its telemetry: not yet
    found = bus.cycle(9, skip=("JC_A3",))
    assert [(d.node, d.kind, d.t_ns) for d in found] == [("JC_A3", "lost", 9 * CYCLE + RELEASE)]
    assert "JC_TLM_A3 missing for 2 cycles" in found[0].detail
    assert (9 * CYCLE + RELEASE) - (8 * CYCLE + 2 * MS) <= 2 * CYCLE  # within 2 cycles of the first missing frame
    assert bus.cycle(10, skip=("JC_A3",)) == []  # each node and kind once


def test_one_lost_frame_between_good_ones_is_no_fault() -> None:
    bus = Bus()
    for k in range(20):
        assert bus.cycle(k, skip=("JC_TLM_B2", "CAM_A_POS") if k % 2 else ()) == []


def test_more_misses_allowed_take_more_cycles_to_detect() -> None:
    bus = Bus(SupervisionConfig(misses=4))
    for k in range(4):
        bus.cycle(k)
    gnc = ("GNC_ATT", "GNC_RATE")  # its frames, not its heartbeat (whose own timeout would end this sooner)
    assert all(bus.cycle(k, skip=gnc) == [] for k in range(4, 7))
    assert [(d.node, d.kind) for d in bus.cycle(7, skip=gnc)] == [("GNC", "lost")]


def test_a_sender_repeating_its_counter_is_frozen() -> None:
    bus = Bus()
    for k in range(5):
        bus.cycle(k)
    assert bus.cycle(5, counter={"JC_TLM_B5": 4}) == []  # 4 after 4: repeated once
    found = bus.cycle(6, counter={"JC_TLM_B5": 4})  # and again: the counter stopped
    assert [(d.node, d.kind) for d in found] == [("JC_B5", "frozen")]
    assert "JC_TLM_B5.Alive stuck at 4" in found[0].detail


def test_a_camera_whose_sequence_number_stops_is_frozen() -> None:
    bus = Bus()
    for k in range(3):
        bus.cycle(k)
    bus.cycle(3, counter={"CAM_B_ATT": 2})
    assert [(d.node, d.kind) for d in bus.cycle(4, counter={"CAM_B_ATT": 2})] == [("CAM_B", "frozen")]


def test_a_node_over_its_frame_budget_is_babbling_and_one_within_it_is_not() -> None:
    bus = Bus()
    budget = bus.sup.nodes["CAM_A"].budget
    expected = 2 + 1  # CAM_A_POS and CAM_A_ATT each cycle, and at most one heartbeat
    assert budget == math.ceil(4.0 * expected) + 4
    assert bus.cycle(0, extra={"CAM_A_POS": budget - 3}) == []  # 3 own frames + extra = exactly the budget
    found = bus.cycle(1, extra={"CAM_A_POS": budget})
    assert [(d.node, d.kind) for d in found] == [("CAM_A", "babbling")]


def test_telemetry_streaming_raises_a_jcs_budget() -> None:
    quiet, streaming = Supervisor(DB, CYCLE), Supervisor(DB, CYCLE, SupervisionConfig(stream_frames_per_cycle=50))
    assert streaming.nodes["JC_A1"].budget == quiet.nodes["JC_A1"].budget + 4 * 50
    assert streaming.nodes["GNC"].budget == quiet.nodes["GNC"].budget


@pytest.mark.parametrize(("angle", "rate", "faulty"), [
    (2 * math.pi, 0.0, True), (-2 * math.pi + 5e-4, 0.0, True), (2 * math.pi - 2e-3, 0.0, False),
    (1.0, 0.51, True), (1.0, -0.6, True), (1.0, 0.5, False)])
def test_a_jc_reporting_its_joint_at_a_limit_is_out_of_limits(angle: float, rate: float, faulty: bool) -> None:
    bus = Bus()
    bus.cycle(0)
    found = bus.cycle(1, angle={"A4": angle}, rate={"A4": rate})
    assert [(d.node, d.kind) for d in found] == ([("JC_A4", "out_of_limits")] if faulty else [])


def test_an_overdue_heartbeat_makes_its_node_lost_even_with_its_frames_coming() -> None:
    bus = Bus()
    for k in range(8):
        bus.cycle(k)
    # from now on EEC_A's heartbeats stop, its status frames go on
    found = [d for k in range(8, 16) for d in bus.cycle(k, lost_heartbeats=("HB_EEC_A",))]
    assert [(d.node, d.kind) for d in found] == [("EEC_A", "lost")]
    # the last heartbeat came at 1.001 s (cycle 4): overdue at the first release more than 2.5 s later, 3.54 s
    assert found[0].t_ns == 14 * CYCLE + RELEASE and "heartbeat overdue" in found[0].detail


def test_one_lost_heartbeat_is_no_fault_and_two_in_a_row_are() -> None:
    bus = Bus()
    for k in range(8):
        bus.cycle(k)
    lost = ("HB_GNC",)
    assert [d for k in range(8, 12) for d in bus.cycle(k, lost_heartbeats=lost)] == []  # that of 2.001 s lost
    assert [d for k in range(12, 24) for d in bus.cycle(k)] == []  # it comes again at 3.001 s: 2.0 s, no fault
    # the heartbeats of 6.001 and 7.001 s lost: overdue at the first release after 7.501 s
    found = [d for k in range(24, 32) for d in bus.cycle(k, lost_heartbeats=lost)]
    assert [(d.node, d.kind, d.t_ns) for d in found] == [("GNC", "lost", 30 * CYCLE + RELEASE)]


def test_a_node_never_heard_from_is_lost_at_the_boot_timeout_and_not_before() -> None:
    bus = Bus()
    early = [d for k in range(8) for d in bus.cycle(k, skip=("RWC",))]
    assert early == []  # 1.79 s: still booting, perhaps
    found = bus.cycle(8, skip=("RWC",))
    assert [(d.node, d.kind) for d in found] == [("RWC", "lost")] and "by 2 s" in found[0].detail


def test_every_node_lost_at_once_names_the_planner_itself() -> None:
    bus = Bus()
    bus.cycle(0)
    every = tuple(bus.sup.nodes)
    assert bus.cycle(1, skip=every) == []
    found = bus.cycle(2, skip=every)
    assert {d.node for d in found} == {*every, "PLANNER"} and found[-1].node == "PLANNER"
    assert found[-1].kind == "lost" and f"all {len(every)} nodes lost at once" in found[-1].detail


def test_some_nodes_lost_do_not_blame_the_planner() -> None:
    bus = Bus()
    bus.cycle(0)
    some = tuple(bus.sup.nodes)[:-1]
    bus.cycle(1, skip=some)
    assert "PLANNER" not in {d.node for d in bus.cycle(2, skip=some)}


def test_supervision_switched_off_finds_nothing() -> None:
    bus = Bus(SupervisionConfig(enabled=False))
    for k in range(12):
        assert bus.cycle(k, skip=("JC_A1", "GNC"), extra={"CAM_A_POS": 500}) == []


def test_bad_supervision_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="misses"):
        SupervisionConfig(misses=0)
    with pytest.raises(ValueError, match="babble_factor"):
        SupervisionConfig(babble_factor=float("nan"))


# -- the boundary of every rule: just inside and just outside each threshold ------------------------------------
QUIET = SupervisionConfig(misses=10_000, boot_timeout_ns=10**15)  # only the rule under test can fire
AT_REST = {"Angle": 0.0, "Rate": 0.0}  # a JC's telemetry (no counter: never frozen)


def variant_db(extra: str = "", **cycle_ms: int):
    """The DBC with heartbeat periods changed (``HB_EEC_A=500``) and ``extra`` DBC lines added."""
    import cantools

    from dualarm_hil.bus.dbc import dbc_path

    text = dbc_path().read_text()
    for name, ms in cycle_ms.items():
        fid = DB.get_message_by_name(name).frame_id
        text = text.replace(f'BA_ "GenMsgCycleTime" BO_ {fid} 1000;', f'BA_ "GenMsgCycleTime" BO_ {fid} {ms};')
    if extra:
        text = text.replace("BU_: PLANNER", "BU_: TOOL PLANNER") + "\n" + extra + "\n"
    return cantools.database.load_string(text, strict=True)


@pytest.mark.parametrize("bad", [dict(misses=0), dict(frozen_repeats=0), dict(babble_slack=-1)])
def test_counts_below_their_minimum_are_refused(bad: dict) -> None:
    with pytest.raises(ValueError, match=r"^misses and frozen_repeats must be >= 1, babble_slack >= 0$"):
        SupervisionConfig(**bad)


@pytest.mark.parametrize("name", ["heartbeat_timeout_periods", "babble_factor", "angle_limit_rad",
                                  "rate_limit_rad_s"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf])
def test_a_factor_or_limit_that_is_not_finite_and_positive_is_refused(name: str, value: float) -> None:
    with pytest.raises(ValueError, match=rf"^{name} must be finite and > 0, got {value!r}$"):
        SupervisionConfig(**{name: value})


@pytest.mark.parametrize("bad", [dict(boot_timeout_ns=0), dict(stream_frames_per_cycle=-0.5),
                                 dict(stream_frames_per_cycle=math.nan)])
def test_a_boot_timeout_of_zero_or_a_negative_stream_is_refused(bad: dict) -> None:
    with pytest.raises(ValueError, match=r"^boot_timeout_ns must be > 0 and stream_frames_per_cycle >= 0$"):
        SupervisionConfig(**bad)


def test_the_smallest_settings_allowed_are_taken() -> None:
    cfg = SupervisionConfig(misses=1, frozen_repeats=1, babble_slack=0, boot_timeout_ns=1,
                            stream_frames_per_cycle=0.0, heartbeat_timeout_periods=1e-9, babble_factor=1e-9,
                            angle_limit_rad=1e-9, rate_limit_rad_s=1e-9)
    assert (cfg.misses, cfg.frozen_repeats, cfg.babble_slack, cfg.boot_timeout_ns) == (1, 1, 0, 1)


def test_a_detection_as_plain_data_keeps_node_kind_seconds_and_evidence() -> None:
    from dualarm_hil.planner.supervision import Detection

    d = Detection("JC_A1", "lost", 1_250_000_000, "why")
    assert d.as_dict() == {"node": "JC_A1", "kind": "lost", "t_s": 1.25, "detail": "why"}


def test_a_heartbeat_is_overdue_one_nanosecond_past_two_and_a_half_periods_and_not_at_them() -> None:
    sup = Supervisor(DB, CYCLE, QUIET)
    sup.decoded("HB_EEC_A", {}, 1_000_000_000)
    assert sup.check(3_500_000_000) == []  # exactly 2.5 periods since (two heartbeats missed): not yet
    found = sup.check(3_500_000_001)
    assert [(d.node, d.kind, d.detail) for d in found if d.node == "EEC_A"] == [
        ("EEC_A", "lost", "heartbeat overdue (2.50 s since the last, limit 2.5 s)")]


def test_a_heartbeat_timeout_follows_the_period_the_dbc_gives_and_the_misses_allowed() -> None:
    sup = Supervisor(variant_db(HB_EEC_A=500), CYCLE, QUIET)
    sup.decoded("HB_EEC_A", {}, 1_000_000_000)
    assert sup.check(2_250_000_000) == []  # 2.5 × 500 ms
    assert [d.detail for d in sup.check(2_250_000_001) if d.node == "EEC_A"] == [
        "heartbeat overdue (1.25 s since the last, limit 1.25 s)"]
    one = Supervisor(DB, CYCLE, SupervisionConfig(misses=10_000, boot_timeout_ns=10**15,
                                                  heartbeat_timeout_periods=1.5))
    one.decoded("HB_EEC_A", {}, 1_000_000_000)
    assert one.check(2_500_000_000) == [] and [d.node for d in one.check(2_500_000_001)] == ["EEC_A"]


def test_a_node_never_heard_is_lost_exactly_at_the_boot_timeout() -> None:
    sup = Supervisor(DB, CYCLE, SupervisionConfig(boot_timeout_ns=2_000_000_000))
    assert sup.check(1_999_999_999) == []
    found = sup.check(2_000_000_000)
    assert ("GNC", "lost", "no GNC_ATT by 2 s") in {(d.node, d.kind, d.detail) for d in found}
    assert {d.node for d in found} == {*sup.nodes, "PLANNER"}


def test_a_heartbeat_never_heard_is_lost_at_its_own_timeout_when_that_is_later_than_the_boot_timeout() -> None:
    sup = Supervisor(DB, CYCLE, SupervisionConfig(misses=10_000, boot_timeout_ns=1_000_000_000))
    for name in CYCLIC:  # every cyclic frame on time: only the missing heartbeats count
        sup.decoded(name, AT_REST, 1)
    assert [d for d in sup.check(2_499_999_999) if "heartbeat" in d.detail] == []
    assert {(d.kind, d.detail) for d in sup.check(2_500_000_000) if d.node != "PLANNER"} == {
        ("lost", "no heartbeat by 2.5 s")}


def test_a_node_never_heard_does_not_stop_the_watch_on_the_others() -> None:
    first = CYCLIC[next(iter(CYCLIC))].senders[0]  # the node of the first watched frame: never heard
    last = next(n for n in reversed(list(CYCLIC)) if CYCLIC[n].senders[0] != first)
    bus = Bus(SupervisionConfig(boot_timeout_ns=10**15))
    bus.cycle(0, skip=(first,))
    bus.cycle(1, skip=(first, last))
    found = bus.cycle(2, skip=(first, last))
    assert [(d.node, d.kind) for d in found] == [(CYCLIC[last].senders[0], "lost")]


def test_a_frame_at_the_release_instant_belongs_to_the_window_that_closes_then() -> None:
    sup = Supervisor(DB, CYCLE, SupervisionConfig(misses=1, boot_timeout_ns=10**15))
    for name in CYCLIC:
        sup.decoded(name, AT_REST, 1)  # just after the first window opened at 0
    for name in HEARTBEATS:
        sup.decoded(name, {}, 1)
    assert sup.check(RELEASE) == []
    sup.decoded("JC_TLM_A1", AT_REST, RELEASE + CYCLE)  # at the next release itself
    found = sup.check(RELEASE + CYCLE)
    assert "JC_A1" not in {d.node for d in found}  # in the closing window: not missed
    found = sup.check(RELEASE + 2 * CYCLE)
    assert [d.detail for d in found if d.node == "JC_A1"] == [
        f"JC_TLM_A1 missing for 1 cycles (last at {(RELEASE + CYCLE) / 1e9:.3f} s)"]


def test_a_silent_node_is_named_with_the_frame_and_the_cycles_it_missed() -> None:
    bus = Bus()
    for k in range(3):
        bus.cycle(k)
    bus.cycle(3, skip=("JC_TLM_A3",))
    found = bus.cycle(4, skip=("JC_TLM_A3",))
    assert [d.detail for d in found] == ["JC_TLM_A3 missing for 2 cycles (last at 0.502 s)"]


@pytest.mark.parametrize("k", [0, 5])
def test_exactly_the_frame_budget_in_any_window_is_no_babble_and_one_more_is(k: int) -> None:
    bus = Bus()
    for i in range(k):
        bus.cycle(i)
    budget = bus.sup.nodes["CAM_A"].budget
    own = 2 + (1 if k % 4 == 0 else 0)  # its two frames, and its heartbeat every fourth cycle
    assert bus.cycle(k, extra={"CAM_A_POS": budget - own}) == []
    found = bus.cycle(k + 1, extra={"CAM_A_POS": budget - own + 1 + (1 if k % 4 == 0 else 0)
                                    - (1 if (k + 1) % 4 == 0 else 0)})
    assert [(d.node, d.kind, d.detail) for d in found] == [
        ("CAM_A", "babbling", f"{budget + 1} frames in one cycle, budget {budget}")]


def test_a_frozen_counter_is_named_with_the_frame_signal_value_and_frames() -> None:
    bus = Bus()
    for k in range(5):
        bus.cycle(k)
    bus.cycle(5, counter={"JC_TLM_B5": 4})
    assert [d.detail for d in bus.cycle(6, counter={"JC_TLM_B5": 4})] == ["JC_TLM_B5.Alive stuck at 4 for 3 frames"]


def test_an_angle_exactly_at_limit_less_margin_is_out_of_limits_and_one_ulp_inside_is_not() -> None:
    cfg = SupervisionConfig()
    edge = cfg.angle_limit_rad - cfg.angle_margin_rad
    for angle, faulty in ((edge, True), (-edge, True), (math.nextafter(edge, 0.0), False)):
        bus = Bus()
        bus.cycle(0)
        found = bus.cycle(1, angle={"A4": angle})
        assert [d.detail for d in found] == ([f"angle {angle:.4f} rad at its limit ±6.2832"] if faulty else [])


def test_a_rate_one_ulp_past_its_limit_is_out_of_limits_with_the_rate_named() -> None:
    bus = Bus()
    bus.cycle(0)
    assert bus.cycle(1, rate={"B1": 0.5}) == []
    found = bus.cycle(2, rate={"B1": math.nextafter(0.5, 1.0)})
    assert [(d.node, d.detail) for d in found] == [("JC_B1", "rate 0.5000 rad/s beyond ±0.5")]


def test_every_node_lost_names_the_planner_with_its_evidence() -> None:
    bus = Bus()
    bus.cycle(0)
    every = tuple(bus.sup.nodes)
    bus.cycle(1, skip=every)
    found = bus.cycle(2, skip=every)
    assert found[-1].detail == (f"all {len(every)} nodes lost at once: the planner's own transmissions (or the "
                                "bus) failed")


def test_the_detections_of_every_release_are_kept_for_the_report() -> None:
    bus = Bus()
    bus.cycle(0)
    bus.cycle(1, skip=("JC_A1",))
    bus.cycle(2, skip=("JC_A1",))  # JC_A1 lost here
    bus.cycle(3, skip=("JC_A1",), counter={"CAM_B_ATT": 2})
    bus.cycle(4, skip=("JC_A1",), counter={"CAM_B_ATT": 2})  # CAM_B frozen here
    assert [(d.node, d.kind) for d in bus.sup.detections] == [("JC_A1", "lost"), ("CAM_B", "frozen")]
    assert bus.sup.faulty == {"JC_A1", "CAM_B"}


def test_a_message_with_no_sender_is_watched_by_no_one() -> None:
    db = variant_db('BO_ 2000 ORPHAN: 8 Vector__XXX\n BA_ "FrameClass" BO_ 2000 4;')
    assert db.get_message_by_name("ORPHAN").senders == []
    sup = Supervisor(db, CYCLE)
    assert set(sup.nodes) == set(Supervisor(DB, CYCLE).nodes)


def test_a_node_with_only_other_frames_gets_a_budget_of_one_frame_a_cycle() -> None:
    db = variant_db('BO_ 2000 TOOL_DIAG: 8 TOOL\nBA_ "FrameClass" BO_ 2000 6;')
    assert Supervisor(db, CYCLE).nodes["TOOL"].budget == math.ceil(4.0 * 1) + 4


def test_a_node_with_only_a_heartbeat_gets_a_budget_of_its_heartbeats() -> None:
    db = variant_db('BO_ 2000 HB_TOOL: 1 TOOL\nBA_ "FrameClass" BO_ 2000 5;\nBA_ "GenMsgCycleTime" BO_ 2000 100;')
    sup = Supervisor(db, CYCLE)
    assert sup.nodes["TOOL"].budget == math.ceil(4.0 * math.ceil(250 / 100)) + 4
    assert sup.nodes["TOOL"].heartbeat_period_ns == 100 * MS


def test_a_jcs_frame_budget_is_four_times_its_telemetry_and_heartbeat_plus_slack() -> None:
    quiet, streaming = Supervisor(DB, CYCLE), Supervisor(DB, CYCLE, SupervisionConfig(stream_frames_per_cycle=50))
    assert quiet.nodes["JC_A1"].budget == math.ceil(4.0 * (1 + 1)) + 4  # JC_TLM and HB each cycle at most
    assert streaming.nodes["JC_A1"].budget == math.ceil(4.0 * (1 + 50 + 1)) + 4


@pytest.mark.parametrize(("attribute_line", "period_ms"), [
    ("", 1000), ('BA_ "GenMsgCycleTime" BO_ 2000 0;', 1000), ('BA_ "GenMsgCycleTime" BO_ 2000 1;', 1)])
def test_a_heartbeat_without_a_usable_dbc_period_is_timed_on_one_second(attribute_line: str, period_ms: int) -> None:
    db = variant_db(f'BO_ 2000 HB_TOOL: 1 TOOL\nBA_ "FrameClass" BO_ 2000 5;\n{attribute_line}')
    assert Supervisor(db, CYCLE).nodes["TOOL"].heartbeat_period_ns == period_ms * MS
