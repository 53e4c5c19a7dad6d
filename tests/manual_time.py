"""A manual `Timebase` for the real-time tests: its clocks move only when the code sleeps or a test says so.

With it the real-time executor's rules (absolute releases, lateness, overruns, delivery by arrival time) are
checked exactly, whatever load the machine is under: no step can be late unless the test makes it late.
"""

from __future__ import annotations


class ManualTime:
    """CLOCK_MONOTONIC and CLOCK_REALTIME that a sleep advances by exactly its length, and `advance` by hand."""

    def __init__(self, mono_ns: int = 5_000_000_000, wall_minus_mono_ns: int = 1_765_000_000_000_000_000) -> None:
        self.mono_ns = mono_ns
        self.wall_minus_mono_ns = wall_minus_mono_ns
        #: every sleep asked for, in ns
        self.sleeps: list[int] = []

    def monotonic_ns(self) -> int:
        return self.mono_ns

    def time_ns(self) -> int:
        return self.mono_ns + self.wall_minus_mono_ns

    def sleep(self, seconds: float) -> None:
        ns = max(1, int(round(seconds * 1e9)))  # a sleep always lets some time pass, as the OS's does
        self.sleeps.append(ns)
        self.mono_ns += ns

    def advance(self, ns: int) -> None:
        """Let ``ns`` of wall time pass (a step that takes that long, another process running meanwhile)."""
        self.mono_ns += ns
