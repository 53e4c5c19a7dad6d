"""The controller's side of the shared-memory wires: `dualarm_hil.wires`' `JointWire`, `WheelWire`, `GripperWire`.

They are what the JC firmware, the reaction-wheel controller and the end-effector controllers are handed in a
real-time run instead of the in-process plant's latched wires, so the same component code runs unchanged. Each
read returns the plant's latest sample; each write is stamped with the bus time it was made (``now_ns``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from dualarm_hil.realtime.shm import WireBlock

NowFn = Callable[[], int]
#: Joint record i of a wire block belongs to joint JOINTS[i] (the planner's order: arm a 1..6, then arm b).
JOINTS = tuple(f"{arm}{i}" for arm in "AB" for i in range(1, 7))


def _finite(value: float, what: str) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{what} must be a finite number, got {value!r}")
    return x


class SharedJointWire:
    """Encoder in, torque out, for joint ``index`` (0..11: A1..A6, then B1..B6), over shared memory; a `JointWire`."""

    def __init__(self, block: WireBlock, index: int, now_ns: NowFn) -> None:
        if not 0 <= index < block.layout.joints:
            raise ValueError(f"joint index {index} outside the block's {block.layout.joints} joints")
        self.index = index
        self._sensor = block.joint_sensor[index]
        self._drive = block.joint_drive[index]
        self._now = now_ns
        self.torque_limit_nm, self.counts_per_rev = block.static("joint", index)

    def read_encoder(self) -> tuple[float, float]:
        """The angle [rad] and rate [rad/s] of the plant's last sample; NaN until the plant has published one."""
        seq, (angle, rate, _t) = self._sensor.read()
        if seq == 0:
            return math.nan, math.nan
        return angle, rate

    def sample(self) -> tuple[int, float, float, int]:
        """(sample number, angle, rate, sample time in bus ns) of the last encoder sample."""
        seq, (angle, rate, t) = self._sensor.read()
        return seq, angle, rate, t

    def write_torque(self, torque_nm: float) -> None:
        """Command the motor torque [N·m], saturated at the joint's limit, stamped with the bus time now."""
        tau = _finite(torque_nm, f"torque for joint {self.index}")
        lim = self.torque_limit_nm
        self._drive.write(min(max(tau, -lim), lim), self._now())


class SharedWheelWire:
    """Speed in, torque out, for reaction wheel ``axis`` (0, 1, 2 = x, y, z), over shared memory; a `WheelWire`."""

    def __init__(self, block: WireBlock, axis: int, now_ns: NowFn) -> None:
        if not 0 <= axis < block.layout.wheels:
            raise ValueError(f"wheel {axis} outside the block's {block.layout.wheels} wheels")
        self.axis = axis
        self._sensor = block.wheel_sensor[axis]
        self._drive = block.wheel_drive[axis]
        self._now = now_ns
        self.torque_limit_nm, _ = block.static("wheel", axis)

    def read_speed(self) -> float:
        """The wheel speed relative to the base [rad/s] of the plant's last sample (0 before the first)."""
        return self._sensor.read()[1][1]

    def write_torque(self, torque_nm: float) -> None:
        """Command the wheel motor torque [N·m], saturated at its limit."""
        tau = _finite(torque_nm, f"wheel {self.axis} torque")
        lim = self.torque_limit_nm
        self._drive.write(min(max(tau, -lim), lim), self._now())


class SharedGripperWire:
    """Close/open command in, closed state out, for gripper ``index`` (0 = arm a, 1 = arm b); a `GripperWire`."""

    def __init__(self, block: WireBlock, index: int, now_ns: NowFn) -> None:
        if not 0 <= index < block.layout.grippers:
            raise ValueError(f"gripper {index} outside the block's {block.layout.grippers} grippers")
        self.index = index
        self._sensor = block.gripper_sensor[index]
        self._drive = block.gripper_drive[index]
        self._now = now_ns

    def command(self, close: bool) -> None:
        """Ask the gripper to close (True) or open (False)."""
        if not isinstance(close, bool):
            raise ValueError(f"gripper {self.index} command must be a bool, got {close!r}")
        self._drive.write(int(close), self._now())

    def is_closed(self) -> bool:
        """Whether the plant reported the gripper closed at its last sample."""
        return bool(self._sensor.read()[1][0])
