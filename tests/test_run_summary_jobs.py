"""The summary's ``jobs``: per component and declared job, its steps' count and duration (and lateness in real
time), built from the executors' own job timing."""

from __future__ import annotations

import pytest

from dualarm_hil.executors.timing import JobTimes, LoopTiming, job_stats
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture
from dualarm_hil.system.run_summary import job_summary

MS = 1_000_000


def test_a_job_s_entry_has_its_count_and_mean_p99_and_max_duration_in_ms():
    times = JobTimes()
    for d in [1 * MS] * 99 + [5 * MS]:
        times.record(d)
    assert times.stats() == {"count": 100, "duration_ms": {"mean": 1.04, "p99": 1.0, "max": 5.0}}
    assert job_stats([]) == {"count": 0, "duration_ms": {"mean": 0.0, "p99": 0.0, "max": 0.0}}


def test_a_real_time_job_s_entry_adds_its_lateness():
    loop = LoopTiming(10 * MS)
    loop.record(0, 2 * MS, 3 * MS)  # released at 0, 2 ms late, a 1 ms step
    loop.record(10 * MS, 10 * MS, 10 * MS + MS // 2)
    assert loop.stats() == {"count": 2, "duration_ms": {"mean": 0.75, "p99": 1.0, "max": 1.0},
                            "lateness_ms": {"p99": 2.0, "max": 2.0}}


def test_the_jobs_of_every_node_process_are_merged_and_sorted_by_component_and_job():
    a = {"PLANNER": {"sync": {"count": 1}, "plan": {"count": 1}}}
    b = {"GNC": {"report": {"count": 2}, "heartbeat": {"count": 1}}}
    jobs = job_summary(a, b)
    assert list(jobs) == ["GNC", "PLANNER"] and list(jobs["GNC"]) == ["heartbeat", "report"]
    assert list(jobs["PLANNER"]) == ["plan", "sync"]


def test_a_lockstep_summary_times_each_declared_job_of_the_planner_and_the_sensors():
    s = run_capture(RunConfig(case="dual", t_max_s=1.2)).summary
    jobs = s["jobs"]
    assert set(jobs) == {"PLANNER", "CAM_A", "CAM_B", "GNC"}
    planner = jobs["PLANNER"]
    assert set(planner) == {"sync", "plan", "heartbeat"}
    assert planner["sync"]["count"] == s["planner"]["cycles"] == 5  # SYNC at 0, 0.25, ..., 1.0 s
    assert planner["plan"]["count"] == 5 and planner["heartbeat"]["count"] == 2
    assert set(jobs["GNC"]) == {"heartbeat", "report"} and jobs["GNC"]["report"]["count"] == 5
    d = planner["plan"]["duration_ms"]
    assert 0 < d["mean"] <= d["max"] and d["p99"] <= d["max"]
    assert "lateness_ms" not in planner["plan"]  # virtual time has no lateness
    with pytest.raises(KeyError):
        s["jobs"]["JC_A1"]  # no declared jobs: every step is its one job, left out
