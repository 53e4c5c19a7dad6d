"""What `run --realtime` prints after the run: the loop table, the stalls and which targets were not held, and why."""

from __future__ import annotations

from rich.console import Console

from dualarm_hil.cli.run_realtime import print_timing


def summary(*, policy="SCHED_FIFO", targets=None, stalls=None):
    jc = {"period_ms": 5.0, "cycles": 4515, "lateness_us": {"p50": 50, "p99": 400, "max": 9000}, "overruns": 9,
          "overrun_pct": 0.2}
    return {"bus": {"interface": "udp_multicast", "channel": "239.74.163.2", "reason": "default",
                    "frames_logged": 3624, "logs": ["bus.log"]},
            "timing": {"time_scale": 1.0, "layout": "per-node", "nodes": {"JC_A1": jc},
                       "planner_deadlines": {"cycles": 0},
                       "targets": targets or {"jc_p99": True, "jc_overruns": False, "planner_deadlines": True},
                       "scheduling": {"policy": policy}, "stalls": stalls or {"count": 0}}}


def printed(s) -> str:
    console = Console(record=True, width=200)
    print_timing(s, console)
    return console.export_text()


def test_a_miss_that_holds_outside_the_stalls_is_put_on_the_host():
    stalls = {"count": 1, "total_ms": 65.9, "longest_ms": 65.9, "windows": [[6.2, 65.9]],
              "lateness_threshold_us": 2000.0,
              "outside": {"jc_lateness_p99_us": 410, "jc_overrun_pct": 0.04, "planner_missed": 0},
              "targets_outside_stalls": {"jc_p99": True, "jc_overruns": True, "planner_deadlines": True}}
    text = printed(summary(stalls=stalls))
    assert "machine stalls: 1 windows (66 ms in all, the longest 66 ms, the first at 6.20 s bus time)" in text
    assert "loop targets not held: JC overruns ≤ 0.1 %; they hold outside the machine's stalls" in text


def test_a_miss_under_normal_scheduling_names_what_the_targets_need():
    text = printed(summary(policy="SCHED_OTHER"))
    assert "machine stalls" not in text
    assert "the loops ran under normal scheduling; the targets need SCHED_FIFO" in text


def test_a_miss_with_no_stall_to_explain_it_points_at_the_measurement_of_the_cpus():
    text = printed(summary(policy="SCHED_FIFO"))
    assert "benchmarks/bench_wakeup.py" in text and "--probe tells them" in text


def test_all_targets_held_is_said_as_such():
    text = printed(summary(targets={"jc_p99": True, "jc_overruns": True, "planner_deadlines": True}))
    assert "loop targets held" in text and "not held" not in text


def test_a_run_that_failed_before_its_processes_started_prints_no_empty_loop_table():
    s = summary(targets={"jc_p99": None, "jc_overruns": None, "planner_deadlines": None})
    s["bus"].update(frames_logged=0, logs=[])
    s["timing"]["nodes"] = {}
    text = printed(s)
    assert "no bus log (the bus was never opened)" in text and "frames logged to" not in text
    assert "real-time loops: none ran" in text and "lateness p50" not in text
    assert "loop targets" not in text
