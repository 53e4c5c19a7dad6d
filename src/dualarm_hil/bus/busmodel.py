"""A bit-level model of one classic CAN bus behind the channel interface of the lockstep executor.

Each frame occupies the bus for its exact bit length (stuffing from its content, or the worst case), the
bus is arbitrated by identifier among the frames at the heads of the node queues when it goes idle, each
node's transmit queue is priority-ordered or FIFO, and faults are injected by node and frame ID. Every
frame's timing is recorded (:class:`~dualarm_hil.bus.busmodel_stats.FrameRecord`), and every node's error
counters and states follow ISO 11898-1's fault confinement (:mod:`~dualarm_hil.bus.busmodel_errors`), bus-off
recovery after 128 × 11 recessive bits included.
"""

from __future__ import annotations

import heapq
from collections import deque
from collections.abc import Iterable
from enum import StrEnum

import can
import numpy as np

from dualarm_hil.bus.bitlen import EOF_BITS, ERROR_FRAME_BITS, IFS_BITS, FrameBits, bit_time_ns, message_bits
from dualarm_hil.bus.bitlen import worst_case_bits as _worst_case_bits
from dualarm_hil.bus.busmodel_errors import (
    RECOVERY_SEQUENCE_BITS,
    RECOVERY_SEQUENCES,
    SUSPEND_TRANSMISSION_BITS,
    ErrorState,
    FaultConfinement,
    NodeErrorReport,
)
from dualarm_hil.bus.busmodel_faults import Babbler, Injection
from dualarm_hil.bus.busmodel_stats import FrameRecord, FrameStats, bus_load, summarize
from dualarm_hil.bus.channel import Broadcast, BroadcastPort, check_time
from dualarm_hil.bus.channel_log import DEFAULT_CHANNEL_NAME, LogTarget, error_frame
from dualarm_hil.component import NEVER_NS

#: Bits from a frame's end (bus idle) back to where its trailing recessive stretch began: ACK delimiter and EOF
#: (8) plus the intermission (3) after a frame; error delimiter (8) plus intermission after an error frame.
_RECESSIVE_TAIL_BITS = 11


class BusModelError(RuntimeError):
    """Something a real bus cannot do (two nodes sending the same identifier at once)."""


class QueuePolicy(StrEnum):
    """How a node's controller picks the next frame to enter arbitration."""

    PRIORITY = "priority"  # lowest identifier first (what CAN schedulability analysis assumes)
    FIFO = "fifo"  # in the order sent (a software queue in front of one mailbox: priority inversion)


_Item = tuple[int, int, str, FrameRecord, can.Message]  # (identifier, sequence, node, record, frame)


class _TxQueues:
    """Every node's transmit queue, arranged so that arbitration is cheap.

    The frames of all priority-queue nodes share one heap: a node's head is its lowest identifier, so the
    lowest of them all is the winner among those nodes. FIFO nodes keep a deque each; only its head competes.
    """

    __slots__ = ("default", "policies", "n", "_heap", "_fifo", "_count")

    def __init__(self, default: QueuePolicy) -> None:
        self.default = default
        self.policies: dict[str, QueuePolicy] = {}
        self.n = 0
        self._heap: list[_Item] = []
        self._fifo: dict[str, deque[_Item]] = {}
        self._count: dict[str, int] = {}

    def count(self, node: str) -> int:
        return self._count.get(node, 0)

    def push(self, item: _Item, *, front: bool = False) -> None:
        """Queue a frame; ``front`` puts back a frame whose attempt failed (it stays the node's next)."""
        node = item[2]
        self.n += 1
        self._count[node] = self._count.get(node, 0) + 1
        if self.policies.get(node, self.default) is QueuePolicy.PRIORITY:
            heapq.heappush(self._heap, item)
        else:
            fifo = self._fifo.setdefault(node, deque())
            fifo.appendleft(item) if front else fifo.append(item)

    def pop_winner_without(self, node: str, t_ns: int) -> _Item:
        """Like :meth:`pop_winner` with ``node`` kept out (suspended); only reached after errors, so simply."""
        heads: dict[str, _Item] = {}
        for it in self._heap:
            if it[2] != node and (it[2] not in heads or it < heads[it[2]]):
                heads[it[2]] = it
        for name, fifo in self._fifo.items():
            if name != node and fifo:
                heads[name] = fifo[0]
        best = min(heads.values())
        for other in heads.values():
            if other[0] == best[0] and other[2] != best[2]:
                _same_id(best, other, t_ns)
        fifo = self._fifo.get(best[2])
        if fifo and fifo[0] is best:
            fifo.popleft()
        else:
            self._heap.remove(best)
            heapq.heapify(self._heap)
        self.n -= 1
        self._count[best[2]] -= 1
        return best

    def pop_winner(self, t_ns: int) -> _Item:
        """Remove and return the frame that wins arbitration among the nodes' heads."""
        best: _Item | None = self._heap[0] if self._heap else None
        if best is not None and len(self._heap) > 1:
            for child in self._heap[1:3]:  # an equal key would sit right below the root
                if child[0] == best[0] and child[2] != best[2]:
                    _same_id(best, child, t_ns)
        source: deque[_Item] | None = None
        for fifo in self._fifo.values():
            if fifo:
                head = fifo[0]
                if best is None or head[0] < best[0]:
                    best, source = head, fifo
                elif head[0] == best[0]:
                    _same_id(best, head, t_ns)
        assert best is not None
        item = source.popleft() if source is not None else heapq.heappop(self._heap)
        self.n -= 1
        self._count[item[2]] -= 1
        return item

    def drain(self, node: str) -> list[_Item]:
        """Remove every frame of ``node``."""
        mine = [it for it in self._heap if it[2] == node]
        if mine:
            self._heap = [it for it in self._heap if it[2] != node]
            heapq.heapify(self._heap)
        mine += self._fifo.pop(node, ())
        self.n -= len(mine)
        self._count[node] = 0
        return mine


