"""The summary of a capture run: the `--json` object of `dualarm-hil run` and `summary.json`."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dualarm_hil.system.recorder import COLUMNS

Array = NDArray[np.float64]


def col(table: Array, name: str) -> Array:
    """One column of a trajectories table by name."""
    return table[:, COLUMNS.index(name)]


def cols(table: Array, names: list[str]) -> Array:
    """Several columns of a trajectories table by name."""
    return table[:, [COLUMNS.index(n) for n in names]]


def base_disturbance(table: Array, t_end_s: float | None = None) -> dict[str, Any]:
    """Base CM and attitude change at ``t_end_s`` (default: the last row) and their maxima over the run."""
    if len(table) == 0:
        return {"base_position_change_m": None, "base_attitude_change_deg": None,
                "max_base_position_deviation_m": None, "max_base_attitude_deviation_deg": None}
    t = col(table, "t_s")
    rows = table if t_end_s is None else table[t <= t_end_s + 1e-9]
    pos = cols(rows, ["base_x_m", "base_y_m", "base_z_m"])
    eul = cols(rows, ["base_yaw_deg", "base_pitch_deg", "base_roll_deg"])
    dpos = pos - pos[0]
    R = Rotation.from_euler("ZYX", eul, degrees=True)
    dang = np.rad2deg((R * R[0].inv()).magnitude())
    return {
        "base_position_change_m": dpos[-1].tolist(),
        "base_attitude_change_deg": (eul[-1] - eul[0]).tolist(),
        "max_base_position_deviation_m": float(np.linalg.norm(dpos, axis=1).max()),
        "max_base_attitude_deviation_deg": float(dang.max()),
    }


def momentum_drift(table: Array) -> dict[str, float | None]:
    """Largest change of the total (robot + target) linear and angular momentum over the run."""
    if len(table) == 0:
        return {"linear": None, "angular": None}
    P = cols(table, ["P_x", "P_y", "P_z"])
    L = cols(table, ["L_x", "L_y", "L_z"])
    return {"linear": float(np.linalg.norm(P - P[0], axis=1).max()),
            "angular": float(np.linalg.norm(L - L[0], axis=1).max())}


def wheel_torque_range(table: Array, case: str, until_s: float | None = None) -> list[float] | None:
    """[min, max] of the three wheel torques in case balance, None in case dual (the wheels are idle); with
    ``until_s`` only the samples before that time (None when there are none)."""
    if case != "balance" or len(table) == 0:
        return None
    tau = cols(table, ["wheel_torque_x_nm", "wheel_torque_y_nm", "wheel_torque_z_nm"])
    if until_s is not None:
        tau = tau[cols(table, ["t_s"])[:, 0] < until_s]
        if len(tau) == 0:
            return None
    return [float(tau.min()), float(tau.max())]


# --- the bus: measured latencies beside the worst-case response times ---------------------------------------


def _stats_us(values_ns: NDArray[np.int64]) -> dict[str, float | None]:
    """Mean, 99th percentile and maximum of integer-ns durations, in µs (None when there are none)."""
    if len(values_ns) == 0:
        return {"mean": None, "p99": None, "max": None}
    v = values_ns / 1e3
    return {"mean": float(v.mean()), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


def _frame_class(message: Any) -> str:
    """The DBC's FrameClass of a message (its enum name; the database default when the message has none)."""
    attrs = message.dbc.attributes if message.dbc is not None else {}
    attr = attrs.get("FrameClass")
    if attr is None:
        return "Telemetry"  # BA_DEF_DEF_ "FrameClass" in dbc/dualarm.dbc
    value = attr.value
    return str(attr.definition.choices[value]) if isinstance(value, int) else str(value)


def run_schedule(cfg: Any, db: Any) -> Any:
    """The run's frame schedule: the DBC's at the run's cycle rate, JC telemetry cyclic if it streams."""
    from dataclasses import replace

    from dualarm_hil.bus.schedule import CYCLIC, schedule_from_database

    schedule = schedule_from_database(db, cycle_hz=cfg.cycle_hz, stream=cfg.telemetry_stream_hz > 0)
    if cfg.telemetry_stream_hz > 0:
        period = int(round(1e9 / cfg.telemetry_stream_hz))
        frames = tuple(replace(f, send_type=CYCLIC, period_ns=period, cycle_locked=False)
                       if f.name.startswith("JC_TLM_") else f for f in schedule.frames)
        schedule = replace(schedule, frames=frames)
    return schedule


