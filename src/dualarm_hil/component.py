"""The contract between components and executors: components own no clock, executors own time."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import can

#: Nanoseconds per second; all component time is integer nanoseconds.
NS_PER_S = 1_000_000_000
#: An instant that never comes [ns]: a deadline not armed, no event pending (later than any run, still a
#: small int, so comparisons with it stay cheap).
NEVER_NS = 1 << 62


class ComponentError(RuntimeError):
    """A component's ``step`` raised or returned something that is not a list of frames (either executor)."""

    def __init__(self, name: str, t_ns: int, reason: str) -> None:
        super().__init__(f"component {name!r} at t = {t_ns} ns: {reason}")
        self.component = name
        self.t_ns = t_ns


@dataclass(frozen=True)
class Job:
    """One periodic job a component declares: ``name`` runs at ``phase_ns + k * period_ns`` (k >= 0).

    Like a Drake LeafSystem's periodic events, a component may say which of its steps do work and which work
    that is, instead of every caller telling them apart with ``t_ns % period`` tests of its own. A component
    declares them with an optional ``jobs()`` method returning a tuple of `Job` (see `Component`); the component
    alone decides what a job does, in ``step``. ``urgent`` marks a deadline-critical job: a process that runs its
    background releases below its real-time priority runs an urgent job's release at that priority.
    """

    name: str
    period_ns: int
    phase_ns: int = 0
    urgent: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"a job needs a non-empty str name, got {self.name!r}")
        for label, value in (("period_ns", self.period_ns), ("phase_ns", self.phase_ns)):
            if not isinstance(value, int) or isinstance(value, bool):
                raise TypeError(f"job {self.name!r}: {label} must be int nanoseconds, got {value!r}")
        if self.period_ns <= 0 or not 0 <= self.phase_ns < self.period_ns:
            raise ValueError(f"job {self.name!r}: period_ns must be > 0 and 0 <= phase_ns < period_ns, got "
                             f"{self.period_ns} and {self.phase_ns}")

    def due(self, t_ns: int) -> bool:
        """True when an instance of this job falls at ``t_ns``."""
        return t_ns >= self.phase_ns and (t_ns - self.phase_ns) % self.period_ns == 0


@dataclass(frozen=True)
class Wakeup:
    """An event-driven job a component has scheduled itself: ``name`` is due at its first step at or after ``t_ns``.

    A periodic `Job` cannot say when work follows an event: a sensor samples on the SYNC it receives and reports
    its processing latency later, whenever that SYNC came. A component with declared jobs says so with an optional
    ``wakeup()`` method returning the earliest such job it has pending (None: none), as a Drake LeafSystem tells
    its simulator its next update time. Executors ask after each of its steps (only a step changes it) and step
    it where the wake-up has come, as where a declared job is due or frames arrived.
    """

    name: str
    t_ns: int


def wakeup_method(component: object) -> Callable[[], Wakeup | None] | None:
    """The component's ``wakeup`` method (`Wakeup`), or None when it has none."""
    wakeup = getattr(component, "wakeup", None)
    if wakeup is None:
        return None
    if not callable(wakeup):
        raise TypeError(f"component {getattr(component, 'name', component)!r}: wakeup must be a method returning "
                        f"a Wakeup or None, got {wakeup!r}")
    return wakeup


def woken(wake: Wakeup | None, t_ns: int) -> bool:
    """True when a pending wake-up has come by ``t_ns``."""
    return wake is not None and wake.t_ns <= t_ns


def work_due(jobs: Iterable[Job], wake: Wakeup | None, t_ns: int) -> tuple[str, ...]:
    """What a declared-job component has to do at ``t_ns``: the names of its jobs due then, and of its wake-up if
    that has come. Both executors step such a component only where this is not empty or frames wait for it."""
    due = tuple(job.name for job in jobs_due(jobs, t_ns))
    return due + (wake.name,) if wake is not None and woken(wake, t_ns) else due


def jobs_due(jobs: Iterable[Job], t_ns: int) -> tuple[Job, ...]:
    """The jobs of ``jobs`` due at ``t_ns``, in declaration order (none: an idle step)."""
    return tuple(job for job in jobs if job.due(t_ns))


def declared_jobs(component: object, period: int, phase: int) -> tuple[Job, ...]:
    """The declared jobs of a component stepped at ``phase + k * period`` (``()`` without a ``jobs()`` method),
    each checked to be a `Job` with a name of its own whose every instant is one of the component's steps (else
    it would never be run): what both executors check on add."""
    declare = getattr(component, "jobs", None)
    if declare is None:
        return ()
    name = getattr(component, "name", component)
    if not callable(declare):
        raise TypeError(f"component {name!r}: jobs must be a method returning its Jobs, got {declare!r}")
    jobs = tuple(declare())
    seen: set[str] = set()
    for job in jobs:
        if not isinstance(job, Job):
            raise TypeError(f"component {name!r}: jobs() must return Job records, got {job!r}")
        if job.name in seen:
            raise ValueError(f"component {name!r} declares job {job.name!r} twice")
        seen.add(job.name)
        if job.period_ns % period or job.phase_ns < phase or (job.phase_ns - phase) % period:
            raise ValueError(f"component {name!r}: job {job.name!r} ({job.phase_ns} + k * {job.period_ns} ns) is "
                             f"not on the component's steps ({phase} + k * {period} ns)")
    return jobs


@runtime_checkable
class Component(Protocol):
    """A node of the emulated system (plant, JC firmware, planner, sensor, controller).

    The executor calls ``step(t_ns, rx)`` at ``phase_ns + k * period_ns`` with every CAN frame delivered to the
    node since its previous step (in delivery order) and sends the frames it returns. ``step`` must not read any
    clock nor draw randomness from anything but a generator handed to the component at construction.

    A component may also have a ``jobs() -> tuple[Job, ...]`` method declaring its periodic jobs (every instant
    of a job is one of its step instants; a step may do several jobs, or none and only take in frames): who
    times, schedules or prioritises its steps asks which jobs a step at ``t_ns`` does (`jobs_due`) instead of
    repeating the component's own phase tests. Without one, every step is the component's single job. A
    component with declared jobs may also have a ``wakeup() -> Wakeup | None`` method: the event-driven job it has
    scheduled itself (`Wakeup`). Such a component promises that a step with no frames, no job due and no wake-up
    come does nothing, so both executors skip it.
    """

    name: str
    period_ns: int
    phase_ns: int

    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """Advance the component to time ``t_ns`` given the frames received, and return the frames to send."""
        ...


def seconds(t_ns: int) -> float:
    """Integer nanoseconds to float seconds (for physics and logs only, never for scheduling)."""
    return t_ns / NS_PER_S


def ns(t_s: float) -> int:
    """Float seconds to integer nanoseconds, rounded to the nearest nanosecond."""
    return int(round(t_s * NS_PER_S))
