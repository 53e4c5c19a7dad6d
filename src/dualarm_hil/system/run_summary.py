"""One run, one summary: built by one function from the nodes' reports, written by one run-folder writer.

Both executors end here. A lockstep run hands `build_summary` its components' reports (`system.reports`), a
real-time run the reports its node processes wrote; the trajectories table, the time reached and how the run
ended come from the executor. The result is the `--json` object of `dualarm-hil run` and `summary.json`
(docs/run-output.md); a real-time run adds ``bus`` (the real bus) and ``timing`` to it.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
from numpy.typing import NDArray

from dualarm_hil.robot.params import mission_arms
from dualarm_hil.system.atomic import deferred_interrupts, replace_atomically, write_text_atomically
from dualarm_hil.system.bus_errors import unmodelled_bus_errors
from dualarm_hil.system.capture_analysis import capture_analysis
from dualarm_hil.system.fault_summary import fault_sections
from dualarm_hil.system.recorder import COLUMNS
from dualarm_hil.system.summary import base_disturbance, momentum_drift, wheel_torque_range

Array = NDArray[np.float64]
#: A run ends this long after its last gripper closed (both executors), so the close shows in the trajectories.
SETTLE_NS = 20_000_000
#: A run stopped on a fault ends this long after the stop, so the joints come to rest in the trajectories.
FAULT_SETTLE_NS = 3_000_000_000


class RunSummary(TypedDict, total=False):
    """The summary's keys (docs/run-output.md has their meanings); ``bus`` and ``timing`` are added by the
    executor's pipeline as is ``jobs`` (`job_summary`), ``capture_source`` and ``notes`` only where they apply."""

    case: str
    status: str
    error: str | None
    captured: bool
    capture_time_s: float | None
    capture_time_by_arm_s: dict[str, float]
    capture_analysis: dict[str, Any]
    true_pose_at_close: dict[str, Any]
    captured_in_box: bool
    sim_time_s: float
    wall_time_s: float
    real_time_factor: float | None
    base_position_change_m: list[float] | None
    base_attitude_change_deg: list[float] | None
    max_base_position_deviation_m: float | None
    max_base_attitude_deviation_deg: float | None
    rw_torque_nm: list[float] | None
    rw_torque_sampled_nm: list[float] | None
    rw_torque_sampled_to_capture_nm: list[float] | None
    momentum_drift: dict[str, float | None]
    frames: dict[str, Any]
    bus_errors: dict[str, Any]
    final_errors: dict[str, dict[str, float]]
    planner: dict[str, Any]
    joint_controllers: dict[str, dict[str, Any]]
    jc_safe_hold: int
    jc_safe_hold_causes: dict[str, int]
    jc_safe_hold_at_end: list[str]
    config: dict[str, Any]
    bus: dict[str, Any]
    timing: dict[str, Any]
    jobs: dict[str, dict[str, dict[str, Any]]]
    capture_source: str
    notes: list[str]
    faults: dict[str, Any]
    safety: dict[str, Any]
    captured_degraded: bool
    outcome: str


