"""One node process of a real-time run: build what it hosts, wait for the start, run its loop, report.

Shared by ``dualarm-hil node ROLE`` and ``python -m firmware_sim``. A process started by the launcher writes
``ready <name>`` to ``--ready-fd`` and waits for ``start <epoch_ns>`` on stdin; one started by hand starts at
``--epoch-ns`` (a CLOCK_REALTIME instant, e.g. agreed with other machines) or now. SIGINT, SIGTERM and SIGHUP end
the loop after the current step; the process then writes its report (``--results``, JSON: status, timing per
node, frame counts, each node's final state) and exits 0 (1 if a component failed).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import can.cli

from dualarm_hil.executors.clock import RunClock, check_time_scale
from dualarm_hil.realtime.process import (
    ENV_PARENT_PID,
    GcWatch,
    StopFlag,
    die_with_parent,
    leave_real_time,
    tune_for_real_time,
)
from dualarm_hil.realtime.roles import JC_OFFSET_NS, Hosted
from dualarm_hil.realtime.shm import SharedBlockError, WireBlock
from dualarm_hil.realtime.shm_wires import JOINTS
from dualarm_hil.realtime.transport import BusPort, BusSpec, resolve_bus

if TYPE_CHECKING:
    from dualarm_hil.executors.realtime import RealtimeExecutor

#: How long a node waits for the wire block and for the plant's first encoder sample.
ATTACH_TIMEOUT_S = 60.0
#: Start delay of a hand-started node without --epoch-ns.
OWN_START_DELAY_NS = 200_000_000


def add_bus_arguments(p: argparse.ArgumentParser) -> None:
    """python-can's own bus flags (as ``python -m can.logger``) plus its configuration file."""
    can.cli.add_bus_arguments(p)
    p.add_argument("--can-config", metavar="FILE", default=None,
                   help="python-can configuration file (default: its usual ~/.canrc, ~/can.conf, /etc/can.conf)")


def add_node_arguments(p: argparse.ArgumentParser) -> None:
    """The options every node process takes."""
    add_bus_arguments(p)
    g = p.add_argument_group("real-time run")
    g.add_argument("--shm", metavar="NAME", help="shared-memory wire block of the run (plant, sensors, joints)")
    g.add_argument("--shm-timeout", type=float, default=ATTACH_TIMEOUT_S, metavar="S",
                   help="wait this long for the wire block and the plant's first sample [%(default)s]")
    g.add_argument("--config", metavar="FILE", help="run_config.json of the run (default: RunConfig defaults)")
    g.add_argument("--time-scale", type=float, default=1.0, metavar="F",
                   help="slow every clock by F (>= 1) for machines that cannot keep real time [%(default)s]")
    g.add_argument("--epoch-ns", type=int, default=None, metavar="N",
                   help="the run's t = 0 as a CLOCK_REALTIME instant in ns (default: 0.2 s from now)")
    g.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop by itself after S seconds of bus time (default: run until a signal)")
    g.add_argument("--results", metavar="FILE", help="write the report (JSON) here at exit")
    g.add_argument("--ready-fd", type=int, default=None, help=argparse.SUPPRESS)
    g.add_argument("--rt-priority", type=int, default=None, metavar="N",
                   help="run the loop SCHED_FIFO at priority N (needs CAP_SYS_NICE; default: normal scheduling)")
    g.add_argument("--rt-priority-background", type=int, default=None, metavar="N",
                   help="with --rt-priority, run the releases that do no urgent declared job (all but the "
                        "planner's SYNC and plan) at this lower SCHED_FIFO priority")
    g.add_argument("--prepoll-us", type=float, default=0.0, metavar="US",
                   help="wake US before each release to take the frames in, so that the step starts on time "
                        "(what a board's CAN receive interrupt does; useful where every frame reaches every "
                        "process, as on udp_multicast) [%(default)s: off]")
    g.add_argument("--jc-offset-us", type=float, default=JC_OFFSET_NS / 1e3, metavar="US",
                   help="JC ticks this long after the plant step of the same millisecond, plus (i mod 5) ms for "
                        "joint i [%(default)s]")
    g.add_argument("--name", default=None, help="process name in logs and reports")
    g.add_argument("--faults", action="append", default=[], metavar="SPEC",
                   help="inject NODE:KIND@ONSET_S[+DURATION_S] (silent, hang or dead) into a node of this process, "
                        "as the lockstep run does (docs/faults.md; repeatable)")
    g.add_argument("--fault-signals", action="store_true",
                   help="the node is alone in this process: a hang stops the process (SIGSTOP, until SIGCONT), "
                        "dead kills it (SIGKILL)")


