"""The lockstep executor: every component stepped in integer-nanosecond virtual time from one event heap.

Components are stepped at ``phase_ns + k * period_ns``, popped from a heap ordered by (time, priority,
sequence). All components due at one instant are stepped against the inputs as they were before the instant:
their received frames were delivered earlier, their latched wires were committed earlier, and what they send
or write is handed to the channel and committed only after the last of them has stepped. The results thus do
not depend on the order components were added or stepped in.

A component that declares its periodic jobs (``jobs()``, `dualarm_hil.component.Job`) is stepped at an instant of
its grid only when a job of it is due there, frames are waiting for it, or the event-driven job it scheduled
itself (``wakeup()``, `dualarm_hil.component.Wakeup`, asked after each of its steps) has come: its other steps
would only return, so they are skipped (the component promises that such a step does nothing). The steps that
do a job are timed per job, a wake-up under its own name (`LockstepExecutor.job_timing`, wall clock; virtual
time is unaffected). The executor keeps, per such component, the next instant a job of it is due or its
wake-up comes, so that an idle step costs one comparison and a look at its receive buffer.

A component that says ``coalescible = True`` (the plant) promises that its step only advances it in time: it
sends nothing, receives nothing, writes no latch of another component, and stepping it at ``t2`` after
``t1`` equals stepping it at every instant between. With ``LockstepExecutor(channel, coalesce=True)`` its steps
are then run lazily: an instant where it alone would step (every other component due there skips an idle step)
runs nothing but the channel, and the owed step, with the latches of that instant, is run just before the next
instant's first other step. The plant then integrates several 1 ms steps in one ``mj_step(nstep=k)`` call, which
is bit-identical to k calls because its controls change only at a latch after another component stepped. The
order of the steps within an instant is unchanged. What this asks of the rest: a latch's commit at an instant
where only coalescible components stepped must do nothing that a later commit does not redo (true of `Latched`,
`LatchGroup` and the plant's snapshot), and ``stop`` and ``progress`` must not read a coalescible component's
state (at such an instant it has not advanced yet). When ``run_until`` returns normally, every owed step has
been run.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from time import perf_counter_ns
from types import TracebackType
from typing import Any

import can
import numpy as np

from dualarm_hil.bus.channel import Channel
from dualarm_hil.component import (
    NEVER_NS,
    Component,
    ComponentError,
    Job,
    Wakeup,
    declared_jobs,
    wakeup_method,
    work_due,
)
from dualarm_hil.executors.latch import Latch, SupportsLatch
from dualarm_hil.executors.timing import JobTimes

#: Nanoseconds per simulated millisecond.
NS_PER_MS = 1_000_000

ProgressFn = Callable[[int], None]
StopFn = Callable[[int], bool]


@dataclass(frozen=True)
class RunStats:
    """What one ``run_until`` call did."""

    t_ns: int
    instants: int
    #: steps called (the idle steps of components with declared jobs are skipped, and counted in ``idle``)
    steps: int
    frames_sent: int
    stopped: bool
    idle: int = 0


@dataclass(eq=False)
class _Slot:
    component: Component
    name: str
    period_ns: int
    priority: int
    can_node: bool
    #: the component's declared jobs (none: every step is stepped), and the wall time of the steps doing each
    jobs: tuple[Job, ...] = ()
    times: dict[str, JobTimes] = field(default_factory=dict)
    #: the component's ``wakeup`` method (with declared jobs only), and what it said after the last step
    wakeup: Callable[[], Wakeup | None] | None = None
    wake: Wakeup | None = None
    #: with declared jobs: the next instant a job is due, and the earlier of it and the wake-up's time (a step
    #: before ``next_due`` with no frames waiting is idle)
    next_job: int = 0
    next_due: int = 0
    #: a coalescible component (``coalescible = True``, run lazily with ``coalesce=True``), and the time of the
    #: step it owes from an instant where it alone was due (None: none owed)
    coalesce: bool = False
    owed: int | None = None


@dataclass(eq=False)
class _Cohort:
    """Components with the same period, priority and next step time share one heap entry."""

    period_ns: int
    priority: int
    slots: list[_Slot]


def next_job_ns(jobs: Sequence[Job], t_ns: int) -> int:
    """The first instant at or after ``t_ns`` where one of ``jobs`` is due (`Job.due`)."""
    best = NEVER_NS
    for job in jobs:
        phase, period = job.phase_ns, job.period_ns
        at = phase if t_ns <= phase else phase + -((phase - t_ns) // period) * period
        best = min(best, at)
    return best


def _check_timing(component: Component) -> tuple[int, int]:
    name = getattr(component, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"component {component!r} needs a non-empty str name")
    period, phase = getattr(component, "period_ns", None), getattr(component, "phase_ns", None)
    for label, value in (("period_ns", period), ("phase_ns", phase)):
        if not isinstance(value, int) or isinstance(value, bool):
            raise TypeError(f"component {name!r}: {label} must be int nanoseconds, got {value!r}")
    assert isinstance(period, int) and isinstance(phase, int)
    if period <= 0:
        raise ValueError(f"component {name!r}: period_ns must be > 0, got {period}")
    if phase < 0:
        raise ValueError(f"component {name!r}: phase_ns must be >= 0, got {phase}")
    if not callable(getattr(component, "step", None)):
        raise TypeError(f"component {name!r} has no step(t_ns, rx) method")
    return period, phase


class LockstepExecutor:
    """Runs components and a channel deterministically in virtual time.

    ``channel`` is any :class:`~dualarm_hil.bus.channel.Channel` (the ideal channel or the bus model). Before
    the components due at ``t`` step, the channel settles everything before ``t`` and the deliveries at
    ``t``, so a frame delivered at ``t`` is in the ``rx`` of a step at ``t``; the frames sent at ``t`` are
    submitted once every component of the instant has stepped, and then the channel runs the rest of ``t``
    (an arbitration at ``t`` includes them).
    """

    def __init__(self, channel: Channel, *, shuffle_ties: np.random.Generator | None = None,
                 coalesce: bool = False) -> None:
        """``shuffle_ties`` (a testing aid) steps the components due at one instant in a random order;
        ``coalesce`` runs the steps of coalescible components lazily (see the module's rule)."""
        self.channel = channel
        self._shuffle = shuffle_ties
        self._coalesce = bool(coalesce)
        #: coalescible slots owing a step, and the instant whose latches are owed with them
        self._owing: list[_Slot] = []
        self._latch_owed: int | None = None
        self._heap: list[tuple[int, int, int, _Cohort]] = []
        self._slots: dict[str, _Slot] = {}
        self._latches: list[Callable[[int], object]] = []
        self._seq = 0
        self._now = 0
        self._started = False
        self._broken: BaseException | None = None

    @property
    def now_ns(self) -> int:
        """Virtual time up to which everything has been run."""
        return self._now

    @property
    def components(self) -> tuple[str, ...]:
        """Names of the components, in the order they were added."""
        return tuple(self._slots)

    def job_timing(self) -> dict[str, dict[str, dict[str, float]]]:
        """Per component with declared jobs, per job: the steps that did it, their mean and longest wall-clock
        duration [µs] (a step doing two jobs counts for both)."""
        return {s.name: {job: t.summary() for job, t in s.times.items()} for s in self._slots.values() if s.jobs}

    def job_stats(self) -> dict[str, dict[str, dict[str, Any]]]:
        """Per component with declared jobs, per job: its entry in the summary's ``jobs`` (`timing.job_stats`)."""
        return {s.name: {job: t.stats() for job, t in s.times.items()} for s in self._slots.values() if s.jobs}

    def add(
        self, component: Component, *, priority: int = 0, can_node: bool = True, receive_own: bool = False
    ) -> None:
        """Schedule ``component`` at ``phase_ns + k * period_ns`` (from the next such time once running).

        ``priority`` orders components due at the same instant (lower first) and the frames they send in
        that instant; ``can_node=False`` adds a component with no CAN port (the plant): it gets no frames
        and must return none. ``receive_own`` lets a node receive the frames it sends. A component with a
        ``jobs()`` method is stepped only where a declared job is due or frames wait (see the module's rule);
        every job must fall on its steps.
        """
        period, phase = _check_timing(component)
        jobs = declared_jobs(component, period, phase)
        if not isinstance(priority, int):
            raise TypeError(f"component {component.name!r}: priority must be int, got {priority!r}")
        if component.name in self._slots:
            raise ValueError(f"a component named {component.name!r} was already added")
        first = phase
        if self._started and first <= self._now:
            first += ((self._now - phase) // period + 1) * period
        slot = _Slot(component, component.name, period, priority, can_node, jobs,
                     {job.name: JobTimes() for job in jobs}, wakeup_method(component) if jobs else None)
        if slot.wakeup is not None:
            slot.wake = slot.wakeup()
        if jobs:
            slot.next_job = next_job_ns(jobs, first)
            slot.next_due = min(slot.next_job, slot.wake.t_ns) if slot.wake is not None else slot.next_job
        if self._coalesce and getattr(component, "coalescible", False) is True:
            if can_node or jobs:
                raise ValueError(f"component {component.name!r}: a coalescible component has no CAN port and no "
                                 "declared jobs (add it with can_node=False)")
            slot.coalesce = True
        if can_node:
            self.channel.attach(component.name, receive_own=receive_own)
        self._slots[component.name] = slot
        for t_next, _, _, cohort in self._heap:
            if t_next == first and cohort.period_ns == period and cohort.priority == priority:
                cohort.slots.append(slot)
                return
        self._push(first, _Cohort(period, priority, [slot]))

    def add_latch(self, latch: Latch | SupportsLatch) -> None:
        """Call ``latch.commit(t_ns)`` after all components due at each instant ``t_ns`` have stepped.

        An object with a ``latch()`` method instead (the plant's wires) is called the same way, without time.
        """
        commit = getattr(latch, "commit", None)
        if callable(commit):
            self._latches.append(commit)
            return
        bare = getattr(latch, "latch", None)
        if not callable(bare):
            raise TypeError(f"{latch!r} has neither commit(t_ns) nor latch()")
        self._latches.append(lambda t_ns: bare())

    def _push(self, t_ns: int, cohort: _Cohort) -> None:
        self._seq += 1
        key = self._seq
        if self._shuffle is not None:
            key += int(self._shuffle.integers(1 << 32)) << 64
        heapq.heappush(self._heap, (t_ns, cohort.priority, key, cohort))

    def run_until(
        self,
        t_end_ns: int,
        *,
        stop: StopFn | None = None,
        progress: ProgressFn | None = None,
        progress_every_ns: int = 10 * NS_PER_MS,
    ) -> RunStats:
        """Run every event at or before ``t_end_ns`` (inclusive) and return what was done.

        ``stop(t_ns)`` is asked after each processed instant; True ends the run there. ``progress(t_ns)`` is
        called each time virtual time passes a multiple of ``progress_every_ns`` and once at the end. The
        channel's log is flushed however the run ends (exception, KeyboardInterrupt); after an exception the
        executor refuses to run again, since some components of the failed instant have already stepped.
        """
        if self._broken is not None:
            raise RuntimeError("the executor stopped on an error earlier and cannot resume") from self._broken
        if not isinstance(t_end_ns, int) or t_end_ns < self._now:
            raise ValueError(f"t_end_ns must be an int >= now ({self._now} ns), got {t_end_ns!r}")
        if progress_every_ns <= 0:
            raise ValueError(f"progress_every_ns must be > 0, got {progress_every_ns}")
        self._started = True
        heap, channel, latches, shuffle = self._heap, self.channel, self._latches, self._shuffle
        take_rx = channel.take_rx
        owing = self._owing
        instants = steps = frames_sent = idle = 0
        stopped = False
        next_mark = (self._now // progress_every_ns + 1) * progress_every_ns
        try:
            while True:
                t_chan = channel.next_event_ns()
                t = heap[0][0] if heap else None
                if t is None or (t_chan is not None and t_chan < t):
                    t = t_chan
                if t is None or t > t_end_ns:
                    break
                if not heap or heap[0][0] != t:
                    channel.advance_to(t)
                else:
                    channel.settle_before(t)
                    outputs: list[tuple[int, str, Sequence[can.Message]]] = []
                    lazy: list[_Slot] = []  # coalescible slots due at t, not stepped yet
                    worked = False  # whether a component other than a coalescible one stepped at t
                    while heap and heap[0][0] == t:
                        cohort = heapq.heappop(heap)[3]
                        slots = cohort.slots
                        if shuffle is not None and len(slots) > 1:
                            slots = [slots[i] for i in shuffle.permutation(len(slots))]
                        for slot in slots:
                            if slot.coalesce:
                                lazy.append(slot)
                                steps += 1
                                continue
                            rx = take_rx(slot.name) if slot.can_node else []
                            due: tuple[str, ...] = ()
                            if slot.jobs:
                                if t >= slot.next_due:
                                    due = work_due(slot.jobs, slot.wake, t)
                                    if t >= slot.next_job:
                                        slot.next_job = next_job_ns(slot.jobs, t + 1)
                                    wake = slot.wake
                                    slot.next_due = slot.next_job if wake is None else min(slot.next_job, wake.t_ns)
                                elif not rx:
                                    idle += 1  # nothing arrived, no job due: the step would only return
                                    continue
                                if not due and not rx:
                                    idle += 1
                                    continue
                            if owing or lazy:  # the owed steps come first, in their order
                                self._run_owed(t, lazy)
                            worked = True
                            start = perf_counter_ns() if due else 0
                            try:
                                out = slot.component.step(t, rx)
                            except Exception as exc:
                                raise ComponentError(slot.name, t, f"step raised {exc!r}") from exc
                            if due:
                                took = perf_counter_ns() - start
                                for job in due:
                                    times = slot.times.get(job)
                                    if times is None:
                                        times = slot.times[job] = JobTimes()
                                    times.record(took)
                            if slot.wakeup is not None:
                                wake = slot.wake = slot.wakeup()
                                slot.next_due = slot.next_job if wake is None else min(slot.next_job, wake.t_ns)
                            steps += 1
                            if out:
                                if not isinstance(out, list | tuple) or not slot.can_node:
                                    what = "frames but has no CAN port" if not slot.can_node else repr(type(out))
                                    raise ComponentError(slot.name, t, f"step returned {what}")
                                outputs.append((slot.priority, slot.name, out))
                        self._push(t + cohort.period_ns, cohort)
                    if worked:
                        if owing or lazy:
                            self._run_owed(t, lazy)
                        if outputs:
                            outputs.sort(key=lambda item: (item[0], item[1]))
                            for _, name, frames in outputs:
                                for frame in frames:
                                    channel.submit(name, t, frame)
                                frames_sent += len(frames)
                        channel.advance_to(t)
                        for commit in latches:
                            commit(t)
                    else:  # only coalescible components were due: their steps and the latches are owed
                        if not lazy:  # nothing at all stepped (every slot idle): the latches run as before
                            self._run_owed(t, lazy)
                            channel.advance_to(t)
                            for commit in latches:
                                commit(t)
                        else:
                            channel.advance_to(t)
                            for slot in lazy:
                                if slot.owed is None:
                                    owing.append(slot)
                                slot.owed = t
                            self._latch_owed = t
                    instants += 1
                self._now = t
                if progress is not None and t >= next_mark:
                    progress(t)
                    next_mark = (t // progress_every_ns + 1) * progress_every_ns
                if stop is not None and stop(t):
                    stopped = True
                    break
            if owing:
                self._run_owed(self._now, [])
            if not stopped:
                self._now = t_end_ns
            if progress is not None:
                progress(self._now)
        except BaseException as exc:
            self._broken = exc
            raise
        finally:
            channel.flush()
        return RunStats(self._now, instants, steps, frames_sent, stopped, idle)

    def _run_owed(self, t_ns: int, lazy: list[_Slot]) -> None:
        """Run what coalescible components owe before another step at ``t_ns``: each one's step owed from earlier
        instants (one step to its last owed time covers them all) and those instants' latches at the last of
        them, then the steps ``lazy`` are due at ``t_ns`` itself (their latches come with the instant's)."""
        owing = self._owing
        if owing:
            for slot in owing:
                assert slot.owed is not None
                self._step_lazy(slot, slot.owed)
                slot.owed = None
            owing.clear()
            t_latch, self._latch_owed = self._latch_owed, None
            assert t_latch is not None
            for commit in self._latches:
                commit(t_latch)
        for slot in lazy:
            self._step_lazy(slot, t_ns)
        lazy.clear()

    @staticmethod
    def _step_lazy(slot: _Slot, t_ns: int) -> None:
        try:
            out = slot.component.step(t_ns, [])
        except Exception as exc:
            raise ComponentError(slot.name, t_ns, f"step raised {exc!r}") from exc
        if out:
            raise ComponentError(slot.name, t_ns, "step returned frames but has no CAN port")

    def close(self) -> None:
        """Flush and close the channel's log."""
        self.channel.close()

    def __enter__(self) -> LockstepExecutor:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
