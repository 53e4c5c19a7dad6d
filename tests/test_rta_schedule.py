"""The schedule table from DBC attributes, its bus load, and measured response times against the analysis."""

from __future__ import annotations

import can
import cantools
import numpy as np
import pytest

from dualarm_hil.bus.busmodel import BusModel
from dualarm_hil.bus.dbc import load_database
from dualarm_hil.bus.schedule import CYCLIC, EVENT, ON_SYNC, schedule_from_database
from dualarm_hil.executors.lockstep import LockstepExecutor
from dualarm_hil.system.schedule_sim import simulate_schedule

MS = 1_000_000
US = 1_000

ATTRIBUTE_DEFINITIONS = """
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ BO_  "GenMsgCycleTimeFast" INT 0 65535;
BA_DEF_ BO_  "GenMsgStartDelayTime" INT 0 65535;
BA_DEF_ BO_  "GenMsgSendType" ENUM  "Cyclic","Event","OnSync";
BA_DEF_ BO_  "FrameClass" ENUM  "EStop","Sync","Command","Measurement","Telemetry","Heartbeat";
BA_DEF_DEF_  "GenMsgCycleTime" 0;
BA_DEF_DEF_  "GenMsgCycleTimeFast" 0;
BA_DEF_DEF_  "GenMsgStartDelayTime" 0;
BA_DEF_DEF_  "GenMsgSendType" "Cyclic";
BA_DEF_DEF_  "FrameClass" "Telemetry";
"""
SEND_TYPE = {CYCLIC: 0, EVENT: 1, ON_SYNC: 2}


def make_dbc(frames: list[dict]) -> cantools.database.can.Database:
    """A DBC text with the given frames: id, name, dlc, sender, cycle [ms], type, offset [ms], fast [ms], sync."""
    nodes = sorted({f["sender"] for f in frames})
    lines = ['VERSION ""', "", "NS_ :", "    BA_DEF_", "    BA_", "    BA_DEF_DEF_", "", "BS_:", "",
             "BU_: " + " ".join(nodes), ""]
    attrs = []
    for f in frames:
        lines += [f"BO_ {f['id']} {f['name']}: {f['dlc']} {f['sender']}",
                  f' SG_ v : 0|{8 * f["dlc"] if f["dlc"] < 8 else 8}@1+ (1,0) [0|0] "" Vector__XXX', ""]
        if f.get("cycle"):
            attrs.append(f'BA_ "GenMsgCycleTime" BO_ {f["id"]} {f["cycle"]};')
        attrs.append(f'BA_ "GenMsgSendType" BO_ {f["id"]} {SEND_TYPE[f.get("type", CYCLIC)]};')
        if f.get("offset"):
            attrs.append(f'BA_ "GenMsgStartDelayTime" BO_ {f["id"]} {f["offset"]};')
        if f.get("fast"):
            attrs.append(f'BA_ "GenMsgCycleTimeFast" BO_ {f["id"]} {f["fast"]};')
        if f.get("sync"):
            attrs.append(f'BA_ "FrameClass" BO_ {f["id"]} 1;')
    text = "\n".join(lines) + ATTRIBUTE_DEFINITIONS + "\n".join(attrs) + "\n"
    return cantools.database.load_string(text, database_format="dbc", strict=True)


SMALL = [
    {"id": 1, "name": "STOP", "dlc": 1, "sender": "PLN", "type": EVENT},
    {"id": 0x80, "name": "START", "dlc": 8, "sender": "PLN", "cycle": 100, "sync": True},
    {"id": 0x100, "name": "CMD", "dlc": 8, "sender": "PLN", "cycle": 100, "offset": 3},
    {"id": 0x300, "name": "TLM", "dlc": 4, "sender": "JC", "type": ON_SYNC, "fast": 10},
    {"id": 0x700, "name": "HB", "dlc": 1, "sender": "JC", "cycle": 1000},
]


