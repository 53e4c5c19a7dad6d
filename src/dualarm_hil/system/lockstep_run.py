"""One capture run in lockstep virtual time: build, run to capture or t_max, summarise, write the run folder."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from dualarm_hil.bus.busmodel import BusModel
from dualarm_hil.bus.busmodel_faults import Injection
from dualarm_hil.bus.channel import IdealChannel
from dualarm_hil.bus.channel_log import DEFAULT_CHANNEL_NAME, LogTarget, TeeListener
from dualarm_hil.executors.lockstep import LockstepExecutor
from dualarm_hil.system.assembly import System, build_system
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.recorder import COLUMNS, Recorder
from dualarm_hil.system.summary import (
    base_disturbance,
    bus_summary,
    momentum_drift,
    true_pose_at_close,
    wheel_torque_range,
)

Array = NDArray[np.float64]
ProgressFn = Callable[[float, float], None]
#: Virtual time the run goes on after the last capture decision, so the gripper closes and is recorded.
SETTLE_NS = 20_000_000


@dataclass
class RunResult:
    """What a run produced: the summary object, the trajectories, the system and the channel (for inspection)."""

    summary: dict[str, Any]
    table: Array
    system: System
    files: list[Path] = field(default_factory=list)
    channel: BusModel | IdealChannel | None = None


def make_channel(cfg: RunConfig, log_path: Path | None, rng: np.random.Generator,
                 listeners: Sequence[can.Listener] = ()) -> BusModel | IdealChannel:
    """The lockstep channel of the run: the bit-level bus model (default) or the fixed-latency ideal channel.

    On the bus model ``channel_latency_us`` is a fixed delay on every frame, ``jitter_us`` and ``loss`` apply to
    every node's frames and ``node_jitter_us`` adds to one node's; ``rng`` draws the jitter and the losses.
    """
    log: LogTarget = None if log_path is None else str(log_path)
    if listeners:  # every frame to the log file and to the listeners (a live dashboard)
        writer = None if log_path is None else can.CanutilsLogWriter(str(log_path), channel=DEFAULT_CHANNEL_NAME)
        log = TeeListener(writer, list(listeners))
    delay_ns = int(round(cfg.channel_latency_us * 1000))
    if cfg.bus == "ideal":
        return IdealChannel(delay_ns, log=log)
    injections = []
    jitter_ns = int(round(cfg.jitter_us * 1000))
    if delay_ns or jitter_ns or cfg.loss:
        injections.append(Injection(delay_ns=delay_ns, jitter_ns=jitter_ns, loss=float(cfg.loss)))
    injections += [Injection(node=node, jitter_ns=int(round(us * 1000))) for node, us in cfg.node_jitter_us if us]
    return BusModel(cfg.bitrate, queue_policy=cfg.queue_policy, rng=rng, injections=injections,
                    worst_case_stuffing=cfg.worst_case_stuffing, log=log)


def run_capture(cfg: RunConfig, *, out_dir: Path | None = None, progress: ProgressFn | None = None,
                plots: bool = True, listeners: Sequence[can.Listener] = ()) -> RunResult:
    """Run one capture; with ``out_dir`` write summary.json, trajectories.csv, bus.log and the plots.

    ``listeners`` receive every frame on the bus as it is delivered, stamped with virtual time (``run
    --dashboard`` passes the dashboard's).

    The bus log and the summary are written even when the run is interrupted (KeyboardInterrupt) or a
    component fails; the summary then says so in ``status``.
    """
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    system = build_system(cfg)
    channel = make_channel(cfg, None if out_dir is None else out_dir / "bus.log", system.bus_rng, listeners)
    ex = LockstepExecutor(channel)
    ex.add(system.plant, can_node=False, priority=-1)
    recorder = Recorder(system.plant, period_ns=int(round(1e9 / cfg.record_hz)))
    ex.add(recorder, can_node=False, priority=-2)
    for node in system.nodes:
        ex.add(node)
    ex.add_latch(system.plant)
    planner = system.planner
    t_end = int(round(cfg.t_max_s * 1e9))
    done_at: list[int] = []

    def stop(t_ns: int) -> bool:
        if planner.done and not done_at:
            done_at.append(t_ns)
        return bool(done_at) and t_ns >= done_at[0] + SETTLE_NS

    status = "completed"
    error: str | None = None
    wall0 = time.perf_counter()
    try:
        stats = ex.run_until(t_end, stop=stop,
                             progress=None if progress is None else (lambda t: progress(t / 1e9, cfg.t_max_s)),
                             progress_every_ns=100_000_000)
        frames_sent = stats.frames_sent
    except KeyboardInterrupt:
        status, error, frames_sent = "interrupted", "KeyboardInterrupt", None
    except Exception as exc:  # a component failed: keep what ran
        status, error, frames_sent = "failed", f"{type(exc).__name__}: {exc}", None
    finally:
        ex.close()
    wall = time.perf_counter() - wall0
    recorder.step(ex.now_ns, [])
    table = recorder.table()
    summary = summarise(cfg, system, table, ex.now_ns, wall, frames_sent, status, error)
    summary["bus"] = bus_summary(cfg, channel, system, ex.now_ns)
    summary["frames"]["lost"] = summary["bus"].get("lost", 0)
    result = RunResult(summary, table, system, channel=channel)
    if out_dir is not None:
        result.files = write_run_folder(out_dir, result, plots=plots)
    return result


def summarise(cfg: RunConfig, system: System, table: Array, t_ns: int, wall_s: float, frames_sent: int | None,
              status: str, error: str | None) -> dict[str, Any]:
    """The run's summary object (the `--json` schema of `dualarm-hil run`)."""
    planner = system.planner
    captures = {k: v / 1e9 for k, v in planner.captured.items()}
    captured = planner.done
    capture_time = max(captures.values()) if captured else None
    sim_time = t_ns / 1e9
    ps = planner.stats
    summary: dict[str, Any] = {
        "case": cfg.case,
        "status": status,
        "error": error,
        "captured": captured,
        "capture_time_s": capture_time,
        "capture_time_by_arm_s": captures,
        "true_pose_at_close": (closes := true_pose_at_close(system.plant, system.robot.limits)),
        "captured_in_box": captured and all(c["in_box"] for c in closes.values()),
        "sim_time_s": sim_time,
        "wall_time_s": wall_s,
        "real_time_factor": sim_time / wall_s if wall_s > 0 else None,
        **base_disturbance(table, capture_time),
        "rw_torque_nm": None if cfg.case != "balance" else [system.rwc.torque_min, system.rwc.torque_max],
        "rw_torque_sampled_nm": wheel_torque_range(table, cfg.case),
        "momentum_drift": momentum_drift(table),
        "frames": {"sent": frames_sent, "rejected": sum(system.rejected_frames().values()),
                   "rejected_by_reason": system.rejected_frames()},
        "final_errors": {k: {"position_m": e[0], "orientation": e[1]} for k, e in ps.last_errors.items()},
        "planner": {"cycles": ps.cycles, "planned": ps.planned, "prepared_used": ps.prepared_used,
                    "estimates_prepared_used": ps.estimates_prepared_used,
                    "stale_inputs": dict(ps.stale),
                    "missing_inputs": dict(ps.missing), "max_input_age_ms": ps.max_age_ms,
                    "min_singular_value": ps.sigma_min, "jc_resets": dict(getattr(ps, "resets", {}))},
        "joint_controllers": {jc.name: {"state": jc.state.name, "faults": int(jc.faults),
                                        "clock_drift_ppm": jc.config.clock_drift_ppm,
                                        "accepted": jc.stats.accepted, "rejected": dict(jc.stats.rejected)}
                              for jc in system.joints},
        **safe_hold_summary(system),
        "config": cfg.as_dict(),
    }
    return summary


def safe_hold_summary(system: System) -> dict[str, Any]:
    """How often JCs entered SAFE_HOLD over the run and why, and how many are in it at the end."""
    causes: dict[str, int] = {}
    entries = 0
    for jc in system.joints:
        for _t, _old, new, cause in jc.stats.transitions:
            if new.name == "SAFE_HOLD":
                entries += 1
                key = "consecutive E2E failures" if "E2E" in cause else \
                    "consecutive rejected setpoints" if "setpoints" in cause else cause
                causes[key] = causes.get(key, 0) + 1
    return {"jc_safe_hold": entries, "jc_safe_hold_causes": causes,
            "jc_safe_hold_at_end": [jc.name for jc in system.joints if jc.state.name == "SAFE_HOLD"]}


def write_run_folder(out: Path, result: RunResult, *, plots: bool = True) -> list[Path]:
    """summary.json, trajectories.csv (columns in docs/run-output.md), and the PNG plots; bus.log is already there."""
    files = []
    traj = out / "trajectories.csv"
    np.savetxt(traj, result.table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")
    files.append(traj)
    summary_path = out / "summary.json"
    if plots and len(result.table) > 1:
        from dualarm_hil.system.plots import write_plots

        files += write_plots(result.table, out, result.summary["case"], result.summary["capture_time_by_arm_s"])
    summary_path.write_text(json.dumps(result.summary, indent=2) + "\n")
    files.append(summary_path)
    log = out / "bus.log"
    if log.exists():
        files.append(log)
    return files
