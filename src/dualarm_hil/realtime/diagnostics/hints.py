"""Why a real-time run missed its loop targets: the hint ``run --realtime`` prints after its timing table.

The hint reads the diagnostics in ``timing``, most telling first: normal scheduling, then the probes' holds
(`probe`), then the machine's stalls (`stalls`), else the single late cycles a busy or virtual CPU has.
"""

from __future__ import annotations

from typing import Any

#: The loop targets by their key in ``timing.targets``, as a person reads them.
TARGET_LABELS = (("jc_p99", "JC lateness p99 ≤ 1 ms"), ("jc_overruns", "JC overruns ≤ 0.1 %"),
                 ("planner_deadlines", "no missed planner deadline"))


def missed_targets(timing: dict[str, Any]) -> list[str]:
    """The labels of the loop targets ``timing`` says the run missed (none held false: an empty list)."""
    targets = timing.get("targets") or {}
    return [label for key, label in TARGET_LABELS if targets.get(key) is False]


def targets_hint(timing: dict[str, Any]) -> str:
    """What the diagnostics in ``timing`` say of the missed targets: whose misses they are."""
    stalls = timing.get("stalls") or {}
    holds = timing.get("host_holds") or {}
    sched = timing.get("scheduling") or {}
    outside_ok = stalls.get("count") and all(v is not False for v in stalls["targets_outside_stalls"].values())
    outside_holds_ok = holds.get("cpus") and all(
        v is not False for v in holds["targets_outside_host_holds"].values())
    if sched.get("policy") == "SCHED_OTHER":
        return ("the loops ran under normal scheduling; the targets need SCHED_FIFO (the default where "
                "permitted: root or CAP_SYS_NICE)")
    if outside_holds_ok:
        return "they hold outside the holds the probes saw: the misses are the host's, not the schedule's"
    if holds.get("cpus"):
        return ("they are missed outside the probes' holds too: the schedule's own misses, or the CPUs coming "
                "back in slices shorter than a hold (a probe p99 well above its usual ~0.2 ms says so)")
    if outside_ok:
        return "they hold outside the machine's stalls: the misses are the host's, not the schedule's"
    return ("single late cycles match the stalls one CPU of a busy or virtual machine has "
            "(benchmarks/bench_wakeup.py measures them; --probe tells them from the schedule's own "
            "misses)")
