"""Fault confinement of the bus model's nodes (ISO 11898-1): error counters, error states and their history.

Each attached node has a transmit and a receive error counter (TEC, REC) and one of three states: error-active,
error-passive (TEC > 127 or REC > 127) or bus-off (TEC > 255). :class:`FaultConfinement` applies the counting
rules the bus model can observe (docs/bus-model.md lists them and the ones left out) and keeps, per node, what a
run's summary reports: :class:`NodeErrorReport`. It knows nothing of timing; the bus model tells it what happened
and when, and decides when a bus-off node has seen its 128 × 11 recessive bits.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

#: TEC step on a transmit error, REC step on a receive error (ISO 11898-1 fault confinement rules 3 and 1).
TEC_ERROR_STEP = 8
REC_ERROR_STEP = 1
#: A counter above this makes the node error-passive; a TEC above :data:`BUS_OFF_LIMIT` makes it bus-off.
ERROR_PASSIVE_LIMIT = 127
BUS_OFF_LIMIT = 255
#: Where a successful reception puts a REC above the error-passive limit (the standard allows 119..127): the
#: lowest, so that a receiver at the limit needs 9 more errors to turn error-passive again, not 1.
REC_AFTER_PASSIVE_RECEPTION = 119
#: A bus-off node recovers after this many sequences of this many consecutive recessive bits.
RECOVERY_SEQUENCES = 128
RECOVERY_SEQUENCE_BITS = 11
#: An error-passive node that has transmitted waits this many bit times after the intermission (suspend).
SUSPEND_TRANSMISSION_BITS = 8


class ErrorState(StrEnum):
    """A node's fault confinement state."""

    ACTIVE = "error-active"
    PASSIVE = "error-passive"
    BUS_OFF = "bus-off"


@dataclass(frozen=True)
class NodeErrorReport:
    """One node's error history up to "now" (times in integer ns of bus time).

    ``tx_errors``/``rx_errors`` count the destroyed frames it sent / received; ``error_passive_ns`` is the time
    it spent error-passive (an episode still open counts up to now); ``bus_off_ns[i]`` is when it went bus-off
    the i-th time and ``recovered_ns[i]`` when it recovered from that (fewer entries if it is still bus-off);
    ``frames_dropped`` counts its frames that vanished because it was bus-off (babble not included).
    """

    node: str
    state: ErrorState
    tec: int
    rec: int
    tec_max: int
    rec_max: int
    tx_errors: int
    rx_errors: int
    error_passive_entries: int
    error_passive_ns: int
    bus_off_ns: tuple[int, ...]
    recovered_ns: tuple[int, ...]
    frames_dropped: int

    @property
    def bus_off_count(self) -> int:
        """How often the node went bus-off."""
        return len(self.bus_off_ns)

    @property
    def eventful(self) -> bool:
        """Whether anything at all happened to the node's counters (a summary lists only these nodes)."""
        return bool(self.tec_max or self.rec_max or self.frames_dropped)


@dataclass
class _Node:
    tec: int = 0
    rec: int = 0
    state: ErrorState = ErrorState.ACTIVE
    tec_max: int = 0
    rec_max: int = 0
    tx_errors: int = 0
    rx_errors: int = 0
    passive_entries: int = 0
    passive_ns: int = 0
    passive_since: int | None = None  # when the open error-passive episode began
    bus_off_ns: list[int] = field(default_factory=list)
    recovered_ns: list[int] = field(default_factory=list)
    dropped: int = 0


