"""What each node of a run reports at its end, as plain data: the one input of the run summary.

A lockstep run takes the reports from its components at the end (`node_reports`); a real-time run gets the
same reports from its node processes (`dualarm_hil.realtime.roles` builds them there with these functions).
Either way `dualarm_hil.system.summary.build_summary` turns them into the run's summary.
"""

from __future__ import annotations

from typing import Any


def jc_report(jc: Any) -> dict[str, Any]:
    """One joint controller: state, faults, commands accepted and rejected, codec rejections, transitions."""
    return {"state": jc.state.name, "faults": int(jc.faults), "clock_drift_ppm": jc.config.clock_drift_ppm,
            "accepted": jc.stats.accepted, "rejected": dict(jc.stats.rejected),
            "rejections": dict(jc.codec.rejections), "filtered": jc.stats.filtered,
            "transitions": [[t, a.name, b.name, cause] for t, a, b, cause in jc.stats.transitions]}


def planner_report(planner: Any) -> dict[str, Any]:
    """The planner: captures, cycles and plans, input freshness, conditioning, errors, resets, rejections."""
    ps = planner.stats
    return {"captured_ns": dict(planner.captured), "in_box_ns": dict(ps.in_box_ns), "done": bool(planner.done),
            "cycles": ps.cycles,
            "planned": ps.planned, "prepared_used": ps.prepared_used,
            "estimates_prepared_used": ps.estimates_prepared_used, "stale_inputs": dict(ps.stale),
            "missing_inputs": dict(ps.missing),
            "max_input_age_ms": {k: float(v) for k, v in ps.max_age_ms.items()},
            "min_singular_value": {k: float(v) for k, v in ps.sigma_min.items()},
            "final_errors": {k: [float(e[0]), float(e[1])] for k, e in ps.last_errors.items()},
            "rate_limited": dict(ps.rate_limited), "jc_resets": dict(getattr(ps, "resets", {})),
            "rejections": dict(planner.codec.rejections), "supervision": supervision_report(planner)}


def supervision_report(planner: Any) -> dict[str, Any]:
    """The planner's supervision: what it detected, what it did about each, whether and when it stopped."""
    return {"enabled": planner.supervisor.config.enabled,
            "detections": [d.as_dict() for d in planner.supervisor.detections],
            "responses": [{**d.as_dict(), "response": response, "arm": arm}
                          for d, response, arm in planner.responses],
            "stopped_s": None if planner.stopped_ns is None else planner.stopped_ns / 1e9,
            "held_arms": sorted(planner.held_arms), "degraded": bool(planner.degraded)}


def sensor_reports(system: Any) -> dict[str, dict[str, Any]]:
    """The cameras, the GNC, the reaction-wheel and the gripper controllers, by node name."""
    nodes = [*system.cameras.values(), system.gnc, system.rwc, *system.eecs.values()]
    rep: dict[str, dict[str, Any]] = {n.name: {"rejections": dict(n.codec.rejections)} for n in nodes}
    for cam in system.cameras.values():
        rep[cam.name]["sent"] = cam.sent
    rwc = system.rwc
    rep[rwc.name].update(torque_min=rwc.torque_min, torque_max=rwc.torque_max, watchdog_fault=rwc.watchdog_fault,
                         watchdog_trips=rwc.watchdog_trips)
    for eec in system.eecs.values():
        rep[eec.name]["closed_at_ns"] = eec.closed_at_ns
    return rep


def node_reports(system: Any) -> dict[str, dict[str, Any]]:
    """Every CAN node's report by node name, and the plant's (what the processes of a real-time run report, in
    one process)."""
    return {"PLANNER": planner_report(system.planner), **{jc.name: jc_report(jc) for jc in system.joints},
            **sensor_reports(system), "plant": plant_report(system.plant)}


def plant_report(plant: Any) -> dict[str, Any]:
    """What the plant says of a run: the drives its watchdogs switched off (the real-time plant adds its own)."""
    return {"drive_watchdog_ms": plant.settings.drive_watchdog_ms, "drive_trips": list(plant.drive_trips)}
