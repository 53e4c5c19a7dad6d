"""Machine stalls found in the processes' lateness traces, and the loop targets judged outside them."""

from __future__ import annotations

from array import array

import numpy as np
import pytest

from dualarm_hil.realtime.diagnostics.stalls import find_stalls, hold_windows, judge_outside, load_traces, stall_report
from dualarm_hil.realtime.node_main import trace_path, write_traces

MS = 1_000_000


def loop(n, period_ns, first_ns=0, late=None, duration_ns=100_000):
    """A trace of n cycles, on time (50 µs) except ``late``: {cycle: lateness ns}."""
    lat = array("q", [50_000] * n)
    for k, v in (late or {}).items():
        lat[k] = v
    return {"lateness_ns": lat, "duration_ns": array("q", [duration_ns] * n), "first_release_ns": first_ns,
            "period_ns": period_ns}


def write(nodes, process, **loops):
    write_traces(trace_path(nodes / f"{process}.json"), loops)


def stalled_plant(n_ms, at_ms, length_ms):
    """A 1 ms plant loop stopped from ``at_ms`` for ``length_ms``: every release in it waits for the end."""
    return loop(n_ms, MS, late={k: (at_ms + length_ms - k) * MS for k in range(at_ms, at_ms + length_ms)})


def test_traces_round_trip_with_the_time_scale_applied(tmp_path):
    write(tmp_path, "jc-A1", JC_A1=loop(4, 5 * MS, first_ns=500_000, late={2: 3 * MS}))
    (t,) = load_traces(tmp_path, time_scale=2.0)
    assert (t.process, t.name, t.period_wall_ns) == ("jc-A1", "JC_A1", 10 * MS)
    assert t.release_ns.tolist() == [1 * MS, 11 * MS, 21 * MS, 31 * MS]
    assert t.lateness_ns[2] == 3 * MS and t.duration_ns.tolist() == [100_000] * 4


def test_a_window_is_a_stall_only_when_every_process_was_held_at_once(tmp_path):
    write(tmp_path, "plant", plant=stalled_plant(200, 100, 30))
    write(tmp_path, "jc-A1", JC_A1=loop(40, 5 * MS, late={20: 30 * MS, 21: 25 * MS}))  # released at 100 ms
    (window,) = find_stalls(load_traces(tmp_path))
    assert window[0] == pytest.approx(100 * MS, abs=0.2 * MS) and window[1] == pytest.approx(130 * MS, abs=0.2 * MS)
    write(tmp_path, "planner", PLANNER=loop(200, MS))  # one process that ran on time all along: no stall
    assert find_stalls(load_traces(tmp_path)) == []


def test_targets_outside_the_stalls_leave_out_the_cycles_it_hit_and_keep_the_others(tmp_path):
    n = 4000  # 20 s of a 5 ms JC
    plant = stalled_plant(5 * n, 10_000, 40)  # the whole machine stops for 40 ms at 10 s
    jc_late = {2000 + k: (40 - 5 * k) * MS for k in range(8)}  # the JC's releases inside the stall overrun
    write(tmp_path, "plant", plant=plant)
    write(tmp_path, "jc-A1", JC_A1=loop(n, 5 * MS, late={**jc_late, 100: 900_000}))
    report = stall_report(load_traces(tmp_path), 1.0, None, 250 * MS, 40 * MS)
    assert report["count"] == 1 and report["longest_ms"] == pytest.approx(40, abs=5)
    assert 0 < report["jc_cycles_excluded"] <= 12
    assert report["outside"]["jc_overrun_pct"] == 0.0
    assert report["targets_outside_stalls"]["jc_overruns"] is True
    assert report["targets_outside_stalls"]["planner_deadlines"] is None  # no planner in this run

    own = {3000 + 10 * k: 6 * MS for k in range(6)}  # six misses of its own, later, with no stall: 0.15 %
    write(tmp_path, "jc-A2", JC_A2=loop(n, 5 * MS, late={**jc_late, **own}))
    report = stall_report(load_traces(tmp_path), 1.0, None, 250 * MS, 40 * MS)
    assert report["outside"]["jc_overrun_pct"] == pytest.approx(600 / (n - 10), rel=0.05)
    assert report["targets_outside_stalls"]["jc_overruns"] is False


