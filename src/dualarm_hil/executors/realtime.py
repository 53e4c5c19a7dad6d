"""The real-time executor: the components of one OS process stepped at absolute deadlines on a python-can bus.

Each component is released at ``phase + offset + k·period`` of bus time (integer ns since the run's epoch; see
`dualarm_hil.executors.clock`), and the executor sleeps until the matching CLOCK_MONOTONIC instant. It then polls
the bus without blocking and steps every component due at that release with ``step(t_ns, rx)``: ``t_ns`` is the
release time, ``rx`` the frames that arrived (bus timestamp ≤ ``t_ns``) since its previous step. What a step
returns goes on the bus, and to the process's other components as CAN broadcasts it.

Deadlines are absolute: a late cycle is still run, is measured (lateness = start − release) and counted as an
overrun when it ends after the next release, and the next cycle keeps its own release — nothing is shifted. A
process that fell behind runs the missed releases back to back until it has caught up.

Same contract as the lockstep executor (`docs/executors.md`); unlike it, inputs are what had arrived by the
wall-clock instant, so a run is not reproducible bit for bit.

A component that declares its periodic jobs (``jobs()``, `dualarm_hil.component.Job`) is stepped, as in
lockstep, only at the releases where a job of it is due, frames arrived for it, or the wake-up it scheduled
itself (``wakeup()``, `dualarm_hil.component.Wakeup`) has come; its other releases would only return and are
skipped. The executor still wakes at each of them and takes the frames in (a frame is taken in at the first
release after its arrival, as in lockstep), so its loop's lateness is measured at every release all the same:
the traces keep one entry per release (`traces`; a skipped one with duration 0), which the stall search needs
(a process held shows at every release, not only at its jobs). Each job is timed on its own
(`RealtimeExecutor.job_timing`, a `LoopTiming` per job over the releases that do it, a wake-up under its name);
`RealtimeExecutor.urgent` says whether a release does an urgent job (the priority a process needs for it).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import can

from dualarm_hil.component import ComponentError, Job, Wakeup, declared_jobs, wakeup_method, work_due
from dualarm_hil.executors.clock import SYSTEM_TIME, RunClock, Timebase
from dualarm_hil.executors.timing import LoopTiming

#: Longest single sleep, so that a stop request is seen within this much wall time.
MAX_SLEEP_NS = 20_000_000
#: No pre-poll when the release is less than this beyond the pre-poll instant already (no idle time to use).
PREPOLL_MIN_GAP_NS = 200_000


def sleep_until(target_mono_ns: int, should_stop: Callable[[], bool], timebase: Timebase = SYSTEM_TIME) -> bool:
    """Sleep to an absolute CLOCK_MONOTONIC instant; True when asked to stop meanwhile."""
    mono, sleep = timebase.monotonic_ns, timebase.sleep
    while True:
        if should_stop():
            return True
        remaining = target_mono_ns - mono()
        if remaining <= 0:
            return False
        sleep(min(remaining, MAX_SLEEP_NS) / 1e9)


class Port(Protocol):
    """What the executor needs of a bus: a send, and a poll that never blocks and returns the frames that arrived,
    each stamped with its bus time of arrival (`dualarm_hil.realtime.transport.BusPort` on python-can)."""

    def send(self, msg: can.Message) -> None: ...

    def poll(self) -> list[can.Message]: ...


@dataclass(eq=False)
class _Slot:
    component: Any
    name: str
    period_ns: int
    first_ns: int
    offset_ns: int
    priority: int
    can_node: bool
    timing: LoopTiming
    after_step: Callable[[int, int, int, int], None] | None = None
    #: the component's declared jobs, and the timing of the releases that do each
    jobs: tuple[Job, ...] = ()
    job_timing: dict[str, LoopTiming] = field(default_factory=dict)
    #: the component's ``wakeup`` method (with declared jobs only), and what it said after the last step
    wakeup: Callable[[], Wakeup | None] | None = None
    wake: Wakeup | None = None
    inbox: list[can.Message] = field(default_factory=list)
    k: int = 0

    def take(self, t_ns: int) -> list[can.Message]:
        """Frames that had arrived by bus time ``t_ns``, in arrival order; later ones wait for the next step."""
        inbox = self.inbox
        if not inbox:
            return []
        limit = t_ns / 1e9
        n = 0
        for msg in inbox:
            if msg.timestamp > limit:
                break
            n += 1
        if n == len(inbox):
            self.inbox = []
            return inbox
        taken = inbox[:n]
        del inbox[:n]
        return taken


@dataclass(frozen=True)
class RealtimeStats:
    """What one ``run`` did: the last release stepped, cycles, frames sent, and whether it was asked to stop."""

    t_ns: int
    #: releases run through, the skipped ones included (``idle``: those of components with declared jobs at
    #: which no job was due, no wake-up had come and nothing had arrived)
    cycles: int
    frames_sent: int
    stopped: bool
    idle: int = 0


class RealtimeExecutor:
    """Steps this process's components at absolute deadlines of a `RunClock`, on a bus `Port` (or no bus)."""

    def __init__(self, port: Port | None, clock: RunClock, *, prepoll_ns: int = 0) -> None:
        """``prepoll_ns`` > 0: wake that long (wall ns) before each release to take the frames in, so that the
        release's own poll finds only the last ones and the step starts on time (a CAN controller's receive
        interrupt does this work on a board); the step still gets exactly the frames that arrived by its release."""
        if prepoll_ns < 0:
            raise ValueError(f"prepoll_ns must be >= 0, got {prepoll_ns}")
        self.port = port
        self.clock = clock
        self.prepoll_ns = int(prepoll_ns)
        self.prepolls = 0
        self._slots: list[_Slot] = []
        #: per component with urgent declared jobs: its release offset and those jobs (`urgent`)
        self._urgent: list[tuple[int, tuple[Job, ...]]] = []
        self.now_ns = 0
        self.frames_sent = 0
        self.local_deliveries = 0

    def add(self, component: Any, *, priority: int = 0, can_node: bool = True, offset_ns: int = 0,
            after_step: Callable[[int, int, int, int], None] | None = None) -> None:
        """Add a component; ``offset_ns`` delays its releases without changing its time.

        The step at nominal time ``t`` (``phase + k·period``) is released at ``t + offset_ns`` and still gets
        ``step(t, rx)``, with the frames that arrived by its release: e.g. JC ticks placed between two plant
        steps, or JCs spread over their period as free-running boards are.

        ``after_step(t_ns, release_mono_ns, start_mono_ns, end_mono_ns)`` is called after each of its steps
        once the frames it returned are on the bus (to time particular jobs, e.g. the planner's commands).
        """
        name = getattr(component, "name", None)
        if not isinstance(name, str) or not name:
            raise ValueError(f"component {component!r} needs a non-empty str name")
        if any(s.name == name for s in self._slots):
            raise ValueError(f"component {name!r} is already added")
        period, phase = getattr(component, "period_ns", None), getattr(component, "phase_ns", None)
        for label, value in (("period_ns", period), ("phase_ns", phase), ("offset_ns", offset_ns)):
            if not isinstance(value, int) or isinstance(value, bool):
                raise TypeError(f"component {name!r}: {label} must be int nanoseconds, got {value!r}")
        assert isinstance(period, int) and isinstance(phase, int)
        if period <= 0 or phase < 0 or offset_ns < 0:
            raise ValueError(f"component {name!r}: period_ns must be > 0, phase_ns and offset_ns >= 0")
        if can_node and self.port is None:
            raise ValueError(f"component {name!r} is a CAN node but this executor has no bus")
        jobs = declared_jobs(component, period, phase)
        job_timing = {job.name: LoopTiming(self.clock.wall_period_ns(job.period_ns)) for job in jobs}
        urgent = tuple(job for job in jobs if job.urgent)
        if urgent:
            self._urgent.append((offset_ns, urgent))
        slot = _Slot(component, name, period, phase + offset_ns, offset_ns, priority, can_node,
                     LoopTiming(self.clock.wall_period_ns(period)), after_step, jobs, job_timing,
                     wakeup_method(component) if jobs else None)
        if slot.wakeup is not None:
            slot.wake = slot.wakeup()
        self._slots.append(slot)

    @property
    def components(self) -> list[Any]:
        """The components, in the order added."""
        return [s.component for s in self._slots]

    def timing(self) -> dict[str, dict[str, Any]]:
        """Per component: cycles, lateness p50/p99/max [µs], overruns (see `dualarm_hil.executors.timing`)."""
        return {s.name: s.timing.summary() for s in self._slots}

    def job_timing(self) -> dict[str, dict[str, dict[str, Any]]]:
        """Per component with declared jobs, per job: the `timing` summary over the releases doing that job (a
        release doing two jobs counts for both; an overrun is the job's step ending after its next release)."""
        return {s.name: {job: t.summary() for job, t in s.job_timing.items()} for s in self._slots if s.jobs}

    def job_stats(self) -> dict[str, dict[str, dict[str, Any]]]:
        """Per component with declared jobs, per job: its entry in the summary's ``jobs`` (`timing.job_stats`,
        with lateness)."""
        return {s.name: {job: t.stats() for job, t in s.job_timing.items()} for s in self._slots if s.jobs}

    @property
    def has_urgent_jobs(self) -> bool:
        """True when a component declares an urgent job: only then do this process's releases differ in the
        priority they need (`urgent`)."""
        return bool(self._urgent)

    def urgent(self, release_ns: int) -> bool:
        """True when a component releases an urgent declared job at ``release_ns`` (bus ns, offsets included):
        the process must wake for it at its own real-time priority."""
        return any(job.due(release_ns - offset) for offset, jobs in self._urgent for job in jobs)

    def traces(self) -> dict[str, dict[str, Any]]:
        """Per component, every cycle's lateness and step duration (wall ns, in release order) with the grid it was
        released on: cycle k was released at bus time ``first_release_ns + k·period_ns``. Every release has its
        entry, the ones skipped for a component with declared jobs too (duration 0, lateness to the moment the
        executor had taken the frames in and found nothing to do): how late the process was at each release."""
        return {s.name: {"lateness_ns": s.timing.lateness, "duration_ns": s.timing.durations,
                         "first_release_ns": s.first_ns, "period_ns": s.period_ns} for s in self._slots}

    def _take_in(self, port: Port) -> None:
        """Poll the bus and put what arrived in every CAN node's inbox."""
        arrivals = port.poll()
        if arrivals:
            self._deliver(arrivals)

    def _deliver(self, arrivals: Sequence[can.Message], sender: _Slot | None = None) -> None:
        for slot in self._slots:
            if slot.can_node and slot is not sender:
                slot.inbox.extend(arrivals)

    def run(self, *, until_ns: int | None = None, should_stop: Callable[[], bool] = lambda: False,
            before_wait: Callable[[int], None] | None = None) -> RealtimeStats:
        """Step every component up to its time ``until_ns`` (inclusive), or until ``should_stop()`` is true.

        ``before_wait(release)`` is called with each release before the executor sleeps towards it (e.g. to set
        the scheduling priority the release's steps need: it must hold from the wake-up on)."""
        clock, port = self.clock, self.port
        timebase = clock.timebase
        heap = [(s.first_ns + s.k * s.period_ns, s.priority, i, s) for i, s in enumerate(self._slots)]
        heapq.heapify(heap)
        cycles = idle = 0
        stopped = False
        mono = timebase.monotonic_ns
        while heap:
            release, _, _, first = heap[0]
            if until_ns is not None and release - first.offset_ns > until_ns:
                heapq.heappop(heap)  # this component is done; the others may still have steps before until_ns
                continue
            target = clock.mono_at(release)
            if before_wait is not None:
                before_wait(release)
            if self.prepoll_ns and port is not None and target - mono() > self.prepoll_ns + PREPOLL_MIN_GAP_NS:
                if sleep_until(target - self.prepoll_ns, should_stop, timebase):
                    stopped = True
                    break
                self._take_in(port)
                self.prepolls += 1
            if sleep_until(target, should_stop, timebase):
                stopped = True
                break
            due = []
            while heap and heap[0][0] == release:
                entry = heapq.heappop(heap)
                if until_ns is None or release - entry[3].offset_ns <= until_ns:
                    due.append(entry)
            if port is not None:
                self._take_in(port)
            self.now_ns = release
            for entry in due:
                slot = entry[3]
                t_ns = release - slot.offset_ns
                rx = slot.take(release) if slot.can_node else []
                jobs: tuple[str, ...] = ()
                if slot.jobs:
                    jobs = work_due(slot.jobs, slot.wake, t_ns)
                    if not jobs and not rx:  # nothing arrived, no job due: the step would only return
                        now = mono()
                        slot.timing.record(target, now, now)
                        idle += 1
                        self._next(heap, entry, slot)
                        cycles += 1
                        continue
                start = mono()
                try:
                    out = slot.component.step(t_ns, rx)
                except Exception as exc:
                    raise ComponentError(slot.name, release, f"step raised {type(exc).__name__}: {exc}") \
                        from exc
                if out:
                    self._send(slot, release, out)
                end = mono()
                slot.timing.record(target, start, end)
                for job in jobs:
                    timing = slot.job_timing.get(job)
                    if timing is None:  # a wake-up: judged against the component's own period
                        timing = slot.job_timing[job] = LoopTiming(slot.timing.period_wall_ns)
                    timing.record(target, start, end)
                if slot.wakeup is not None:
                    slot.wake = slot.wakeup()
                if slot.after_step is not None:
                    slot.after_step(t_ns, target, start, end)
                self._next(heap, entry, slot)
                cycles += 1
        return RealtimeStats(self.now_ns, cycles, self.frames_sent, stopped, idle)

    @staticmethod
    def _next(heap: list[Any], entry: tuple[Any, ...], slot: _Slot) -> None:
        """Queue the slot's next release."""
        slot.k += 1
        heapq.heappush(heap, (slot.first_ns + slot.k * slot.period_ns, slot.priority, entry[2], slot))

    def _send(self, slot: _Slot, t_ns: int, out: Any) -> None:
        if not isinstance(out, list):
            raise ComponentError(slot.name, t_ns, f"step returned {type(out).__name__}, expected a list")
        if not slot.can_node:
            raise ComponentError(slot.name, t_ns, "is not a CAN node but returned frames")
        assert self.port is not None
        for msg in out:
            if not isinstance(msg, can.Message):
                raise ComponentError(slot.name, t_ns, f"returned {type(msg).__name__}, expected can.Message")
            self.port.send(msg)
            self.frames_sent += 1
        if len(self._slots) > 1:
            stamp = self.clock.bus_now_ns() / 1e9  # as if received back from the bus now
            copies = [can.Message(timestamp=stamp, arbitration_id=m.arbitration_id, is_extended_id=m.is_extended_id,
                                  is_remote_frame=m.is_remote_frame, dlc=m.dlc, data=m.data, is_rx=True, check=False)
                      for m in out]
            self._deliver(copies, sender=slot)
            self.local_deliveries += len(out)
