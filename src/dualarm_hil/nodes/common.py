"""Plumbing every emulated node shares: its codec, its heartbeat, and SYNC tracking."""

from __future__ import annotations

from collections.abc import Sequence

import can

from dualarm_hil.bus import Codec, Decoded, Rejected

HEARTBEAT_PERIOD_NS = 1_000_000_000
OPERATIONAL = 2


class NodeBase:
    """A CAN node with a name (its DBC node), a codec, a heartbeat and a record of the last SYNC it saw."""

    def __init__(self, node: str, *, period_ns: int, phase_ns: int = 0, codec: Codec | None = None,
                 heartbeat_period_ns: int = HEARTBEAT_PERIOD_NS) -> None:
        self.name = node
        self.node = node
        self.period_ns = int(period_ns)
        self.phase_ns = int(phase_ns)
        self.codec = codec or Codec(node=node)
        self.heartbeat_period_ns = int(heartbeat_period_ns)
        self._next_heartbeat_ns = 0
        self.state = OPERATIONAL
        self.fault_active = False
        self.last_sync_cycle: int | None = None
        self.last_sync_ns: int | None = None
        self.filtered = 0
        #: the Alive counter of the node's status frame (+1 mod 16 per frame), for the planner's supervision
        self._alive = 0

    def decode_all(self, rx: Sequence[can.Message]) -> list[tuple[Decoded, int]]:
        """Decode what arrived, dropping (and counting, in the codec) every rejected frame.

        Returns each accepted frame with its receive time in integer ns (the frame timestamp set by the channel).
        """
        out = []
        accepts = self.codec.accepts
        for msg in rx:
            if not accepts(msg.arbitration_id):
                self.filtered += 1  # the acceptance filter: frames for other nodes never reach the codec
                continue
            res = self.codec.decode(msg)
            if isinstance(res, Rejected):
                continue
            t_rx = int(round(msg.timestamp * 1e9))
            if res.name == "SYNC":
                self.last_sync_cycle = int(res.values["CycleCounter"])
                self.last_sync_ns = t_rx
            out.append((res, t_rx))
        return out

    def heartbeat(self, t_ns: int) -> list[can.Message]:
        """HB_<node> once per heartbeat period."""
        if t_ns < self._next_heartbeat_ns:
            return []
        self._next_heartbeat_ns = t_ns - (t_ns % self.heartbeat_period_ns) + self.heartbeat_period_ns
        return [self.codec.encode(f"HB_{self.node}", {"State": self.state, "FaultActive": int(self.fault_active)},
                                  timestamp=t_ns / 1e9)]
