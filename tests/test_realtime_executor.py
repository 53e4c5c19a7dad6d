"""The real-time executor: absolute deadlines, counted overruns, frame delivery by arrival time, the time scale."""

from __future__ import annotations

import time
import uuid

import can
import pytest

from dualarm_hil.executors.component import ComponentError
from dualarm_hil.executors.realtime import RealtimeExecutor
from dualarm_hil.realtime.clock import RunClock, check_time_scale
from dualarm_hil.realtime.timing import LoopTiming, percentile
from dualarm_hil.realtime.transport import BusPort

MS = 1_000_000


class Recorder:
    """A component that records its calls and can be told to take too long or to send."""

    def __init__(self, name: str, period_ns: int, *, phase_ns: int = 0, slow_at: frozenset[int] = frozenset(),
                 slow_ns: int = 0, send: dict[int, can.Message] | None = None) -> None:
        self.name, self.period_ns, self.phase_ns = name, period_ns, phase_ns
        self.calls: list[tuple[int, list[can.Message], int]] = []
        self.slow_at, self.slow_ns, self.send = slow_at, slow_ns, send or {}

    def step(self, t_ns: int, rx):
        self.calls.append((t_ns, list(rx), time.monotonic_ns()))
        if len(self.calls) - 1 in self.slow_at:
            time.sleep(self.slow_ns / 1e9)
        msg = self.send.get(t_ns)
        return [msg] if msg is not None else []


def clock_now(lead_ns: int = 20 * MS, scale: float = 1.0) -> RunClock:
    return RunClock(time.time_ns() + lead_ns, scale)


def test_releases_are_absolute_a_late_cycle_is_counted_not_shifted():
    clock = clock_now()
    c = Recorder("c", 5 * MS, slow_at=frozenset({3}), slow_ns=12 * MS)
    ex = RealtimeExecutor(None, clock)
    ex.add(c, can_node=False)
    stats = ex.run(until_ns=60 * MS)
    times = [t for t, _, _ in c.calls]
    assert times == [k * 5 * MS for k in range(13)]  # every release stepped, none dropped or moved
    timing = ex.timing()["c"]
    assert timing["cycles"] == 13 == stats.cycles
    assert timing["overruns"] >= 1  # the slow cycle ended after the next release
    started = [m - clock.mono_at(t) for t, _, m in c.calls]
    assert min(started) >= 0  # never before its release
    assert started[4] >= 7 * MS  # the next one waited for the slow one (12 ms from 15 ms: started at >= 27 ms)
    assert timing["lateness_us"]["max"] >= 7_000


def test_offset_delays_the_release_but_not_the_components_time():
    clock = clock_now()
    c = Recorder("jc", 5 * MS)
    ex = RealtimeExecutor(None, clock)
    ex.add(c, can_node=False, offset_ns=2 * MS)
    ex.run(until_ns=12 * MS)
    assert [t for t, _, _ in c.calls] == [0, 5 * MS, 10 * MS]
    assert all(m >= clock.mono_at(t + 2 * MS) for t, _, m in c.calls)


def test_a_frame_reaches_only_the_steps_released_after_it_arrived_and_never_its_sender():
    channel = f"rt-{uuid.uuid4().hex}"
    clock = clock_now()
    with can.Bus(interface="virtual", channel=channel) as a, can.Bus(interface="virtual", channel=channel) as b:
        port = BusPort(b, clock)
        ping = can.Message(arbitration_id=0x111, data=b"\x01", is_extended_id=False)
        sender = Recorder("sender", 2 * MS, send={4 * MS: ping})
        listener = Recorder("listener", 2 * MS)
        ex = RealtimeExecutor(port, clock)
        ex.add(sender)
        ex.add(listener)
        # a frame from another process, put on the bus while the executor waits for bus time 5 ms
        ex.run(until_ns=4 * MS)
        a.send(can.Message(arbitration_id=0x222, data=b"\x02", is_extended_id=False))
        ex.run(until_ns=12 * MS)
    got = {t: [m.arbitration_id for m in rx] for t, rx, _ in listener.calls}
    assert got[4 * MS] == []  # sent during the 4 ms release: it arrived after that release, so it waits
    assert 0x111 in got[6 * MS]  # delivered locally, as CAN broadcasts it
    assert any(0x222 in ids for ids in got.values())
    assert all(0x111 not in [m.arbitration_id for m in rx] for _, rx, _ in sender.calls)
    stamps = [m.timestamp for _, rx, _ in listener.calls for m in rx]
    assert all(0 < s < 0.05 for s in stamps), stamps  # restamped with bus time, not the wall clock