def test_schedule_reads_sender_period_offset_and_send_type_from_the_dbc() -> None:
    s = schedule_from_database(make_dbc(SMALL))
    assert s.cycle_ns == 100 * MS and s.sync_name == "START"
    rows = {f.name: (f.frame_id, f.sender, f.send_type, f.period_ns, f.offset_ns, f.cycle_locked) for f in s.frames}
    assert rows == {
        "STOP": (1, "PLN", EVENT, None, 0, False),
        "START": (0x80, "PLN", CYCLIC, 100 * MS, 0, True),
        "CMD": (0x100, "PLN", CYCLIC, 100 * MS, 3 * MS, True),
        "TLM": (0x300, "JC", ON_SYNC, 100 * MS, 0, True),
        "HB": (0x700, "JC", CYCLIC, 1000 * MS, 0, False),
    }


def test_cycle_rate_rescales_only_the_frames_on_the_planner_cycle() -> None:
    s = schedule_from_database(make_dbc(SMALL), cycle_hz=20.0)
    assert s.cycle_ns == 50 * MS
    assert {f.name: f.period_ns for f in s.frames} == {
        "STOP": None, "START": 50 * MS, "CMD": 50 * MS, "TLM": 50 * MS, "HB": 1000 * MS}
    with pytest.raises(ValueError, match="does not fit"):
        schedule_from_database(make_dbc(SMALL), cycle_hz=400.0)  # CMD's 3 ms offset in a 2.5 ms cycle
    with pytest.raises(ValueError, match=r"\(0, 1000\] Hz"):
        schedule_from_database(make_dbc(SMALL), cycle_hz=0.0)


def test_streaming_sends_frames_with_a_fast_cycle_time_at_that_rate() -> None:
    s = schedule_from_database(make_dbc(SMALL), stream=True)
    tlm = s.frame("TLM")
    assert (tlm.send_type, tlm.period_ns, tlm.cycle_locked) == (CYCLIC, 10 * MS, False)


def test_load_is_the_sum_of_worst_case_frame_times_over_periods() -> None:
    """At 1 Mbit/s: START, CMD 135 us / 100 ms; TLM 4 bytes 95 us / 100 ms; HB 1 byte 65 us / 1 s:
    (135 + 135 + 95) / 100e3 + 65 / 1e6 = 0.003650 + 0.000065 = 0.003715 (the event frame has no period)."""
    assert schedule_from_database(make_dbc(SMALL)).load(1_000_000) == pytest.approx(0.003715)


def test_onsync_frames_without_a_sync_frame_are_an_error() -> None:
    frames = [f for f in SMALL if f["name"] != "START"]
    with pytest.raises(ValueError, match="TLM is sent on SYNC but no frame has FrameClass Sync"):
        schedule_from_database(make_dbc(frames))


def test_nominal_schedule_of_the_project_dbc_loads_1_mbit_bus_under_5_percent_at_4_hz() -> None:
    s = schedule_from_database(load_database())
    assert s.cycle_ns == 250 * MS  # the DBC's SYNC cycle time: the paper's 4 Hz
    assert 0.0 < s.load(1_000_000) < 0.05
    assert all(r.schedulable for r in s.analyse(1_000_000, sync_tick_ns=5 * MS))


def _assert_measured_within_wcrt(schedule, bitrate, duration_ns, jitter_ns, tick_ns, **kw) -> dict:
    wcrt = {r.frame.name: r.wcrt_ns for r in schedule.analyse(bitrate, jitter_ns=jitter_ns, sync_tick_ns=tick_ns)}
    run = simulate_schedule(schedule, bitrate, duration_ns, jitter_ns=jitter_ns, sync_tick_ns=tick_ns, **kw)
    periodic = {f.name for f in schedule.periodic()}
    assert set(run.measured) == periodic  # every periodic frame was measured
    for name, m in run.measured.items():
        assert wcrt[name] is not None and m.max_response_ns <= wcrt[name], (name, m.max_response_ns, wcrt[name])
    return {name: (m.max_response_ns, wcrt[name]) for name, m in run.measured.items()}


