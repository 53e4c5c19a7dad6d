"""The real-time executor: absolute deadlines, counted overruns, frame delivery by arrival time, the time scale.

Every test here runs the executor on a `ManualTime` timebase: its clocks move only when the executor sleeps or a
step is made to take time, so lateness, overruns and arrival order are exact and no machine load can change them.
"""

from __future__ import annotations

import time

import can
import pytest
from manual_time import ManualTime

from dualarm_hil.component import ComponentError
from dualarm_hil.executors.clock import RunClock, check_time_scale
from dualarm_hil.executors.realtime import RealtimeExecutor
from dualarm_hil.executors.timing import LoopTiming, percentile

MS = 1_000_000


class Recorder:
    """A component that records its calls (bus time, frames, monotonic start) and can take time or send."""

    def __init__(self, name: str, period_ns: int, tb: ManualTime, *, phase_ns: int = 0,
                 slow_at: frozenset[int] = frozenset(), slow_ns: int = 0, step_ns: int = 0,
                 send: dict[int, can.Message] | None = None) -> None:
        self.name, self.period_ns, self.phase_ns, self.tb = name, period_ns, phase_ns, tb
        self.calls: list[tuple[int, list[can.Message], int]] = []
        self.slow_at, self.slow_ns, self.step_ns, self.send = slow_at, slow_ns, step_ns, send or {}

    def step(self, t_ns: int, rx):
        self.calls.append((t_ns, list(rx), self.tb.monotonic_ns()))
        self.tb.advance(self.slow_ns if len(self.calls) - 1 in self.slow_at else self.step_ns)
        msg = self.send.get(t_ns)
        return [msg] if msg is not None else []


def manual_clock(lead_ns: int = 20 * MS, scale: float = 1.0) -> tuple[RunClock, ManualTime]:
    """A run clock whose epoch is ``lead_ns`` ahead, on a manual timebase."""
    tb = ManualTime()
    return RunClock(tb.time_ns() + lead_ns, scale, timebase=tb), tb


class ScriptedPort:
    """A bus port whose polls return scripted frames (bus ms, id), one batch per call, and record when they came.

    What it is sent is kept in ``sent``; nothing sent comes back (as a real port drops its own echoes)."""

    def __init__(self, clock: RunClock, batches: list[list[tuple[int, int]]]) -> None:
        self.clock, self.batches, self.polled_at = clock, batches, []
        self.sent: list[can.Message] = []

    def poll(self) -> list[can.Message]:
        self.polled_at.append(self.clock.bus_now_ns())
        batch = self.batches.pop(0) if self.batches else []
        return [can.Message(timestamp=ms / 1e3, arbitration_id=fid, data=b"\x00", is_extended_id=False)
                for ms, fid in batch]

    def send(self, msg: can.Message) -> None:
        self.sent.append(msg)


def test_releases_are_absolute_a_late_cycle_is_counted_not_shifted():
    clock, tb = manual_clock()
    c = Recorder("c", 5 * MS, tb, slow_at=frozenset({3}), slow_ns=12 * MS)
    ex = RealtimeExecutor(None, clock)
    ex.add(c, can_node=False)
    stats = ex.run(until_ns=60 * MS)
    times = [t for t, _, _ in c.calls]
    assert times == [k * 5 * MS for k in range(13)]  # every release stepped, none dropped or moved
    started = [m - clock.mono_at(t) for t, _, m in c.calls]
    # cycle 3 (15 ms) takes 12 ms, to 27 ms: the releases of 20 and 25 ms start at 27 ms, 7 and 2 ms late, back to
    # back; from 30 ms on every release starts on time again
    assert started == [0, 0, 0, 0, 7 * MS, 2 * MS] + [0] * 7
    timing = ex.timing()["c"]
    assert timing["cycles"] == 13 == stats.cycles
    assert timing["overruns"] == 2  # 15 ms ended at 27 (> 20), 20 ms ended at 27 (> 25); 25 ms ended before 30
    assert timing["lateness_us"]["max"] == 7_000


def test_offset_delays_the_release_but_not_the_components_time():
    clock, tb = manual_clock()
    c = Recorder("jc", 5 * MS, tb)
    ex = RealtimeExecutor(None, clock)
    ex.add(c, can_node=False, offset_ns=2 * MS)
    ex.run(until_ns=12 * MS)
    assert [t for t, _, _ in c.calls] == [0, 5 * MS, 10 * MS]
    assert [m for _, _, m in c.calls] == [clock.mono_at(t + 2 * MS) for t, _, _ in c.calls]


