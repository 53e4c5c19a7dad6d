"""The run's time base: bus time in integer ns since a common epoch, optionally slowed by a time-scale factor.

Every process of a run is handed the same epoch as a CLOCK_REALTIME instant (so processes on several machines
with synchronised clocks can share it) and converts it once to its own CLOCK_MONOTONIC, which then drives every
deadline. With a time scale F, one nanosecond of bus time lasts F nanoseconds of wall time: all clocks of the
run are slowed by the same factor, for machines that cannot keep real time.

The OS clocks are reached through a :class:`Timebase` (``SYSTEM_TIME`` in every run), so that a test can hand the
clock and the real-time executor a manual one and check their timing rules without racing the machine's load.
"""

from __future__ import annotations

import math
import time
from typing import Protocol


class Timebase(Protocol):
    """The OS clocks a run reads and sleeps on: CLOCK_MONOTONIC and CLOCK_REALTIME in ns, and a sleep."""

    def monotonic_ns(self) -> int: ...

    def time_ns(self) -> int: ...

    def sleep(self, seconds: float) -> None: ...


class SystemTime:
    """The machine's own clocks (`time.monotonic_ns`, `time.time_ns`, `time.sleep`)."""

    monotonic_ns = staticmethod(time.monotonic_ns)
    time_ns = staticmethod(time.time_ns)
    sleep = staticmethod(time.sleep)


SYSTEM_TIME: Timebase = SystemTime()


def wall_minus_monotonic_ns(samples: int = 5, timebase: Timebase = SYSTEM_TIME) -> int:
    """CLOCK_REALTIME − CLOCK_MONOTONIC in ns, from the tightest of a few back-to-back readings."""
    best: tuple[int, int] | None = None
    for _ in range(samples):
        m0 = timebase.monotonic_ns()
        w = timebase.time_ns()
        m1 = timebase.monotonic_ns()
        if best is None or m1 - m0 < best[0]:
            best = (m1 - m0, w - (m0 + m1) // 2)
    assert best is not None
    return best[1]


def check_time_scale(time_scale: float) -> float:
    """A time scale is a finite factor ≥ 1 (a run may be slowed, never sped up); raise naming the bad value."""
    if not (isinstance(time_scale, int | float) and math.isfinite(time_scale) and time_scale >= 1.0):
        raise ValueError(f"time scale must be a finite number >= 1 (1 = real time), got {time_scale!r}")
    return float(time_scale)


class RunClock:
    """Bus time of one run in this process: ``bus_ns = (monotonic − epoch) / time_scale``."""

    def __init__(self, epoch_wall_ns: int, time_scale: float = 1.0, *, timebase: Timebase = SYSTEM_TIME) -> None:
        if not isinstance(epoch_wall_ns, int) or epoch_wall_ns <= 0:
            raise ValueError(f"epoch must be a positive CLOCK_REALTIME instant in ns, got {epoch_wall_ns!r}")
        self.epoch_wall_ns = epoch_wall_ns
        self.time_scale = check_time_scale(time_scale)
        #: The OS clocks this run reads; the executor sleeps on the same.
        self.timebase = timebase
        self._offset_ns = wall_minus_monotonic_ns(timebase=timebase)
        self.epoch_mono_ns = epoch_wall_ns - self._offset_ns

    def mono_at(self, bus_ns: int) -> int:
        """The CLOCK_MONOTONIC instant (ns) at which bus time ``bus_ns`` is reached."""
        return self.epoch_mono_ns + int(round(bus_ns * self.time_scale))

    def bus_now_ns(self) -> int:
        """Bus time now (may be negative before the epoch)."""
        return int((self.timebase.monotonic_ns() - self.epoch_mono_ns) / self.time_scale)

    def bus_from_mono_ns(self, mono_ns: int) -> int:
        """Bus time of a CLOCK_MONOTONIC instant."""
        return int((mono_ns - self.epoch_mono_ns) / self.time_scale)

    def bus_from_wall_s(self, wall_s: float) -> int:
        """Bus time of a CLOCK_REALTIME timestamp in float seconds (what python-can stamps received frames with)."""
        return int((wall_s * 1e9 - self.epoch_wall_ns) / self.time_scale)

    def wall_period_ns(self, bus_period_ns: int) -> int:
        """How long a bus-time period lasts on the wall clock."""
        return int(round(bus_period_ns * self.time_scale))


def sleep_until_mono(target_ns: int, *, max_chunk_ns: int = 50_000_000) -> int:
    """Sleep until CLOCK_MONOTONIC reaches ``target_ns`` or at most ``max_chunk_ns``; return the ns still left."""
    remaining = target_ns - time.monotonic_ns()
    if remaining > 0:
        time.sleep(min(remaining, max_chunk_ns) / 1e9)
        remaining = target_ns - time.monotonic_ns()
    return max(remaining, 0)
