"""One capture run in lockstep virtual time: build, run to capture or t_max, summarise, write the run folder."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from dualarm_hil.bus import load_database
from dualarm_hil.bus.busmodel import BusModel
from dualarm_hil.bus.busmodel_faults import Injection
from dualarm_hil.bus.channel import IdealChannel
from dualarm_hil.bus.channel_log import DEFAULT_CHANNEL_NAME, LogTarget, TeeListener
from dualarm_hil.executors.lockstep import LockstepExecutor
from dualarm_hil.system.assembly import System, build_system
from dualarm_hil.system.bus_errors import modelled_bus_errors, unmodelled_bus_errors
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.fault_injection import bus_rules, wrap_nodes
from dualarm_hil.system.recorder import Recorder
from dualarm_hil.system.reports import node_reports
from dualarm_hil.system.run_summary import FAULT_SETTLE_NS, SETTLE_NS, build_summary, job_summary, write_run_folder
from dualarm_hil.system.summary import bus_summary, true_pose_at_close
from firmware_sim.states import State

Array = NDArray[np.float64]
ProgressFn = Callable[[float, float], None]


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
    every node's frames and ``node_jitter_us`` adds to one node's; ``rng`` draws the jitter and the losses. The
    run's ``babble`` and ``corrupt`` faults are bus-model rules too (`fault_injection.bus_rules`).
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
    fault_rules, babblers = bus_rules(cfg.faults, load_database())
    return BusModel(cfg.bitrate, queue_policy=cfg.queue_policy, rng=rng, injections=injections + fault_rules,
                    babblers=babblers, worst_case_stuffing=cfg.worst_case_stuffing, log=log,
                    bus_off_recovery=cfg.bus_off_recovery)


def run_capture(cfg: RunConfig, *, out_dir: Path | None = None, progress: ProgressFn | None = None,
                plots: bool = True, render: bool = False, listeners: Sequence[can.Listener] = (),
                render_progress: Callable[[int, int], None] | None = None) -> RunResult:
    """Run one capture; with ``out_dir`` write summary.json, trajectories.csv, bus.log, the plots and with
    ``render`` the pictures (`dualarm-hil run` renders unless --no-render; they come after the run's clock,
    ``render_progress(done, total)`` after each).

    ``listeners`` receive every frame on the bus as it is delivered, stamped with virtual time (``run
    --dashboard`` passes the dashboard's).

    The bus log and the summary are written even when the run is interrupted (KeyboardInterrupt) or a
    component fails; the summary then says so in ``status``.
    """
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    system = build_system(cfg)
    channel = make_channel(cfg, None if out_dir is None else out_dir / "bus.log", system.bus_rng, listeners)
    ex = LockstepExecutor(channel, coalesce=True)  # the plant's idle instants run as one mj_step call
    ex.add(system.plant, can_node=False, priority=-1)
    recorder = Recorder(system.plant, period_ns=int(round(1e9 / cfg.record_hz)))
    ex.add(recorder, can_node=False, priority=-2)
    for node in wrap_nodes(system.nodes, cfg.faults):
        ex.add(node)
    ex.add_latch(system.plant)
    planner = system.planner
    t_end = int(round(cfg.t_max_s * 1e9))
    done_at: list[int] = []
    all_held_since: list[int] = []

    joints = system.joints
    safe_hold = State.SAFE_HOLD

    def stop(t_ns: int) -> bool:  # asked after every instant: the cheap tests first
        if not done_at and planner.done:
            done_at.append(t_ns)
        if planner.stopped_ns is not None:  # stopped on a fault: let the joints come to rest, then end
            return t_ns >= planner.stopped_ns + FAULT_SETTLE_NS
        if joints[0].state is safe_hold and all(jc.state is safe_hold for jc in joints):  # every JC stopped
            all_held_since[:] = all_held_since or [t_ns]
            if t_ns >= all_held_since[0] + FAULT_SETTLE_NS:
                return True
        else:
            all_held_since.clear()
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
    if status == "completed" and (planner.stopped_ns is not None or all_held_since):
        status = "fault_stop"
    wall = time.perf_counter() - wall0
    recorder.step(ex.now_ns, [])
    table = recorder.table()
    bus = bus_summary(cfg, channel, system, ex.now_ns)
    summary = build_summary(cfg, node_reports(system), table, t_ns=ex.now_ns, wall_s=wall, frames_sent=frames_sent,
                            lost=bus.get("lost", 0), status=status, error=error,
                            true_pose_at_close=true_pose_at_close(system.plant, system.robot.limits),
                            bus_off=bus.get("bus_off", 0),
                            bus_errors=modelled_bus_errors(channel) if isinstance(channel, BusModel)
                            else unmodelled_bus_errors(why="the ideal channel has no errors"))
    summary["bus"] = bus
    summary["jobs"] = job_summary(ex.job_stats())
    result = RunResult(summary, table, system, channel=channel)
    if out_dir is not None:
        result.files = write_run_folder(out_dir, summary, table, plots=plots, render=render,
                                        render_progress=render_progress)
    return result