def test_a_frame_reaches_only_the_steps_released_after_it_arrived_and_never_its_sender():
    clock, tb = manual_clock()
    # polls, one per release (2 ms apart from 0): a frame of another process, stamped 5 ms, comes in at the
    # 6 ms release's poll
    port = ScriptedPort(clock, [[], [], [], [(5, 0x222)]])
    ping = can.Message(arbitration_id=0x111, data=b"\x01", is_extended_id=False)
    sender = Recorder("sender", 2 * MS, tb, step_ns=100_000, send={4 * MS: ping})  # a step takes 0.1 ms
    listener = Recorder("listener", 2 * MS, tb)
    ex = RealtimeExecutor(port, clock)  # type: ignore[arg-type]
    ex.add(sender)
    ex.add(listener)
    ex.run(until_ns=12 * MS)
    got = {t: [m.arbitration_id for m in rx] for t, rx, _ in listener.calls}
    # 0x111 is sent 0.1 ms into the 4 ms release: it arrived after that release, so the listener gets it at 6 ms,
    # then 0x222 (stamped 5 ms, polled at 6 ms), in the order they came in; 0x111 is delivered locally, as CAN
    # broadcasts it, and sent on the bus once
    assert got == {0: [], 2 * MS: [], 4 * MS: [], 6 * MS: [0x111, 0x222], 8 * MS: [], 10 * MS: [], 12 * MS: []}
    assert [m.arbitration_id for m in port.sent] == [0x111]
    # the sender hears the other process's frame, never its own
    assert {t: [m.arbitration_id for m in rx] for t, rx, _ in sender.calls if rx} == {6 * MS: [0x222]}
    stamps = {m.arbitration_id: m.timestamp for _, rx, _ in listener.calls for m in rx}
    assert stamps == {0x222: 0.005, 0x111: pytest.approx(0.0041, abs=1e-9)}  # the local copy stamped at its send


def test_a_prepoll_takes_frames_in_ahead_and_the_step_still_gets_exactly_those_arrived_by_its_release():
    clock, _ = manual_clock(lead_ns=50 * MS)  # time for the first release's pre-poll too
    # polls in order: pre-poll and poll of the releases at 0, 40 and 80 ms
    port = ScriptedPort(clock, [[], [], [(10, 0x201)], [(35, 0x202), (41, 0x203)], [], [(79, 0x204)]])
    ex = RealtimeExecutor(port, clock, prepoll_ns=10 * MS)  # type: ignore[arg-type]
    listener = Recorder("listener", 40 * MS, clock.timebase)  # type: ignore[arg-type]
    ex.add(listener)
    ex.run(until_ns=80 * MS)
    got = {t: [m.arbitration_id for m in rx] for t, rx, _ in listener.calls}
    # what the pre-poll took in and what the release's own poll found both reach the step; a frame stamped after
    # the release waits for the next one
    assert got == {0: [], 40 * MS: [0x201, 0x202], 80 * MS: [0x203, 0x204]}
    assert ex.prepolls == 3
    assert port.polled_at == [-10 * MS, 0, 30 * MS, 40 * MS, 70 * MS, 80 * MS]  # 10 ms ahead, then at the release
    with pytest.raises(ValueError, match="prepoll_ns"):
        RealtimeExecutor(None, clock, prepoll_ns=-1)


def test_no_prepoll_when_the_release_is_too_close_to_use_one():
    """A release due sooner than the pre-poll lead (+ 0.2 ms) is polled once, at the release."""
    clock, tb = manual_clock(lead_ns=5 * MS)  # the first release is 5 ms away: less than the 10 ms lead
    port = ScriptedPort(clock, [])
    ex = RealtimeExecutor(port, clock, prepoll_ns=10 * MS)  # type: ignore[arg-type]
    ex.add(Recorder("listener", 40 * MS, tb))
    ex.run(until_ns=40 * MS)
    assert ex.prepolls == 1 and port.polled_at == [0, 30 * MS, 40 * MS]


def test_the_time_scale_slows_every_release_by_one_factor():
    clock, tb = manual_clock(scale=3.0)
    c = Recorder("c", 10 * MS, tb)
    ex = RealtimeExecutor(None, clock)
    ex.add(c, can_node=False)
    ex.run(until_ns=100 * MS)
    assert [t for t, _, _ in c.calls] == [k * 10 * MS for k in range(11)]
    # bus time t is reached 3·t after the epoch: the 100 ms run ends 300 ms of wall time after it
    assert [m for _, _, m in c.calls] == [clock.epoch_mono_ns + 3 * t for t, _, _ in c.calls]
    assert ex.timing()["c"]["period_ms"] == 30.0


