"""Run a schedule on the bus model in lockstep with stand-in senders, and measure each frame's response time.

One component per sending node sends that node's frames with random payloads (exact stuffing varies): cyclic
frames at ``offset + k * period``, OnSync frames at the node's first tick after the cycle's SYNC arrived (the
SYNC's sender: with the SYNC). A
frame's measured response time is from its initiating event (its nominal release; for OnSync frames the
start of the cycle) to its last EOF bit: what the response-time analysis bounds.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can
import numpy as np

from dualarm_hil.bus.busmodel import BusModel, QueuePolicy
from dualarm_hil.bus.busmodel_faults import Injection
from dualarm_hil.bus.channel_log import LogTarget
from dualarm_hil.bus.schedule import CYCLIC, ON_SYNC, Schedule, ScheduledFrame
from dualarm_hil.executors.lockstep import LockstepExecutor


class ScheduleSender:
    """Stand-in for one node: sends its scheduled frames, nothing else."""

    def __init__(
        self, node: str, frames: Sequence[ScheduledFrame], sync_id: int | None, tick_ns: int,
        rng: np.random.Generator,
    ) -> None:
        self.name = node
        self._cyclic = [f for f in frames if f.send_type == CYCLIC and f.period_ns]
        self._on_sync = [f for f in frames if f.send_type == ON_SYNC]
        self._sync_id = sync_id
        self._rng = rng
        steps = [f.period_ns for f in self._cyclic if f.period_ns] + [f.offset_ns for f in self._cyclic]
        if self._on_sync:
            steps.append(tick_ns)
        self.period_ns = math.gcd(*steps) or tick_ns
        self.phase_ns = 0

    def _frame(self, f: ScheduledFrame) -> can.Message:
        return can.Message(arbitration_id=f.frame_id, data=self._rng.bytes(f.dlc), is_extended_id=False)

    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """Send the cyclic frames due now, and the OnSync frames if a SYNC arrived since the last step."""
        due = [f for f in self._cyclic
               if t_ns >= f.offset_ns and (t_ns - f.offset_ns) % f.period_ns == 0]  # type: ignore[operator]
        out = [self._frame(f) for f in due]
        # The SYNC's own sender does not hear it on the bus: it sends its OnSync frames with it.
        if self._on_sync and (any(m.arbitration_id == self._sync_id for m in rx)
                              or any(f.frame_id == self._sync_id for f in due)):
            out += [self._frame(f) for f in self._on_sync]
        return out


@dataclass(frozen=True)
class MeasuredFrame:
    """Measured response times of one frame over a run (ns, from its initiating event)."""

    name: str
    frame_id: int
    count: int
    max_response_ns: int
    mean_response_ns: float


@dataclass
class ScheduleRun:
    """What a simulated run of a schedule measured, with the bus model for further statistics."""

    measured: dict[str, MeasuredFrame]
    bus: BusModel
    duration_ns: int

    def mean_load(self) -> float:
        """Average bus load over the run."""
        return float(self.bus.bus_load(self.duration_ns, self.duration_ns)[0])


def simulate_schedule(
    schedule: Schedule,
    bitrate: int,
    duration_ns: int,
    *,
    seed: int = 0,
    jitter_ns: int = 0,
    sync_tick_ns: int = 1_000_000,
    queue_policy: QueuePolicy | str = QueuePolicy.PRIORITY,
    worst_case_stuffing: bool = False,
    log: LogTarget = None,
    progress: Callable[[int], None] | None = None,
) -> ScheduleRun:
    """Run the schedule for ``duration_ns`` on a :class:`BusModel` and measure every periodic frame.

    ``jitter_ns`` is injected on every frame (uniform, seeded); ``sync_tick_ns`` is how often nodes look for
    the SYNC. Event frames are not sent.
    """
    root = np.random.default_rng(seed)
    bus_rng, node_rng = root.spawn(2)
    injections = [Injection(jitter_ns=jitter_ns)] if jitter_ns else []
    bus = BusModel(bitrate, queue_policy=queue_policy, rng=bus_rng, injections=injections,
                   worst_case_stuffing=worst_case_stuffing, log=log)
    sync = schedule.sync
    by_node: dict[str, list[ScheduledFrame]] = {}
    for f in schedule.frames:
        by_node.setdefault(f.sender, []).append(f)
    ex = LockstepExecutor(bus)
    for node, rng in zip(sorted(by_node), node_rng.spawn(len(by_node)), strict=True):
        ex.add(ScheduleSender(node, by_node[node], sync.frame_id if sync else None, sync_tick_ns, rng))
    try:
        ex.run_until(duration_ns, progress=progress, progress_every_ns=max(duration_ns // 100, 1))
    finally:
        ex.close()
    return ScheduleRun(_measure(schedule, bus), bus, duration_ns)


def _measure(schedule: Schedule, bus: BusModel) -> dict[str, MeasuredFrame]:
    sync = schedule.sync
    responses: dict[int, list[int]] = {}
    for r in bus.records:
        if r.outcome != "delivered":
            continue
        responses.setdefault(r.frame_id, []).append(r.t_delivered_ns - _initiating_event(schedule, r.frame_id,
                                                                                           r.t_submit_ns, sync))
    out = {}
    for f in schedule.frames:
        rs = responses.get(f.frame_id)
        if rs:
            out[f.name] = MeasuredFrame(f.name, f.frame_id, len(rs), max(rs), float(np.mean(rs)))
    return out


def _initiating_event(schedule: Schedule, frame_id: int, t_submit: int, sync: ScheduledFrame | None) -> int:
    f = next(f for f in schedule.frames if f.frame_id == frame_id)
    if f.send_type == ON_SYNC and sync is not None and sync.period_ns:
        return (t_submit - sync.offset_ns) // sync.period_ns * sync.period_ns + sync.offset_ns
    return t_submit
