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
              rate: dict[str, float] | None = None) -> list:
        """Cycle k: every node's frames (heartbeats each second), then the release's check."""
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
                if HEARTBEATS[name].senders[0] not in skip:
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
    hb = HEARTBEATS.pop("HB_EEC_A")
    try:
        found = [d for k in range(8, 16) for d in bus.cycle(k)]
    finally:
        HEARTBEATS["HB_EEC_A"] = hb
    assert [(d.node, d.kind) for d in found] == [("EEC_A", "lost")]
    # the last heartbeat came at 1.001 s (cycle 4): overdue at the first release more than 1.5 s later, 2.54 s
    assert found[0].t_ns == 10 * CYCLE + RELEASE and "heartbeat overdue" in found[0].detail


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
