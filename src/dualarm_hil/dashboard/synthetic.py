"""Synthetic bus traffic encoded through the DBC, for the dashboard's tests and its throughput benchmark.

:class:`SyntheticTraffic` produces the frames of nominal planner cycles (SYNC, joint commands with E2E, joint
telemetry, cameras, GNC, wheels, grippers, heartbeats) with deterministic values, and lets a caller override any
joint's telemetry (a SAFE_HOLD with FaultWatchdog), silence a joint or a node, or stream telemetry at 200 Hz.
It is a signal source for checking the display, not a model of the robot.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from pathlib import Path

import can

from dualarm_hil.bus import Codec, E2ESender
from dualarm_hil.dashboard.catalog import catalog_of

#: The paper's Θ0 (Eq. 81) in degrees, used as the joints' starting angles on both arms.
THETA0_DEG = (0.0, -130.0, 88.75, -30.0, -218.76, -25.0)


def joint_angle(index: int, t: float) -> float:
    """Joint ``index``'s synthetic angle at time ``t`` [rad]: Θ0 plus a slow 0.5°/s ramp."""
    return math.radians(THETA0_DEG[index % 6] + 0.5 * t)


class SyntheticTraffic:
    """Frames of a planner cycle at time ``t``, built only through the codec (strict encoding)."""

    def __init__(self, codec: Codec | None = None, *, cycle_hz: float = 4.0) -> None:
        self.codec = codec if codec is not None else Codec(node=None)
        self.catalog = catalog_of(self.codec.db)
        self.cycle_s = 1.0 / cycle_hz
        self._senders: dict[str, E2ESender] = {}

    def _e2e(self, name: str, values: Mapping[str, float | int | str], t: float) -> can.Message:
        sender = self._senders.get(name)
        if sender is None:
            sender = self._senders[name] = E2ESender(self.codec, name)
        return sender.encode(values, timestamp=t)

    def telemetry(self, joint: str, t: float, **override: float | int | str) -> can.Message:
        """One JC_TLM frame: the synthetic angle lagging the command by 0.1°, OPERATIONAL, no fault."""
        i = [j.name for j in self.catalog.joints].index(joint)
        values: dict[str, float | int | str] = {
            "Angle": joint_angle(i, t) - math.radians(0.1), "Rate": math.radians(0.5), "Torque": 0.5 + 0.1 * i,
            "State": "OPERATIONAL", "Alive": int(round(t / self.cycle_s)) % 16,
            **{f: 0 for f in self.catalog.jc_faults}}
        values.update(override)
        return self.codec.encode(f"JC_TLM_{joint}", values, timestamp=t)

    def cycle(self, k: int, t: float, *, tlm: Mapping[str, Mapping[str, float | int | str]] | None = None,
              silent: frozenset[str] = frozenset(), heartbeats: bool = True,
              captured: bool = False) -> list[can.Message]:
        """The frames of planner cycle ``k`` starting at ``t`` [s], in bus order within the cycle.

        ``tlm`` overrides telemetry signals per joint; ``silent`` names joints (their telemetry), nodes (all they
        send) or messages that stay off the bus; ``heartbeats`` adds every node's HB once a second.
        """
        enc = self.codec.encode
        frames = [enc("SYNC", {"CycleCounter": k, "PlannerTime": round(t, 6)}, timestamp=t)]
        tlm = tlm or {}
        for j in self.catalog.joints:
            if j.name not in silent and j.tlm not in silent and j.node not in silent:
                frames.append(self.telemetry(j.name, t + 0.005, **tlm.get(j.name, {})))
        for arm_i, arm in enumerate(self.catalog.arms):
            frames.append(enc(f"GRIPPER_STATUS_{arm}", {
                "State": "CLOSED" if captured else "OPEN", "Opening": 0.0 if captured else 1.0,
                "Force": 20.0 if captured else 0.0, "InCaptureBox": int(captured), "Captured": int(captured),
                "FaultE2E": 0, "FaultWatchdog": 0, "Alive": k % 16}, timestamp=t + 0.005))
            frames.append(enc(f"CAM_{arm}_POS", {"RelPosX": 0.1 + 0.01 * arm_i, "RelPosY": -0.02, "RelPosZ": 0.3,
                                                  "Seq": k % 16, "Valid": 1, "Age": 0.021}, timestamp=t + 0.021))
            frames.append(enc(f"CAM_{arm}_ATT", {"RelYaw": math.radians(10.0), "RelPitch": math.radians(-5.0),
                                                  "RelRoll": math.radians(2.5), "Seq": k % 16, "Age": 0.021},
                              timestamp=t + 0.021))
        frames.append(enc("GNC_ATT", {"Yaw": math.radians(0.2), "Pitch": math.radians(-0.1),
                                      "Roll": math.radians(0.05), "Valid": 1, "Seq": k % 16}, timestamp=t + 0.006))
        frames.append(enc("GNC_RATE", {"RateX": 0.001, "RateY": -0.002, "RateZ": 0.0005, "Valid": 1,
                                       "Seq": k % 16}, timestamp=t + 0.006))
        frames.append(enc("RW_TLM_SPEED", {"SpeedX": 12.5, "SpeedY": -3.25, "SpeedZ": 0.0, "State": "OPERATIONAL",
                                           "FaultE2E": 0, "FaultWatchdog": 0, "FaultSpeedLimit": 0, "Alive": k % 16},
                          timestamp=t + 0.005))
        frames.append(enc("RW_TLM_TORQUE", {"TorqueX": 0.01, "TorqueY": 0.0, "TorqueZ": -0.02, "FaultTorqueSat": 0},
                          timestamp=t + 0.005))
        for i, j in enumerate(self.catalog.joints):
            frames.append(self._e2e(j.cmd, {"Mode": "TRACK", "AngleSetpoint": joint_angle(i, t + self.cycle_s),
                                            "RateSetpoint": math.radians(0.5)}, t + 0.040))
        if heartbeats and round(t / self.cycle_s) % round(1.0 / self.cycle_s) == 0:
            for node, hb in self.catalog.heartbeats.items():
                if node not in silent and hb not in silent:
                    frames.append(enc(hb, {"State": "OPERATIONAL", "FaultActive": 0}, timestamp=t))
        return [f for f in frames if not self._silenced(f, silent)]

    def _silenced(self, frame: can.Message, silent: frozenset[str]) -> bool:
        name = self.codec.name_of(frame.arbitration_id)
        return name is None or name in silent or bool(self.codec.spec(name).senders & silent)

    def cycles(self, duration_s: float, **kwargs: object) -> Iterator[can.Message]:
        """Frames of every cycle in [0, duration_s), time-ordered."""
        n = int(round(duration_s / self.cycle_s))
        for k in range(n):
            yield from sorted(self.cycle(k, k * self.cycle_s, **kwargs), key=lambda m: m.timestamp)  # type: ignore[arg-type]

    def streaming(self, duration_s: float, stream_hz: float = 200.0) -> Iterator[can.Message]:
        """Nominal cycles plus every joint's telemetry at ``stream_hz`` (12 × 200 Hz = 2,400 frames/s), in order."""
        period = 1.0 / stream_hz
        names = [j.name for j in self.catalog.joints]
        n_cycle = int(round(self.cycle_s / period))
        for k in range(int(round(duration_s / self.cycle_s))):
            t = k * self.cycle_s
            frames = [f for f in self.cycle(k, t) if self.codec.name_of(f.arbitration_id) not in
                      {j.tlm for j in self.catalog.joints}]
            for s in range(n_cycle):
                ts = t + s * period + 0.0001
                frames.extend(self.telemetry(j, ts) for j in names)
            yield from sorted(frames, key=lambda m: m.timestamp)


def write_log(path: str | Path, frames: Iterator[can.Message] | list[can.Message], channel: str = "vcan0") -> int:
    """Write frames to a candump .log with python-can's writer; returns how many."""
    n = 0
    with can.CanutilsLogWriter(path, channel=channel) as writer:
        for msg in frames:
            writer.on_message_received(msg)
            n += 1
    return n
