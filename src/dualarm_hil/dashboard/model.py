"""The state the dashboard shows, built only from frames decoded through the DBC (a listener codec).

:class:`DashboardModel` absorbs ``can.Message`` frames (decoding each with ``Codec(node=None)``; rejected frames
are counted by reason, never applied) and keeps the last decoded values of every message. :meth:`view` freezes
what the screen shows at one instant "now" of the data's time base, with each value's age and whether it is stale
(older than ``stale_factor`` times its DBC cycle time); the renderer only formats a view.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import can

from dualarm_hil.bus import Codec, Decoded, Rejected
from dualarm_hil.dashboard.busstats import ERROR_FAMILY, UNKNOWN_FAMILY, WindowStats, frame_bits_total
from dualarm_hil.dashboard.catalog import FAULT_PREFIX, Catalog, JointSpec, catalog_of

#: A value is stale when its message is older than this many DBC cycle times (heartbeats: missing).
DEFAULT_STALE_FACTOR = 2.5
#: SYNC frames kept to measure the planner's cycle rate.
SYNC_HISTORY = 9
#: SYNC.CycleCounter is 24 bits (dbc): it wraps to 0 after 16777215.
SYNC_COUNTER_MOD = 1 << 24
#: A SYNC at most this many cycles behind the newest is a late one, not a planner restart.
SYNC_REORDER = 4


@dataclass(frozen=True, slots=True)
class Reading:
    """One message's last decoded values, its age at the view's "now" [s] and whether that age makes it stale."""

    name: str
    values: Mapping[str, float | int]
    age: float
    stale: bool

    def __getitem__(self, signal: str) -> float | int:
        return self.values[signal]


@dataclass(frozen=True, slots=True)
class JointView:
    """One joint's row: the last command and telemetry, and the tracking error at the last telemetry."""

    spec: JointSpec
    cmd: Reading | None
    tlm: Reading | None
    #: Telemetry angle minus the setpoint in effect when that telemetry was sent [rad].
    error: float | None
    mode: str | None
    state: str | None
    faults: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class ArmView:
    """One arm's camera measurement of its handle, and its gripper's command and status."""

    arm: str
    cam_pos: Reading | None
    cam_att: Reading | None
    gripper: Reading | None
    gripper_cmd: Reading | None


@dataclass(frozen=True, slots=True)
class HeartbeatView:
    """One node's heartbeat: last state, age, and whether it is missing (not seen within the stale factor)."""

    node: str
    reading: Reading | None
    state: str | None
    missing: bool


@dataclass(frozen=True, slots=True)
class FaultReportView:
    """One FAULT_REPORT: the node the planner's supervision found faulty, how, its reaction, when (data time)."""

    t: float
    node: str
    kind: str
    reaction: str
    count: int


#: FAULT_REPORTs the dashboard keeps (the newest last).
FAULT_REPORTS_KEPT = 5


@dataclass(frozen=True, slots=True)
class BusView:
    """Frame rates, load and rejections over the statistics window ending at "now"."""

    window_s: float
    frames_per_s: float
    load: float
    bitrate: int
    #: (family, number of IDs seen in it, frames/s), in ID order of the family's first member.
    families: tuple[tuple[str, int, float], ...]
    by_id: Mapping[int, float]
    rejections: Mapping[str, int]
    last_reject: str | None
    #: Error frames seen since the start (python-can's ``is_error_frame``) and per second over the window: the
    #: controllers' error counters are not on the wire, this is what a listener can know of bus errors.
    error_frames: int = 0
    error_frames_per_s: float = 0.0


@dataclass(frozen=True, slots=True)
class DashboardView:
    """Everything the screen shows at one instant ``now`` (data time, seconds)."""

    catalog: Catalog
    now: float | None
    first_t: float | None
    absorbed: int
    decoded: int
    joints: tuple[JointView, ...]
    arms: tuple[ArmView, ...]
    sync: Reading | None
    planner_rate_hz: float | None
    sync_gaps: int
    estop: Reading | None
    readings: Mapping[str, Reading]
    heartbeats: tuple[HeartbeatView, ...]
    bus: BusView
    #: the last `FAULT_REPORTS_KEPT` FAULT_REPORTs, oldest first
    faults: tuple[FaultReportView, ...] = ()

    def reading(self, name: str) -> Reading | None:
        """The last values of message ``name`` (None if never received)."""
        return self.readings.get(name)