class ScriptedPort:
    """A bus port whose polls return scripted frames (bus ms, id), one batch per call, and record when they came."""

    def __init__(self, clock: RunClock, batches: list[list[tuple[int, int]]]) -> None:
        self.clock, self.batches, self.polled_at = clock, batches, []

    def poll(self) -> list[can.Message]:
        self.polled_at.append(self.clock.bus_now_ns())
        batch = self.batches.pop(0) if self.batches else []
        return [can.Message(timestamp=ms / 1e3, arbitration_id=fid, data=b"\x00", is_extended_id=False)
                for ms, fid in batch]


def test_a_prepoll_takes_frames_in_ahead_and_the_step_still_gets_exactly_those_arrived_by_its_release():
    clock = clock_now(lead_ns=50 * MS)  # time for the first release's pre-poll too
    # polls in order: pre-poll and poll of the releases at 0, 40 and 80 ms
    port = ScriptedPort(clock, [[], [], [(10, 0x201)], [(35, 0x202), (41, 0x203)], [], [(79, 0x204)]])
    ex = RealtimeExecutor(port, clock, prepoll_ns=10 * MS)  # type: ignore[arg-type]
    listener = Recorder("listener", 40 * MS)
    ex.add(listener)
    ex.run(until_ns=80 * MS)
    got = {t: [m.arbitration_id for m in rx] for t, rx, _ in listener.calls}
    # what the pre-poll took in and what the release's own poll found both reach the step; a frame stamped after
    # the release waits for the next one
    assert got == {0: [], 40 * MS: [0x201, 0x202], 80 * MS: [0x203, 0x204]}
    assert ex.prepolls == 3 and len(port.polled_at) == 6
    with pytest.raises(ValueError, match="prepoll_ns"):
        RealtimeExecutor(None, clock, prepoll_ns=-1)


def test_the_time_scale_slows_every_release_by_one_factor():
    clock = clock_now(scale=3.0)
    c = Recorder("c", 10 * MS)
    ex = RealtimeExecutor(None, clock)
    ex.add(c, can_node=False)
    ex.run(until_ns=100 * MS)
    assert [t for t, _, _ in c.calls] == [k * 10 * MS for k in range(11)]
    # bus time t is reached 3·t after the epoch: the 100 ms run cannot end before 300 ms of wall time
    assert all(m >= clock.epoch_mono_ns + 3 * t for t, _, m in c.calls)
    assert ex.timing()["c"]["period_ms"] == 30.0


def test_a_stop_request_ends_the_loop_between_releases():
    clock = clock_now()
    c = Recorder("c", 5 * MS)
    ex = RealtimeExecutor(None, clock)
    ex.add(c, can_node=False)
    stats = ex.run(should_stop=lambda: len(c.calls) >= 3)
    assert stats.stopped and len(c.calls) == 3


def test_a_failing_step_is_reported_with_the_component_and_time():
    class Bad(Recorder):
        def step(self, t_ns, rx):
            if t_ns == 10 * MS:
                raise RuntimeError("boom")
            return []

    ex = RealtimeExecutor(None, clock_now())
    ex.add(Bad("bad", 5 * MS), can_node=False)
    with pytest.raises(ComponentError, match=r"'bad' at t = 10000000 ns: step raised RuntimeError: boom"):
        ex.run(until_ns=20 * MS)


