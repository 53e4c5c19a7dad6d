"""`run_realtime`: the whole HIL as OS processes on a python-can bus, a capture in real time, one summary.

The launcher builds the assembly once (to validate the configuration, size the wire block and resolve each JC's
firmware configuration), creates the shared-memory wire block, starts its bus logger, then the node processes of
the layout (``per-node``: plant, planner, sensors and one ``python -m firmware_sim`` per JC; ``grouped``: the 12
JCs in one firmware process; ``compact``: the plant alone, planner and sensors in one process, the JCs in one). When
every process has reported ready it hands them one common epoch. It stops them all (SIGTERM) once the planner's
gripper CLOSE commands for every mission arm have been on the bus for the settle time (as lockstep stops), at
``t_max``, on SIGINT or SIGTERM, or when a process fails, then writes the run folder from their reports.

Processes never outlive it: each gets PR_SET_PDEATHSIG and checks its parent at start, is signalled and then
killed after a grace period, and the wire block is unlinked in a ``finally``.
"""

from __future__ import annotations

import os
import select
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from dualarm_hil.executors.clock import RunClock, check_time_scale
from dualarm_hil.realtime.bus_logger import BusLogger
from dualarm_hil.realtime.configs import jc_config_to_dict, read_json, write_json
from dualarm_hil.realtime.diagnostics.deadlines import loop_targets, planner_deadlines, worst
from dualarm_hil.realtime.diagnostics.probe import start_probes
from dualarm_hil.realtime.diagnostics.reports import trace_reports
from dualarm_hil.realtime.fault_signals import (
    SignalFault,
    annotate,
    apply_due,
    assign,
    next_signal_ns,
    refuse_wire_faults,
    release,
)
from dualarm_hil.realtime.process import ENV_PARENT_PID, ENV_RUN_ID, StopFlag, resolve_rt_priority
from dualarm_hil.realtime.roles import JC_OFFSET_NS, jc_configs_of
from dualarm_hil.realtime.shm_wires import JOINTS
from dualarm_hil.realtime.summary import nodes_of, realtime_summary, timing_of
from dualarm_hil.realtime.transport import (
    IN_PROCESS_INTERFACES,
    BusError,
    BusSpec,
    one_handle_hint,
    resolve_bus,
)
from dualarm_hil.robot.params import mission_arms
from dualarm_hil.system.run_summary import FAULT_SETTLE_NS, SETTLE_NS, write_run_folder

Array = NDArray[np.float64]
LAYOUTS = ("per-node", "grouped", "compact")
#: Wall time between the start line and the epoch (every process must have read it by then).
START_LEAD_NS = 400_000_000
STOP_GRACE_S = 15.0
POLL_S = 0.02
ProgressFn = Callable[[float, float], None]
#: Node processes run numpy's BLAS single-threaded: a worker pool would compete with the loops for the cores
#: (and, under SCHED_FIFO, run at normal priority while the loop waits on it).
SINGLE_THREADED = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
#: With ``rt_priority`` P, each process runs SCHED_FIFO at P plus this, deadline-monotonic: the plant (1 ms),
#: the JCs (5 ms ticks), the planner (commands due within COMMAND_DEADLINE_NS), then the sensor process, whose
#: SYNC job (about 2 ms of camera and GNC work) has the loosest deadline: its 20 ms processing latency.
RT_PRIORITY_OFFSETS = {"plant": 3, "planner": 2, "jcs": 1, "sensors": 0}
#: The planner runs only its SYNC and plan jobs at its own priority; the rest of its ticks (absorbing the
#: telemetry and camera frames, preparing FK, factorisation and estimates) wait below the JCs, at P plus this.
RT_PRIORITY_BACKGROUND = 0
#: The JC processes wake this long (wall µs) before each tick to take in the frames that came meanwhile: on
#: udp_multicast every frame reaches every process (~10 µs each to receive and drop in Python), and a tick after
#: the telemetry or command burst would otherwise start 100–300 µs late (docs/realtime.md).
JC_PREPOLL_US = 300.0


@dataclass
class RealtimeResult:
    """What a real-time run produced: the summary object, the plant's trajectories and the files written."""

    summary: dict[str, Any]
    table: Array
    out_dir: Path
    files: list[Path] = field(default_factory=list)