class DashboardModel:
    """The last decoded value of every message plus bus statistics; fed frames, asked for views."""

    def __init__(self, codec: Codec | None = None, *, bitrate: int | None = None,
                 stale_factor: float = DEFAULT_STALE_FACTOR, window_s: float = 1.0) -> None:
        if not stale_factor > 0:
            raise ValueError(f"stale factor must be > 0, got {stale_factor!r}")
        self.codec = codec if codec is not None else Codec(node=None)
        self.catalog = catalog_of(self.codec.db)
        self.bitrate = int(bitrate) if bitrate is not None else self.catalog.bitrate
        if self.bitrate <= 0:
            raise ValueError(f"bitrate must be > 0 bit/s, got {bitrate!r}")
        self.stale_factor = float(stale_factor)
        self.stats = WindowStats(window_s)
        self.latest: dict[str, Decoded] = {}
        self.fault_reports: deque[FaultReportView] = deque(maxlen=FAULT_REPORTS_KEPT)
        self.absorbed = 0
        self.decoded = 0
        self.error_frames = 0
        self.first_t: float | None = None
        self.last_t: float | None = None
        self._joint_by_tlm = {j.tlm: j for j in self.catalog.joints}
        self._tracking: dict[str, float] = {}
        self._sync: deque[tuple[float, int]] = deque(maxlen=SYNC_HISTORY)
        #: the (unwrapped) counters of recent SYNCs counted as lost, in case one arrives late after all
        self._missing: deque[int] = deque(maxlen=SYNC_HISTORY)
        self.sync_gaps = 0
        self.last_reject: Rejected | None = None
        self._family_order: dict[str, int] = {}

    # -- feeding ------------------------------------------------------------------------------------------
    def absorb(self, msg: can.Message) -> None:
        """Take one received frame into the state (a rejected frame only counts, by reason)."""
        t = msg.timestamp
        self.absorbed += 1
        if self.first_t is None:
            self.first_t = t
        if self.last_t is None or t > self.last_t:
            self.last_t = t
        result = self.codec.decode(msg)
        if isinstance(result, Rejected):
            self.last_reject = result
            name = result.name
        else:
            name = result.name
        if msg.is_error_frame:
            family = ERROR_FAMILY
            self.error_frames += 1
        elif name is None:
            family = UNKNOWN_FAMILY
        else:
            family = self.catalog.family[name]
        if family not in self._family_order:
            self._family_order[family] = msg.arbitration_id if name is not None else 0x800
        self.stats.add(t, msg.arbitration_id, family, frame_bits_total(msg))
        if isinstance(result, Decoded):
            self._apply(result)

    def absorb_all(self, frames: Iterable[can.Message]) -> int:
        """Absorb every frame of ``frames``; returns how many."""
        n = 0
        absorb = self.absorb
        for msg in frames:
            absorb(msg)
            n += 1
        return n

    def _apply(self, d: Decoded) -> None:
        self.decoded += 1
        name = d.name
        joint = self._joint_by_tlm.get(name)
        if joint is not None:
            cmd = self.latest.get(joint.cmd)
            if cmd is not None and cmd.timestamp <= d.timestamp:
                self._tracking[joint.name] = float(d.values["Angle"]) - float(cmd.values["AngleSetpoint"])
        elif name == "SYNC":
            self._count_sync(d.timestamp, int(d.values["CycleCounter"]))
        elif name == "FAULT_REPORT":
            v, choice = d.values, self.catalog.choice
            self.fault_reports.append(FaultReportView(d.timestamp, choice(name, "Node", v["Node"]),
                                                      choice(name, "Kind", v["Kind"]),
                                                      choice(name, "Reaction", v["Reaction"]), int(v["Count"])))
        self.latest[name] = d

    def _count_sync(self, t: float, counter: int) -> None:
        """Follow the planner's cycle counter: lost SYNCs, a late one, a restart, the 24-bit wrap.

        Counters are unwrapped (modulo 2²⁴), so a wrap is a step of +1. A counter up to `SYNC_REORDER` cycles
        behind the newest is a late SYNC (a reordered or merged log): shown, but neither a gap nor a restart, and
        if a gap had been counted for it, the gap is taken back. Further behind, the planner restarted: the rate
        is measured afresh."""
        if not self._sync:
            self._sync.append((t, counter))
            return
        last = self._sync[-1][1]
        step = (counter - last) % SYNC_COUNTER_MOD
        if 0 < step < SYNC_COUNTER_MOD // 2:  # forward, across a wrap too
            for lost in range(last + 1, last + step):
                self._missing.append(lost)
            self.sync_gaps += step - 1
            self._sync.append((t, last + step))
        elif step == 0 or SYNC_COUNTER_MOD - step <= SYNC_REORDER:  # repeated or late
            late = last - (SYNC_COUNTER_MOD - step) % SYNC_COUNTER_MOD
            if late in self._missing:
                self._missing.remove(late)
                self.sync_gaps -= 1
        else:  # the planner restarted
            self._sync.clear()
            self._missing.clear()
            self._sync.append((t, counter))

    # -- viewing ------------------------------------------------------------------------------------------
    def _reading(self, name: str, now: float) -> Reading | None:
        d = self.latest.get(name)
        if d is None:
            return None
        age = max(0.0, now - d.timestamp)
        cycle = self.catalog.cycle_s.get(name, 0.0)
        return Reading(name, d.values, age, cycle > 0 and age > self.stale_factor * cycle)

    def planner_rate_hz(self) -> float | None:
        """Planner cycles per second over the last SYNC frames (from the cycle counter, so lost SYNCs count)."""
        if len(self._sync) < 2:
            return None
        (t0, c0), (t1, c1) = self._sync[0], self._sync[-1]
        return (c1 - c0) / (t1 - t0) if t1 > t0 else None

    def view(self, now: float | None = None) -> DashboardView:
        """What the screen shows at ``now`` (data time; default: the newest frame's timestamp)."""
        if now is None:
            now = self.last_t
        cat = self.catalog
        readings: dict[str, Reading] = {}
        if now is not None:
            self.stats.evict(now)
            for name in self.latest:
                r = self._reading(name, now)
                if r is not None:
                    readings[name] = r
        joints = []
        for j in cat.joints:
            cmd, tlm = readings.get(j.cmd), readings.get(j.tlm)
            mode = cat.choice(j.cmd, "Mode", cmd["Mode"]) if cmd is not None else None
            state = cat.choice(j.tlm, "State", tlm["State"]) if tlm is not None else None
            faults = tuple(f.removeprefix(FAULT_PREFIX) for f in cat.jc_faults if tlm is not None and tlm[f])
            joints.append(JointView(j, cmd, tlm, self._tracking.get(j.name), mode, state, faults))
        arms = tuple(ArmView(a, readings.get(f"CAM_{a}_POS"), readings.get(f"CAM_{a}_ATT"),
                             readings.get(f"GRIPPER_STATUS_{a}"), readings.get(f"GRIPPER_CMD_{a}"))
                     for a in cat.arms)
        heartbeats = []
        listened = (now - self.first_t) if now is not None and self.first_t is not None else 0.0
        for node, msg in cat.heartbeats.items():
            r = readings.get(msg)
            limit = self.stale_factor * cat.cycle_s.get(msg, 0.0)
            missing = r.stale if r is not None else (limit > 0 and listened > limit)
            state = cat.choice(msg, "State", r["State"]) if r is not None else None
            heartbeats.append(HeartbeatView(node, r, state, missing))
        rates = self.stats.rate_by_family()
        families = tuple(sorted(((fam, len(self.stats.family_ids.get(fam, ())), rate) for fam, rate in rates.items()),
                                key=lambda row: self._family_order.get(row[0], 0x800)))
        rej = self.last_reject
        bus = BusView(self.stats.window_s, self.stats.frames_per_s(), self.stats.load(self.bitrate), self.bitrate,
                      families, self.stats.rate_by_id(), dict(self.codec.rejections),
                      None if rej is None else f"{rej.reason.value}: {rej.detail}", self.error_frames,
                      rates.get(ERROR_FAMILY, 0.0))
        return DashboardView(cat, now, self.first_t, self.absorbed, self.decoded, tuple(joints), arms,
                             readings.get("SYNC"), self.planner_rate_hz(), self.sync_gaps, readings.get("ESTOP"),
                             readings, tuple(heartbeats), bus, tuple(self.fault_reports))
