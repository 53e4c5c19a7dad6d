"""The planner's supervision of the other nodes, CANopen heartbeat-consumer style (docs/faults.md).

Every frame a node sends once per planner cycle (the DBC's ``Telemetry`` and ``Measurement`` classes: JC_TLM_*,
CAM_*, GNC_*, RW_TLM_*, GRIPPER_STATUS_*) is watched over the windows between two planning releases, and every
heartbeat against 2.5 of its DBC periods. At each release `Supervisor.check` says which nodes became:

* ``lost``: a watched frame missed ``misses`` windows in a row (2: detected at most 2 cycles after the first
  missing frame), a heartbeat overdue (2.5 periods: two heartbeats missed), or nothing at all heard from the
  node by the boot timeout. A silent,
  dead, hung or bus-off node looks like this on the wire;
* ``frozen``: frames keep coming but their ``Alive`` (or ``Seq``) counter stopped (a stuck sender repeating its
  last frame);
* ``babbling``: more frames in one window than the node's budget (its expected frames times a factor);
* ``out_of_limits``: a JC reports its joint at or beyond its angle limit, or faster than its rate limit.

Every node lost in the same window also makes the planner itself ``lost``: its own frames (SYNC, which every
node answers) no longer reach them, or the bus failed.

It owns no clock and no bus: the planner node hands it what arrived (`frame`, `decoded`) and asks it at its
release (`check`). Which frames, periods and senders there are comes from the DBC.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

from cantools.database.can import Database

from dualarm_hil.bus.validate import attribute

DetectionKind = Literal["lost", "frozen", "babbling", "out_of_limits"]
#: Frame classes a node sends once per planner cycle (on SYNC, or sampled on it).
CYCLIC_CLASSES = ("Telemetry", "Measurement")
#: Signals that count frames: a sender adds one per frame (JC_TLM, RW_TLM_SPEED, GRIPPER_STATUS; CAM, GNC)
COUNTER_SIGNALS = ("Alive", "Seq")


@dataclass(frozen=True)
class SupervisionConfig:
    """How the planner watches the other nodes; the frames and periods themselves come from the DBC."""

    enabled: bool = True
    #: consecutive planning windows a watched frame may miss before its node is lost
    misses: int = 2
    #: a heartbeat is overdue after this many of its DBC periods (CANopen's consumer time > producer time): two
    #: missed heartbeats and half a period, so that one lost on a lossy bus is no node failure
    heartbeat_timeout_periods: float = 2.5
    #: a node never heard from by then is lost [ns]
    boot_timeout_ns: int = 2_000_000_000
    #: a node babbles when one window holds more than ``babble_factor`` × its expected frames + ``babble_slack``
    babble_factor: float = 4.0
    babble_slack: int = 4
    #: JC telemetry frames each JC streams per cycle besides its answer to SYNC (`RunConfig.telemetry_stream_hz`)
    stream_frames_per_cycle: float = 0.0
    #: frames in a row with an unchanged counter that make a sender frozen
    frozen_repeats: int = 2
    #: a JC's joint limits as its telemetry must respect them (the JCs' `angle_limits_rad`, `rate_limit_rad_s`)
    angle_limit_rad: float = 2.0 * math.pi
    angle_margin_rad: float = 1e-3
    rate_limit_rad_s: float = 0.5

    def __post_init__(self) -> None:
        if self.misses < 1 or self.frozen_repeats < 1 or self.babble_slack < 0:
            raise ValueError("misses and frozen_repeats must be >= 1, babble_slack >= 0")
        for name in ("heartbeat_timeout_periods", "babble_factor", "angle_limit_rad", "rate_limit_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be finite and > 0, got {value!r}")
        if self.boot_timeout_ns <= 0 or not self.stream_frames_per_cycle >= 0:
            raise ValueError("boot_timeout_ns must be > 0 and stream_frames_per_cycle >= 0")


@dataclass(frozen=True)
class Detection:
    """A node found faulty: which, how, when (the planner's time), and the evidence in words."""

    node: str
    kind: DetectionKind
    t_ns: int
    detail: str

    def as_dict(self) -> dict[str, object]:
        """Plain data for the planner's report."""
        return {"node": self.node, "kind": self.kind, "t_s": self.t_ns / 1e9, "detail": self.detail}


@dataclass
class _Watched:
    """One frame a node sends every cycle: when it last came, how many windows it missed, its counter."""

    node: str
    last_rx_ns: int | None = None
    missed: int = 0
    counter: int | None = None
    repeats: int = 0


@dataclass
class _NodeWatch:
    heartbeat_ns: int | None = None
    heartbeat_period_ns: int = 1_000_000_000
    frames_in_window: int = 0
    budget: int = 0
    flagged: set[str] = field(default_factory=set)


class Supervisor:
    """Watches every node but the planner itself; `check` at each planning release returns new detections."""

    def __init__(self, db: Database, cycle_ns: int, config: SupervisionConfig | None = None, *,
                 planner: str = "PLANNER") -> None:
        self.config = config or SupervisionConfig()
        self.cycle_ns = int(cycle_ns)
        self.planner = planner
        self._sender: dict[int, str] = {}
        self._watched: dict[str, _Watched] = {}
        self._heartbeat_of: dict[str, str] = {}
        self.nodes: dict[str, _NodeWatch] = {}
        expected: dict[str, float] = {}
        for m in db.messages:
            node = m.senders[0] if m.senders else None
            if node is None or node == planner:
                continue
            self._sender[m.frame_id] = node
            watch = self.nodes.setdefault(node, _NodeWatch())
            cls = attribute(m, "FrameClass")
            if cls in CYCLIC_CLASSES:
                self._watched[m.name] = _Watched(node)
                expected[node] = expected.get(node, 0.0) + 1.0
                if m.name.startswith("JC_TLM_"):
                    expected[node] += self.config.stream_frames_per_cycle
            elif cls == "Heartbeat":
                self._heartbeat_of[m.name] = node
                period = attribute(m, "GenMsgCycleTime")
                if isinstance(period, int) and period > 0:
                    watch.heartbeat_period_ns = period * 1_000_000
                expected[node] = expected.get(node, 0.0) + math.ceil(self.cycle_ns / watch.heartbeat_period_ns)
        for node, watch in self.nodes.items():
            frames = self.config.babble_factor * expected.get(node, 1.0)
            watch.budget = int(math.ceil(frames)) + self.config.babble_slack
        self._window_start_ns = 0
        #: (node, kind, evidence) found since the last check; the check stamps them with its release
        self._pending: list[tuple[str, DetectionKind, str]] = []
        self.detections: list[Detection] = []

    # -- what arrived -------------------------------------------------------------------------------------------
    def frame(self, arbitration_id: int) -> None:
        """Count one frame seen on the bus (before decoding, so that garbage counts towards a babbler's budget)."""
        node = self._sender.get(arbitration_id)
        if node is not None:
            self.nodes[node].frames_in_window += 1

    def decoded(self, name: str, values: Mapping[str, float | int], t_rx_ns: int) -> None:
        """Take one decoded frame: its arrival, its counter, and (JC telemetry) the joint's limits."""
        watched = self._watched.get(name)
        if watched is not None:
            watched.last_rx_ns = t_rx_ns
            for signal in COUNTER_SIGNALS:
                if signal in values:
                    value = int(values[signal])
                    watched.repeats = watched.repeats + 1 if value == watched.counter else 0
                    watched.counter = value
                    if watched.repeats >= self.config.frozen_repeats:
                        self._flag(watched.node, "frozen",
                                   f"{name}.{signal} stuck at {value} for {watched.repeats + 1} frames")
                    break
            if name.startswith("JC_TLM_"):
                self._limits(watched.node, values)
            return
        node = self._heartbeat_of.get(name)
        if node is not None:
            self.nodes[node].heartbeat_ns = t_rx_ns

    def _limits(self, node: str, values: Mapping[str, float | int]) -> None:
        cfg = self.config
        angle, rate = float(values["Angle"]), float(values["Rate"])
        if abs(angle) >= cfg.angle_limit_rad - cfg.angle_margin_rad:
            self._flag(node, "out_of_limits", f"angle {angle:.4f} rad at its limit ±{cfg.angle_limit_rad:.4f}")
        elif abs(rate) > cfg.rate_limit_rad_s:
            self._flag(node, "out_of_limits", f"rate {rate:.4f} rad/s beyond ±{cfg.rate_limit_rad_s:g}")

    def _flag(self, node: str, kind: DetectionKind, detail: str) -> None:
        watch = self.nodes[node]
        if kind not in watch.flagged:
            watch.flagged.add(kind)
            self._pending.append((node, kind, detail))

    # -- the release --------------------------------------------------------------------------------------------
    def check(self, t_ns: int) -> list[Detection]:
        """Close the window ending at ``t_ns`` (a planning release) and return the faults found since the last
        check, each node and kind once per run (found in the window's frames, or now: lost, babbling)."""
        if not self.config.enabled:
            self._pending.clear()
            return []
        cfg = self.config
        start = self._window_start_ns
        for name, w in self._watched.items():
            if w.last_rx_ns is None:
                if t_ns >= cfg.boot_timeout_ns:
                    self._flag(w.node, "lost", f"no {name} by {cfg.boot_timeout_ns / 1e9:g} s")
                continue
            w.missed = w.missed + 1 if w.last_rx_ns <= start else 0
            if w.missed >= cfg.misses:
                self._flag(w.node, "lost", f"{name} missing for {w.missed} cycles "
                           f"(last at {w.last_rx_ns / 1e9:.3f} s)")
        for node, watch in self.nodes.items():
            if watch.frames_in_window > watch.budget:
                self._flag(node, "babbling", f"{watch.frames_in_window} frames in one cycle, budget "
                           f"{watch.budget}")
            watch.frames_in_window = 0
            limit = int(cfg.heartbeat_timeout_periods * watch.heartbeat_period_ns)
            if watch.heartbeat_ns is None:
                if t_ns >= max(cfg.boot_timeout_ns, limit):
                    self._flag(node, "lost", f"no heartbeat by {max(cfg.boot_timeout_ns, limit) / 1e9:g} s")
            elif t_ns - watch.heartbeat_ns > limit:
                self._flag(node, "lost", f"heartbeat overdue ({(t_ns - watch.heartbeat_ns) / 1e9:.2f} s "
                           f"since the last, limit {limit / 1e9:g} s)")
        lost_now = {node for node, kind, _ in self._pending if kind == "lost"}
        if lost_now and lost_now == set(self.nodes) and self.planner not in self.faulty:
            # every node lost in the same window: it is the planner's own frames (SYNC first) that stopped
            # reaching them, or the bus itself
            self._pending.append((self.planner, "lost", f"all {len(lost_now)} nodes lost at once: the planner's "
                                  "own transmissions (or the bus) failed"))
        self._window_start_ns = t_ns
        # stamped with the release: that is when the planner acts on them (the evidence's own time is in detail)
        found = [Detection(node, kind, t_ns, detail) for node, kind, detail in self._pending]
        self._pending = []
        self.detections += found
        return found

    @property
    def faulty(self) -> set[str]:
        """Every node detected faulty so far."""
        return {d.node for d in self.detections}