@dataclass
class _Proc:
    name: str
    argv: list[str]
    results: Path
    log: Path
    popen: subprocess.Popen | None = None
    killed: bool = False
    #: the DBC nodes it hosts, and whether an injected fault stopped or killed it (then it is not a failure)
    nodes: tuple[str, ...] = ()
    faulted: bool = False


#: The DBC nodes each role's process hosts.
ROLE_NODES = {"plant": (), "planner": ("PLANNER",), "sensors": ("CAM_A", "CAM_B", "GNC", "RWC", "EEC_A", "EEC_B")}


def process_plan(layout: str, *, run_dir: Path, shm: str, spec: BusSpec, time_scale: float, t_max_s: float,
                 rt_priority: int | None = None, jc_offset_us: float = JC_OFFSET_NS / 1e3,
                 exclude: Sequence[str] = (), jc_prepoll_us: float = JC_PREPOLL_US) -> list[_Proc]:
    """The node processes of ``layout`` and their command lines (``exclude``: nodes real hardware provides)."""
    if layout not in LAYOUTS:
        raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {layout!r}")
    py = sys.executable
    common = [*spec.cli_args(), "--shm", shm, "--config", str(run_dir / "run_config.json"),
              "--time-scale", repr(time_scale), "--duration", repr(t_max_s + 5.0),
              "--jc-offset-us", repr(jc_offset_us)]

    def priority(*kinds: str) -> list[str]:
        if rt_priority is None:
            return []
        background = ["--rt-priority-background", str(rt_priority + RT_PRIORITY_BACKGROUND)] \
            if "planner" in kinds else []
        return ["--rt-priority", str(rt_priority + max(RT_PRIORITY_OFFSETS[k] for k in kinds)), *background]

    jc_args = ["--jc-config", str(run_dir / "jc_config.json")]
    prepoll = ["--prepoll-us", repr(jc_prepoll_us)] if jc_prepoll_us else []
    joints = [j for j in JOINTS if j not in exclude]
    follow = [j for j in JOINTS if j in exclude]
    plant_extra = ["--follow", ",".join(follow)] if follow else []
    roles = [r for r in ("plant", "planner", "sensors") if r not in exclude]
    groups: list[tuple[str, list[str]]] = []
    if layout == "compact":  # the plant alone (it must never wait for another node's job), the rest shared
        if "plant" in roles:
            groups.append(("plant", ["-m", "dualarm_hil", "node", "plant", *plant_extra, *priority("plant")]))
        rest = [r for r in roles if r != "plant"]
        if rest:
            groups.append(("+".join(rest), ["-m", "dualarm_hil", "node", ",".join(rest), *priority(*rest)]))
    else:
        for role in roles:
            groups.append((role, ["-m", "dualarm_hil", "node", role, *(plant_extra if role == "plant" else []),
                                  *priority(role)]))
    if layout == "per-node":
        groups += [(f"jc-{j}", ["-m", "firmware_sim", "--joint", j, *jc_args, *priority("jcs"), *prepoll])
                   for j in joints]
    elif joints:
        groups.append(("jcs", ["-m", "firmware_sim", "--joints", ",".join(joints), *jc_args, *priority("jcs"),
                               *prepoll]))
    nodes = run_dir / "nodes"
    logs = run_dir / "logs"

    def hosts(name: str) -> tuple[str, ...]:
        if name.startswith("jc-"):
            return (f"JC_{name[3:]}",)
        if name == "jcs":
            return tuple(f"JC_{j}" for j in joints)
        return tuple(n for role in name.split("+") for n in ROLE_NODES[role])

    return [_Proc(name, [py, *argv, *common, "--name", name, "--results", str(nodes / f"{name}.json")],
                  nodes / f"{name}.json", logs / f"{name}.log", nodes=hosts(name)) for name, argv in groups]