def _same_id(a: _Item, b: _Item, t_ns: int) -> None:
    raise BusModelError(f"nodes {a[2]!r} and {b[2]!r} both entered ID {a[0]:#05x} into arbitration at "
                        f"t = {t_ns} ns: an identifier must belong to one node")


class _Tx:
    """The transmission attempt on the bus now."""

    __slots__ = ("node", "item", "t_start", "t_done", "ok")

    def __init__(self, node: str, item: _Item, t_start: int, t_done: int, ok: bool) -> None:
        self.node, self.item, self.t_start, self.t_done, self.ok = node, item, t_start, t_done, ok


class BusModel(BroadcastPort):
    """A classic CAN bus at ``bitrate`` bit/s, in integer-nanosecond virtual time.

    ``worst_case_stuffing`` makes every frame as long as the worst stuffing pattern allows (what the
    schedulability analysis assumes); otherwise stuffing is computed exactly from each frame's content.
    ``rng`` (a seeded numpy Generator) is required by any random injection. Frames are logged when
    delivered (last EOF bit), error frames when their flag starts. ``bus_off_recovery=False`` keeps a bus-off
    node off the bus for good (a controller waiting for its host's restart request that never comes).
    """

    def __init__(
        self,
        bitrate: int = 1_000_000,
        *,
        queue_policy: QueuePolicy | str = QueuePolicy.PRIORITY,
        rng: np.random.Generator | None = None,
        injections: Iterable[Injection] = (),
        babblers: Iterable[Babbler] = (),
        worst_case_stuffing: bool = False,
        log: LogTarget = None,
        channel_name: str = DEFAULT_CHANNEL_NAME,
        record: bool = True,
        bus_off_recovery: bool = True,
    ) -> None:
        self.bitrate = bitrate
        self.bus_off_recovery = bus_off_recovery
        self.bit_ns = bit_time_ns(bitrate)
        self.default_policy = QueuePolicy(queue_policy)
        self.rng = rng
        self.worst_case_stuffing = worst_case_stuffing
        self.record = record
        self._bus = Broadcast(log, channel_name)
        self.take_rx = self._bus.take_rx  # type: ignore[method-assign]  # skip one call per step
        self._injections: list[Injection] = []
        self._queues = _TxQueues(self.default_policy)
        self._arrivals: list[tuple[int, int, str, FrameRecord, can.Message, int]] = []
        self._tx: _Tx | None = None
        self._free_ns = 0
        self._now = 0
        self._seq = 0
        self._bits_cache: dict[tuple[int, bool, int, bytes], FrameBits] = {}
        self._babblers: list[Babbler] = []
        self._babble_of: dict[FrameRecord, int] = {}
        self._errors = FaultConfinement()
        self._nodes: list[str] = []
        self._bus_off: set[str] = set()
        #: Bus-off nodes -> the sequences of 11 recessive bits each still has to see before the current stretch.
        self._recovery_need: dict[str, int] = {}
        #: Where the bus's current (or latest) stretch of recessive bits began, and when a recovery is due in it.
        self._recessive_since = 0
        self._recover_at = NEVER_NS
        #: The error-passive node that has just transmitted and the end of its suspend transmission.
        self._suspended: tuple[str, int] | None = None
        self.records: list[FrameRecord] = []
        self.busy_starts: list[int] = []
        self.busy_ends: list[int] = []
        self.error_frames = 0
        for rule in injections:
            self.inject(rule)
        for babbler in babblers:
            self.add_babbler(babbler)

    # --- configuration -------------------------------------------------------------------------------------

    def attach(self, node: str, *, receive_own: bool = False, queue_policy: QueuePolicy | str | None = None) -> None:
        """Register a node; ``queue_policy`` overrides the bus default for its transmit queue."""
        self._bus.attach(node, receive_own=receive_own)
        self._nodes.append(node)
        if queue_policy is not None:
            self.set_queue_policy(node, queue_policy)

    def set_queue_policy(self, node: str, policy: QueuePolicy | str) -> None:
        """Choose ``node``'s transmit queue policy (before it sends anything)."""
        if self._queues.count(node):
            raise RuntimeError(f"node {node!r} has queued frames; set its queue policy before it sends")
        self._queues.policies[node] = QueuePolicy(policy)

    def inject(self, rule: Injection) -> None:
        """Add a fault or latency rule."""
        if rule.needs_rng and self.rng is None:
            raise ValueError(f"{rule} draws random numbers: pass rng=np.random.default_rng(seed) to BusModel")
        self._injections.append(rule)

    def add_babbler(self, babbler: Babbler) -> None:
        """Make ``babbler.node`` flood the bus from ``babbler.start_ns``."""
        if babbler.start_ns < self._now:
            raise ValueError(f"babbler starts at {babbler.start_ns} ns, before the bus time {self._now} ns")
        self._babblers.append(babbler)
        self._push_babble(len(self._babblers) - 1, babbler.start_ns)

    # --- the channel interface -----------------------------------------------------------------------------

    def submit(self, node: str, t_ns: int, frame: can.Message) -> None:
        """``node`` sends ``frame`` at ``t_ns``: it enters the node's queue after any injected delay."""
        self._bus.require_attached(node)
        check_time(t_ns, self._now, f"frame from {node!r}")
        if not isinstance(frame, can.Message):
            raise TypeError(f"node {node!r} sent {type(frame).__name__}, expected can.Message")
        bits = self._frame_length(frame)  # also rejects non-classic frames now, with the sender known
        delay, lost = 0, False
        for rule in self._injections:
            if rule.matches(node, frame.arbitration_id, t_ns):
                delay += rule.delay_ns
                if rule.jitter_ns:
                    delay += int(self._rng().integers(0, rule.jitter_ns + 1))
                if rule.loss >= 1.0 or (rule.loss > 0.0 and self._rng().random() < rule.loss):
                    lost = True
        rec = FrameRecord(node, frame.arbitration_id, frame.dlc, t_ns, t_ns + delay, bits=bits)
        if self.record:
            self.records.append(rec)
        if lost:
            rec.outcome = "lost"
            return
        self._seq += 1
        heapq.heappush(self._arrivals, (t_ns + delay, self._seq, node, rec, frame, -1))

    def next_event_ns(self) -> int | None:
        """The next transmission end, queue arrival or arbitration."""
        t = self._next_event()
        return None if t >= NEVER_NS else t

    def settle_before(self, t_ns: int) -> None:
        """Run the bus up to ``t_ns``, finishing a transmission that ends at ``t_ns`` but starting nothing there.

        An arbitration due at ``t_ns`` waits for :meth:`advance_to`, so frames nodes send at ``t_ns`` take part.
        """
        check_time(t_ns, self._now, "settle_before")
        if self._next_event() > t_ns:
            self._now = t_ns
            return
        while True:
            t = self._next_event()
            if t < t_ns or (t == t_ns and self._tx is not None and self._tx.t_done == t_ns):
                self._process(t)
            else:
                break
        self._now = t_ns

    def advance_to(self, t_ns: int) -> None:
        """Run the bus up to and including ``t_ns``."""
        check_time(t_ns, self._now, "advance_to")
        while (t := self._next_event()) <= t_ns:
            self._process(t)
        self._now = t_ns


    # --- results -------------------------------------------------------------------------------------------

    def stats(self, *, include_babble: bool = False) -> dict[int, FrameStats]:
        """Per frame ID delays and latencies of everything recorded so far."""
        return summarize(self.records, include_babble=include_babble)

    def bus_load(self, window_ns: int, t_end_ns: int | None = None) -> np.ndarray:
        """Busy fraction of each window of ``window_ns`` from 0 to ``t_end_ns`` (default: now)."""
        return bus_load(self.busy_starts, self.busy_ends, window_ns, self._now if t_end_ns is None else t_end_ns)

    def tec(self, node: str) -> int:
        """The node's transmit error counter."""
        return self._errors.tec(node)

    def rec(self, node: str) -> int:
        """The node's receive error counter."""
        return self._errors.rec(node)

    def error_state(self, node: str) -> ErrorState:
        """The node's fault confinement state: error-active, error-passive or bus-off."""
        return self._errors.state(node)

    def is_bus_off(self, node: str) -> bool:
        """Whether the node is bus-off now (it sends nothing until it recovers, if recovery is on)."""
        return node in self._bus_off

    def error_reports(self) -> dict[str, NodeErrorReport]:
        """Every attached node's error history up to now, by node in attach order."""
        return {node: self._errors.report(node, self._now) for node in self._nodes}

    # --- internals -----------------------------------------------------------------------------------------

    def _rng(self) -> np.random.Generator:
        assert self.rng is not None
        return self.rng

    def _frame_length(self, msg: can.Message) -> int:
        """Bits the frame occupies the bus for, interframe space included (exact or worst-case stuffing)."""
        exact = self._bits(msg)  # cached; raises for anything but a classic base frame
        return _worst_case_bits(msg.dlc) if self.worst_case_stuffing else exact.total

    def _bits(self, msg: can.Message) -> FrameBits:
        key = (msg.arbitration_id, msg.is_remote_frame, msg.dlc, bytes(msg.data))
        bits = self._bits_cache.get(key)
        if bits is None:
            bits = message_bits(msg)  # raises a descriptive error for anything but a classic base frame
            if len(self._bits_cache) > 4096:
                self._bits_cache.clear()
            self._bits_cache[key] = bits
        return bits

    def _push_babble(self, index: int, t_ns: int) -> None:
        b = self._babblers[index]
        if not b.active(t_ns):
            return
        msg = can.Message(arbitration_id=b.frame_id, data=b.data, is_extended_id=False)
        rec = FrameRecord(b.node, b.frame_id, len(b.data), t_ns, t_ns, bits=self._frame_length(msg), babble=True)
        self._babble_of[rec] = index
        if self.record:
            self.records.append(rec)
        self._seq += 1
        heapq.heappush(self._arrivals, (t_ns, self._seq, b.node, rec, msg, index))

    def _next_event(self) -> int:
        t = self._tx.t_done if self._tx is not None else NEVER_NS
        if self._arrivals and self._arrivals[0][0] < t:
            t = self._arrivals[0][0]
        if self._tx is None and self._queues.n:
            t_arb = max(self._free_ns, self._now)
            s = self._suspended
            if s is not None and t_arb < s[1] and self._queues.count(s[0]) == self._queues.n:
                t_arb = s[1]  # only the suspended node has frames: it starts when its suspension ends
            if t_arb < t:
                t = t_arb
        if self._recover_at < t:
            t = self._recover_at
        return t

    def _process(self, t: int) -> None:
        self._now = t
        tx = self._tx
        if tx is not None and tx.t_done == t:
            self._finish(tx)
        elif self._recover_at == t:
            self._recover(t)
        elif self._arrivals and self._arrivals[0][0] == t:
            while self._arrivals and self._arrivals[0][0] == t:
                _, seq, node, rec, msg, babbler = heapq.heappop(self._arrivals)
                if node in self._bus_off:
                    self._drop(rec)
                    if babbler >= 0 and self._babblers[babbler].period_ns:  # it keeps trying
                        self._push_babble(babbler, t + self._babblers[babbler].period_ns)
                    continue
                self._queues.push((msg.arbitration_id, seq, node, rec, msg))
                if babbler >= 0 and self._babblers[babbler].period_ns:
                    self._push_babble(babbler, t + self._babblers[babbler].period_ns)
        else:
            self._arbitrate(t)

    def _arbitrate(self, t: int) -> None:
        s = self._suspended
        if s is not None and t < s[1]:
            item = self._queues.pop_winner_without(s[0], t)
        else:
            item = self._queues.pop_winner(t)
        self._suspended = None
        if self._recovery_need:  # the SOF ends the recessive stretch: bus-off nodes count what it held
            seen = (t - self._recessive_since) // (RECOVERY_SEQUENCE_BITS * self.bit_ns)
            for off in self._recovery_need:
                self._recovery_need[off] -= seen
            self._recover_at = NEVER_NS
        _, _, node, rec, msg = item
        corrupt = False
        for rule in self._injections:
            if rule.corrupt > 0.0 and rule.matches(node, msg.arbitration_id, t):
                if rule.corrupt >= 1.0 or self._rng().random() < rule.corrupt:
                    corrupt = True
        through_eof = rec.bits - IFS_BITS
        through_ack = through_eof - EOF_BITS
        rec.attempts += 1
        if rec.t_first_start_ns < 0:
            rec.t_first_start_ns = t
        done = t + (through_ack if corrupt else through_eof) * self.bit_ns
        self._tx = _Tx(node, item, t, done, not corrupt)

    def _finish(self, tx: _Tx) -> None:
        self._tx = None
        _, _, _, rec, msg = tx.item
        bit = self.bit_ns
        self.busy_starts.append(tx.t_start)
        if tx.ok:
            self._free_ns = tx.t_done + IFS_BITS * bit
            self.busy_ends.append(self._free_ns)
            rec.t_start_ns, rec.t_delivered_ns, rec.outcome = tx.t_start, tx.t_done, "delivered"
            if self._errors.touched:
                self._after_frame(tx.node, tx.t_done)
            self._bus.deliver(msg, tx.t_done, tx.node)
            index = self._babble_of.pop(rec, -1)
            if index >= 0 and not self._babblers[index].period_ns:
                self._push_babble(index, tx.t_done)
            return
        self.error_frames += 1
        self._bus.log.write(error_frame(tx.t_done, self._bus.channel_name))
        self._free_ns = tx.t_done + (ERROR_FRAME_BITS + IFS_BITS) * bit
        self.busy_ends.append(self._free_ns)
        errors = self._errors
        errors.receive_error([n for n in self._nodes if n != tx.node and n not in self._bus_off], tx.t_done)
        if errors.transmit_error(tx.node, tx.t_done):
            self._go_bus_off(tx.node, rec)
        else:
            self._queues.push(tx.item, front=True)
            self._suspend_if_passive(tx.node)
        self._recessive_from(self._free_ns - _RECESSIVE_TAIL_BITS * bit)

    def _after_frame(self, sender: str, t_ns: int) -> None:
        """The counters after a successful frame (once any error has happened): TEC and RECs down by one."""
        self._errors.transmit_ok(sender, t_ns)
        self._errors.receive_ok(sender, t_ns)
        self._suspend_if_passive(sender)
        self._recessive_from(self._free_ns - _RECESSIVE_TAIL_BITS * self.bit_ns)

    def _suspend_if_passive(self, node: str) -> None:
        """An error-passive transmitter waits 8 bit times after the intermission before it may send again."""
        if self._errors.state(node) is ErrorState.PASSIVE:
            self._suspended = (node, self._free_ns + SUSPEND_TRANSMISSION_BITS * self.bit_ns)

    def _recessive_from(self, t_ns: int) -> None:
        """A stretch of recessive bits began at ``t_ns``: when the first bus-off node will have seen enough."""
        self._recessive_since = t_ns
        if self._recovery_need:
            need = min(self._recovery_need.values())
            self._recover_at = t_ns + need * RECOVERY_SEQUENCE_BITS * self.bit_ns

    def _recover(self, t: int) -> None:
        """Every bus-off node whose 128th sequence of 11 recessive bits ends at ``t`` is error-active again."""
        seen = (t - self._recessive_since) // (RECOVERY_SEQUENCE_BITS * self.bit_ns)
        for node in [n for n, need in self._recovery_need.items() if need <= seen]:
            del self._recovery_need[node]
            self._bus_off.discard(node)
            self._errors.recover(node, t)
            for index, b in enumerate(self._babblers):
                if b.node == node and not b.period_ns:
                    self._push_babble(index, t)
        self._recover_at = NEVER_NS
        self._recessive_from(self._recessive_since)

    def _drop(self, rec: FrameRecord) -> None:
        """The frame vanishes: its sender is bus-off."""
        rec.outcome = "bus-off"
        self._babble_of.pop(rec, None)
        if not rec.babble:
            self._errors.dropped(rec.node)

    def _go_bus_off(self, node: str, failed: FrameRecord) -> None:
        self._bus_off.add(node)
        if self.bus_off_recovery:
            self._recovery_need[node] = RECOVERY_SEQUENCES
        self._drop(failed)
        for _, _, _, rec, _ in self._queues.drain(node):
            self._drop(rec)