def test_add_refuses_bad_timing_duplicates_and_can_nodes_without_a_bus():
    ex = RealtimeExecutor(None, clock_now())
    with pytest.raises(ValueError, match="no bus"):
        ex.add(Recorder("a", MS))
    ex.add(Recorder("a", MS), can_node=False)
    with pytest.raises(ValueError, match="already added"):
        ex.add(Recorder("a", MS), can_node=False)
    with pytest.raises(TypeError, match="int nanoseconds"):
        ex.add(Recorder("b", 1.5), can_node=False)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="period_ns must be > 0"):
        ex.add(Recorder("c", 0), can_node=False)


def test_clock_converts_between_bus_time_and_both_system_clocks():
    epoch = time.time_ns()
    clock = RunClock(epoch, 2.0)
    assert clock.mono_at(1_000) - clock.mono_at(0) == 2_000
    assert abs(clock.bus_from_wall_s(epoch / 1e9 + 2.0) - 1_000_000_000) < 1_000  # float-second resolution
    assert abs(clock.bus_now_ns() - clock.bus_from_mono_ns(time.monotonic_ns())) < 1_000_000
    for bad in (0.5, float("inf"), "2"):
        with pytest.raises(ValueError, match="time scale"):
            check_time_scale(bad)  # type: ignore[arg-type]


def test_loop_timing_percentiles_and_overruns():
    assert percentile([], 99) == 0
    assert percentile(list(range(1, 101)), 50) == 50
    assert percentile(list(range(1, 101)), 99) == 99
    t = LoopTiming(period_wall_ns=1_000)
    t.record(0, 100, 500)  # on time
    t.record(1_000, 1_900, 2_100)  # late and finished after the next release: an overrun
    s = t.summary()
    assert s["cycles"] == 2 and s["overruns"] == 1 and s["overrun_pct"] == 50.0
    assert s["lateness_us"]["max"] == 0.9


def test_planner_jobs_time_sync_and_commands_and_the_deadline_summary_counts_misses():
    from dualarm_hil.realtime.roles import PlannerJobs
    from dualarm_hil.realtime.summary import planner_deadlines

    jobs = PlannerJobs(cycle_ns=250_000_000, compute_ns=40_000_000)
    # cycle 0: SYNC 0.2 ms late; commands on the bus 3 ms after the planning release, the step itself 2.5 ms
    jobs.observe(0, 1_000, 201_000, 300_000)
    jobs.observe(40_000_000, 10_000_000, 10_500_000, 13_000_000)
    # cycle 1: SYNC 2 ms late (a miss); commands 1 ms after release
    jobs.observe(250_000_000, 20_000_000, 22_000_000, 22_100_000)
    jobs.observe(290_000_000, 30_000_000, 30_200_000, 31_000_000)
    jobs.observe(123_000, 0, 0, 0)  # another release of the planner: neither job
    report = planner_deadlines({"jobs": [jobs.jobs[k] for k in sorted(jobs.jobs)]}, time_scale=1.0)
    assert report["cycles"] == 2 and report["missed"] == 1
    assert report["sync_lateness_us"]["max"] == 2000.0
    assert report["commands_sent_after_release_us"]["max"] == 3000.0
    assert report["planning_step_us"]["p50"] == 800.0 and report["planning_step_us"]["max"] == 2500.0


def test_loop_targets_say_which_target_a_run_missed():
    from dualarm_hil.realtime.summary import loop_targets

    jcs = {"loops": 12, "lateness_p99_us": 840.0, "overrun_pct": 0.155}
    assert loop_targets(jcs, {"cycles": 91, "missed": 0}) == {"jc_p99": True, "jc_overruns": False,
                                                             "planner_deadlines": True}
    jcs = {"loops": 12, "lateness_p99_us": 1001.0, "overrun_pct": 0.1}
    assert loop_targets(jcs, {"cycles": 91, "missed": 2}) == {"jc_p99": False, "jc_overruns": True,
                                                             "planner_deadlines": False}
    # a run with its JCs on real boards and the planner elsewhere has nothing to judge
    assert loop_targets({"loops": 0}, {"cycles": 0, "missed": None}) == {"jc_p99": None, "jc_overruns": None,
                                                                        "planner_deadlines": None}