def default_out_dir(case: str) -> Path:
    """runs/realtime-<case>-<time>."""
    return Path("runs") / f"realtime-{case}-{time.strftime('%Y%m%d-%H%M%S')}"


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class _Launch:
    """One run's processes, signals and logger (the body of `run_realtime`)."""

    def __init__(self, cfg: Any, spec: BusSpec, out: Path, time_scale: float, say: Callable[[str], None]) -> None:
        self.cfg, self.spec, self.out, self.time_scale, self.say = cfg, spec, out, time_scale, say
        self.stop = StopFlag()
        self.procs: list[_Proc] = []
        self.run_id = uuid.uuid4().hex[:12]
        self.clock: RunClock | None = None
        self.notes: list[str] = []
        self.probes: list[subprocess.Popen] = []
        #: the faults done by signals (`fault_signals`)
        self.signals: list[SignalFault] = []

    def env(self) -> dict[str, str]:
        """The environment of every process the run starts: its id, the launcher's pid, single-threaded BLAS."""
        return {**os.environ, ENV_RUN_ID: self.run_id, ENV_PARENT_PID: str(os.getpid()), "PYTHONUNBUFFERED": "1",
                **SINGLE_THREADED}

    def spawn(self, procs: list[_Proc], ready_w: int) -> None:
        env = self.env()
        for p in procs:
            with open(p.log, "wb") as log:
                p.popen = subprocess.Popen([*p.argv, "--ready-fd", str(ready_w)], stdin=subprocess.PIPE,
                                           stdout=log, stderr=subprocess.STDOUT, env=env, pass_fds=(ready_w,))
            self.procs.append(p)

    def failed_process(self) -> str | None:
        """A line naming the first process that exited, with the end of its log; None while all run."""
        for p in self.procs:
            if p.popen is not None and not p.faulted and p.popen.poll() is not None:
                if self._faulted_since(p):  # it died of its fault (read the clock after the exit was seen)
                    continue
                tail = p.log.read_text(errors="replace").strip().splitlines()[-1:] if p.log.exists() else []
                return f"process {p.name} exited with code {p.popen.returncode}" + (f": {tail[0]}" if tail else "")
        return None

    def _faulted_since(self, proc: _Proc) -> bool:
        """Whether an injected hang or dead of ``proc``'s node has begun by now (its exit is then the fault's)."""
        now = self.clock.bus_now_ns() if self.clock is not None else None
        hit = now is not None and any(s.proc is proc and s.spec.onset_ns <= now for s in self.signals)
        proc.faulted = proc.faulted or hit
        return hit

    def wait_ready(self, ready_r: int, timeout_s: float) -> None:
        waiting = {p.name for p in self.procs}
        deadline = time.monotonic() + timeout_s
        buf = b""
        while waiting:
            if self.stop():
                raise KeyboardInterrupt
            if (why := self.failed_process()) is not None:
                hint = one_handle_hint(self.spec) if "cannot open" in why else ""
                raise RuntimeError(f"{why} (before the start){hint}")
            if time.monotonic() > deadline:
                raise TimeoutError(f"processes not ready after {timeout_s:.0f} s: {', '.join(sorted(waiting))} "
                                   f"(logs in {self.out / 'logs'})")
            readable, _, _ = select.select([ready_r], [], [], 0.1)
            if readable:
                chunk = os.read(ready_r, 4096)
                buf += chunk
                *lines, buf = buf.split(b"\n")
                for line in lines:
                    parts = line.decode().split()
                    if len(parts) == 2 and parts[0] == "ready":
                        waiting.discard(parts[1])

    def start(self) -> int:
        epoch = time.time_ns() + START_LEAD_NS
        for p in self.procs:
            assert p.popen is not None and p.popen.stdin is not None
            p.popen.stdin.write(f"start {epoch}\n".encode())
            p.popen.stdin.close()
        self.clock = RunClock(epoch, self.time_scale)
        return epoch

    def terminate(self) -> None:
        """SIGTERM every process still running (the JCs first: the fastest to stop) and the probes (which write
        their traces when they stop), wait, SIGKILL what is left. A process an injected hang stopped is
        continued first, so that it can stop."""
        release(self.signals)
        running = [(p.name, p.popen) for p in sorted(self.procs, key=lambda p: not p.name.startswith("jc"))
                   if p.popen is not None] + [(f"probe pid {probe.pid}", probe) for probe in self.probes]
        for _name, popen in running:
            if popen.poll() is None:
                try:
                    popen.send_signal(signal.SIGTERM)
                except ProcessLookupError:
                    pass
            if popen.stdin is not None and not popen.stdin.closed:
                try:
                    popen.stdin.close()
                except OSError:
                    pass
        deadline = time.monotonic() + STOP_GRACE_S
        killed: set[str] = set()
        for name, popen in running:
            try:
                popen.wait(timeout=max(deadline - time.monotonic(), 0.1))
            except subprocess.TimeoutExpired:
                popen.kill()
                popen.wait()
                killed.add(name)
                self.notes.append(f"{name} did not stop within {STOP_GRACE_S:.0f} s and was killed")
        for p in self.procs:
            p.killed = p.killed or p.name in killed


