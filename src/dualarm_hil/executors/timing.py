"""Loop timing of one real-time component: lateness of each release and overruns, summarised at the end.

Lateness is the wall time from a cycle's release (its absolute deadline ``epoch + k·period``) to the moment its
step started. A cycle overruns when its step finishes after the next release: it is counted, and the next cycle
still has its own absolute release (late cycles are never silently shifted). All figures are wall-clock, so with
a time scale F a period lasts F times its nominal length.
"""

from __future__ import annotations

from array import array
from typing import Any


def percentile(sorted_values: list[int] | array, q: float) -> int:
    """Nearest-rank percentile ``q`` in [0, 100] of an ascending sequence (0 for an empty one)."""
    n = len(sorted_values)
    if n == 0:
        return 0
    rank = max(1, min(n, int(-(-q * n // 100))))  # ceil(q·n / 100), at least 1
    return int(sorted_values[rank - 1])


class LoopTiming:
    """Lateness samples (ns) and overrun count of one component's loop."""

    __slots__ = ("period_wall_ns", "lateness", "durations", "overruns", "max_duration_ns", "per_second_max", "_t0")

    def __init__(self, period_wall_ns: int) -> None:
        self.period_wall_ns = int(period_wall_ns)
        self.lateness = array("q")
        #: each cycle's step duration (ns): with the lateness, whether it overran (the traces keep both)
        self.durations = array("q")
        self.overruns = 0
        self.max_duration_ns = 0
        #: The largest lateness in each wall-clock second of the loop (to tell a start-up transient from noise).
        self.per_second_max = array("q")
        self._t0: int | None = None

    def record(self, release_mono_ns: int, start_ns: int, end_ns: int) -> None:
        """One cycle: released at ``release_mono_ns``, stepped from ``start_ns`` to ``end_ns`` (monotonic ns)."""
        late = start_ns - release_mono_ns
        self.lateness.append(late)
        if self._t0 is None:
            self._t0 = release_mono_ns
        sec = (release_mono_ns - self._t0) // 1_000_000_000
        per_s = self.per_second_max
        while len(per_s) <= sec:
            per_s.append(0)
        if late > per_s[sec]:
            per_s[sec] = late
        if end_ns - release_mono_ns > self.period_wall_ns:
            self.overruns += 1
        d = end_ns - start_ns
        self.durations.append(d)
        if d > self.max_duration_ns:
            self.max_duration_ns = d

    @property
    def cycles(self) -> int:
        """Cycles run so far."""
        return len(self.lateness)

    def stats(self) -> dict[str, Any]:
        """The entry in the summary's ``jobs`` of a job timed by this loop (`job_stats`, with lateness)."""
        return job_stats(self.durations, self.lateness)

    def summary(self) -> dict[str, Any]:
        """Cycles, lateness p50/p99/max [µs], overruns and their share [%], the longest step [µs]."""
        values = sorted(self.lateness)
        n = len(values)
        return {
            "period_ms": self.period_wall_ns / 1e6,
            "cycles": n,
            "lateness_us": {"p50": percentile(values, 50) / 1e3, "p99": percentile(values, 99) / 1e3,
                            "max": (values[-1] if n else 0) / 1e3},
            "overruns": self.overruns,
            "overrun_pct": 100.0 * self.overruns / n if n else 0.0,
            "max_step_us": self.max_duration_ns / 1e3,
            "lateness_max_by_second_us": [round(v / 1e3, 1) for v in self.per_second_max],
        }


def job_stats(durations_ns: list[int] | array, lateness_ns: list[int] | array | None = None) -> dict[str, Any]:
    """One job's entry in the summary's ``jobs`` (`dualarm_hil.system.run_summary.job_summary`): how many steps
    did it, their mean, p99 and longest duration [ms], and in real time the p99 and largest lateness [ms]."""
    durations = sorted(durations_ns)
    n = len(durations)
    out: dict[str, Any] = {"count": n, "duration_ms": {
        "mean": round(sum(durations) / n / 1e6, 4) if n else 0.0,
        "p99": percentile(durations, 99) / 1e6, "max": (durations[-1] if n else 0) / 1e6}}
    if lateness_ns is not None:
        late = sorted(lateness_ns)
        out["lateness_ms"] = {"p99": percentile(late, 99) / 1e6, "max": (late[-1] if late else 0) / 1e6}
    return out


class JobTimes:
    """Wall-clock durations of the steps that did one declared job (`dualarm_hil.component.Job`) of a component
    in lockstep, where virtual time has no lateness to measure: how many, their mean and the longest."""

    __slots__ = ("steps", "total_ns", "max_ns", "durations")

    def __init__(self) -> None:
        self.steps = 0
        self.total_ns = 0
        self.max_ns = 0
        #: each step's duration (ns), for the p99 of `stats`
        self.durations = array("q")

    def record(self, duration_ns: int) -> None:
        """One step that did the job, lasting ``duration_ns`` (wall ns)."""
        self.steps += 1
        self.total_ns += duration_ns
        self.durations.append(duration_ns)
        if duration_ns > self.max_ns:
            self.max_ns = duration_ns

    def stats(self) -> dict[str, Any]:
        """The job's entry in the summary's ``jobs`` (`job_stats`)."""
        return job_stats(self.durations)

    def summary(self) -> dict[str, Any]:
        """Steps, mean and longest duration [µs]."""
        return {"steps": self.steps, "mean_us": self.total_ns / self.steps / 1e3 if self.steps else 0.0,
                "max_us": self.max_ns / 1e3}
