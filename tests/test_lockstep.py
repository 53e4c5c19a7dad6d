"""The lockstep executor: timing of steps, instant semantics, stop/progress hooks, errors and log flushing."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from dualarm_hil.bus.channel import IdealChannel
from dualarm_hil.executors.latch import Latched
from dualarm_hil.executors.lockstep import ComponentError, LockstepExecutor

MS = 1_000_000


def frame(arbitration_id: int, data: bytes = b"") -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False)


class Recorder:
    """Records every step time and the frames it received; sends ``send(t)`` frames."""

    def __init__(self, name: str, period_ns: int, phase_ns: int = 0, send=None) -> None:
        self.name, self.period_ns, self.phase_ns = name, period_ns, phase_ns
        self.steps: list[int] = []
        self.rx: list[tuple[int, int, float]] = []
        self._send = send

    def step(self, t_ns: int, rx):
        self.steps.append(t_ns)
        self.rx += [(t_ns, m.arbitration_id, m.timestamp) for m in rx]
        return self._send(t_ns) if self._send else []


def test_components_step_at_phase_plus_multiples_of_period() -> None:
    ex = LockstepExecutor(IdealChannel())
    a, b = Recorder("a", 5 * MS, 2 * MS), Recorder("b", 3 * MS)
    ex.add(a)
    ex.add(b)
    stats = ex.run_until(15 * MS)
    assert a.steps == [2 * MS, 7 * MS, 12 * MS]
    assert b.steps == [0, 3 * MS, 6 * MS, 9 * MS, 12 * MS, 15 * MS]
    assert stats.steps == 9 and stats.instants == 8 and stats.t_ns == 15 * MS and ex.now_ns == 15 * MS


def test_frame_sent_at_an_instant_is_not_seen_by_components_stepped_at_that_instant() -> None:
    ex = LockstepExecutor(IdealChannel(latency_ns=0))
    tx = Recorder("tx", MS, send=lambda t: [frame(0x100)])
    rx = Recorder("rx", MS)
    ex.add(rx)
    ex.add(tx)
    ex.run_until(3 * MS)
    # Sent at 0, 1, 2, 3 ms with zero latency: each is seen one step later, delivered at its send time.
    assert rx.rx == [(MS, 0x100, 0.0), (2 * MS, 0x100, 0.001), (3 * MS, 0x100, 0.002)]


def test_frame_delivered_exactly_at_a_step_time_is_in_that_steps_rx() -> None:
    ex = LockstepExecutor(IdealChannel(latency_ns=MS))
    ex.add(Recorder("tx", 5 * MS, send=lambda t: [frame(0x100)]))
    rx = Recorder("rx", MS)
    ex.add(rx)
    ex.run_until(6 * MS)
    assert rx.rx == [(MS, 0x100, 0.001), (6 * MS, 0x100, 0.006)]


def test_latched_wire_write_is_visible_only_after_the_instant() -> None:
    wire = Latched(0)
    seen: list[tuple[int, int]] = []

    class Writer:
        name, period_ns, phase_ns = "writer", MS, 0

        def step(self, t_ns, rx):
            wire.write(t_ns // MS + 1)
            return []

    class Reader:
        name, period_ns, phase_ns = "reader", MS, 0

        def step(self, t_ns, rx):
            seen.append((t_ns, wire.read()))
            return []

    for order in ((Writer(), Reader()), (Reader(), Writer())):
        wire.__init__(0)
        seen.clear()
        ex = LockstepExecutor(IdealChannel())
        for c in order:
            ex.add(c, can_node=False)
        ex.add_latch(wire)
        ex.run_until(3 * MS)
        assert seen == [(0, 0), (MS, 1), (2 * MS, 2), (3 * MS, 3)]


def test_priority_orders_frames_sent_in_one_instant() -> None:
    ch = IdealChannel()
    ex = LockstepExecutor(ch)
    sink = Recorder("sink", MS, phase_ns=MS)
    ex.add(Recorder("zz", MS, send=lambda t: [frame(0x1)]), priority=-1)
    ex.add(Recorder("aa", MS, send=lambda t: [frame(0x2)]), priority=0)
    ex.add(Recorder("bb", MS, send=lambda t: [frame(0x3)]), priority=-1)
    ex.add(sink)
    ex.run_until(MS)
    # priority -1 first (bb before zz by name), then aa
    assert [aid for _, aid, _ in sink.rx] == [0x3, 0x1, 0x2]


def test_stop_callable_ends_the_run_at_that_instant_and_run_resumes_later() -> None:
    ex = LockstepExecutor(IdealChannel())
    a = Recorder("a", MS)
    ex.add(a)
    stats = ex.run_until(100 * MS, stop=lambda t: t >= 4 * MS)
    assert stats.stopped and stats.t_ns == 4 * MS and a.steps[-1] == 4 * MS
    ex.run_until(6 * MS)
    assert a.steps == [k * MS for k in range(7)]


def test_split_runs_match_one_run() -> None:
    def build():
        ex = LockstepExecutor(IdealChannel(latency_ns=300_000))
        rx = Recorder("rx", 2 * MS, 1)
        ex.add(Recorder("tx", 3 * MS, send=lambda t: [frame(0x10, t.to_bytes(8, "little"))]))
        ex.add(rx)
        return ex, rx

    one, rx_one = build()
    one.run_until(30 * MS)
    split, rx_split = build()
    for t_end in (1, 7 * MS, 7 * MS, 19 * MS + 5, 30 * MS):
        split.run_until(t_end)
    assert rx_one.rx == rx_split.rx and rx_one.steps == rx_split.steps


def test_progress_is_called_each_n_simulated_ms_and_at_the_end() -> None:
    ex = LockstepExecutor(IdealChannel())
    ex.add(Recorder("a", MS))
    calls: list[int] = []
    ex.run_until(25 * MS, progress=calls.append, progress_every_ns=10 * MS)
    assert calls == [10 * MS, 20 * MS, 25 * MS]


def test_component_added_while_running_starts_at_its_next_period_time() -> None:
    ex = LockstepExecutor(IdealChannel())
    ex.add(Recorder("a", MS))
    ex.run_until(7 * MS)
    late = Recorder("late", 5 * MS, 1 * MS)
    ex.add(late)
    ex.run_until(20 * MS)
    assert late.steps == [11 * MS, 16 * MS]


@pytest.mark.parametrize(
    ("period", "phase", "message"),
    [(0, 0, "period_ns must be > 0"), (1.5, 0, "period_ns must be int"), (MS, -1, "phase_ns must be >= 0")],
)
def test_bad_component_timing_is_rejected_with_the_field_named(period, phase, message) -> None:
    ex = LockstepExecutor(IdealChannel())
    with pytest.raises((ValueError, TypeError), match=message):
        ex.add(Recorder("bad", period, phase))


def test_duplicate_component_name_is_rejected() -> None:
    ex = LockstepExecutor(IdealChannel())
    ex.add(Recorder("jc1", MS))
    with pytest.raises(ValueError, match="'jc1' was already added"):
        ex.add(Recorder("jc1", MS))


def test_component_without_can_port_must_not_send() -> None:
    ex = LockstepExecutor(IdealChannel())
    ex.add(Recorder("plant", MS, send=lambda t: [frame(0x1)]), can_node=False)
    with pytest.raises(ComponentError, match="'plant' at t = 0 ns: step returned frames but has no CAN port"):
        ex.run_until(MS)


def _failing_setup(log: Path, exc: BaseException) -> LockstepExecutor:
    ex = LockstepExecutor(IdealChannel(latency_ns=0, log=log))

    def send(t: int):
        if t == 5 * MS:
            raise exc
        return [frame(0x123, b"\x01")]

    ex.add(Recorder("node", MS, send=send))
    ex.add(Recorder("other", MS))
    return ex


def test_component_exception_names_the_component_and_flushes_the_log(tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    ex = _failing_setup(log, ZeroDivisionError("boom"))
    with pytest.raises(ComponentError, match=r"'node' at t = 5000000 ns: step raised ZeroDivisionError"):
        ex.run_until(10 * MS)
    # The file is still open (not closed by anyone) but every frame up to the failure is on disk.
    assert len(log.read_text().splitlines()) == 5
    with pytest.raises(RuntimeError, match="cannot resume"):
        ex.run_until(20 * MS)
    ex.close()


def test_keyboard_interrupt_propagates_and_flushes_the_log(tmp_path: Path) -> None:
    log = tmp_path / "run.log"
    ex = _failing_setup(log, KeyboardInterrupt())
    with pytest.raises(KeyboardInterrupt):
        ex.run_until(10 * MS)
    assert log.read_text().splitlines()[-1] == "(0.004000) vcan0 123#01 R"
    ex.close()


def test_objects_with_a_bare_latch_method_are_latched_after_each_instant() -> None:
    class PlantLike:
        def __init__(self) -> None:
            self.latched = 0

        def latch(self) -> None:
            self.latched += 1

    ex = LockstepExecutor(IdealChannel())
    ex.add(Recorder("a", 2 * MS))
    plant = PlantLike()
    ex.add_latch(plant)
    ex.run_until(10 * MS)
    assert plant.latched == 6
    with pytest.raises(TypeError, match="neither commit"):
        ex.add_latch(object())


def test_latch_group_publishes_only_written_values_in_one_commit() -> None:
    from dualarm_hil.executors.latch import LatchGroup

    group = LatchGroup()
    a, b = group.value(1.0), group.value(2.0)
    a.write(10.0)
    assert (a.read(), b.read()) == (1.0, 2.0)
    group.commit(7)
    assert (a.read(), b.read()) == (10.0, 2.0)
    assert (a.committed_at_ns, b.committed_at_ns) == (7, None)
    group.commit(8)  # nothing written: nothing changes
    assert a.committed_at_ns == 7


def test_a_declared_job_is_due_on_its_grid_alone_and_bad_declarations_are_refused() -> None:
    from dualarm_hil.component import Job, jobs_due

    sync, plan = Job("sync", 250 * MS), Job("plan", 250 * MS, 40 * MS, urgent=True)
    assert [t for t in range(0, 600 * MS, MS) if plan.due(t)] == [40 * MS, 290 * MS, 540 * MS]
    assert sync.due(0) and sync.due(500 * MS) and not sync.due(1) and not plan.due(40 * MS - 250 * MS)
    assert jobs_due((sync, plan), 290 * MS) == (plan,) and jobs_due((sync, plan), 7 * MS) == ()
    with pytest.raises(ValueError, match="non-empty str name"):
        Job("", MS)
    with pytest.raises(TypeError, match="period_ns must be int"):
        Job("x", 1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="0 <= phase_ns < period_ns"):
        Job("x", MS, MS)


class Jobbed(Recorder):
    """A Recorder that declares its jobs: ``a`` every 10 ms and ``b`` 4 ms after each."""

    def __init__(self, name: str, jobs=None) -> None:
        super().__init__(name, MS)
        from dualarm_hil.component import Job

        self._jobs = (Job("a", 10 * MS), Job("b", 10 * MS, 4 * MS)) if jobs is None else jobs

    def jobs(self):
        return self._jobs


def test_a_component_with_declared_jobs_is_stepped_at_its_job_instants_and_when_frames_wait() -> None:
    ex = LockstepExecutor(IdealChannel())
    jobbed, plain = Jobbed("jobbed"), Recorder("plain", MS)
    sender = Recorder("sender", 100 * MS, 5 * MS, send=lambda t: [frame(0x10)])
    for c in (jobbed, plain, sender):
        ex.add(c)
    stats = ex.run_until(20 * MS)
    # the frame sent at 5 ms is taken in at the next tick, 6 ms; every other tick of "jobbed" is skipped
    assert jobbed.steps == [0, 4 * MS, 6 * MS, 10 * MS, 14 * MS, 20 * MS]
    assert jobbed.rx == [(6 * MS, 0x10, 0.005)]
    assert plain.steps == [k * MS for k in range(21)]  # no declared jobs: every step, as before
    assert stats.steps == 6 + 21 + 1 and stats.idle == 21 - 6
    timing = ex.job_timing()
    assert list(timing) == ["jobbed"] and timing["jobbed"]["a"]["steps"] == 3 and timing["jobbed"]["b"]["steps"] == 2


class Echo(Jobbed):
    """A Jobbed that answers each frame it takes in 3 ms later: an event-driven job (`Wakeup`) named ``echo``."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        self.due: list[int] = []

    def step(self, t_ns: int, rx):
        super().step(t_ns, rx)
        self.due += [t_ns + 3 * MS for _ in rx]
        while self.due and self.due[0] <= t_ns:
            self.due.pop(0)
        return []

    def wakeup(self):
        from dualarm_hil.component import Wakeup

        return Wakeup("echo", self.due[0]) if self.due else None


