"""``timing.stalls`` and ``timing.host_holds`` of a real-time run, from one reading of its lateness traces.

The launcher calls `trace_reports` once the processes have stopped; an unreadable trace or probe file is
reported in place of the figures rather than losing the summary.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dualarm_hil.realtime.diagnostics.probe import host_holds_report
from dualarm_hil.realtime.diagnostics.stalls import load_traces, stall_report


def trace_reports(nodes_dir: Path, time_scale: float, planner: dict[str, Any] | None, system: Any, probed: bool,
                   epoch: int | None, end_wall_ns: int) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """``timing.stalls`` and, for a probed run, ``timing.host_holds``, from one reading of the lateness traces (an
    error there must not lose the summary)."""
    not_started = {"error": "the run did not start"}
    if system is None:
        return {"count": None, **not_started}, not_started if probed else None
    cfg = system.planner.config
    try:
        traces = load_traces(nodes_dir, time_scale)
    except Exception as exc:  # a trace unreadable
        why = {"error": f"{type(exc).__name__}: {exc}"}
        return {"count": None, **why}, why if probed else None
    try:
        stalls = stall_report(traces, time_scale, planner, cfg.cycle_ns, cfg.compute_ns)
    except Exception as exc:
        stalls = {"count": None, "error": f"{type(exc).__name__}: {exc}"}
    if not probed:
        return stalls, None
    if epoch is None:
        return stalls, not_started
    try:
        holds = host_holds_report(nodes_dir, epoch, end_wall_ns, traces, planner, cfg.cycle_ns, cfg.compute_ns,
                                  time_scale)
    except Exception as exc:  # a probe trace unreadable
        holds = {"error": f"{type(exc).__name__}: {exc}"}
    return stalls, holds
