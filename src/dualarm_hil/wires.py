"""The "wires" between a node and the plant: the electrical interface of an emulated device, not CAN.

Every protocol a node or the firmware is handed a device through is defined here, with the readings the sensor
wires return; nothing in this module imports the plant, so firmware and nodes depend on it alone.

| protocol | device | the node reads | the node writes | implementations |
|---|---|---|---|---|
| `JointWire` | joint encoder + motor driver | angle [rad], rate [rad/s] | torque [N·m] (JC) | plant, shm, rig |
| `WheelWire` | reaction-wheel tachometer + driver | speed [rad/s] | torque [N·m] (RWC) | plant, shm |
| `GripperWire` | gripper actuator + capture switch | closed (bool) | close/open (EEC_k) | plant, shm |
| `CameraWire` | hand-eye camera k | `CameraReading` (CAM_k) | — | plant.sensors |
| `StarSensorWire` | star tracker on the base | `AttitudeReading` (GNC) | — | plant.sensors |
| `GyroWire` | rate gyro on the base | `RateReading` (GNC) | — | plant.sensors |

Implementations: in lockstep `dualarm_hil.plant.wires` (latched: a read returns the sample of the plant's last
latch, a write acts from its next one) and `dualarm_hil.plant.sensors` (readings of the state published by the
last latch); in real time `dualarm_hil.realtime.shm_wires` (a read returns the plant's latest 1 kHz sample, a
write is taken at its next release), while the sensor processes run `plant.sensors` on a mirrored state;
`firmware_sim.single_joint.SingleJointRig` is a one-joint `JointWire` for tests. Every implementation
saturates a torque at its drive's limit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray


@runtime_checkable
class JointWire(Protocol):
    """One joint's encoder and motor driver: its JC reads the encoder and writes the torque; the plant does the rest."""

    def read_encoder(self) -> tuple[float, float]:
        """The joint angle [rad, multi-turn] and rate [rad/s] as the encoder last reported them (whole counts)."""
        ...

    def write_torque(self, torque_nm: float) -> None:
        """Command the motor torque [N·m]; it is saturated at the joint's torque limit."""
        ...


@runtime_checkable
class WheelWire(Protocol):
    """One reaction wheel's tachometer and motor driver: the RWC reads the speed and writes the torque."""

    def read_speed(self) -> float:
        """The wheel speed relative to the base [rad/s] as last sampled."""
        ...

    def write_torque(self, torque_nm: float) -> None:
        """Command the wheel motor torque [N·m]; it is saturated at the wheel's torque limit."""
        ...


@runtime_checkable
class GripperWire(Protocol):
    """One gripper's actuator and capture switch: its EEC commands close/open and reads whether it holds the handle."""

    def command(self, close: bool) -> None:
        """Close (True: weld the EE to its handle) or open (False) the gripper."""
        ...

    def is_closed(self) -> bool:
        """Whether the gripper was closed on the handle when last sampled."""
        ...


@dataclass(frozen=True)
class AttitudeReading:
    """Star sensor: base attitude Ψ_b as z-y-x Euler angles [α, β, γ] (rad) at time ``t_ns``."""

    t_ns: int
    euler_zyx_rad: NDArray[np.float64]


@dataclass(frozen=True)
class RateReading:
    """Gyro: base angular velocity in the base frame Σ_B (rad/s) at time ``t_ns``."""

    t_ns: int
    body_rate_rad_s: NDArray[np.float64]


@dataclass(frozen=True)
class CameraReading:
    """Hand-eye camera k (Eq. 56): handle k's position r_eh (m) and attitude Ψ_eh (z-y-x, rad) in the EE-k frame."""

    t_ns: int
    arm: str
    position_m: NDArray[np.float64]
    euler_zyx_rad: NDArray[np.float64]


@runtime_checkable
class CameraWire(Protocol):
    """Hand-eye camera ``arm`` ("a" or "b"): its camera node (CAM_k) reads it on SYNC; it writes nothing."""

    arm: str

    def read(self) -> CameraReading:
        """Handle ``arm``'s pose in the EE frame, stamped with the time of the plant state it was taken from."""
        ...


@runtime_checkable
class StarSensorWire(Protocol):
    """The star tracker on the base: the GNC node reads it on SYNC."""

    def read(self) -> AttitudeReading:
        """The base attitude, stamped with the time of the plant state it was taken from."""
        ...


@runtime_checkable
class GyroWire(Protocol):
    """The rate gyro on the base: the GNC node reads it on SYNC, with the star sensor."""

    def read(self) -> RateReading:
        """The base body rate, stamped with the time of the plant state it was taken from."""
        ...
