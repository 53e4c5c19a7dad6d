"""The contract between components and executors: components own no clock, executors own time."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import can

#: Nanoseconds per second; all component time is integer nanoseconds.
NS_PER_S = 1_000_000_000


class ComponentError(RuntimeError):
    """A component's ``step`` raised or returned something that is not a list of frames (either executor)."""

    def __init__(self, name: str, t_ns: int, reason: str) -> None:
        super().__init__(f"component {name!r} at t = {t_ns} ns: {reason}")
        self.component = name
        self.t_ns = t_ns


@runtime_checkable
class Component(Protocol):
    """A node of the emulated system (plant, JC firmware, planner, sensor, controller).

    The executor calls ``step(t_ns, rx)`` at ``phase_ns + k * period_ns`` with every CAN frame delivered to the
    node since its previous step (in delivery order) and sends the frames it returns. ``step`` must not read any
    clock nor draw randomness from anything but a generator handed to the component at construction.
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
