"""The plant's side of the wires: `dualarm_hil.wires`' joint, wheel and gripper wires, all latched.

Latching keeps lockstep order-independent: a read returns what the last ``latch()`` sampled, and a write only takes
effect when the next ``latch()`` hands it to the physics, which uses it from the next physics step on. The
executor calls ``Plant.latch()`` once after every instant (or each wire's own ``latch()``). The wires reach the
plant through its public wire API only (`Plant.encoder_sample`, `command_torque`, `latch_joint`, ...); the
sensor wires are `dualarm_hil.plant.sensors`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from dualarm_hil.plant.plant import Plant


def _finite(value: float, what: str) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    return x


def quantise_angle(angle_rad: float | np.ndarray, counts_per_rev: int | np.ndarray) -> float | np.ndarray:
    """The angle an incremental encoder with ``counts_per_rev`` counts reports: the nearest whole count."""
    return np.rint(angle_rad * (counts_per_rev / (2.0 * np.pi))) * (2.0 * np.pi / counts_per_rev)


def quantise_rate(rate_rad_s: float | np.ndarray, counts_per_rev: int | np.ndarray) -> float | np.ndarray:
    """The rate the encoder interface reports: whole counts per second."""
    return quantise_angle(rate_rad_s, counts_per_rev)


class PlantJointWire:
    """Encoder in, torque out, for joint ``index`` (0..11: arm a joints 1..6, then arm b); a `JointWire`."""

    def __init__(self, plant: Plant, index: int) -> None:
        self.index = index
        self.arm = "a" if index < plant.robot.arms["a"].n else "b"
        self.joint = index % plant.robot.arms["a"].n  # 0-based joint number within its arm
        drive = plant.robot.drives[self.joint]
        self.torque_limit_nm = drive.torque_limit_nm
        self.counts_per_rev = drive.encoder_counts_per_rev
        self._actuator = int(plant.index.joint_actuators[index])
        self._what = f"torque for joint {self.arm}{self.joint + 1}"  # for the error, built once, not per write
        # the plant's wire API as bound methods, looked up once: these calls run 200 times a second per joint
        self._sample, self._command, self._latch = plant.encoder_sample, plant.command_torque, plant.latch_joint

    def read_encoder(self) -> tuple[float, float]:
        """The angle [rad] and rate [rad/s] sampled at the last latch, quantised to whole counts (per second)."""
        return self._sample(self.index)

    def write_torque(self, torque_nm: float) -> None:
        """Command the motor torque [N·m], saturated at the joint's limit; applied from the next latch on."""
        tau = float(torque_nm)  # `_finite`, inlined: 2400 writes a simulated second
        if not math.isfinite(tau):
            raise ValueError(f"{self._what} must be a finite number, got {torque_nm!r}")
        lim = self.torque_limit_nm
        self._command(self._actuator, -lim if tau < -lim else lim if tau > lim else tau)

    def latch(self) -> None:
        """Hand the pending torque to the physics and sample the encoder (this wire only)."""
        self._latch(self.index)


class PlantWheelWire:
    """Speed in, torque out, for the reaction wheel about base axis ``axis`` (0, 1, 2 = x, y, z); a `WheelWire`."""

    def __init__(self, plant: Plant, axis: int) -> None:
        self.axis = axis
        self.torque_limit_nm = plant.robot.wheel_torque_limit_nm
        self._actuator = int(plant.index.wheel_actuators[axis])
        self._sample, self._command, self._latch = plant.wheel_speed_sample, plant.command_torque, plant.latch_wheel

    def read_speed(self) -> float:
        """The wheel speed relative to the base [rad/s], sampled at the last latch."""
        return self._sample(self.axis)

    def write_torque(self, torque_nm: float) -> None:
        """Command the wheel motor torque [N·m], saturated at its limit; applied from the next latch on."""
        tau = _finite(torque_nm, f"wheel {self.axis} torque")
        lim = self.torque_limit_nm
        self._command(self._actuator, min(max(tau, -lim), lim))

    def latch(self) -> None:
        """Hand the pending torque to the physics and sample the speed (this wire only)."""
        self._latch(self.axis)


class PlantGripperWire:
    """Close/open command in, closed state out, for arm ``arm``'s gripper (closing welds the EE to its handle).

    A `GripperWire`; it holds the command until the latch carries it out with `Plant.close_gripper`/`open_gripper`.
    """

    def __init__(self, plant: Plant, arm: str) -> None:
        self._plant = plant
        self.arm = arm
        self._pending: bool | None = None
        self._closed = False

    def command(self, close: bool) -> None:
        """Ask the gripper to close (True) or open (False); acts at the next latch."""
        if not isinstance(close, bool | np.bool_):
            raise ValueError(f"gripper {self.arm} command must be a bool, got {close!r}")
        self._pending = bool(close)

    def is_closed(self) -> bool:
        """Whether the gripper was closed at the last latch."""
        return self._closed

    def discard(self) -> None:
        """Drop a command not yet latched (the plant's reset)."""
        self._pending = None

    def latch(self) -> None:
        """Carry out a pending command and sample the state."""
        if self._pending is not None:
            if self._pending:
                self._plant.close_gripper(self.arm)
            else:
                self._plant.open_gripper(self.arm)
            self._pending = None
        self._closed = self._plant.gripper_closed(self.arm)