def bus_summary(cfg: Any, channel: Any, system: Any, t_end_ns: int) -> dict[str, Any]:
    """Per-frame queueing delay, transmission time and end-to-end latency, bus load, and each frame's WCRT.

    Measured response times are taken as `bus-load` takes them, from each frame's initiating event: its send
    (plus the fixed ``channel_latency_us`` delay, a shift the analysis does not see) or, for OnSync frames, the
    start of the cycle. The WCRT is Davis et al. (2007) with the run's jitter (the largest of any node) and
    the slowest OnSync sender's tick; it assumes priority queues and no losses or errors.
    """
    from dualarm_hil.bus import load_database
    from dualarm_hil.bus.busmodel import BusModel
    from dualarm_hil.bus.schedule import ON_SYNC

    if not isinstance(channel, BusModel):
        return {"model": "ideal", "latency_us": cfg.channel_latency_us}
    db = load_database()
    schedule = run_schedule(cfg, db)
    delay_ns = int(round(cfg.channel_latency_us * 1000))
    node_jitter_us = max((us for _, us in cfg.node_jitter_us), default=0.0)
    jitter_ns = int(round(cfg.jitter_us * 1000)) + int(round(node_jitter_us * 1000))
    on_sync_senders = {f.sender for f in schedule.frames if f.send_type == ON_SYNC}
    tick_ns = max((n.period_ns for n in system.nodes if n.name in on_sync_senders), default=0)
    analysis = {r.frame.name: r for r in schedule.analyse(cfg.bitrate, jitter_ns=jitter_ns, sync_tick_ns=tick_ns)}
    records = [r for r in channel.records if not r.babble]
    fid = np.array([r.frame_id for r in records], dtype=np.int64)
    ok = np.array([r.outcome == "delivered" for r in records], dtype=bool)
    t_sub = np.array([r.t_submit_ns for r in records], dtype=np.int64)
    t_q = np.array([r.t_queued_ns for r in records], dtype=np.int64)
    t_start = np.array([r.t_start_ns for r in records], dtype=np.int64)
    t_del = np.array([r.t_delivered_ns for r in records], dtype=np.int64)
    retx = np.array([max(r.attempts - 1, 0) for r in records], dtype=np.int64)
    cycle = cfg.cycle_ns
    frames: dict[str, dict[str, Any]] = {}
    classes: dict[str, list[NDArray[np.bool_]]] = {}
    worst: tuple[float, str | None] = (0.0, None)
    holds = True
    for f in schedule.frames:
        mine = fid == f.frame_id
        if not mine.any():
            continue
        d = mine & ok
        if f.send_type == ON_SYNC:
            event = (t_sub[d] - 2 * delay_ns) // cycle * cycle + 2 * delay_ns
        else:
            event = t_sub[d] + delay_ns
        response = t_del[d] - event
        r = analysis[f.name]
        wcrt = r.wcrt_ns
        resp_max = int(response.max()) if len(response) else None
        within = None if wcrt is None or resp_max is None else resp_max <= wcrt
        if within is False:
            holds = False
        if wcrt and resp_max is not None and resp_max / wcrt > worst[0]:
            worst = (resp_max / wcrt, f.name)
        cls = _frame_class(db.get_message_by_frame_id(f.frame_id))
        classes.setdefault(cls, []).append(mine)
        frames[f.name] = {
            "id": f"0x{f.frame_id:03X}", "class": cls, "sender": f.sender, "send_type": f.send_type,
            "sent": int(mine.sum()), "delivered": int(d.sum()),
            "lost": int(sum(records[i].outcome == "lost" for i in np.flatnonzero(mine))),
            "bus_off": int(sum(records[i].outcome == "bus-off" for i in np.flatnonzero(mine))),
            "retransmissions": int(retx[mine].sum()),
            "queueing_us": _stats_us(t_start[d] - t_q[d]), "transmission_us": _stats_us(t_del[d] - t_start[d]),
            "latency_us": _stats_us(t_del[d] - t_sub[d]), "response_us": _stats_us(response),
            "wcrt_us": None if wcrt is None else wcrt / 1e3, "within_wcrt": within,
        }
    by_class = {}
    for cls, masks in sorted(classes.items()):
        m = np.logical_or.reduce(masks)
        d = m & ok
        by_class[cls] = {"sent": int(m.sum()), "delivered": int(d.sum()),
                         "queueing_us": _stats_us(t_start[d] - t_q[d]),
                         "transmission_us": _stats_us(t_del[d] - t_start[d]),
                         "latency_us": _stats_us(t_del[d] - t_sub[d])}
    load = {"mean_pct": None, "max_per_cycle_pct": None, "max_per_10ms_pct": None}
    if t_end_ns > 0:
        load = {"mean_pct": 100.0 * float(channel.bus_load(t_end_ns, t_end_ns)[0]),
                "max_per_cycle_pct": 100.0 * float(channel.bus_load(cycle, t_end_ns).max()),
                "max_per_10ms_pct": 100.0 * float(channel.bus_load(10_000_000, t_end_ns).max())}
    return {
        "model": "bit-level", "bitrate": cfg.bitrate, "queue_policy": cfg.queue_policy,
        "worst_case_stuffing": cfg.worst_case_stuffing,
        "sent": len(records), "delivered": int(ok.sum()), "lost": sum(r.outcome == "lost" for r in records),
        "bus_off": sum(r.outcome == "bus-off" for r in records),
        "retransmissions": int(retx.sum()), "error_frames": channel.error_frames,
        "load_pct": load, "worst_case_load_pct": 100.0 * schedule.load(cfg.bitrate),
        "analysis": {"jitter_us": jitter_ns / 1e3, "sync_tick_us": tick_ns / 1e3,
                     "assumes": "priority queues, worst-case stuffing, no losses or errors",
                     "applies": cfg.queue_policy == "priority" and cfg.loss == 0},
        "all_within_wcrt": holds, "worst_response_to_wcrt": {"ratio": worst[0], "frame": worst[1]},
        "classes": by_class, "frames": frames,
    }


