"""The real-time loop targets and the planner's deadlines: what a run's timing is judged against.

Per node loop lateness and overruns are measured by the executor (`dualarm_hil.executors.timing`); this judges
them: the worst JC loop (`worst`), each planner cycle's SYNC and command deadlines (`planner_deadlines`), and the
targets of issue #6 (`loop_targets`), which ``timing.targets`` holds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from dualarm_hil.executors.timing import percentile

#: A planner cycle misses its deadline when SYNC leaves more than SYNC_DEADLINE_NS after the cycle start, or the
#: commands more than COMMAND_DEADLINE_NS after the planning release (one JC tick: they still reach every JC
#: at the tick at which lockstep delivers them); both in wall time, scaled by the time scale.
SYNC_DEADLINE_NS = 1_000_000
COMMAND_DEADLINE_NS = 5_000_000


def worst(timing: dict[str, dict[str, Any]], prefix: str) -> dict[str, Any]:
    """The worst lateness p99/max and overrun share over the loops whose names start with ``prefix``."""
    loops = [t for name, t in timing.items() if name.startswith(prefix)]
    if not loops:
        return {"loops": 0}
    return {"loops": len(loops),
            "lateness_p99_us": max(t["lateness_us"]["p99"] for t in loops),
            "lateness_max_us": max(t["lateness_us"]["max"] for t in loops),
            "overrun_pct": max(t["overrun_pct"] for t in loops),
            "overruns": sum(t["overruns"] for t in loops)}


def missed_deadline(job: Sequence[int | None], time_scale: float) -> bool:
    """Whether one planner cycle's job timing (`roles.PlannerJobs`: SYNC lateness, commands on the bus after the
    planning release, the step) missed the SYNC or the command deadline."""
    sync_ns, cmd_ns = job[0], job[1]
    assert sync_ns is not None
    return sync_ns > SYNC_DEADLINE_NS * time_scale or (cmd_ns is not None and cmd_ns > COMMAND_DEADLINE_NS * time_scale)


def planner_deadlines(planner: dict[str, Any] | None, time_scale: float) -> dict[str, Any]:
    """Missed planner deadlines from the planner report's per-cycle job timing (`roles.PlannerJobs`)."""
    if not planner or "jobs" not in planner:
        return {"cycles": 0, "missed": None}
    sync_ok = SYNC_DEADLINE_NS * time_scale
    cmd_ok = COMMAND_DEADLINE_NS * time_scale
    missed = 0
    sync_late, cmd_done, cmd_step = [], [], []
    for sync_ns, cmd_ns, step_ns in planner["jobs"]:
        sync_late.append(sync_ns)
        if cmd_ns is not None:
            cmd_done.append(cmd_ns)
            cmd_step.append(step_ns)
        if missed_deadline((sync_ns, cmd_ns), time_scale):
            missed += 1
    sync_late.sort()
    cmd_done.sort()
    cmd_step.sort()

    def us(values: list[int]) -> dict[str, float]:
        return {"p50": percentile(values, 50) / 1e3, "p99": percentile(values, 99) / 1e3,
                "max": (values[-1] if values else 0) / 1e3}

    return {"cycles": len(planner["jobs"]), "missed": missed,
            "sync_deadline_us": sync_ok / 1e3, "command_deadline_us": cmd_ok / 1e3,
            "sync_lateness_us": us(sync_late), "commands_sent_after_release_us": us(cmd_done),
            "planning_step_us": us(cmd_step)}


#: The real-time loop targets (issue #6): every 200 Hz JC loop with lateness p99 ≤ 1 ms and overruns ≤ 0.1 %,
#: no missed planner deadline.
JC_P99_TARGET_US = 1000.0
JC_OVERRUN_TARGET_PCT = 0.1


def loop_targets(jcs: dict[str, Any], deadlines: dict[str, Any]) -> dict[str, bool | None]:
    """Whether the run held each loop target (None where it had no JC loops or no planner cycles)."""
    has_jcs, has_planner = bool(jcs.get("loops")), bool(deadlines.get("cycles"))
    return {"jc_p99": jcs["lateness_p99_us"] <= JC_P99_TARGET_US if has_jcs else None,
            "jc_overruns": jcs["overrun_pct"] <= JC_OVERRUN_TARGET_PCT if has_jcs else None,
            "planner_deadlines": deadlines["missed"] == 0 if has_planner else None}


def unexplained_watchdog_stops(nodes: dict[str, dict[str, Any]], cycle_ns: int, watchdog_ns: int,
                               time_scale: float) -> list[tuple[str, float]]:
    """Each JC watchdog stop, as (JC, t [s]), that no late planner explains. A JC stops on its watchdog when no
    valid command reached it for ``watchdog_ns``; on a lossless bus that needs a planner cycle in that span (and
    the cycle before it, whose commands were the last to arrive) that missed its deadline or never ran. ``nodes``
    are the run's node reports (the planner's ``jobs`` and ``job_cycles``, each JC's ``transitions``)."""
    planner = nodes.get("PLANNER") or {}
    cycles = planner.get("job_cycles", [])
    if not cycles:
        raise ValueError("no planner job timing in the node reports: nothing to judge a watchdog stop by")
    ran = set(cycles)
    late = {k for k, job in zip(cycles, planner.get("jobs", []), strict=True) if missed_deadline(job, time_scale)}
    out = []
    for name, rep in sorted(nodes.items()):
        if not name.startswith("JC_"):
            continue
        for t, _old, new, cause in rep.get("transitions", []):
            if new != "SAFE_HOLD" or cause != "watchdog":
                continue
            span = range(max((t - watchdog_ns) // cycle_ns - 1, 0), t // cycle_ns + 1)
            if not any(k in late or k not in ran for k in span):
                out.append((name, t / 1e9))
    return out
