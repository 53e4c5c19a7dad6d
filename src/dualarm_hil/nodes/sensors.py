"""The sensor nodes: hand-eye camera processors and the GNC subsystem (star sensor + gyro).

Each is triggered by SYNC, samples its sensor wire (`dualarm_hil.wires`) at that instant, and sends its frames
after its processing latency, with the measurement's age (send time minus sampling time) in the frame.

Their jobs, in the planner's model (`dualarm_hil.component`): the sample is the step at which a SYNC arrives
(every executor steps a node where frames arrived), the report is event-driven (a `Wakeup` its processing
latency after the sample, whenever the SYNC came), and the heartbeat is their one periodic `Job`. Every other
1 ms tick does nothing, and the executors skip it.
"""

from __future__ import annotations

from collections.abc import Sequence

import can
import numpy as np

from dualarm_hil.bus import Codec
from dualarm_hil.component import Job, Wakeup
from dualarm_hil.nodes.common import NodeBase
from dualarm_hil.wires import CameraWire, GyroWire, StarSensorWire

TICK_NS = 1_000_000


def _wrap(angle: float) -> float:
    """Angle into [−π, π)."""
    return float((angle + np.pi) % (2 * np.pi) - np.pi)


class SyncSampledNode(NodeBase):
    """A sensor node: samples on each SYNC it receives, sends the reading after its processing latency.

    Values are clipped to the ranges the DBC gives their signals (a reading outside the range is marked invalid
    where the frame has a Valid bit), and each frame carries the measurement's age where the frame has one.
    """

    def __init__(self, node: str, *, latency_ns: int, codec: Codec | None, tick_ns: int) -> None:
        super().__init__(node, period_ns=tick_ns, codec=codec)
        if latency_ns < 0:
            raise ValueError(f"{node} latency must be >= 0 ns, got {latency_ns}")
        self.latency_ns = int(latency_ns)
        self._pending: list[tuple[int, int, object]] = []
        self._seq = 0
        self.sent = 0
        # the heartbeat is a periodic job where it falls on the ticks (HB once per second on 1 ms ticks); on
        # ticks that do not divide its period nothing is declared, and every tick is stepped as before
        hb = self.heartbeat_period_ns
        self._jobs = (Job("heartbeat", hb, 0),) if hb % self.period_ns == 0 else ()

    def jobs(self) -> tuple[Job, ...]:
        """The node's periodic job: ``heartbeat`` once per heartbeat period (the sample and the report are
        event-driven: a SYNC's arrival and `wakeup`)."""
        return self._jobs

    def wakeup(self) -> Wakeup | None:
        """``report``, due when the oldest pending sample's processing latency has elapsed (None: none pending)."""
        pending = self._pending
        return Wakeup("report", pending[0][0]) if pending else None

    def sample(self) -> tuple[int, object]:
        """Read the sensor now: (sampling time in ns, reading)."""
        raise NotImplementedError

    def frames(self, reading: object, seq: int, age_s: float, t_s: float) -> list[can.Message]:
        """Encode one reading."""
        raise NotImplementedError

    def clip(self, message: str, signal: str, value: float) -> float:
        """``value`` limited to the signal's DBC range."""
        lo, hi = self.codec.spec(message).range_of(signal)
        return float(min(max(value, lo), hi))

    def clip_all(self, message: str, values: dict[str, float]) -> tuple[dict[str, float], bool]:
        """Every value limited to its signal's DBC range, and whether all of them were inside it (the Valid bit)."""
        clipped = {name: self.clip(message, name, v) for name, v in values.items()}
        return clipped, all(abs(clipped[name] - v) < 1e-12 for name, v in values.items())

    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """Sample on SYNC, send when the processing latency has elapsed (`wakeup`), and the heartbeat."""
        out: list[can.Message] = []
        for res, _t in self.decode_all(rx):
            if res.name == "SYNC":
                taken, reading = self.sample()
                self._pending.append((t_ns + self.latency_ns, taken, reading))
        while self._pending and self._pending[0][0] <= t_ns:
            _due, taken, reading = self._pending.pop(0)
            out.extend(self.frames(reading, self._seq, (t_ns - taken) / 1e9, t_ns / 1e9))
            self._seq = (self._seq + 1) % 16
            self.sent += 1
        return out + self.heartbeat(t_ns)