def bus_spec_from_args(args: argparse.Namespace) -> BusSpec:
    """The bus the python-can flags (or their environment and config files) describe.

    As ``can.cli.create_bus_from_namespace`` does, ``--fd``, ``--data-bitrate`` and ``--timing`` go to the bus
    as keyword arguments.
    """
    extra = dict(getattr(args, "bus_kwargs", None) or {})
    for key in ("fd", "data_bitrate", "timing"):
        if key in args:
            extra[key] = getattr(args, key)
    return resolve_bus(getattr(args, "interface", None), getattr(args, "channel", None),
                       getattr(args, "bitrate", None), extra or None, config_file=getattr(args, "can_config", None))


def wait_for_start(ready_fd: int, name: str, stop: StopFlag) -> int | None:
    """Tell the launcher we are ready, then read ``start <epoch_ns>`` from stdin (None: stopped first)."""
    os.write(ready_fd, f"ready {name}\n".encode())
    os.close(ready_fd)
    while not stop():
        readable, _, _ = select.select([sys.stdin], [], [], 0.1)
        if not readable:
            continue
        line = sys.stdin.buffer.readline().decode().split()
        if len(line) == 2 and line[0] == "start":
            return int(line[1])
        return None  # stdin closed or garbage: the launcher gave up
    return None


def _plain(obj: Any) -> Any:
    """JSON fallback for numpy scalars and other odd values."""
    item = getattr(obj, "item", None)
    return item() if callable(item) else str(obj)


def write_report(path: str | Path, report: dict[str, Any]) -> None:
    """Write atomically (a reader never sees half a file)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(report, indent=1, default=_plain) + "\n")
    tmp.replace(path)


def trace_path(results: str | Path) -> Path:
    """Where a process with report ``results`` (``nodes/<name>.json``) writes its loops' lateness traces."""
    path = Path(results)
    return path.with_name(path.stem + ".lateness.npz")


def write_traces(path: Path, traces: dict[str, dict[str, Any]]) -> None:
    """Every loop's lateness trace as one ``.npz`` (``<component>.lateness_ns``, ``.duration_ns``,
    ``.first_release_ns``, ``.period_ns``), written atomically; `dualarm_hil.realtime.diagnostics.stalls.load_traces`
    reads it."""
    import numpy as np

    arrays = {f"{name}.{key}": np.asarray(value, dtype=np.int64) for name, t in traces.items()
              for key, value in t.items()}
    tmp = path.with_name(path.name + ".tmp")
    with tmp.open("wb") as f:
        np.savez(f, **arrays)
    tmp.replace(path)


