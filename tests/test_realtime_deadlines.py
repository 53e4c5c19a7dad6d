"""A JC's watchdog stop in a real-time run is allowed only where a late planner explains it
(`deadlines.unexplained_watchdog_stops`): judged here on hand-made node reports."""

from __future__ import annotations

import pytest

from dualarm_hil.realtime.diagnostics.deadlines import COMMAND_DEADLINE_NS, unexplained_watchdog_stops

MS = 1_000_000
CYCLE = 250 * MS
WATCHDOG = 750 * MS
ON_TIME = [200_000, 3 * MS, 2 * MS]  # SYNC lateness, commands after the release, the step (ns)
LATE = [200_000, COMMAND_DEADLINE_NS + 1, 2 * MS]


def reports(jobs: dict[int, list[int]], stops: dict[str, int]) -> dict[str, dict]:
    cycles = sorted(jobs)
    nodes: dict[str, dict] = {"PLANNER": {"job_cycles": cycles, "jobs": [jobs[k] for k in cycles]}}
    for jc, t in stops.items():
        nodes[jc] = {"transitions": [[1 * 10**9, "PRE_OPERATIONAL", "OPERATIONAL", "TRACK"],
                                     [t, "OPERATIONAL", "SAFE_HOLD", "watchdog"]]}
    return nodes


def test_a_watchdog_stop_with_every_planner_cycle_on_time_is_unexplained() -> None:
    nodes = reports(dict.fromkeys(range(40), ON_TIME), {"JC_A2": 5 * 10**9})
    assert unexplained_watchdog_stops(nodes, CYCLE, WATCHDOG, 1.0) == [("JC_A2", 5.0)]


def test_a_late_or_missing_planner_cycle_in_the_watchdog_span_explains_the_stop() -> None:
    t = 5 * 10**9  # the span: cycles 16 (its commands the last that came) to 20
    for k in (16, 18, 20):
        late = dict.fromkeys(range(40), ON_TIME)
        late[k] = LATE
        assert unexplained_watchdog_stops(reports(late, {"JC_A2": t}), CYCLE, WATCHDOG, 1.0) == []
        missing = dict.fromkeys((c for c in range(40) if c != k), ON_TIME)
        assert unexplained_watchdog_stops(reports(missing, {"JC_A2": t}), CYCLE, WATCHDOG, 1.0) == []


def test_a_late_cycle_outside_the_span_does_not_explain_the_stop() -> None:
    t = 5 * 10**9
    for k in (15, 21):
        jobs = dict.fromkeys(range(40), ON_TIME)
        jobs[k] = LATE
        assert unexplained_watchdog_stops(reports(jobs, {"JC_B6": t}), CYCLE, WATCHDOG, 1.0) == [("JC_B6", 5.0)]


def test_only_watchdog_stops_are_judged_and_the_time_scale_stretches_the_deadline() -> None:
    nodes = reports(dict.fromkeys(range(40), ON_TIME), {})
    nodes["JC_A1"] = {"transitions": [[5 * 10**9, "OPERATIONAL", "SAFE_HOLD", "e-stop"]]}
    nodes["plant"] = {"transitions": [[5 * 10**9, "OPERATIONAL", "SAFE_HOLD", "watchdog"]]}
    assert unexplained_watchdog_stops(nodes, CYCLE, WATCHDOG, 1.0) == []
    slow = reports({**dict.fromkeys(range(40), ON_TIME), 18: LATE}, {"JC_A3": 5 * 10**9})
    assert unexplained_watchdog_stops(slow, CYCLE, WATCHDOG, 2.0) == [("JC_A3", 5.0)]  # late at 1x, not at 2x


def test_reports_without_the_planners_timing_cannot_judge_and_say_so() -> None:
    with pytest.raises(ValueError, match="no planner job timing"):
        unexplained_watchdog_stops({"JC_A1": {"transitions": []}}, CYCLE, WATCHDOG, 1.0)
