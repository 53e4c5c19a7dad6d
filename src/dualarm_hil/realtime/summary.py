"""The summary of a real-time run: `dualarm_hil.system.run_summary.build_summary` of its processes' reports,
plus ``bus`` (the real bus), ``timing`` and ``jobs`` (each node process's per-job timing).

The lockstep run builds its summary with the same function from its components' reports, so the two share one
schema and one set of rules. ``timing`` adds the real-time figures: per node loop lateness and overruns, the
planner's deadlines, each process's exit; those judgements of the host's timing (deadlines, targets, stalls,
probes) are `dualarm_hil.realtime.diagnostics`, which this module does not import.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dualarm_hil.robot.params import Limits
from dualarm_hil.system.run_summary import RunSummary, build_summary, job_summary
from dualarm_hil.system.summary import true_pose_from_table

Array = NDArray[np.float64]
def nodes_of(reports: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Every node's report, from every process."""
    out: dict[str, dict[str, Any]] = {}
    for rep in reports.values():
        out.update(rep.get("nodes") or {})
    return out


def timing_of(reports: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Every component's loop timing, with the process that ran it."""
    out: dict[str, dict[str, Any]] = {}
    for proc, rep in reports.items():
        for name, t in (rep.get("timing") or {}).items():
            out[name] = {**t, "process": proc}
    return out


def realtime_summary(cfg: Any, reports: dict[str, dict[str, Any]], table: Array, *, status: str, error: str | None,
                     wall_s: float, timing: dict[str, Any], bus: dict[str, Any],
                     ended_s: float | None = None) -> RunSummary:
    """The summary of a real-time run: `build_summary` of its processes' reports, with ``bus`` and ``timing``."""
    nodes = nodes_of(reports)
    captures = {k: v / 1e9 for k, v in nodes.get("PLANNER", {}).get("captured_ns", {}).items()}
    t_ns = max([rep.get("t_ns", 0) for rep in reports.values()] + [nodes.get("plant", {}).get("t_ns", 0)])
    summary = build_summary(cfg, nodes, table, t_ns=t_ns, wall_s=wall_s,
                            frames_sent=sum(rep.get("frames_sent", 0) for rep in reports.values()),
                            lost=bus.get("lost", 0), status=status, error=error,
                            true_pose_at_close=true_pose_from_table(table, captures, Limits()),
                            error_frames_seen=max([0] + [(r.get("bus") or {}).get("error_frames", 0)
                                                         for r in reports.values()]),
                            judged_until_s=ended_s)
    summary["bus"] = bus
    summary["timing"] = timing
    summary["jobs"] = job_summary(*(rep.get("jobs") or {} for rep in reports.values()))
    return summary