def test_a_stop_request_ends_the_loop_between_releases():
    clock, tb = manual_clock()
    c = Recorder("c", 5 * MS, tb)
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

    clock, tb = manual_clock()
    ex = RealtimeExecutor(None, clock)
    ex.add(Bad("bad", 5 * MS, tb), can_node=False)
    with pytest.raises(ComponentError, match=r"'bad' at t = 10000000 ns: step raised RuntimeError: boom"):
        ex.run(until_ns=20 * MS)


def test_add_refuses_bad_timing_duplicates_and_can_nodes_without_a_bus():
    clock, tb = manual_clock()
    ex = RealtimeExecutor(None, clock)
    with pytest.raises(ValueError, match="no bus"):
        ex.add(Recorder("a", MS, tb))
    ex.add(Recorder("a", MS, tb), can_node=False)
    with pytest.raises(ValueError, match="already added"):
        ex.add(Recorder("a", MS, tb), can_node=False)
    with pytest.raises(TypeError, match="int nanoseconds"):
        ex.add(Recorder("b", 1.5, tb), can_node=False)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="period_ns must be > 0"):
        ex.add(Recorder("c", 0, tb), can_node=False)


def test_clock_converts_between_bus_time_and_both_system_clocks():
    tb = ManualTime()
    epoch = tb.time_ns() + 3 * MS  # the run starts in 3 ms
    clock = RunClock(epoch, 2.0, timebase=tb)
    assert clock.epoch_mono_ns == tb.monotonic_ns() + 3 * MS
    assert clock.mono_at(1_000) - clock.mono_at(0) == 2_000
    assert abs(clock.bus_from_wall_s(epoch / 1e9 + 2.0) - 1_000_000_000) < 1_000  # float-second resolution
    assert clock.bus_now_ns() == clock.bus_from_mono_ns(tb.monotonic_ns()) == -1_500_000  # 3 ms of wall, halved
    tb.advance(5 * MS)
    assert clock.bus_now_ns() == 1 * MS
    # on the machine's own clocks the epoch is placed within a few µs of the same instant on CLOCK_MONOTONIC
    system = RunClock(time.time_ns() + 3 * MS)
    assert abs(system.epoch_mono_ns - (time.monotonic_ns() + 3 * MS)) < 1_000 * MS  # loose: a held vCPU parts two reads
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
    from dualarm_hil.component import Job
    from dualarm_hil.realtime.diagnostics.deadlines import planner_deadlines
    from dualarm_hil.realtime.roles import PlannerJobs

    jobs = PlannerJobs((Job("sync", 250_000_000, 0), Job("plan", 250_000_000, 40_000_000), Job("heartbeat", 10**9)))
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
    from dualarm_hil.realtime.diagnostics.deadlines import loop_targets

    jcs = {"loops": 12, "lateness_p99_us": 840.0, "overrun_pct": 0.155}
    assert loop_targets(jcs, {"cycles": 91, "missed": 0}) == {"jc_p99": True, "jc_overruns": False,
                                                             "planner_deadlines": True}
    jcs = {"loops": 12, "lateness_p99_us": 1001.0, "overrun_pct": 0.1}
    assert loop_targets(jcs, {"cycles": 91, "missed": 2}) == {"jc_p99": False, "jc_overruns": True,
                                                             "planner_deadlines": False}
    # a run with its JCs on real boards and the planner elsewhere has nothing to judge
    assert loop_targets({"loops": 0}, {"cycles": 0, "missed": None}) == {"jc_p99": None, "jc_overruns": None,
                                                                        "planner_deadlines": None}


class JobbedRecorder(Recorder):
    """A Recorder that declares an urgent job ``sync`` every 10 ms and a job ``plan`` 4 ms after each."""

    def jobs(self):
        from dualarm_hil.component import Job

        return (Job("sync", 10 * MS, 0, urgent=True), Job("plan", 10 * MS, 4 * MS))


