"""Every knob of a capture run in one dataclass, validated, with the defaults docs/reproduction.md uses."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np

from dualarm_hil.robot.params import (
    DEFAULT_FRAMES,
    FRAMES,
    TARGET_ANGULAR_VELOCITY_DEG,
    TARGET_LINEAR_VELOCITY,
    VELOCITY_GAIN,
    WHEEL_TORQUE_LIMIT,
    Frames,
    FrameSet,
)
from dualarm_hil.system.fault_spec import FaultSpec, parse_fault

Case = Literal["dual", "balance"]
BusKind = Literal["model", "ideal"]
QueuePolicyName = Literal["priority", "fifo"]

#: Bitrates the run accepts (bit/s): classic CAN from 125 kbit/s to 1 Mbit/s.
MIN_BITRATE, MAX_BITRATE = 125_000, 1_000_000
#: Largest |crystal error| a JC accepts (firmware_sim.config.JCConfig).
MAX_DRIFT_PPM = 1e5
#: Alive-counter tolerance range of the E2E receivers (dualarm_hil.bus.e2e.E2EReceiver: 1..14).
COUNTER_TOLERANCE_RANGE = (1, 14)
#: The largest value of each numeric setting. RunConfig refuses more, so that ``run --set``, a sweep's values, a
#: campaign's ``--set`` and the Python API meet the same bounds as the command line's options, which take these.
MAX_T_MAX_S = 86_400.0  # a day of simulated time
MAX_GAIN = 1_000.0  # [1/s] K_p, K_o; also the largest JC watchdog in planner periods
MAX_LATENCY_MS = 60_000.0
MAX_US = 1e6
MAX_CYCLE_HZ = 1_000.0
MAX_SPEED_M_S, MAX_OMEGA_DEG_S = 10.0, 360.0  # the target's velocity, per component
MAX_RAMP_S, MAX_WHEEL_TORQUE_NM, MAX_BASE_FEEDBACK = 60.0, 100.0, 100.0
MAX_RECORD_HZ = 1_000.0  # the plant's 1 ms step: a faster recording has nothing new to record
UPPER_BOUNDS = {"t_max_s": MAX_T_MAX_S, "k_position": MAX_GAIN, "k_orientation": MAX_GAIN,
                "jc_watchdog_periods": MAX_GAIN, "cycle_hz": MAX_CYCLE_HZ, "record_hz": MAX_RECORD_HZ,
                "compute_ms": MAX_LATENCY_MS, "camera_latency_ms": MAX_LATENCY_MS, "gnc_latency_ms": MAX_LATENCY_MS,
                "channel_latency_us": MAX_US, "startup_ramp_s": MAX_RAMP_S,
                "wheel_torque_limit_nm": MAX_WHEEL_TORQUE_NM, "base_feedback_gain": MAX_BASE_FEEDBACK}
#: The JCs' control tick [ns] (firmware_sim.config.JCConfig.period_ns): a telemetry stream is a whole number of them
JC_TICK_NS = 5_000_000

#: Eq. (86) is missing from the paper: our target drift, held in `dualarm_hil.robot.params` (the one source).
DEFAULT_TARGET_VELOCITY = TARGET_LINEAR_VELOCITY
DEFAULT_TARGET_ANGULAR_VELOCITY_DEG = TARGET_ANGULAR_VELOCITY_DEG


@dataclass(frozen=True)
class RunConfig:
    """A capture run: scenario, planner, schedule and latencies, noise, and where the output goes."""

    case: Case = "dual"
    seed: int = 0
    t_max_s: float = 60.0
    target_velocity: tuple[float, float, float] = DEFAULT_TARGET_VELOCITY
    target_angular_velocity_deg: tuple[float, float, float] = DEFAULT_TARGET_ANGULAR_VELOCITY_DEG
    k_position: float = VELOCITY_GAIN
    k_orientation: float = VELOCITY_GAIN
    method: Literal["decomposed", "gjm"] = "decomposed"
    balance_law: Literal["eq77", "eq78"] = "eq77"
    #: Case balance: Eq. (78) held at position level with feedback on the base CM's measured offset from its
    #: start, on top of ``balance_law`` (`dualarm_hil.planner.inverse.position_level_balance`); False: the rate
    #: law alone. ``base_feedback_gain`` is the feedback's gain [1/s].
    balance_feedback: bool = True
    base_feedback_gain: float = 2.0
    balance_arm: Literal["half-turn", "mirrored"] = "half-turn"
    #: The joint-axis and frame reconstruction: a name of `dualarm_hil.robot.params.FRAMES` (docs/robot-model.md),
    #: or a `Frames` object itself (a candidate of ``tools/joint_axes_search.py --criterion capture``).
    frames: FrameSet | Frames = DEFAULT_FRAMES
    capture_policy: Literal["together", "each"] = "together"
    #: Beyond the paper: the planned joint rates rise linearly to their full value over this long [s] after
    #: the first plan; 0: as planned (`dualarm_hil.planner.rate_shaping`, docs/planner.md).
    startup_ramp_s: float = 0.0
    #: The reaction wheels' motor torque limit [N·m] (not in the paper).
    wheel_torque_limit_nm: float = WHEEL_TORQUE_LIMIT
    cycle_hz: float = 4.0
    compute_ms: float = 40.0
    camera_latency_ms: float = 20.0
    gnc_latency_ms: float = 5.0
    channel_latency_us: float = 0.0
    activation: Literal["on_receipt", "next_sync"] = "on_receipt"
    compensate_latency: bool = False
    camera_position_noise_m: float = 2e-4
    camera_angle_noise_deg: float = 0.02
    star_sensor_noise_deg: float = 0.001
    gyro_noise_rad_s: float = 1e-6
    telemetry_stream_hz: float = 0.0
    #: The channel: "model" is the bit-level BusModel (docs/bus-model.md), "ideal" the fixed-latency IdealChannel.
    bus: BusKind = "model"
    bitrate: int = 1_000_000
    queue_policy: QueuePolicyName = "priority"
    worst_case_stuffing: bool = False
    #: Uniform random delay in [0, jitter_us] between every node's send and its controller queue (seeded).
    jitter_us: float = 0.0
    #: Extra jitter for single nodes, ((node, us), ...); it adds to ``jitter_us`` for that node's frames.
    node_jitter_us: tuple[tuple[str, float], ...] = ()
    #: Probability that any frame is lost before its controller queue (seeded).
    loss: float = 0.0
    #: A bus-off node rejoins after 128 × 11 recessive bits (ISO 11898-1); False keeps it off (docs/bus-model.md).
    bus_off_recovery: bool = True
    #: Crystal error of every JC [ppm], plus a seeded uniform spread in [-spread, +spread] drawn per JC.
    jc_drift_ppm: float = 0.0
    jc_drift_spread_ppm: float = 0.0
    #: Largest alive-counter advance the command receivers (JCs, RWC, EECs) accept. The firmware's own default,
    #: 1, rejects the first command after every lost one; 3 lets up to 2 consecutive losses pass (docs/sweep.md).
    counter_tolerance: int = 3
    #: A JC with no accepted command for this many planner periods stops and latches SAFE_HOLD.
    jc_watchdog_periods: float = 3.0
    #: The planner sends RESET to a JC that reports SAFE_HOLD and re-plans that joint from its measured angle.
    recover_safe_hold: bool = True
    #: Faults to inject (docs/faults.md): `FaultSpec`s, or their ``NODE:KIND@ONSET_S[+DURATION_S]`` text.
    faults: tuple[FaultSpec, ...] = ()
    #: The planner watches every node (docs/faults.md); on a detected fault it stops (ESTOP), degrades to a
    #: one-arm capture where the fault leaves an arm whole, or only reports.
    supervise: bool = True
    fault_reaction: Literal["stop", "degrade", "report"] = "stop"
    #: Planner cycles in a row a watched frame may miss before its node counts as lost (2: a loss is detected
    #: within 2 cycles; frame loss studies raise it, or set ``fault_reaction="report"``).
    supervision_misses: int = 2
    #: Heartbeats in a row a node may miss before it counts as lost (its timeout is that many periods and half
    #: one more, CANopen's consumer time): 2, so that one heartbeat lost on a lossy bus is no node failure.
    heartbeat_misses: int = 2
    #: Each joint and wheel drive switches its output off when its controller wrote no torque for this long
    #: [ms] (`PlantSettings.drive_watchdog_ms`; 0 = none): what makes a hung controller's joint coast rather than
    #: keep its last torque. 250 ms: above this VM's longest hold of a healthy process (~130 ms), so a
    #: real-time run does not trip it, and about the planner's 0.29 s detection of a lost node.
    drive_watchdog_ms: float = 250.0
    record_hz: float = 20.0
    extra: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        problems = self._fault_problems()
        if self.case not in ("dual", "balance"):
            problems.append(f"case must be 'dual' or 'balance', got {self.case!r}")
        for name, allowed in (("method", ("decomposed", "gjm")), ("balance_law", ("eq77", "eq78")),
                              ("balance_arm", ("half-turn", "mirrored")),
                              ("capture_policy", ("together", "each")),
                              ("activation", ("on_receipt", "next_sync"))):
            if getattr(self, name) not in allowed:
                problems.append(f"{name} must be one of {', '.join(allowed)}; got {getattr(self, name)!r}")
        if not isinstance(self.frames, Frames) and self.frames not in FRAMES:
            problems.append(f"frames must be one of {', '.join(FRAMES)} or a Frames object; got {self.frames!r}")
        # finite too: an infinite latency, gain or t_max would pass a bare comparison and fail deep in the run
        for name in ("t_max_s", "k_position", "k_orientation", "cycle_hz", "record_hz", "wheel_torque_limit_nm"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                problems.append(f"{name} must be a finite number > 0, got {getattr(self, name)!r}")
        for name in ("compute_ms", "camera_latency_ms", "gnc_latency_ms", "channel_latency_us",
                     "camera_position_noise_m", "camera_angle_noise_deg", "star_sensor_noise_deg",
                     "gyro_noise_rad_s", "telemetry_stream_hz", "startup_ramp_s", "drive_watchdog_ms",
                     "base_feedback_gain"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                problems.append(f"{name} must be a finite number >= 0, got {getattr(self, name)!r}")
        for name, limit in (("target_velocity", MAX_SPEED_M_S), ("target_angular_velocity_deg", MAX_OMEGA_DEG_S)):
            v = getattr(self, name)
            if len(v) != 3 or not all(np.isfinite(x) and abs(x) <= limit for x in v):
                problems.append(f"{name} must be three finite numbers within ±{limit:g}, got {v!r}")
        for name, limit in UPPER_BOUNDS.items():
            value = getattr(self, name)
            if np.isfinite(value) and value > limit:
                problems.append(f"{name} must be at most {limit:g}, got {value!r}")
        if self.telemetry_stream_hz > 0 and np.isfinite(self.telemetry_stream_hz) and (
                round(1e9 / self.telemetry_stream_hz) % JC_TICK_NS):
            problems.append(f"telemetry_stream_hz must give a whole number of 5 ms JC ticks (200, 100, 50, 40, 25, "
                            f"20 Hz, ...), got {self.telemetry_stream_hz!r}")
        if np.isfinite(self.drive_watchdog_ms) and self.drive_watchdog_ms >= 0 and (
                round(self.drive_watchdog_ms * 1e6) % 1_000_000):
            problems.append(f"drive_watchdog_ms must be a whole number of the plant's 1 ms steps, got "
                            f"{self.drive_watchdog_ms!r}")
        t_max_ns = self.t_max_s * 1e9 if np.isfinite(self.t_max_s) else math.inf
        for f in self.faults:
            if f.onset_ns >= t_max_ns:
                problems.append(f"fault {f} starts at or after the run's end (t_max {self.t_max_s:g} s)")
        if self.cycle_hz > 0 and self.compute_ms >= 1000.0 / self.cycle_hz:
            problems.append(f"compute_ms ({self.compute_ms}) must be shorter than the cycle "
                            f"({1000.0 / self.cycle_hz:.1f} ms at {self.cycle_hz} Hz)")
        if self.cycle_hz > 0 and round(1e9 / self.cycle_hz) % 1_000_000:
            problems.append(f"the cycle at {self.cycle_hz} Hz must be a whole number of milliseconds")
        if self.compute_ms >= 0 and round(self.compute_ms * 1e6) % 1_000_000:
            problems.append(f"compute_ms must be a whole number of milliseconds (the planner's 1 ms tick), "
                            f"got {self.compute_ms}")
        problems += self._bus_problems()
        if problems:
            raise ValueError("; ".join(problems))

    def _fault_problems(self) -> list[str]:
        """Parse fault texts into `FaultSpec`s (in place) and say what is wrong with the fault knobs."""
        problems = []
        if isinstance(self.faults, str | FaultSpec):
            object.__setattr__(self, "faults", (self.faults,))
        specs = []
        for f in self.faults:
            if isinstance(f, str):
                try:
                    f = parse_fault(f, _can_nodes())
                except ValueError as exc:
                    problems.append(str(exc))
                    continue
            if not isinstance(f, FaultSpec):
                problems.append(f"faults holds {f!r}: give FaultSpecs or NODE:KIND@ONSET_S[+DURATION_S] texts")
                continue
            if f.node not in _can_nodes():
                problems.append(f"fault {f}: unknown node {f.node!r}")
            if f.kind in ("babble", "corrupt") and self.bus != "model":
                problems.append(f"fault {f}: {f.kind} acts on the wire and needs bus='model'")
            specs.append(f)
        object.__setattr__(self, "faults", tuple(specs))
        if type(self.supervision_misses) is not int or not 1 <= self.supervision_misses <= 40:
            problems.append(f"supervision_misses must be an integer in 1..40, got {self.supervision_misses!r}")
        if type(self.heartbeat_misses) is not int or not 1 <= self.heartbeat_misses <= 40:
            problems.append(f"heartbeat_misses must be an integer in 1..40, got {self.heartbeat_misses!r}")
        if self.fault_reaction not in ("stop", "degrade", "report"):
            problems.append(f"fault_reaction must be one of stop, degrade, report; got {self.fault_reaction!r}")
        return problems

    def _bus_problems(self) -> list[str]:
        """What is wrong with the bus, jitter, loss, drift and counter-tolerance knobs."""
        problems = []
        for name, allowed in (("bus", ("model", "ideal")), ("queue_policy", ("priority", "fifo"))):
            if getattr(self, name) not in allowed:
                problems.append(f"{name} must be one of {', '.join(allowed)}; got {getattr(self, name)!r}")
        if type(self.bitrate) is not int or not MIN_BITRATE <= self.bitrate <= MAX_BITRATE:
            problems.append(f"bitrate must be a whole number of bit/s in {MIN_BITRATE}..{MAX_BITRATE}, "
                            f"got {self.bitrate!r}")
        elif 1_000_000_000 % self.bitrate:
            problems.append(f"bitrate {self.bitrate} bit/s has no whole-nanosecond bit time "
                            "(use e.g. 125000, 250000, 500000, 800000, 1000000)")
        if not (np.isfinite(self.jitter_us) and self.jitter_us >= 0):
            problems.append(f"jitter_us must be >= 0, got {self.jitter_us!r}")
        nodes = _can_nodes()
        named = [item[0] for item in self.node_jitter_us if len(item) == 2]
        if len(set(named)) != len(named):
            problems.append(f"node_jitter_us names a node twice: {named}")
        for item in self.node_jitter_us:
            if len(item) != 2:
                problems.append(f"node_jitter_us entries are (node, us) pairs, got {item!r}")
                continue
            node, us = item
            if node not in nodes:
                problems.append(f"node_jitter_us: unknown node {node!r}; nodes are {', '.join(nodes)}")
            if not (isinstance(us, int | float) and np.isfinite(us) and us >= 0):
                problems.append(f"node_jitter_us: jitter of {node} must be >= 0 us, got {us!r}")
        if not (isinstance(self.loss, int | float) and 0.0 <= self.loss <= 1.0):
            problems.append(f"loss must be a probability in [0, 1], got {self.loss!r}")
        if not isinstance(self.bus_off_recovery, bool):
            problems.append(f"bus_off_recovery must be True or False, got {self.bus_off_recovery!r}")
        if not np.isfinite(self.jc_drift_spread_ppm) or self.jc_drift_spread_ppm < 0:
            problems.append(f"jc_drift_spread_ppm must be >= 0, got {self.jc_drift_spread_ppm!r}")
        elif not (np.isfinite(self.jc_drift_ppm)
                  and abs(self.jc_drift_ppm) + self.jc_drift_spread_ppm < MAX_DRIFT_PPM):
            problems.append(f"|jc_drift_ppm| + jc_drift_spread_ppm must stay below {MAX_DRIFT_PPM:g} ppm (a crystal "
                            f"error), got {self.jc_drift_ppm!r} and {self.jc_drift_spread_ppm!r}")
        if not (np.isfinite(self.jc_watchdog_periods) and self.jc_watchdog_periods > 0):
            problems.append(f"jc_watchdog_periods must be > 0, got {self.jc_watchdog_periods!r}")
        lo, hi = COUNTER_TOLERANCE_RANGE
        if type(self.counter_tolerance) is not int or not lo <= self.counter_tolerance <= hi:
            problems.append(f"counter_tolerance must be an integer in {lo}..{hi}, got {self.counter_tolerance!r}")
        if self.bus == "ideal":
            modelled = [name for name, default in (("bitrate", 1_000_000), ("queue_policy", "priority"),
                                                   ("worst_case_stuffing", False), ("jitter_us", 0.0),
                                                   ("node_jitter_us", ()), ("loss", 0.0), ("bus_off_recovery", True))
                        if getattr(self, name) != default]
            if modelled:
                problems.append(f"{', '.join(modelled)}: only with bus='model' (the ideal channel has no bit "
                                "timing, queues, jitter or loss, only channel_latency_us)")
        return problems

    @property
    def cycle_ns(self) -> int:
        """The planner period T in integer ns."""
        return int(round(1e9 / self.cycle_hz))

    def as_dict(self) -> dict[str, Any]:
        """Plain data for summary.json."""
        d = asdict(self)
        d["target_velocity"] = list(self.target_velocity)
        d["target_angular_velocity_deg"] = list(self.target_angular_velocity_deg)
        d["node_jitter_us"] = {node: us for node, us in self.node_jitter_us}
        d["faults"] = [str(f) for f in self.faults]
        if isinstance(self.frames, Frames):
            d["frames"] = self.frames.as_dict()
        return d


def _can_nodes() -> list[str]:
    """The CAN nodes of the DBC (every name a per-node knob may use)."""
    from dualarm_hil.bus import load_database

    return [n.name for n in load_database().nodes]
