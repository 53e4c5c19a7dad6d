"""Faults of a lockstep run (`FaultSpec`) made real: a wrapped component, or a rule of the bus model.

``silent``, ``hang`` and ``dead`` wrap the node (`FaultyNode`): the executor steps the wrapper, which steps the
node, drops what it sends, or neither. ``babble`` and ``corrupt`` act on the wire, so they are bus-model rules
(`Babbler`, `Injection`); they need ``bus="model"``. The real-time run does the same with signals to the
node's process (`dualarm_hil.realtime.launcher`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

import can
from cantools.database.can import Database

from dualarm_hil.bus.busmodel_faults import Babbler, Injection
from dualarm_hil.system.fault_spec import FaultSpec

#: Kinds that need the bus model (they act on the wire, not on the node).
WIRE_KINDS = ("babble", "corrupt")


class FaultyNode:
    """``node`` with its faults applied: the executor sees the node's name, timing and jobs, and this `step`.

    * ``silent``: the node steps, and what it sends is dropped (its transmitter is dead);
    * ``hang``: the node is not stepped (frames for it are lost) and its outputs stay as they were, the
      plant holding a JC's last torque;
    * ``dead``: as ``hang`` for good, with the drive switched off first (a JC's torque, the wheels' torques 0).
    """

    def __init__(self, node: Any, faults: Sequence[FaultSpec], *,
                 on_start: Callable[[FaultSpec], None] | None = None) -> None:
        self.node = self.wrapped = node
        self.faults = tuple(faults)
        #: called once as each fault begins, after its own effect is set up (a real-time node process stops or
        #: kills itself here: `dualarm_hil.realtime.fault_signals`)
        self.on_start = on_start
        self._started: set[FaultSpec] = set()
        self.name = node.name
        self.period_ns = node.period_ns
        self.phase_ns = getattr(node, "phase_ns", 0)
        self._drive_off_done = False
        #: steps the fault swallowed, and frames it dropped
        self.skipped_steps = 0
        self.dropped_frames = 0

    def __getattr__(self, name: str) -> Any:
        if name in ("jobs", "wakeup"):  # only a node that declares them has them (the executors ask with getattr)
            return getattr(self.node, name)
        raise AttributeError(name)

    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """The node's step as the active faults leave it."""
        active = [f for f in self.faults if f.active(t_ns)]
        kinds = {f.kind for f in active}
        if "dead" in kinds and not self._drive_off_done:
            drive_off(self.node)
            self._drive_off_done = True
        for f in active:
            if f not in self._started:
                self._started.add(f)
                if self.on_start is not None:
                    self.on_start(f)
        if "dead" in kinds:
            self.skipped_steps += 1
            return []
        if "hang" in kinds:
            self.skipped_steps += 1
            return []
        out = self.node.step(t_ns, rx)
        if "silent" in kinds:
            self.dropped_frames += len(out)
            return []
        return out


def drive_off(node: Any) -> None:
    """Switch off what ``node`` drives: a JC's motor, the reaction wheels (a dead board's amplifier)."""
    wire = getattr(node, "wire", None)
    if wire is not None and hasattr(wire, "write_torque"):
        wire.write_torque(0.0)
    for wheel in getattr(node, "wheels", ()):
        wheel.write_torque(0.0)


def wrap_nodes(nodes: Iterable[Any], faults: Sequence[FaultSpec]) -> list[Any]:
    """``nodes`` with every node that has a silent, hang or dead fault wrapped in a `FaultyNode`."""
    out = []
    for node in nodes:
        mine = [f for f in faults if f.node == node.name and f.kind not in WIRE_KINDS]
        out.append(FaultyNode(node, mine) if mine else node)
    return out


def bus_rules(faults: Sequence[FaultSpec], db: Database) -> tuple[list[Injection], list[Babbler]]:
    """The bus-model rules of the wire faults: corruption of the node's frames, and its babbling on its
    highest-priority frame (the lowest ID it sends, with zero data of that frame's length)."""
    injections, babblers = [], []
    for f in faults:
        if f.kind == "corrupt":
            injections.append(Injection(node=f.node, corrupt=f.probability, start_ns=f.onset_ns, stop_ns=f.stop_ns))
        elif f.kind == "babble":
            own = sorted((m.frame_id, m.length) for m in db.messages if f.node in m.senders)
            frame_id, length = own[0]
            babblers.append(Babbler(node=f.node, frame_id=frame_id, start_ns=f.onset_ns, stop_ns=f.stop_ns,
                                    data=bytes(length)))
    return injections, babblers
