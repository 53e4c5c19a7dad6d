"""One CSV row per run of a sweep: the worker that runs a grid point, and the row it makes of the summary."""

from __future__ import annotations

import math
import time
import traceback
from typing import Any

from dualarm_hil.sweep.grid import GridPoint

#: The columns of sweep.csv, in order (docs/sweep.md describes each).
COLUMNS: tuple[str, ...] = (
    "index", "case", "param", "value", "seed", "status", "captured", "capture_time_s",
    "capture_time_a_s", "capture_time_b_s", "sim_time_s", "wall_time_s", "real_time_factor",
    "final_position_error_a_m", "final_orientation_error_a_deg", "final_position_error_b_m",
    "final_orientation_error_b_deg", "max_base_position_deviation_m", "max_base_attitude_deviation_deg",
    "base_position_change_norm_m", "base_attitude_change_norm_deg", "rw_torque_min_nm", "rw_torque_max_nm",
    "frames_sent", "frames_rejected", "frames_lost", "stale_inputs", "jc_safe_hold", "jc_resets", "bus_load_pct",
    "bus_max_latency_us", "bus_within_wcrt", "outcome", "faults_detected", "detection_latency_s", "unsafe", "error",
)


def _norm(v: list[float] | None) -> float | None:
    return None if v is None else math.sqrt(sum(x * x for x in v))


def _deg(e_o: float) -> float:
    """‖ΔO‖ (= sin of the relative rotation angle, Eq. 58) as degrees."""
    return math.degrees(math.asin(min(max(e_o, 0.0), 1.0)))


def base_row(point: GridPoint) -> dict[str, Any]:
    """The columns every row has, whatever happened to the run."""
    row: dict[str, Any] = dict.fromkeys(COLUMNS)
    row.update(index=point.index, case=point.case, param=point.param, value=point.value, seed=point.seed)
    return row


def row_from_summary(point: GridPoint, s: dict[str, Any]) -> dict[str, Any]:
    """The CSV row of a run's summary (`dualarm-hil run --json` schema)."""
    row = base_row(point)
    by_arm = s.get("capture_time_by_arm_s") or {}
    errors = s.get("final_errors") or {}
    rw = s.get("rw_torque_nm")
    bus = s.get("bus") or {}
    frames = bus.get("frames") or {}
    latencies = [f["latency_us"]["max"] for f in frames.values() if f["latency_us"]["max"] is not None]
    row.update(
        status=s["status"], captured=bool(s["captured"]), capture_time_s=s["capture_time_s"],
        capture_time_a_s=by_arm.get("a"), capture_time_b_s=by_arm.get("b"),
        sim_time_s=s["sim_time_s"], wall_time_s=s["wall_time_s"], real_time_factor=s["real_time_factor"],
        max_base_position_deviation_m=s["max_base_position_deviation_m"],
        max_base_attitude_deviation_deg=s["max_base_attitude_deviation_deg"],
        base_position_change_norm_m=_norm(s["base_position_change_m"]),
        base_attitude_change_norm_deg=_norm(s["base_attitude_change_deg"]),
        rw_torque_min_nm=None if rw is None else rw[0], rw_torque_max_nm=None if rw is None else rw[1],
        frames_sent=s["frames"]["sent"], frames_rejected=s["frames"]["rejected"],
        frames_lost=s["frames"].get("lost", 0),
        stale_inputs=sum((s.get("planner") or {}).get("stale_inputs", {}).values()),
        jc_safe_hold=s.get("jc_safe_hold"),
        jc_resets=sum(((s.get("planner") or {}).get("jc_resets") or {}).values()),
        bus_load_pct=(bus.get("load_pct") or {}).get("mean_pct"),
        bus_max_latency_us=max(latencies, default=None),
        bus_within_wcrt=bus.get("all_within_wcrt"),
        error=s.get("error"),
    )
    faults = s.get("faults") or {}
    latencies = [f["latency_s"] for f in faults.get("injected", []) if f.get("latency_s") is not None]
    row.update(outcome=s.get("outcome"), faults_detected=len(faults.get("detected", [])),
               detection_latency_s=min(latencies, default=None), unsafe=(s.get("safety") or {}).get("unsafe"))
    for k in ("a", "b"):
        if k in errors:
            row[f"final_position_error_{k}_m"] = errors[k]["position_m"]
            row[f"final_orientation_error_{k}_deg"] = _deg(errors[k]["orientation"])
    return row


def run_point(point: GridPoint) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Run one grid point (in a worker process or a Dask worker): its row, and the run's summary if it ran.

    Never raises for a failed run: an invalid config or an exception becomes the row's ``error``.
    """
    if point.config is None:
        row = base_row(point)
        row.update(status="invalid", captured=False, error=point.error)
        return row, None
    from dualarm_hil.system.lockstep_run import run_capture

    t0 = time.perf_counter()
    try:
        summary = run_capture(point.config, plots=False).summary
    except Exception as exc:  # a failure anywhere (assembly, executor) is this run's row, not the sweep's end
        row = base_row(point)
        last = traceback.format_exception_only(exc)[-1].strip()
        row.update(status="failed", captured=False, wall_time_s=time.perf_counter() - t0, error=last)
        return row, None
    return row_from_summary(point, summary), summary
