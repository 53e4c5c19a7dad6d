"""The run's faults in real time: the lockstep wrapper inside the node's process, and signals for hang and dead.

Every fault goes to the process hosting its node (``--faults`` of the node process) and is applied there by the
same `FaultyNode` the lockstep run uses, at the node's first step at or after the onset. When the node has a
process to itself (a JC in the ``per-node`` layout, the planner), ``hang`` and ``dead`` are real signals
(``--fault-signals``): at that step the process switches a dead JC's drive off (zero torque in its wire slot:
a dead board's amplifier disables) and sends itself SIGKILL, or sends itself SIGSTOP; the launcher sends SIGCONT
at a hang's end. A process stops itself because that is exact: a signal from the launcher would come a poll
late, after the node's next frame. ``babble`` and ``corrupt`` act on the wire: a real bus cannot be made to
destroy frames from software, so they are lockstep-only and refused here.

Supervision, not the launcher, decides what happens next: a process killed or stopped by a fault is not a
failed run (`Launch.failed_process` skips it), and the run goes on until the planner's ESTOP settles or t_max.
"""

from __future__ import annotations

import os
import signal
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

from dualarm_hil.system.fault_injection import WIRE_KINDS
from dualarm_hil.system.fault_spec import FaultSpec

#: Kinds done with a signal when the node has a process to itself.
SIGNAL_KINDS = ("hang", "dead")


class FaultProcess(Protocol):
    """What the faults need of a node process (the launcher's `_Proc`)."""

    name: str
    nodes: tuple[str, ...]
    argv: list[str]
    popen: Any
    faulted: bool


def refuse_wire_faults(faults: Sequence[FaultSpec]) -> None:
    """Raise ValueError for a fault a real-time run cannot make (babble, corrupt)."""
    wire = [str(f) for f in faults if f.kind in WIRE_KINDS]
    if wire:
        raise ValueError(f"{', '.join(wire)}: babble and corrupt act on the wire, and a real bus cannot be made to "
                         "destroy or flood frames from software; run them in lockstep (without --realtime)")


@dataclass
class SignalFault:
    """One fault done by signals to ``proc``: what was sent so far."""

    spec: FaultSpec
    proc: FaultProcess
    started: bool = False
    ended: bool = False
    #: the launcher's poll that saw the onset pass, and the bus time its SIGCONT ended a hang
    applied_ns: int | None = None
    ended_ns: int | None = None

    def next_ns(self) -> int | None:
        """The bus time of this fault's next signal (None: nothing more to send)."""
        if not self.started:
            return self.spec.onset_ns
        if self.spec.kind == "hang" and not self.ended:
            return self.spec.stop_ns
        return None


def assign(faults: Sequence[FaultSpec], procs: Sequence[FaultProcess]) -> list[SignalFault]:
    """Split the faults: hang/dead of a node alone in its process become `SignalFault`s; every other one is added
    to the ``--faults`` of the process hosting its node. Raises ValueError for a node no process hosts."""
    refuse_wire_faults(faults)
    signals = []
    for f in faults:
        host = next((p for p in procs if f.node in p.nodes), None)
        if host is None:
            raise ValueError(f"fault {f}: no process of this run hosts {f.node} (real hardware provides it?)")
        host.argv += ["--faults", str(f)]
        if f.kind in SIGNAL_KINDS and host.nodes == (f.node,):
            if "--fault-signals" not in host.argv:
                host.argv.append("--fault-signals")
            signals.append(SignalFault(f, host))
    return signals


def signal_self(spec: FaultSpec) -> None:
    """A node process's `FaultyNode.on_start` with ``--fault-signals``: SIGKILL for dead (its drive is off by
    now), SIGSTOP for hang (the launcher continues it at the hang's end)."""
    if spec.kind == "dead":
        os.kill(os.getpid(), signal.SIGKILL)
    elif spec.kind == "hang":
        os.kill(os.getpid(), signal.SIGSTOP)


def apply_due(signals: Sequence[SignalFault], now_ns: int, say: Callable[[str], None]) -> None:
    """At bus time ``now_ns`` (the launcher's poll): from a fault's onset on, its process is expected to stop or
    die (it does that itself); at a hang's end, SIGCONT."""
    for s in signals:
        pid = s.proc.popen.pid if s.proc.popen is not None else None
        if pid is None:
            continue
        if not s.started and now_ns >= s.spec.onset_ns:
            s.started = s.proc.faulted = True
            s.applied_ns = now_ns
            say(f"fault {s.spec}: {s.proc.name} (pid {pid}) {'kills' if s.spec.kind == 'dead' else 'stops'} "
                f"itself at its first step from {s.spec.onset_ns / 1e9:g} s")
        stop = s.spec.stop_ns
        if s.started and not s.ended and s.spec.kind == "hang" and stop is not None and now_ns >= stop:
            s.ended, s.ended_ns = True, now_ns
            _signal(pid, signal.SIGCONT)
            say(f"fault {s.spec}: continued {s.proc.name} at {now_ns / 1e9:.3f} s")


def next_signal_ns(signals: Sequence[SignalFault]) -> int | None:
    """The bus time of the next signal any fault has to send (the launcher sleeps no longer than that)."""
    due = [t for s in signals if (t := s.next_ns()) is not None]
    return min(due, default=None)


def annotate(injected: list[dict[str, Any]], signals: Sequence[SignalFault]) -> None:
    """Say in summary.json's ``faults.injected`` how each signal fault was made and when it went out."""
    for entry in injected:
        s = next((s for s in signals if str(s.spec) == entry["spec"]), None)
        entry["applied_by"] = f"SIG{'KILL' if s.spec.kind == 'dead' else 'STOP'} of its process" if s else \
            "the node process's fault wrapper"
        if s is not None and s.ended_ns is not None:
            entry["continued_t_s"] = s.ended_ns / 1e9


def release(signals: Sequence[SignalFault]) -> None:
    """SIGCONT every process a hang left stopped, so that it can stop cleanly and write its report."""
    for s in signals:
        if s.started and not s.ended and s.spec.kind == "hang" and s.proc.popen is not None:
            _signal(s.proc.popen.pid, signal.SIGCONT)
            s.ended = True


def _signal(pid: int, sig: int) -> None:
    try:
        os.kill(pid, sig)
    except ProcessLookupError:  # it had ended already
        pass
