"""The planner's cycle as a table of frames (sender, period, offset), read from the DBC's attributes.

Nothing about frames is restated here: names, IDs, senders, lengths and timing come from the cantools
``Database`` (``GenMsgCycleTime`` [ms], ``GenMsgSendType`` Cyclic/Event/OnSync, ``GenMsgCycleTimeFast`` [ms]
for optional streaming, ``GenMsgStartDelayTime`` [ms] as the offset when defined, ``FrameClass`` "Sync" to
find the frame that starts each planner cycle). Frames on the planner's cycle follow ``cycle_hz``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from cantools.database.can import Database, Message

from dualarm_hil.bus.bitlen import bit_time_ns, worst_case_bits
from dualarm_hil.bus.rta import RtaFrame, RtaResult, analyse
from dualarm_hil.component import NS_PER_S

NS_PER_MS = 1_000_000
#: The paper's planner rate, used only when the database has no frame of class "Sync" to take it from.
DEFAULT_CYCLE_HZ = 4.0

CYCLIC, EVENT, ON_SYNC = "Cyclic", "Event", "OnSync"


@dataclass(frozen=True)
class ScheduledFrame:
    """One frame of the schedule (times in integer ns).

    ``period_ns`` is None for event frames. ``offset_ns`` is the release offset within the period for cyclic
    frames; OnSync frames are released when the node has received the cycle's SYNC. ``cycle_locked`` frames
    run at the planner's rate.
    """

    name: str
    frame_id: int
    sender: str
    dlc: int
    send_type: str
    period_ns: int | None
    offset_ns: int
    cycle_locked: bool

    def worst_case_ns(self, bitrate: int) -> int:
        """Longest time on the bus, interframe space included."""
        return worst_case_bits(self.dlc) * bit_time_ns(bitrate)


@dataclass(frozen=True)
class Schedule:
    """The frames of one planner cycle, sorted by identifier (= priority)."""

    cycle_ns: int
    frames: tuple[ScheduledFrame, ...]
    sync_name: str | None

    @property
    def sync(self) -> ScheduledFrame | None:
        """The frame that starts each planner cycle, if the database names one."""
        return next((f for f in self.frames if f.name == self.sync_name), None)

    def frame(self, name: str) -> ScheduledFrame:
        """Look a frame up by its DBC name."""
        for f in self.frames:
            if f.name == name:
                return f
        raise KeyError(f"no frame {name!r} in the schedule")

    def periodic(self) -> list[ScheduledFrame]:
        """Frames with a period (cyclic and OnSync)."""
        return [f for f in self.frames if f.period_ns is not None]

    def load(self, bitrate: int) -> float:
        """Bus utilisation of the periodic frames at worst-case length: ``sum C_i / T_i``."""
        return sum(f.worst_case_ns(bitrate) / f.period_ns for f in self.periodic() if f.period_ns)

    def rta_frames(
        self,
        bitrate: int,
        *,
        jitter_ns: int = 0,
        sync_tick_ns: int = 0,
        event_interarrival_ns: int | None = None,
        sync_response_ns: int = 0,
    ) -> list[RtaFrame]:
        """The frames as the response-time analysis sees them.

        Every frame gets ``jitter_ns`` of queuing jitter (e.g. the bus model's injected jitter). OnSync frames
        are measured from the start of the cycle: their jitter adds the SYNC's response time and the
        sender's tick (it notices the SYNC at its next step). Event frames count as sporadic with a minimum
        inter-arrival of ``event_interarrival_ns`` (default: one per cycle).
        """
        out = []
        for f in self.frames:
            period = f.period_ns if f.period_ns is not None else (event_interarrival_ns or self.cycle_ns)
            jitter = jitter_ns + (sync_response_ns + sync_tick_ns if f.send_type == ON_SYNC else 0)
            out.append(RtaFrame(f.name, f.frame_id, f.worst_case_ns(bitrate), period, jitter))
        return out

    def analyse(
        self, bitrate: int, *, jitter_ns: int = 0, sync_tick_ns: int = 0, event_interarrival_ns: int | None = None
    ) -> list[RtaResult]:
        """Worst-case response times of every frame (Davis et al. 2007), OnSync jitter from the SYNC's own.

        The SYNC's response time feeds the OnSync frames' jitter, which may feed back if an OnSync frame
        outranks the SYNC: iterate to the fixed point.
        """
        bit_ns = bit_time_ns(bitrate)
        sync_r = 0
        for _ in range(100):
            frames = self.rta_frames(bitrate, jitter_ns=jitter_ns, sync_tick_ns=sync_tick_ns,
                                     event_interarrival_ns=event_interarrival_ns, sync_response_ns=sync_r)
            results = analyse(frames, bit_ns)
            sync = next((r for r in results if r.frame.name == self.sync_name), None)
            new = sync.wcrt_ns if sync is not None and sync.wcrt_ns is not None else 0
            if new == sync_r:
                return results
            sync_r = new
        raise RuntimeError("SYNC response time and OnSync jitter did not reach a fixed point")

    def with_cycle(self, cycle_hz: float) -> Schedule:
        """The same schedule with the planner running at ``cycle_hz``."""
        cycle = _cycle_ns(cycle_hz)
        frames = []
        for f in self.frames:
            if f.cycle_locked:
                if f.offset_ns >= cycle:
                    raise ValueError(f"frame {f.name}: offset {f.offset_ns} ns does not fit a {cycle} ns cycle")
                f = replace(f, period_ns=cycle)
            frames.append(f)
        return Schedule(cycle, tuple(frames), self.sync_name)


def _cycle_ns(cycle_hz: float) -> int:
    if not 0.0 < cycle_hz <= 1000.0:
        raise ValueError(f"planner cycle rate must be in (0, 1000] Hz, got {cycle_hz}")
    return int(round(NS_PER_S / cycle_hz))


def _attribute(db: Database, message: Message, name: str) -> object | None:
    """A message attribute's value (enum values by name), its database default, or None if undefined."""
    attrs = message.dbc.attributes if message.dbc is not None else {}
    if name in attrs:
        value, definition = attrs[name].value, attrs[name].definition
    else:
        defs = db.dbc.attribute_definitions if db.dbc is not None else {}
        if name not in defs:
            return None
        definition = defs[name]
        value = definition.default_value
    if definition is not None and definition.type_name == "ENUM" and isinstance(value, int):
        return definition.choices[value]
    return value


def _ms(db: Database, message: Message, name: str) -> int:
    value = _attribute(db, message, name)
    try:
        return int(value or 0) * NS_PER_MS  # type: ignore[call-overload]
    except (TypeError, ValueError) as exc:
        raise ValueError(f"frame {message.name}: attribute {name} = {value!r} is not a whole number of ms") from exc


def schedule_from_database(db: Database, *, cycle_hz: float | None = None, stream: bool = False) -> Schedule:
    """The schedule of every frame in ``db``; ``stream`` sends frames with ``GenMsgCycleTimeFast`` at that rate.

    The planner's nominal cycle is the ``GenMsgCycleTime`` of the frame whose ``FrameClass`` is "Sync" (the
    paper's 4 Hz if there is none); frames with that cycle time, and OnSync frames, are cycle-locked.
    """
    messages: Sequence[Message] = sorted(db.messages, key=lambda m: m.frame_id)
    syncs = [m for m in messages if _attribute(db, m, "FrameClass") == "Sync"]
    if len(syncs) > 1:
        raise ValueError(f"more than one frame of class Sync: {[m.name for m in syncs]}")
    sync_name = syncs[0].name if syncs else None
    nominal = _ms(db, syncs[0], "GenMsgCycleTime") if syncs else _cycle_ns(DEFAULT_CYCLE_HZ)
    if nominal <= 0:
        raise ValueError(f"the Sync frame {sync_name} has no GenMsgCycleTime")
    frames = []
    for m in messages:
        if m.is_extended_frame or m.is_fd or m.length > 8:
            raise ValueError(f"frame {m.name} is not a classic CAN 2.0A frame")
        if not m.senders:
            raise ValueError(f"frame {m.name} ({m.frame_id:#05x}) has no sender in the DBC")
        send_type = str(_attribute(db, m, "GenMsgSendType") or CYCLIC)
        period = _ms(db, m, "GenMsgCycleTime")
        offset = _ms(db, m, "GenMsgStartDelayTime")
        if send_type == ON_SYNC:
            if sync_name is None:
                raise ValueError(f"frame {m.name} is sent on SYNC but no frame has FrameClass Sync")
            period = nominal
        fast = _ms(db, m, "GenMsgCycleTimeFast") if stream else 0
        if fast:
            send_type, period = CYCLIC, fast
            locked = False
        elif send_type == EVENT or period == 0:
            send_type, period, locked = EVENT, 0, False
        else:
            locked = send_type == ON_SYNC or period == nominal
        frames.append(ScheduledFrame(m.name, m.frame_id, m.senders[0], m.length, send_type,
                                     period or None, offset, locked))
    schedule = Schedule(nominal, tuple(frames), sync_name)
    return schedule.with_cycle(cycle_hz) if cycle_hz is not None else schedule
