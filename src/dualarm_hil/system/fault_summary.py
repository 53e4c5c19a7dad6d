"""The summary's ``faults``, ``safety`` and ``outcome``: what was injected, what was detected and when, and whether
the reaction left the robot safe (docs/faults.md). Built from the nodes' reports and the trajectories, so a
lockstep and a real-time run are judged alike.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dualarm_hil.system.recorder import COLUMNS

Array = NDArray[np.float64]
#: The joints' angle limit [rad] (the JCs' soft limits, `firmware_sim.config.JCConfig.angle_limits_rad`).
JOINT_ANGLE_LIMIT_RAD = 2.0 * math.pi
#: Time the reaction is given before the joints must be at rest [s]: a JC's controlled stop from its 0.5 rad/s
#: rate limit at 0.5 rad/s² takes 1 s (from the planner's 5°/s, 0.17 s).
REACTION_S = 1.0
#: A live joint moving faster than this after the reaction is not at rest [rad/s].
AT_REST_RAD_S = 0.01
#: Kinds after which a JC no longer drives its joint: it is not a "live" joint.
NOT_LIVE_KINDS = ("dead", "hang")
OUTCOMES = ("captured", "captured_degraded", "fault_stop", "unsafe", "undetected", "no_capture", "interrupted",
            "failed")
_JOINTS = [f"{k}{i}" for k in "ab" for i in range(1, 7)]


def detections(cfg: Any, nodes: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """Every detection of the run, earliest first: the planner's supervision and, for the planner itself, the
    JCs' watchdogs (a JC that hears no command for its watchdog limit has lost the planner). Each one gets the
    latency from the onset of the injected fault on its node (None where none was injected)."""
    out = [dict(d, by="PLANNER") for d in nodes.get("PLANNER", {}).get("supervision", {}).get("detections", [])]
    watchdog = [(t, name) for name, rep in nodes.items() if name.startswith("JC_")
                for t, _old, new, cause in rep.get("transitions", []) if new == "SAFE_HOLD" and cause == "watchdog"]
    if watchdog:
        t, jc = min(watchdog)
        out.append({"node": "PLANNER", "kind": "lost", "t_s": t / 1e9, "by": jc,
                    "detail": f"{jc}: no valid command for its watchdog limit"})
    onsets: dict[str, list[float]] = {}
    for f in cfg.faults:
        onsets.setdefault(f.node, []).append(f.onset_ns / 1e9)
    for d in out:
        before = [t for t in onsets.get(d["node"], []) if t <= d["t_s"]]
        d["latency_s"] = d["t_s"] - max(before) if before else None
    return sorted(out, key=lambda d: d["t_s"])


def reaction_time_s(nodes: dict[str, dict[str, Any]], found: list[dict[str, Any]]) -> float | None:
    """When the run reacted to a fault: the planner's stop or its first held arm, or (the planner lost) the
    first JC watchdog stop."""
    times = _planner_reactions(nodes) + [d["t_s"] for d in found if d["by"] != "PLANNER"]
    return min(times) if times else None


def _planner_reactions(nodes: dict[str, dict[str, Any]]) -> list[float]:
    sup = nodes.get("PLANNER", {}).get("supervision", {})
    return [r["t_s"] for r in sup.get("responses", []) if r["response"] in ("stop", "hold_arm")]


def watchdog_holds(nodes: dict[str, dict[str, Any]]) -> list[tuple[str, float, float | None]]:
    """Each JC watchdog stop as (JC, entered SAFE_HOLD [s], left it [s] or None): a JC that hears no command for
    its watchdog limit stops its own joint, and the planner may RESET it later (a lossy bus), which ends it."""
    holds = []
    for name, rep in nodes.items():
        if not name.startswith("JC_"):
            continue
        start = None
        for t, _old, new, cause in rep.get("transitions", []):
            if start is None:
                if new == "SAFE_HOLD" and cause == "watchdog":
                    start = t / 1e9
            else:  # a JC records only changes of state: the next transition leaves SAFE_HOLD
                holds.append((name, start, t / 1e9))
                start = None
        if start is not None:
            holds.append((name, start, None))
    return sorted(holds, key=lambda h: h[1])


def safety(cfg: Any, nodes: dict[str, dict[str, Any]], table: Array, t_react_s: float | None,
           until_s: float | None = None) -> dict[str, Any]:
    """Whether the robot stayed safe: no joint beyond its angle limit over the run, and every live joint a
    reaction stopped at rest from ``REACTION_S`` after it (a dead or hung JC's joint is not live: it is free, or
    driven by the last torque until its drive's watchdog switches it off).

    Two reactions stop joints. The planner's stop (every live joint) or held arm (that arm's) holds them to the
    end of the run. A JC's watchdog stop holds that JC's joint only, until the JC leaves SAFE_HOLD (a RESET
    after the planner is heard again, as on a lossy bus) or to the end (the planner really lost, so every JC
    stops). ``t_react_s`` is reported as the run's reaction time (`reaction_time_s`)."""
    col = {name: i for i, name in enumerate(COLUMNS)}
    if until_s is not None and len(table):
        table = table[table[:, col["t_s"]] <= until_s]
    violation = 0.0
    if len(table):
        theta = table[:, [col[f"theta_{j}_rad"] for j in _JOINTS]]
        violation = max(0.0, float(np.max(np.abs(theta))) - JOINT_ANGLE_LIMIT_RAD)
    not_live = {f.node for f in cfg.faults if f.kind in NOT_LIVE_KINDS}
    sup = nodes.get("PLANNER", {}).get("supervision", {})
    held = set(sup.get("held_arms", []))
    # (joint, from [s], to [s] or None): where each stopped live joint has to be at rest
    windows: list[tuple[str, float, float | None]] = []
    planner = _planner_reactions(nodes)
    if planner:
        stopped = sup.get("stopped_s") is not None or not held
        windows = [(j, min(planner) + REACTION_S, None) for j in _JOINTS
                   if f"JC_{j.upper()}" not in not_live and (stopped or j[0] in held)]
    windows += [(jc[3:].lower(), t0 + REACTION_S, t1) for jc, t0, t1 in watchdog_holds(nodes) if jc not in not_live]
    rate_after = None
    checked: set[str] = set()
    if t_react_s is not None and len(table):
        t = table[:, col["t_s"]]
        for joint, t_from, t_to in windows:
            rows = (t >= t_from) & (t < t_to if t_to is not None else True)
            if rows.any():
                rate = float(np.max(np.abs(table[rows, col[f"rate_{joint}_rad_s"]])))
                rate_after = rate if rate_after is None else max(rate_after, rate)
            checked.add(f"JC_{joint.upper()}")
    unsafe = violation > 0.0 or (rate_after is not None and rate_after > AT_REST_RAD_S)
    return {"unsafe": bool(unsafe), "max_limit_violation_rad": violation,
            "max_live_joint_rate_after_reaction_rad_s": rate_after, "reaction_t_s": t_react_s,
            "live_joints_checked": [f"JC_{j.upper()}" for j in _JOINTS if f"JC_{j.upper()}" in checked]}