def test_planner_deadlines_missed_in_a_stall_are_left_out_and_the_others_counted(tmp_path):
    write(tmp_path, "plant", plant=stalled_plant(2000, 1040, 30))  # stops at the planning release of cycle 4
    write(tmp_path, "planner", PLANNER=loop(2000, MS, late={1040 + k: (30 - k) * MS for k in range(30)}))
    ok, late_cmd = [100_000, 2 * MS, 1_900_000], [100_000, 31 * MS, 30 * MS]
    planner = {"jobs": [ok, ok, [3 * MS, 2 * MS, 1_900_000], ok, late_cmd, ok], "job_cycles": [0, 1, 2, 3, 4, 5]}
    report = stall_report(load_traces(tmp_path), 1.0, planner, 250 * MS, 40 * MS)
    assert report["planner_cycles_excluded"] == 1
    assert report["outside"]["planner_missed"] == 1  # cycle 2's late SYNC: no stall then
    assert report["targets_outside_stalls"]["planner_deadlines"] is False
    assert np.isclose(report["windows"][0][0], 1.040, atol=1e-3)


def test_a_loops_holds_are_its_late_releases_merged_where_they_overlap():
    # 1 ms releases; cycles 3-5 wait for one 4 ms stop (3, 2, 1 ms late), cycle 9 alone 1.5 ms
    release = np.arange(12, dtype=np.int64) * MS
    late = np.full(12, 50_000, dtype=np.int64)
    late[3:6] = [3 * MS, 2 * MS, 1 * MS]
    late[9] = 1_500_000
    assert hold_windows(release, late, threshold_ns=900_000) == [(3 * MS, 6 * MS), (9 * MS, 10_500_000)]
    assert hold_windows(release, late, threshold_ns=5 * MS) == []


def test_targets_judged_outside_given_windows_exclude_only_the_cycles_they_hit(tmp_path):
    # one JC held 8 ms at 500 ms (one overrun): inside a window found elsewhere (a probe) it is excused
    write(tmp_path, "jc-A1", JC_A1=loop(1000, 5 * MS, late={100: 8 * MS, 101: 3 * MS}))
    traces = load_traces(tmp_path)
    strict = judge_outside(traces, [], None, 250 * MS, 40 * MS, 1.0)
    assert strict["outside"]["jc_overrun_pct"] == pytest.approx(0.1) and strict["jc_cycles_excluded"] == 0
    assert strict["targets"]["jc_overruns"] is True  # 0.1 % is within the budget
    excused = judge_outside(traces, [(500 * MS, 508 * MS)], None, 250 * MS, 40 * MS, 1.0)
    assert excused["outside"]["jc_overrun_pct"] == 0.0
    assert excused["jc_cycles_excluded"] == 4  # 495..513 ms (widened by 5 ms): releases 495, 500, 505, 510
    assert excused["outside"]["planner_missed"] is None and excused["targets"]["planner_deadlines"] is None


def test_a_missing_frame_is_explained_only_where_its_sender_answered_after_the_next_sync():
    """EEC_A (5 ms loop) answers each SYNC at its first release; cycle [0, 250 ms) lacks its frame."""
    from dualarm_hil.realtime.diagnostics.stalls import Trace, unexplained_missing

    def eec(late_ns: int) -> Trace:
        release = np.arange(0, 500_000_000, 5_000_000, dtype=np.int64)
        lateness = np.zeros_like(release)
        lateness[0] = late_ns  # its answer to the SYNC at 0
        return Trace("sensors", "EEC_A", release, lateness, np.zeros_like(release), 5_000_000)

    epoch = 1_000_000_000_000_000_000
    cycles = [(epoch / 1e9, epoch / 1e9 + 0.25, {"GRIPPER_STATUS_A"})]
    senders = {"GRIPPER_STATUS_A": ["EEC_A"]}.__getitem__
    # held 251 ms: its answer started after the next SYNC, so its frame went into the next cycle
    assert unexplained_missing(cycles, [eec(251_000_000)], epoch, senders) == []
    # held 3 ms (over the stall threshold, but the answer still came in time): the frame was left out
    assert unexplained_missing(cycles, [eec(3_000_000)], epoch, senders) == [(epoch / 1e9, ["GRIPPER_STATUS_A"])]
    # another loop's hold explains nothing about EEC_A's frame
    other = eec(251_000_000)
    other = Trace("sensors", "RWC", other.release_ns, other.lateness_ns, other.duration_ns, other.period_wall_ns)
    assert unexplained_missing(cycles, [other, eec(0)], epoch, senders) == [(epoch / 1e9, ["GRIPPER_STATUS_A"])]