def test_declared_jobs_are_timed_each_on_its_own_releases_and_say_which_releases_are_urgent():
    clock, tb = manual_clock()
    jobbed = JobbedRecorder("jobbed", MS, tb, step_ns=100_000, slow_at=frozenset({3}), slow_ns=3 * MS)
    plain = Recorder("plain", MS, tb)
    ex = RealtimeExecutor(None, clock)
    ex.add(jobbed, can_node=False, offset_ns=MS // 2)
    ex.add(plain, can_node=False)
    stats = ex.run(until_ns=20 * MS)
    # only the job releases are stepped (no frames can come: no bus); a plain component has every release
    assert [c[0] for c in jobbed.calls] == [0, 4 * MS, 10 * MS, 14 * MS, 20 * MS]
    assert [c[0] for c in plain.calls] == [k * MS for k in range(21)]
    assert stats.idle == 21 - 5 and stats.cycles == 2 * 21
    timing = ex.job_timing()
    assert list(timing) == ["jobbed"] and timing["jobbed"]["sync"]["cycles"] == 3
    plan = timing["jobbed"]["plan"]
    assert plan["cycles"] == 2 and plan["max_step_us"] == 3000.0 and plan["overruns"] == 0  # the 14 ms plan
    assert timing["jobbed"]["sync"]["max_step_us"] == 100.0
    # urgent: the sync releases, at their offset; plan is not urgent, a plain component has no jobs
    assert [t for t in range(0, 21 * MS, MS // 2) if ex.urgent(t)] == [MS // 2, 10 * MS + MS // 2,
                                                                       20 * MS + MS // 2]


def test_a_skipped_release_keeps_its_trace_entry_with_its_lateness_and_no_duration():
    clock, tb = manual_clock()
    # the 4 ms plan takes 3.2 ms: the releases of 5, 6 and 7 ms (skipped: no job) are woken late, back to back
    jobbed = JobbedRecorder("jobbed", MS, tb, step_ns=100_000, slow_at=frozenset({1}), slow_ns=3_200_000)
    ex = RealtimeExecutor(None, clock)
    ex.add(jobbed, can_node=False)
    ex.run(until_ns=10 * MS)
    trace = ex.traces()["jobbed"]
    assert len(trace["lateness_ns"]) == 11 and trace["first_release_ns"] == 0 and trace["period_ns"] == MS
    assert list(trace["duration_ns"]) == [100_000, 0, 0, 0, 3_200_000, 0, 0, 0, 0, 0, 100_000]
    assert list(trace["lateness_ns"])[4:9] == [0, 2_200_000, 1_200_000, 200_000, 0]
    # the plan and the two skipped releases woken more than a period late overran, as idle steps did before
    assert ex.timing()["jobbed"]["cycles"] == 11 and ex.timing()["jobbed"]["overruns"] == 3


class JobbedEcho(JobbedRecorder):
    """A JobbedRecorder that answers each frame it takes in 3 ms later (a `Wakeup` named ``echo``)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.due: list[int] = []

    def step(self, t_ns, rx):
        out = super().step(t_ns, rx)
        self.due += [t_ns + 3 * MS for _ in rx]
        while self.due and self.due[0] <= t_ns:
            self.due.pop(0)
        return out

    def wakeup(self):
        from dualarm_hil.component import Wakeup

        return Wakeup("echo", self.due[0]) if self.due else None


def test_a_declared_job_component_is_stepped_where_frames_arrived_or_its_wakeup_came():
    clock, tb = manual_clock()
    port = ScriptedPort(clock, [[]] * 6 + [[(5, 0x222)]])  # polled at the 6 ms release
    echo = JobbedEcho("echo", MS, tb)
    ex = RealtimeExecutor(port, clock)  # type: ignore[arg-type]
    ex.add(echo)
    ex.run(until_ns=12 * MS)
    # jobs at 0, 4, 10; the frame at 6 ms; its echo 3 ms later, at 9 ms: every other release skipped
    assert [c[0] for c in echo.calls] == [0, 4 * MS, 6 * MS, 9 * MS, 10 * MS]
    assert [m.arbitration_id for m in echo.calls[2][1]] == [0x222]
    assert ex.job_timing()["echo"]["echo"]["cycles"] == 1


def test_declared_jobs_off_a_component_s_releases_are_refused():
    from dualarm_hil.component import Job

    class OffGrid(Recorder):
        def jobs(self):
            return (Job("x", 10 * MS, MS // 2),)

    clock, tb = manual_clock()
    with pytest.raises(ValueError, match="not on the component's steps"):
        RealtimeExecutor(None, clock).add(OffGrid("off", MS, tb), can_node=False)