class NodeProcess:
    """Runs a `Hosted` set of components in this process; see the module docstring for the protocol."""

    def __init__(self, args: argparse.Namespace, name: str) -> None:
        self.args = args
        self.name = name
        self.clock: RunClock | None = None
        self.report: dict[str, Any] = {"process": name, "pid": os.getpid(), "status": "starting", "error": None,
                                       "notes": []}

    def now_ns(self) -> int:
        """Bus time now (0 before the start): what wires stamp their writes with."""
        return self.clock.bus_now_ns() if self.clock is not None else 0

    def say(self, text: str) -> None:
        """One line on stderr."""
        print(f"{self.name}: {text}", file=sys.stderr, flush=True)

    def run(self, build: Any, *, needs_shm: bool, creates_shm: bool = False) -> int:
        """``build(block, now_ns) -> Hosted``; run it to the end; return the exit status.

        With ``creates_shm`` (a process hosting the plant) a missing block is not waited for: ``build`` gets
        None and creates it (``Hosted.block``), and this process unlinks it at the end.
        """
        args = self.args
        if os.environ.get(ENV_PARENT_PID):
            die_with_parent()
        stop = StopFlag()
        restore = stop.install()
        block: WireBlock | None = None
        port: BusPort | None = None
        hosted: Hosted | None = None
        executor = None
        failed = False
        try:
            time_scale = check_time_scale(args.time_scale)
            if needs_shm:
                if not args.shm:
                    raise ValueError("--shm NAME is required: the wires of the plant, sensors and joints")
                try:
                    block = WireBlock.attach(args.shm, timeout_s=0.0 if creates_shm else args.shm_timeout)
                except SharedBlockError:
                    if not creates_shm:
                        raise
            hosted = build(block, self.now_ns)
            if args.faults:
                hosted.components = faulty_components(hosted.components, args.faults, args.fault_signals)
            if hosted.block is not None:
                block = hosted.block
                self.say(f"created the wire block {block.name!r}")
            can_nodes = any(opts.get("can_node", True) for _, opts in hosted.components)
            bus = None
            if can_nodes:
                spec = bus_spec_from_args(args)
                self.say(spec.describe())
                bus = spec.open()
            self.report["notes"] += tune_for_real_time(args.rt_priority)
            if args.ready_fd is not None:
                epoch = wait_for_start(args.ready_fd, self.name, stop)
            else:
                epoch = args.epoch_ns or time.time_ns() + OWN_START_DELAY_NS
            if epoch is None:
                self.report["status"] = "stopped"
                if bus is not None:
                    bus.shutdown()
                return 0
            self.clock = clock = RunClock(epoch, time_scale)
            from dualarm_hil.realtime.transport import node_ids

            if bus is not None:
                from dualarm_hil.bus import load_database

                own, accept = node_ids(load_database(), hosted.dbc_nodes)
                port = BusPort(bus, clock, own_ids=own, accept_ids=accept | hosted.accept_ids)
            from dualarm_hil.executors.realtime import RealtimeExecutor

            executor = RealtimeExecutor(port, clock, prepoll_ns=int(round(args.prepoll_us * 1e3)))
            for component, opts in hosted.components:
                executor.add(component, **opts)
            if block is not None and any(type(getattr(c, "wrapped", c)).__name__ == "JointController"
                                        for c in executor.components):
                self._wait_for_plant(block, stop)
            if port is not None:
                port.poll()  # anything queued before the epoch is not this run's
            until = None if args.duration is None else int(round(args.duration * 1e9))
            cpu0 = time.process_time()
            with GcWatch() as collector:
                stats = executor.run(until_ns=until, should_stop=stop, before_wait=self._priority_switch(executor))
            self.report["gc"] = collector.report()
            self.report["loop_cpu_s"] = time.process_time() - cpu0
            self.report["status"] = "stopped" if stats.stopped else "completed"
        except Exception as exc:  # report it; the launcher marks the run failed
            failed = True
            self.report["status"] = "failed"
            self.report["error"] = f"{type(exc).__name__}: {exc}"
            traceback.print_exc()
        finally:
            leave_real_time()
            self._finish(executor, port, hosted, stop)
            if port is not None:
                port.close()
            if block is not None:
                block.close()
            restore()
        return 1 if failed else 0

    def _priority_switch(self, executor: RealtimeExecutor) -> Callable[[int], None] | None:
        """With --rt-priority and --rt-priority-background: before sleeping towards each release, the priority its
        steps need (an urgent release must wake the process at its own priority, not behind the JCs). Which
        releases are urgent the executor says from its components' declared jobs (`RealtimeExecutor.urgent`); a
        process whose components declare no urgent job runs every release at --rt-priority."""
        high, low = self.args.rt_priority, self.args.rt_priority_background
        if high is None or low is None or not executor.has_urgent_jobs or os.sched_getscheduler(0) != os.SCHED_FIFO:
            return None
        if not 1 <= low < high:
            raise ValueError(f"--rt-priority-background {low} must be 1..{high - 1} (below --rt-priority {high})")
        params = {True: os.sched_param(high), False: os.sched_param(low)}
        now = [True]
        urgent = executor.urgent

        def switch(release_ns: int) -> None:
            want = urgent(release_ns)
            if want != now[0]:
                os.sched_setparam(0, params[want])
                now[0] = want

        return switch

    def _wait_for_plant(self, block: WireBlock, stop: StopFlag) -> None:
        deadline = time.monotonic() + self.args.shm_timeout
        while block.joint_sensor[0].seq() == 0:
            if stop() or time.monotonic() > deadline:
                raise TimeoutError(f"the plant published no encoder sample in {block.name!r} "
                                   f"within {self.args.shm_timeout:.0f} s")
            time.sleep(0.01)

    def _finish(self, executor: Any, port: BusPort | None, hosted: Hosted | None, stop: StopFlag) -> None:
        rep = self.report
        rep["signal"] = stop.signal
        rep["cpu_s"] = time.process_time()
        if executor is not None:
            rep["t_ns"] = executor.now_ns
            rep["frames_sent"] = executor.frames_sent
            rep["timing"] = executor.timing()
            rep["jobs"] = executor.job_stats()
        if port is not None:
            rep["bus"] = {"sent": port.sent, "received": port.received, "echoes_dropped": port.echoes,
                          "foreign_own_ids": port.foreign_own_ids, "filtered": port.filtered,
                          "error_frames": port.error_frames, "send_errors": port.send_errors}
        out_dir = Path(self.args.results).parent if self.args.results else None
        if hosted is not None:
            try:
                rep["nodes"] = hosted.report(out_dir)
            except Exception as exc:  # the report must still be written
                rep["report_error"] = f"{type(exc).__name__}: {exc}"
                traceback.print_exc()
        if self.args.results:
            if executor is not None:
                try:
                    write_traces(trace_path(self.args.results), executor.traces())
                except Exception:  # the report must still be written
                    traceback.print_exc()
            write_report(self.args.results, rep)