@dataclass(frozen=True)
class RealtimeOptions:
    """How a capture runs in real time (`run_realtime`); every field is checked when the options are made.

    The bus: ``bus``, or ``interface``/``channel``/``bitrate``/``bus_kwargs``/``can_config`` resolved by python-can's
    rules (`resolve_bus`). ``exclude`` names the nodes real hardware provides (``planner``, ``sensors``, joints
    such as ``A1``, whose plant joint then follows that board's telemetry). ``rt_priority``: ``"auto"`` runs the
    loops SCHED_FIFO from `DEFAULT_RT_PRIORITY` where permitted (else normal scheduling), ``None``/``"off"`` normal
    scheduling, an int that base priority (refused with the reason if not permitted). ``probe`` pins a sleeper
    above every loop on each CPU (`dualarm_hil.realtime.diagnostics.probe`; needs SCHED_FIFO) and judges the
    targets outside its holds too (``timing.host_holds``). ``plots``/``render``: the run folder's plots and
    pictures (docs/run-output.md).
    """

    bus: BusSpec | None = None
    interface: str | None = None
    channel: str | int | None = None
    bitrate: int | None = None
    bus_kwargs: dict[str, Any] | None = None
    can_config: str | Path | None = None
    time_scale: float = 1.0
    out_dir: Path | None = None
    layout: str = "per-node"
    blf: bool = False
    rt_priority: int | str | None = "auto"
    plots: bool = True
    render: bool = False
    exclude: Sequence[str] = ()
    jc_offset_us: float = JC_OFFSET_NS / 1e3
    startup_timeout_s: float = 300.0
    probe: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "time_scale", check_time_scale(self.time_scale))
        if self.layout not in LAYOUTS:
            raise ValueError(f"layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        bad = [x for x in self.exclude if x not in ("planner", "sensors", *JOINTS)]
        if bad:
            raise ValueError(f"cannot exclude {', '.join(bad)}: real hardware can stand in for planner, sensors or "
                             f"joints {', '.join(JOINTS)}")
        if not self.startup_timeout_s > 0:
            raise ValueError(f"startup timeout must be > 0 s, got {self.startup_timeout_s!r}")

    def bus_spec(self) -> BusSpec:
        """The bus these options name."""
        return self.bus or resolve_bus(self.interface, self.channel, self.bitrate, self.bus_kwargs,
                                       config_file=self.can_config)


def run_realtime(cfg: Any, options: RealtimeOptions | None = None, *, progress: ProgressFn | None = None,
                 say: Callable[[str], None] = _say, listeners: Sequence[can.Listener] = (),
                 render_progress: Callable[[int, int], None] | None = None) -> RealtimeResult:
    """Run one capture in real time on a python-can bus as ``options`` say; write the run folder; return the
    summary.

    ``progress(t_s, t_max_s)`` is called as bus time passes, ``say`` gets the start-up lines, ``listeners`` see
    every frame on the bus (a live dashboard), ``render_progress(done, total)`` follows the pictures. The
    summary has the lockstep schema plus ``timing``; ``status`` is ``completed``, ``interrupted``
    (SIGINT/SIGTERM) or ``failed``.
    """
    o = options or RealtimeOptions()
    time_scale, layout, exclude, probe = o.time_scale, o.layout, o.exclude, o.probe
    refuse_wire_faults(cfg.faults)
    from dualarm_hil.system.assembly import build_system

    spec = o.bus_spec()
    if spec.interface in IN_PROCESS_INTERFACES:
        raise BusError(f"the python-can '{spec.interface}' bus does not leave its process: a real-time run needs "
                       "socketcan, udp_multicast or a real adapter")
    base_priority, scheduling = resolve_rt_priority(o.rt_priority, max(RT_PRIORITY_OFFSETS.values()))
    if probe and base_priority is None:
        raise ValueError("--probe needs the loops on SCHED_FIFO (its probes must outrank them to tell the host's "
                         f"holds apart), but this run would use {scheduling.removeprefix('scheduling: ')}")
    say(spec.describe())
    say(scheduling)
    out = o.out_dir or default_out_dir(cfg.case)
    out.mkdir(parents=True, exist_ok=True)
    (out / "nodes").mkdir(exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    for stale in [*(out / "nodes").glob("*.json"), *(out / "nodes").glob("*.lateness.npz"),
                  *(out / "nodes").glob("probe-cpu*.npz")]:
        stale.unlink()
    run = _Launch(cfg, spec, out, time_scale, say)
    main_thread = threading.current_thread() is threading.main_thread()
    restore = run.stop.install() if main_thread else (lambda: None)
    wall0 = time.perf_counter()
    status, error = "completed", None
    logger: BusLogger | None = None
    block = None
    system = None
    epoch = None
    started_at = None
    try:
        from dualarm_hil.realtime.plant_host import block_for_plant

        system = build_system(cfg)
        write_json(out / "run_config.json", cfg.as_dict())
        write_json(out / "jc_config.json", {n: jc_config_to_dict(c) for n, c in jc_configs_of(system).items()})
        block = block_for_plant(system.plant, f"dualarm-{run.run_id}")
        logs = [out / "bus.log"] + ([out / "bus.blf"] if o.blf else [])
        logger = BusLogger(spec, logs, listeners).start()
        procs = process_plan(layout, run_dir=out, shm=block.name, spec=spec, time_scale=time_scale,
                             t_max_s=cfg.t_max_s, rt_priority=base_priority, jc_offset_us=o.jc_offset_us,
                             exclude=exclude)
        run.signals = assign(cfg.faults, procs)
        if probe:
            run.probes = start_probes(out / "nodes", out / "logs", cfg.t_max_s * time_scale + o.startup_timeout_s
                                      + 60.0, run.env())
        ready_r, ready_w = os.pipe()
        try:
            run.spawn(procs, ready_w)
            os.close(ready_w)
            run.wait_ready(ready_r, o.startup_timeout_s)
        finally:
            os.close(ready_r)
        started_at = time.perf_counter()
        epoch = run.start()
        status, error = _supervise(run, logger, cfg, progress)
    except KeyboardInterrupt:
        status, error = "interrupted", "KeyboardInterrupt"
    except Exception as exc:  # a failed start (bad bus, a process died, ...): keep what ran
        status, error = "failed", f"{type(exc).__name__}: {exc}"
    finally:
        ended_wall_ns = time.time_ns()
        run.terminate()
        if logger is not None:
            logger.stop()
        if block is not None:
            block.close()
        restore()
    wall = time.perf_counter() - (started_at or wall0)
    if run.stop() and status == "completed":
        status, error = "interrupted", f"signal {run.stop.signal}"
    reports = _reports(run)
    table = _table(reports, system.plant if system is not None else None)
    loops, planner = timing_of(reports), nodes_of(reports).get("PLANNER")
    jcs, deadlines = worst(loops, "JC_"), planner_deadlines(planner, time_scale)
    stalls, host_holds = trace_reports(out / "nodes", time_scale, planner, system, probe, epoch, ended_wall_ns)
    timing = {"executor": "realtime", "time_scale": time_scale, "layout": layout, "run_id": run.run_id,
              "scheduling": {"policy": "SCHED_OTHER" if base_priority is None else "SCHED_FIFO",
                             "rt_priority": base_priority, "reason": scheduling},
              "shm": None if block is None else block.name,
              "epoch_wall_ns": epoch, "startup_s": None if started_at is None else started_at - wall0,
              "nodes": loops, "joint_controllers": jcs, "planner_deadlines": deadlines,
              "targets": loop_targets(jcs, deadlines),
              "stalls": stalls, "host_holds": host_holds,
              "processes": {p.name: {"pid": p.popen.pid if p.popen else None,
                                     "exit_code": p.popen.returncode if p.popen else None, "killed": p.killed,
                                     "status": reports.get(p.name, {}).get("status", "no report"),
                                     "loop_cpu_s": reports.get(p.name, {}).get("loop_cpu_s"),
                                     "notes": reports.get(p.name, {}).get("notes", [])} for p in run.procs},
              "notes": run.notes}
    bus_info = {"model": "python-can", **spec.as_dict(), "frames_logged": logger.frames if logger else 0,
                "logs": [str(p) for p in (logger.paths if logger else [])],
                "logger_error": logger.error if logger else None,
                "errors": _bus_errors(reports)}
    if status == "completed":
        failed = [n for n, r in reports.items() if r.get("status") == "failed"]
        if failed:
            status = "failed"
            error = "; ".join(f"{n}: {reports[n].get('error')}" for n in failed)
    if status == "completed" and (planner or {}).get("supervision", {}).get("stopped_s") is not None:
        status = "fault_stop"  # the planner stopped on a fault (and t_max came before the settle time ran out)
    ended_s = run.clock.bus_from_wall_s(ended_wall_ns / 1e9) / 1e9 if run.clock is not None else None
    summary = realtime_summary(cfg, reports, table, status=status, error=error, wall_s=wall, timing=timing,
                               bus=bus_info, ended_s=ended_s)
    annotate(summary["faults"]["injected"], run.signals)
    if "PLANNER" not in nodes_of(reports) and logger is not None and epoch is not None and run.clock is not None:
        _captures_from_bus(summary, logger, run.clock, cfg, table)
    result = RealtimeResult(summary, table, out)
    result.files = write_run_folder(out, summary, table, plots=o.plots, render=o.render,
                                    render_progress=render_progress)
    return result


def _supervise(run: _Launch, logger: BusLogger, cfg: Any, progress: ProgressFn | None) -> tuple[str, str | None]:
    """Wait for the capture (on the bus), t_max, a signal or a failure; return (status, error)."""
    assert run.clock is not None
    clock = run.clock
    mission = mission_arms(cfg.case)
    t_end = int(round(cfg.t_max_s * 1e9))
    while True:
        due = next_signal_ns(run.signals)  # a fault's signal goes out at its time, not up to a poll later
        wait_s = POLL_S if due is None else (clock.mono_at(due) - time.monotonic_ns()) / 1e9
        time.sleep(min(max(wait_s, 0.0), POLL_S))
        now = clock.bus_now_ns()
        if progress is not None:
            progress(max(now, 0) / 1e9, cfg.t_max_s)
        if run.stop():
            return "interrupted", f"signal {run.stop.signal}"
        apply_due(run.signals, now, run.say)  # before the process check: a faulted process has not failed
        if (why := run.failed_process()) is not None:
            return "failed", why
        if logger.error is not None:
            return "failed", f"bus logger: {logger.error}"
        if logger.estop_seen is not None:  # the planner stopped on a fault: let the joints come to rest
            if now >= clock.bus_from_wall_s(logger.estop_seen) + FAULT_SETTLE_NS:
                return "fault_stop", None
        elif all(k in logger.close_seen for k in mission):
            done = max(clock.bus_from_wall_s(logger.close_seen[k]) for k in mission)
            if now >= done + SETTLE_NS:
                return "completed", None
        if now >= t_end:
            return "completed", None


def _reports(run: _Launch) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for p in run.procs:
        if p.results.exists():
            try:
                out[p.name] = read_json(p.results, "node report")
            except ValueError as exc:
                out[p.name] = {"status": "unreadable report", "error": str(exc)}
        else:
            out[p.name] = {"status": "no report"}
    return out


def _table(reports: dict[str, dict[str, Any]], plant: Any) -> Array:
    """The trajectories of the run: the plant's raw samples replayed through the lockstep Recorder."""
    from dualarm_hil.realtime.plant_host import replay_rows
    from dualarm_hil.system.recorder import COLUMNS

    path = nodes_of(reports).get("plant", {}).get("samples")
    if path and Path(path).exists():
        return replay_rows(plant, np.load(path))
    return np.zeros((0, len(COLUMNS)))


def _bus_errors(reports: dict[str, dict[str, Any]]) -> dict[str, int]:
    total: dict[str, int] = {}
    for rep in reports.values():
        for key in ("foreign_own_ids", "error_frames", "send_errors"):
            total[key] = total.get(key, 0) + (rep.get("bus") or {}).get(key, 0)
    return total


def _captures_from_bus(summary: dict[str, Any], logger: BusLogger, clock: RunClock, cfg: Any, table: Array) -> None:
    """With an external planner: capture times are the bus times of its gripper CLOSE commands."""
    from dualarm_hil.system.summary import base_disturbance

    caps = {k: clock.bus_from_wall_s(ts) / 1e9 for k, ts in logger.close_seen.items()}
    mission = mission_arms(cfg.case)
    summary["capture_time_by_arm_s"] = caps
    summary["captured"] = all(k in caps for k in mission)
    summary["capture_time_s"] = max(caps.values()) if summary["captured"] else None
    summary["capture_source"] = "gripper CLOSE frames on the bus (external planner)"
    summary.update(base_disturbance(table, summary["capture_time_s"]))