def true_pose_at_close(plant, limits) -> dict[str, Any]:
    """Per arm, the true handle pose in the EE frame when its gripper closed, and whether it was in the box.

    The planner decides on a camera measurement that is as old as the camera's latency; this is what the plant
    actually held (docs/latency-study.md shows the two can differ by centimetres at seconds of latency).
    """
    out: dict[str, Any] = {}
    for arm, (t_ns, r_eh, A_eh) in sorted(plant.closed_at.items()):
        out[arm] = _close_entry(t_ns / 1e9, float(np.linalg.norm(r_eh)), float(Rotation.from_matrix(A_eh).magnitude()),
                                limits)
    return out


def _close_entry(t_s: float, e_p: float, angle_rad: float, limits) -> dict[str, Any]:
    """One arm's true pose error at its close, and whether it lay inside the capture box."""
    return {"t_s": t_s, "position_error_m": e_p, "angle_error_deg": float(np.rad2deg(angle_rad)),
            "in_box": bool(e_p <= limits.capture_position and angle_rad <= limits.capture_angle)}


def true_pose_from_table(table: Array, captures: dict[str, float], limits) -> dict[str, Any]:
    """As :func:`true_pose_at_close`, from the recorded trajectory's first sample at or after each close.

    For runs whose plant lives in another process (the real-time run); the sample is up to one recording
    period (50 ms at 20 Hz) after the close.
    """
    out: dict[str, Any] = {}
    if len(table) == 0:
        return out
    t = col(table, "t_s")
    for arm, t_close in sorted(captures.items()):
        i = min(int(np.searchsorted(t, t_close - 1e-9)), len(t) - 1)
        e_p = float(np.linalg.norm(cols(table[i : i + 1], [f"rel_{c}_{arm}_m" for c in "xyz"])[0]))
        angle_rad = float(np.deg2rad(col(table, f"rel_angle_{arm}_deg")[i]))
        out[arm] = _close_entry(float(t[i]), e_p, angle_rad, limits)
    return out