def safe_hold_summary(jcs: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """How often JCs entered SAFE_HOLD over the run and why, and which are in it at the end (from JC reports)."""
    causes: dict[str, int] = {}
    entries = 0
    for rep in jcs.values():
        for _t, _old, new, cause in rep.get("transitions", []):
            if new == "SAFE_HOLD":
                entries += 1
                key = "consecutive E2E failures" if "E2E" in cause else \
                    "consecutive rejected setpoints" if "setpoints" in cause else cause
                causes[key] = causes.get(key, 0) + 1
    return {"jc_safe_hold": entries, "jc_safe_hold_causes": causes,
            "jc_safe_hold_at_end": [name for name, rep in jcs.items() if rep["state"] == "SAFE_HOLD"]}


def rejected_by_reason(nodes: dict[str, dict[str, Any]]) -> dict[str, int]:
    """Frames the nodes' codecs rejected, by reason, summed over the nodes (the plant has no codec)."""
    total: dict[str, int] = {}
    for name, rep in nodes.items():
        if name == "plant":
            continue
        for reason, n in (rep.get("rejections") or {}).items():
            total[str(reason)] = total.get(str(reason), 0) + n
    return total


def build_summary(cfg: Any, nodes: dict[str, dict[str, Any]], table: Array, *, t_ns: int, wall_s: float,
                  frames_sent: int | None, lost: int, status: str, error: str | None,
                  true_pose_at_close: dict[str, Any], bus_off: int | None = None,
                  bus_errors: dict[str, Any] | None = None, error_frames_seen: int = 0,
                  judged_until_s: float | None = None) -> RunSummary:
    """The summary of a run from its nodes' reports (by node name) and its trajectories ``table``.

    ``lost`` counts frames dropped before their transmit queue, ``bus_off`` those that vanished because their
    sender was bus-off (None: not measured). ``bus_errors`` is the modelled section
    (`system.bus_errors.modelled_bus_errors`); without it the section says the counters are not measured and
    gives ``error_frames_seen``.

    ``true_pose_at_close`` is the true handle pose at each close: the lockstep plant records it exactly, a
    real-time run reads it off the table (`system.summary.true_pose_from_table`).

    ``judged_until_s`` ends the time the safety verdict looks at (a real-time run: when it ended, before its
    processes were stopped one by one and the plant ran on without its JCs).
    """
    planner = nodes.get("PLANNER", {})
    captures = {k: v / 1e9 for k, v in planner.get("captured_ns", {}).items()}
    captured = bool(planner.get("done")) and all(k in captures for k in mission_arms(cfg.case))
    capture_time = max(captures.values()) if captured else None
    sim_time = t_ns / 1e9
    rejected = rejected_by_reason(nodes)
    jcs = {name: rep for name, rep in sorted(nodes.items()) if name.startswith("JC_")}
    rwc = nodes.get("RWC", {})
    return {
        "case": cfg.case,
        "status": status,
        "error": error,
        "captured": captured,
        "capture_time_s": capture_time,
        "capture_time_by_arm_s": captures,
        "capture_analysis": capture_analysis(planner, cfg.case),
        "true_pose_at_close": true_pose_at_close,
        "captured_in_box": captured and bool(true_pose_at_close)
        and all(c["in_box"] for c in true_pose_at_close.values()),
        "sim_time_s": sim_time,
        "wall_time_s": wall_s,
        "real_time_factor": sim_time / wall_s if wall_s > 0 else None,
        **base_disturbance(table, capture_time),  # type: ignore[typeddict-item]
        "rw_torque_nm": None if cfg.case != "balance" or not rwc else [rwc["torque_min"], rwc["torque_max"]],
        "rw_torque_sampled_nm": wheel_torque_range(table, cfg.case),
        "rw_torque_sampled_to_capture_nm": None if capture_time is None
        else wheel_torque_range(table, cfg.case, until_s=capture_time),
        "momentum_drift": momentum_drift(table),
        "frames": {"sent": frames_sent, "rejected": sum(rejected.values()), "rejected_by_reason": rejected,
                   "lost": lost, "bus_off": bus_off},
        "bus_errors": bus_errors if bus_errors is not None else unmodelled_bus_errors(error_frames_seen),
        "final_errors": {k: {"position_m": e[0], "orientation": e[1]}
                         for k, e in planner.get("final_errors", {}).items()},
        "planner": {"cycles": planner.get("cycles", 0), "planned": planner.get("planned", 0),
                    "prepared_used": planner.get("prepared_used", 0),
                    "estimates_prepared_used": planner.get("estimates_prepared_used", 0),
                    "stale_inputs": planner.get("stale_inputs", {}),
                    "missing_inputs": planner.get("missing_inputs", {}),
                    "max_input_age_ms": planner.get("max_input_age_ms", {}),
                    "min_singular_value": planner.get("min_singular_value", {}),
                    "jc_resets": planner.get("jc_resets", {})},
        "joint_controllers": {name: {"state": rep["state"], "faults": rep["faults"],
                                     "clock_drift_ppm": rep["clock_drift_ppm"], "accepted": rep["accepted"],
                                     "rejected": rep["rejected"]} for name, rep in jcs.items()},
        **safe_hold_summary(jcs),  # type: ignore[typeddict-item]
        **fault_sections(cfg, nodes, table, status=status, captured=captured,  # type: ignore[typeddict-item]
                         judged_until_s=judged_until_s),
        "config": cfg.as_dict(),
    }


def job_summary(*per_executor: dict[str, dict[str, dict[str, Any]]]) -> dict[str, dict[str, dict[str, Any]]]:
    """``jobs``: per component and declared job, how many steps did it and their duration [ms] (mean, p99, max),
    and in a real-time run their lateness [ms] (p99, max), from each executor's ``job_stats()`` (a real-time run
    has one per node process); components and jobs sorted by name. Wall-clock figures: they measure the machine."""
    merged: dict[str, dict[str, dict[str, Any]]] = {}
    for stats in per_executor:
        merged.update(stats)
    return {name: dict(sorted(jobs.items())) for name, jobs in sorted(merged.items())}


def _plain(obj: Any) -> Any:
    """JSON fallback for numpy scalars and other odd values."""
    item = getattr(obj, "item", None)
    return item() if callable(item) else str(obj)


def summary_json(summary: RunSummary | dict[str, Any]) -> str:
    """The summary as the JSON `summary.json` holds and `run --json` prints."""
    return json.dumps(summary, indent=2, default=_plain)


def write_run_folder(out: Path, summary: RunSummary | dict[str, Any], table: Array, *,
                     plots: bool = True, render: bool = False,
                     render_progress: Callable[[int, int], None] | None = None) -> list[Path]:
    """trajectories.csv, summary.json, the PNG plots and with ``render`` the pictures (initial.png, final.png,
    capture.gif; columns and files in docs/run-output.md), written next to what the run left there already
    (bus.log, and a real-time run's bus.blf, nodes/ and logs/).

    trajectories.csv and summary.json come first, each written atomically with SIGINT and SIGTERM held until
    both are whole (`dualarm_hil.system.atomic`), so that a run interrupted while its folder is written still
    leaves them; the signal then ends the run as it would have. A plot or picture that fails (or is interrupted)
    is named in the summary's ``notes`` rather than losing the rest. The pictures are rendered from the files
    just written (`dualarm_hil.render`, which reads them as `dualarm-hil render` does), ``render_progress(done,
    total)`` after each picture, and where they are missing or failed summary.json is written again with the
    note."""
    traj = out / "trajectories.csv"
    with deferred_interrupts():
        replace_atomically(traj, lambda tmp: np.savetxt(tmp, table, delimiter=",", header=",".join(COLUMNS),
                                                        comments="", fmt="%.9g"))
        path = _write_summary(out, summary)
    files = [traj, path]
    notes = []
    try:
        if plots and len(table) > 1:
            try:
                from dualarm_hil.system.plots import write_plots

                files += write_plots(table, out, summary["case"], summary["capture_time_by_arm_s"])
            except Exception as exc:  # plots are a convenience: the summary says why they are missing
                notes.append(f"plots failed: {type(exc).__name__}: {exc}")
        if render and len(table) > 0:
            try:
                pictures, note = _render(out, render_progress)
                files += pictures
            except Exception as exc:  # pictures are a convenience: the summary says why they are missing
                note = f"pictures failed: {type(exc).__name__}: {exc}"
            if note is not None:
                print(f"dualarm-hil: {note}", file=sys.stderr)
                notes.append(note)
    except KeyboardInterrupt:
        notes.append("interrupted while the plots and pictures were written: some are missing")
        raise
    finally:
        if notes:
            summary.setdefault("notes", []).extend(notes)
            with deferred_interrupts():
                _write_summary(out, summary)
    files += [p for p in (out / "bus.log", out / "bus.blf") if p.exists()]
    return files


def _render(out: Path, progress: Callable[[int, int], None] | None) -> tuple[list[Path], str | None]:
    """The run's pictures from its overview camera (the animation as MP4 where it can be written, else GIF) and
    the one line saying why some are missing (None: all written)."""
    from dualarm_hil.render.encode import default_format
    from dualarm_hil.render.launch import RenderOptions, render_run

    outcome = render_run(out, RenderOptions(format=default_format()), progress=progress)
    return outcome.files, outcome.note


def _write_summary(out: Path, summary: RunSummary | dict[str, Any]) -> Path:
    """summary.json, atomically."""
    return write_text_atomically(out / "summary.json", summary_json(summary) + "\n")