class FaultConfinement:
    """The counters and states of every node, changed by the events the bus model reports.

    ``touched`` stays False until the first error: until then a successful frame changes nothing, so the bus
    model skips the bookkeeping on a healthy bus.
    """

    def __init__(self) -> None:
        self._nodes: dict[str, _Node] = {}
        self.touched = False
        #: Nodes whose REC is above 0 (a successful reception decrements only these).
        self._rec_nonzero: set[str] = set()

    def _node(self, name: str) -> _Node:
        n = self._nodes.get(name)
        if n is None:
            n = self._nodes[name] = _Node()
        return n

    # --- queries -------------------------------------------------------------------------------------------

    def tec(self, node: str) -> int:
        """The node's transmit error counter."""
        n = self._nodes.get(node)
        return 0 if n is None else n.tec

    def rec(self, node: str) -> int:
        """The node's receive error counter."""
        n = self._nodes.get(node)
        return 0 if n is None else n.rec

    def state(self, node: str) -> ErrorState:
        """The node's fault confinement state."""
        n = self._nodes.get(node)
        return ErrorState.ACTIVE if n is None else n.state

    def report(self, node: str, now_ns: int) -> NodeErrorReport:
        """The node's history up to ``now_ns``."""
        n = self._nodes.get(node) or _Node()
        open_ns = now_ns - n.passive_since if n.passive_since is not None else 0
        return NodeErrorReport(node, n.state, n.tec, n.rec, n.tec_max, n.rec_max, n.tx_errors, n.rx_errors,
                               n.passive_entries, n.passive_ns + open_ns, tuple(n.bus_off_ns),
                               tuple(n.recovered_ns), n.dropped)

    # --- events --------------------------------------------------------------------------------------------

    def transmit_error(self, node: str, t_ns: int) -> bool:
        """``node``'s frame was destroyed and it sent an error flag at ``t_ns``: TEC += 8; True if now bus-off."""
        self.touched = True
        n = self._node(node)
        n.tx_errors += 1
        n.tec += TEC_ERROR_STEP
        n.tec_max = max(n.tec_max, n.tec)
        self._update(n, t_ns)
        return n.state is ErrorState.BUS_OFF

    def transmit_ok(self, node: str, t_ns: int) -> None:
        """``node`` sent a frame successfully: TEC -= 1 (not below 0)."""
        n = self._nodes.get(node)
        if n is not None and n.tec:
            n.tec -= 1
            self._update(n, t_ns)

    def receive_error(self, receivers: list[str], t_ns: int) -> None:
        """Every node of ``receivers`` detected the error (and flagged it) at ``t_ns``: REC += 1."""
        self.touched = True
        for name in receivers:
            n = self._node(name)
            n.rx_errors += 1
            n.rec += REC_ERROR_STEP
            n.rec_max = max(n.rec_max, n.rec)
            self._rec_nonzero.add(name)
            self._update(n, t_ns)

    def receive_ok(self, sender: str, t_ns: int) -> None:
        """A frame of ``sender`` was received correctly by every other node that is not bus-off: REC -= 1, or
        down to 119 from above 127."""
        for name in list(self._rec_nonzero):
            n = self._nodes[name]
            if name == sender or n.state is ErrorState.BUS_OFF:
                continue
            n.rec = REC_AFTER_PASSIVE_RECEPTION if n.rec > ERROR_PASSIVE_LIMIT else n.rec - 1
            if not n.rec:
                self._rec_nonzero.discard(name)
            self._update(n, t_ns)

    def dropped(self, node: str) -> None:
        """A frame of ``node`` vanished because the node is bus-off."""
        self._node(node).dropped += 1

    def recover(self, node: str, t_ns: int) -> None:
        """``node`` saw its 128 × 11 recessive bits at ``t_ns``: error-active again with TEC = REC = 0."""
        n = self._nodes[node]
        n.tec = n.rec = 0
        self._rec_nonzero.discard(node)
        n.recovered_ns.append(t_ns)
        n.state = ErrorState.ACTIVE

    # --- internals -----------------------------------------------------------------------------------------

    def _update(self, n: _Node, t_ns: int) -> None:
        """Move the node to the state its counters give (bus-off is left only by :meth:`recover`)."""
        if n.state is ErrorState.BUS_OFF:
            return
        if n.tec > BUS_OFF_LIMIT:
            new = ErrorState.BUS_OFF
        elif n.tec > ERROR_PASSIVE_LIMIT or n.rec > ERROR_PASSIVE_LIMIT:
            new = ErrorState.PASSIVE
        else:
            new = ErrorState.ACTIVE
        if new is n.state:
            return
        if n.passive_since is not None:
            n.passive_ns += t_ns - n.passive_since
            n.passive_since = None
        if new is ErrorState.PASSIVE:
            n.passive_entries += 1
            n.passive_since = t_ns
        elif new is ErrorState.BUS_OFF:
            n.bus_off_ns.append(t_ns)
        n.state = new
