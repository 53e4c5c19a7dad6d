"""The scheduling a real-time run picks: SCHED_FIFO by default where permitted, else normal, always said."""

from __future__ import annotations

import argparse
import os

import pytest

from dualarm_hil.cli.run_realtime import rt_priority_choice
from dualarm_hil.realtime import process
from dualarm_hil.realtime.process import DEFAULT_RT_PRIORITY, fifo_refusal, resolve_rt_priority

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops

linux_only = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no sched_setscheduler here")


def refuse_fifo(monkeypatch):
    def refuse(_pid, policy, _param):
        if policy == os.SCHED_FIFO:
            raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(process.os, "sched_setscheduler", refuse)


@linux_only
def test_auto_takes_fifo_where_permitted_and_leaves_the_caller_as_it_was():
    if fifo_refusal(DEFAULT_RT_PRIORITY + 3) is not None:
        pytest.skip("SCHED_FIFO is not permitted to this user")
    before = os.sched_getscheduler(0)
    base, line = resolve_rt_priority("auto", 3)
    assert base == DEFAULT_RT_PRIORITY
    assert line.startswith("scheduling: SCHED_FIFO 10-13 (default")
    assert os.sched_getscheduler(0) == before  # the probe undid itself


@linux_only
def test_auto_falls_back_to_normal_scheduling_and_says_why_when_fifo_is_refused(monkeypatch):
    refuse_fifo(monkeypatch)
    base, line = resolve_rt_priority("auto", 3)
    assert base is None
    assert "SCHED_OTHER" in line and "SCHED_FIFO 13 refused: Operation not permitted" in line
    assert "CAP_SYS_NICE" in line


@linux_only
def test_an_explicit_priority_that_is_refused_is_an_error_naming_it(monkeypatch):
    refuse_fifo(monkeypatch)
    with pytest.raises(ValueError, match="--rt-priority 20: SCHED_FIFO 23 refused"):
        resolve_rt_priority(20, 3)


def test_off_is_normal_scheduling_and_out_of_range_priorities_are_refused():
    assert resolve_rt_priority(None, 3)[0] is None
    assert resolve_rt_priority("off", 3)[0] is None
    for bad in (0, 97, -5):
        with pytest.raises(ValueError, match=r"1\.\.96"):
            resolve_rt_priority(bad, 3)
    with pytest.raises(ValueError, match="'auto', 'off' or an int"):
        resolve_rt_priority("fast", 3)


def test_the_command_line_takes_auto_off_or_a_number():
    assert rt_priority_choice("auto") == "auto"
    assert rt_priority_choice("OFF") is None and rt_priority_choice("none") is None
    assert rt_priority_choice("15") == 15
    with pytest.raises(argparse.ArgumentTypeError, match="expected auto, off or a priority"):
        rt_priority_choice("high")


class _Urgent:
    """A component whose ``sync`` job, every 250 ns, is urgent (``urgent=False``: the same job, not urgent)."""

    name, period_ns, phase_ns = "urgent", 1, 0

    def __init__(self, urgent: bool = True) -> None:
        self.urgent = urgent

    def jobs(self):
        from dualarm_hil.component import Job

        return (Job("sync", 250, 0, urgent=self.urgent),)

    def step(self, t_ns, rx):
        return []


def _executor_with(*components):
    from dualarm_hil.executors.clock import RunClock
    from dualarm_hil.executors.realtime import RealtimeExecutor

    ex = RealtimeExecutor(None, RunClock(1))
    for component in components:
        ex.add(component, can_node=False)
    return ex


def test_the_planner_process_runs_only_its_urgent_releases_at_its_own_priority(monkeypatch):
    from types import SimpleNamespace

    from dualarm_hil.realtime.node_main import NodeProcess

    calls = []
    monkeypatch.setattr(os, "sched_getscheduler", lambda _pid: os.SCHED_FIFO, raising=False)
    monkeypatch.setattr(os, "sched_setparam", lambda _pid, param: calls.append(param.sched_priority),
                        raising=False)
    node = NodeProcess.__new__(NodeProcess)
    node.args = SimpleNamespace(rt_priority=12, rt_priority_background=10)
    switch = node._priority_switch(_executor_with(_Urgent()))
    for release in (0, 1, 2, 250, 251):
        switch(release)
    assert calls == [10, 12, 10]  # down after SYNC, up for the next urgent release, down again
    node.args = SimpleNamespace(rt_priority=12, rt_priority_background=12)
    with pytest.raises(ValueError, match="below --rt-priority 12"):
        node._priority_switch(_executor_with(_Urgent()))
    node.args = SimpleNamespace(rt_priority=12, rt_priority_background=None)
    assert node._priority_switch(_executor_with(_Urgent())) is None


def test_a_process_whose_components_declare_no_urgent_job_keeps_every_release_at_its_own_priority(monkeypatch):
    from types import SimpleNamespace

    from dualarm_hil.realtime.node_main import NodeProcess

    monkeypatch.setattr(os, "sched_getscheduler", lambda _pid: os.SCHED_FIFO, raising=False)
    node = NodeProcess.__new__(NodeProcess)
    node.args = SimpleNamespace(rt_priority=12, rt_priority_background=10)
    # jobs, none urgent (the sensors' heartbeat): no switch, nothing runs below --rt-priority
    assert node._priority_switch(_executor_with(_Urgent(urgent=False))) is None


def test_the_planner_s_urgent_releases_come_from_its_declared_jobs_through_the_executor():
    from types import SimpleNamespace

    from dualarm_hil.planner.node import PlannerConfig, PlannerNode
    from dualarm_hil.realtime.roles import host_planner
    from dualarm_hil.robot.params import build_robot

    ms = 1_000_000
    planner = PlannerNode(build_robot("dual"), PlannerConfig(cycle_ns=125 * ms, compute_ns=30 * ms))
    hosted = host_planner(SimpleNamespace(planner=planner))
    ex = _executor_with(*(c for c, _opts in hosted.components))
    assert ex.has_urgent_jobs
    assert [t for t in range(0, 300 * ms, ms) if ex.urgent(t)] == [0, 30 * ms, 125 * ms, 155 * ms, 250 * ms,
                                                                   280 * ms]


def test_the_collector_watch_counts_collections_and_their_longest_pause():
    import gc

    from dualarm_hil.realtime.process import GcWatch

    with GcWatch() as watch:
        gc.collect()
        gc.collect(0)
    report = watch.report()
    assert report["collections"][2] >= 1 and report["collections"][0] >= 1
    assert report["max_pause_us"][2] > 0
    assert watch._callback not in gc.callbacks  # removed on exit