def faulty_components(components: list[tuple[Any, dict[str, Any]]], texts: list[str], signals: bool = False
                      ) -> list[tuple[Any, dict[str, Any]]]:
    """The process's components with the ``--faults`` on them (`FaultyNode`, as in lockstep; with ``signals``
    a hang or dead stops or kills this process, `fault_signals.signal_self`); a fault on a node this process does
    not host is an error."""
    from dualarm_hil.realtime.fault_signals import signal_self
    from dualarm_hil.system.fault_injection import WIRE_KINDS, FaultyNode
    from dualarm_hil.system.fault_spec import parse_fault

    faults = [parse_fault(text) for text in texts]
    names = {getattr(c, "name", None) for c, _ in components}
    for f in faults:
        if f.node not in names:
            hosted = ", ".join(sorted(map(str, names)))
            raise ValueError(f"fault {f}: {f.node} is not a node of this process ({hosted})")
        if f.kind in WIRE_KINDS:
            raise ValueError(f"fault {f}: {f.kind} acts on the wire and needs the lockstep bus model")
    out = []
    for c, opts in components:
        mine = [f for f in faults if f.node == getattr(c, "name", None)]
        out.append((FaultyNode(c, mine, on_start=signal_self if signals else None), opts) if mine else (c, opts))
    return out


def builder_for(roles: list[str], *, joints: list[str] | None = None, follow: list[str] | None = None,
                config: str | None = None, jc_config: str | None = None, shm_name: str | None = None,
                jc_offset_ns: int = JC_OFFSET_NS) -> tuple[Any, bool]:
    """(``build(block, now_ns) -> Hosted``, whether it needs the wire block) for a set of roles.

    The heavy roles build the lockstep assembly once (`build_system`) from ``config`` (run_config.json) and take
    their components from it; the joints alone with ``jc_config`` need neither numpy nor MuJoCo.
    """
    from dualarm_hil.realtime.roles import ROLES, host_joints

    bad = [r for r in roles if r not in ROLES]
    if bad or not roles:
        raise ValueError(f"unknown role(s) {', '.join(bad) or '(none)'}: roles are {', '.join(ROLES)}")
    if follow and "plant" not in roles:
        raise ValueError("--follow is a plant option: the plant drives those joints after their JC_TLM frames")
    if joints is not None and "joints" not in roles:
        raise ValueError("--joints needs the joints role")
    heavy = [r for r in roles if r != "joints"] or ([] if jc_config else ["joints"])

    def build(block: WireBlock | None, now_ns: Any) -> Hosted:
        hosted = Hosted()
        system = cfg = None
        if heavy:
            from dualarm_hil.realtime.configs import read_run_config
            from dualarm_hil.system.assembly import build_system
            from dualarm_hil.system.config import RunConfig

            cfg = read_run_config(config) if config else RunConfig()
            system = build_system(cfg)
        if block is None and "plant" in roles and shm_name:
            from dualarm_hil.realtime.plant_host import block_for_plant

            block = hosted.block = block_for_plant(system.plant, shm_name)  # type: ignore[union-attr]
        assert block is not None or roles == ["planner"]
        if "plant" in roles:
            from dualarm_hil.realtime.roles import host_plant

            hosted = hosted.merge(host_plant(system, cfg, block, follow or ()))  # type: ignore[arg-type]
        if "planner" in roles:
            from dualarm_hil.realtime.roles import host_planner

            hosted = hosted.merge(host_planner(system))
        if "sensors" in roles:
            from dualarm_hil.realtime.roles import host_sensors

            hosted = hosted.merge(host_sensors(system, block, now_ns))  # type: ignore[arg-type]
        if "joints" in roles:
            if jc_config:
                from dualarm_hil.realtime.configs import read_jc_configs

                configs = read_jc_configs(jc_config)
            else:
                from dualarm_hil.realtime.roles import jc_configs_of

                configs = jc_configs_of(system)
            hosted = hosted.merge(host_joints(joints or list(JOINTS), block, now_ns, configs,  # type: ignore[arg-type]
                                              offset_ns=jc_offset_ns))
        return hosted

    return build, roles != ["planner"]