def test_measured_response_times_on_the_project_schedule_stay_within_the_wcrt() -> None:
    s = schedule_from_database(load_database())
    _assert_measured_within_wcrt(s, 1_000_000, 20_000 * MS, 200 * US, 5 * MS, seed=1)
    fast = s.with_cycle(20.0)
    assert 0.3 < fast.load(250_000) < 0.5
    _assert_measured_within_wcrt(fast, 250_000, 4_000 * MS, 0, 1 * MS, seed=2, worst_case_stuffing=True)


def random_schedule(seed: int) -> list[dict]:
    """SYNC and 14 frames from 5 nodes, periods 10..50 ms or on a 10 ms SYNC: heavy load at 125 kbit/s."""
    rng = np.random.default_rng(seed)
    ids = sorted(rng.choice(np.arange(0x10, 0x7F0), 14, replace=False).tolist())
    frames = [{"id": 0x08, "name": "SYNC", "dlc": 8, "sender": "N0", "cycle": 10, "sync": True}]
    for k, fid in enumerate(ids):
        kind = rng.choice([CYCLIC, CYCLIC, ON_SYNC])
        f = {"id": fid, "name": f"F{k}", "dlc": int(rng.integers(1, 9)), "sender": f"N{rng.integers(0, 5)}",
             "type": str(kind)}
        if kind == CYCLIC:
            f["cycle"] = int(rng.choice([10, 20, 25, 50]))
        frames.append(f)
    return frames


@pytest.mark.parametrize("seed", [0, 1, 3])  # worst-case loads 0.89, 0.69, 0.77
def test_measured_response_times_on_heavily_loaded_random_schedules_stay_within_the_wcrt(seed: int) -> None:
    s = schedule_from_database(make_dbc(random_schedule(seed)))
    assert 0.6 < s.load(125_000) < 0.95
    _assert_measured_within_wcrt(s, 125_000, 2_000 * MS, 300 * US, 1 * MS, seed=seed)
    _assert_measured_within_wcrt(s, 125_000, 1_000 * MS, 0, 1 * MS, seed=seed, worst_case_stuffing=True)


class Sends:
    """Sends the given identifiers (8 zero bytes each) in the given order every 10 ms."""

    def __init__(self, name: str, ids: list[int]) -> None:
        self.name, self.period_ns, self.phase_ns, self.ids = name, 10 * MS, 0, ids

    def step(self, t_ns, rx):
        return [can.Message(arbitration_id=i, data=bytes(8), is_extended_id=False) for i in self.ids]


def test_fifo_queues_break_the_bound_that_assumes_priority_queues() -> None:
    """Negative control: node N queues two long low-priority frames before its high-priority HI. With a FIFO
    queue HI waits behind them (and behind Q's OTHER), past the WCRT the analysis gives for priority queues."""
    frames = [
        {"id": 0x20, "name": "HI", "dlc": 8, "sender": "N", "cycle": 10},
        {"id": 0x30, "name": "OTHER", "dlc": 8, "sender": "Q", "cycle": 10},
        {"id": 0x700, "name": "LO_A", "dlc": 8, "sender": "N", "cycle": 10},
        {"id": 0x701, "name": "LO_B", "dlc": 8, "sender": "N", "cycle": 10},
    ]
    s = schedule_from_database(make_dbc(frames))
    wcrt_hi = s.analyse(125_000)[0].wcrt_ns
    assert wcrt_hi == 2 * 1_080 * US  # blocked by one 135-bit frame, then its own 135 bits
    measured = {}
    for policy in ("priority", "fifo"):
        bus = BusModel(125_000, queue_policy=policy, worst_case_stuffing=True)
        ex = LockstepExecutor(bus)
        ex.add(Sends("N", [0x700, 0x701, 0x20]))
        ex.add(Sends("Q", [0x30]))
        ex.run_until(100 * MS)
        measured[policy] = bus.stats()[0x20].max_response_ns
    assert measured["priority"] <= wcrt_hi < measured["fifo"]
    assert measured["fifo"] == 4 * 1_080 * US - 3 * 8 * US  # OTHER, LO_A, LO_B, then HI