class CameraNode(SyncSampledNode):
    """Hand-eye camera processor k: pose of handle k in the EE-k frame, 250 ms image period (Sect. 4.2)."""

    def __init__(self, camera: CameraWire, *, latency_ns: int = 20_000_000, codec: Codec | None = None,
                 tick_ns: int = TICK_NS) -> None:
        super().__init__(f"CAM_{camera.arm.upper()}", latency_ns=latency_ns, codec=codec, tick_ns=tick_ns)
        self.camera = camera
        arm = camera.arm.upper()
        self._pos, self._att = f"CAM_{arm}_POS", f"CAM_{arm}_ATT"

    def sample(self) -> tuple[int, object]:
        """The camera's reading of the published plant state."""
        reading = self.camera.read()
        return reading.t_ns, reading

    def frames(self, reading: object, seq: int, age_s: float, t_s: float) -> list[can.Message]:
        """CAM_k_POS and CAM_k_ATT of one measurement (the same Seq pairs them)."""
        p, e = reading.position_m, reading.euler_zyx_rad  # type: ignore[attr-defined]
        pos, att, c = self._pos, self._att, self.clip
        # a position outside the DBC range, or a measurement older than the Age range, is sent with Valid=0
        # (docs/protocol.md): the planner must not take a saturated value for a measured one
        values, valid = self.clip_all(pos, {"RelPosX": p[0], "RelPosY": p[1], "RelPosZ": p[2], "Age": age_s})
        return [
            self.codec.encode(pos, {**values, "Seq": seq, "Valid": int(valid)}, timestamp=t_s),
            self.codec.encode(att, {"RelYaw": c(att, "RelYaw", _wrap(e[0])), "RelPitch": c(att, "RelPitch", e[1]),
                                    "RelRoll": c(att, "RelRoll", _wrap(e[2])), "Seq": seq,
                                    "Age": c(att, "Age", age_s)}, timestamp=t_s),
        ]


class GncNode(SyncSampledNode):
    """The GNC subsystem: base attitude Ψ_b (star sensor) and body rate ω_0 (gyro), sampled on SYNC."""

    def __init__(self, star: StarSensorWire, gyro: GyroWire, *, latency_ns: int = 5_000_000, codec: Codec | None = None,
                 tick_ns: int = TICK_NS) -> None:
        super().__init__("GNC", latency_ns=latency_ns, codec=codec, tick_ns=tick_ns)
        self.star, self.gyro = star, gyro

    def sample(self) -> tuple[int, object]:
        """Star sensor and gyro, read together."""
        att = self.star.read()
        return att.t_ns, (att, self.gyro.read())

    def frames(self, reading: object, seq: int, age_s: float, t_s: float) -> list[can.Message]:
        """GNC_ATT and GNC_RATE of one sample."""
        att, rate = reading  # type: ignore[misc]
        e, w = att.euler_zyx_rad, rate.body_rate_rad_s
        # yaw and roll are wrapped into their range; a pitch or a rate outside the DBC range is sent clipped,
        # with Valid=0
        angles, att_ok = self.clip_all("GNC_ATT", {"Yaw": _wrap(e[0]), "Pitch": e[1], "Roll": _wrap(e[2])})
        rates, rate_ok = self.clip_all("GNC_RATE", {"RateX": w[0], "RateY": w[1], "RateZ": w[2]})
        return [
            self.codec.encode("GNC_ATT", {**angles, "Valid": int(att_ok), "Seq": seq}, timestamp=t_s),
            self.codec.encode("GNC_RATE", {**rates, "Valid": int(rate_ok), "Seq": seq}, timestamp=t_s),
        ]