def test_a_component_is_also_stepped_where_the_wakeup_it_scheduled_has_come() -> None:
    ex = LockstepExecutor(IdealChannel())
    echo = Echo("echo")
    sender = Recorder("sender", 100 * MS, 5 * MS, send=lambda t: [frame(0x10)])
    ex.add(echo)
    ex.add(sender)
    stats = ex.run_until(20 * MS)
    # jobs at 0, 4, 10, 14, 20; the frame taken in at 6 ms, its echo due at 9 ms (no job, no frame there)
    assert echo.steps == [0, 4 * MS, 6 * MS, 9 * MS, 10 * MS, 14 * MS, 20 * MS]
    assert stats.idle == 21 - 7
    assert ex.job_timing()["echo"]["echo"]["steps"] == 1  # timed under the wake-up's name


def test_declared_jobs_off_the_component_s_steps_or_twice_named_are_refused() -> None:
    from dualarm_hil.component import Job

    ex = LockstepExecutor(IdealChannel())
    with pytest.raises(ValueError, match="not on the component's steps"):
        ex.add(Jobbed("off-grid", (Job("a", 10 * MS, MS // 2),)))
    with pytest.raises(ValueError, match="declares job 'a' twice"):
        ex.add(Jobbed("twice", (Job("a", 10 * MS), Job("a", 20 * MS))))
    with pytest.raises(TypeError, match="must return Job records"):
        ex.add(Jobbed("bad", ("a",)))
    assert ex.components == ()