def outcome(status: str, captured: bool, degraded: bool, unsafe: bool, injected: bool, detected: bool) -> str:
    """One word for how the run ended (a fault campaign's cell): see `OUTCOMES` and docs/faults.md."""
    if status in ("failed", "interrupted"):
        return status
    if unsafe:
        return "unsafe"
    if degraded:
        return "captured_degraded"
    if captured:
        return "captured"
    if status == "fault_stop":
        return "fault_stop"
    if injected and not detected:
        return "undetected"
    return "no_capture"


def fault_sections(cfg: Any, nodes: dict[str, dict[str, Any]], table: Array, *, status: str,
                   captured: bool, judged_until_s: float | None = None) -> dict[str, Any]:
    """The summary's ``faults``, ``safety``, ``captured_degraded`` and ``outcome``."""
    found = detections(cfg, nodes)
    sup = nodes.get("PLANNER", {}).get("supervision", {})
    injected = [f.as_dict() for f in cfg.faults]
    for entry in injected:
        mine = [d for d in found if d["node"] == entry["node"] and d["t_s"] >= entry["onset_s"]]
        entry["detected_t_s"] = mine[0]["t_s"] if mine else None
        entry["latency_s"] = mine[0]["latency_s"] if mine else None
    t_react = reaction_time_s(nodes, found)
    safe = safety(cfg, nodes, table, t_react, judged_until_s)
    degraded = bool(sup.get("degraded"))
    detected_injected = any(e["detected_t_s"] is not None for e in injected)
    return {
        "faults": {"injected": injected, "detected": found, "reaction": cfg.fault_reaction,
                   "supervised": bool(sup.get("enabled")), "responses": sup.get("responses", []),
                   "held_arms": sup.get("held_arms", []), "stopped_s": sup.get("stopped_s"),
                   "drive_watchdog_trips": nodes.get("plant", {}).get("drive_trips", [])},
        "safety": safe,
        "captured_degraded": degraded,
        "outcome": outcome(status, captured, degraded, safe["unsafe"], bool(injected), detected_injected),
    }
