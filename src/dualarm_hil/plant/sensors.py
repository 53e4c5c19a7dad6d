"""The plant's sensor wires (`dualarm_hil.wires`): star sensor, gyro and hand-eye cameras, reading the published state.

Every reading carries ``t_ns``, the time of the state it was taken from. Noise is optional, zero-mean Gaussian,
drawn from a numpy Generator handed in; attitude noise is a small random rotation (not noise on Euler angles,
which would be ill-conditioned near β = ±90°).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dualarm_hil.plant.state import PlantState
from dualarm_hil.robot.params import ARMS
from dualarm_hil.robot.rotations import euler_zyx_from_matrix
from dualarm_hil.wires import AttitudeReading, CameraReading, RateReading

Array = NDArray[np.float64]


def _check(sigma: float, rng: np.random.Generator | None, what: str) -> float:
    if not sigma >= 0.0:
        raise ValueError(f"{what} noise must be a non-negative standard deviation, got {sigma!r}")
    if sigma > 0.0 and rng is None:
        raise ValueError(f"{what} noise is on but no rng was given: pass a seeded numpy Generator")
    return float(sigma)


def _perturb(R: Array, sigma: float, rng: np.random.Generator | None) -> Array:
    """R rotated by a random rotation vector with per-axis standard deviation ``sigma`` (in R's own frame)."""
    if sigma == 0.0 or rng is None:
        return R
    return R @ Rotation.from_rotvec(rng.normal(0.0, sigma, 3)).as_matrix()


class StarSensor:
    """Base attitude, as a star tracker on the base reports it; a `StarSensorWire`."""

    def __init__(self, state: PlantState, *, sigma_rad: float = 0.0, rng: np.random.Generator | None = None) -> None:
        self._state = state
        self.sigma_rad = _check(sigma_rad, rng, "star sensor")
        self._rng = rng

    def read(self) -> AttitudeReading:
        """The base attitude of the published state."""
        A0 = _perturb(self._state.base_attitude(), self.sigma_rad, self._rng)
        return AttitudeReading(self._state.t_ns, euler_zyx_from_matrix(A0))


class Gyro:
    """Base body rate, as a rate-integrating gyro package on the base reports it; a `GyroWire`."""

    def __init__(self, state: PlantState, *, sigma_rad_s: float = 0.0, rng: np.random.Generator | None = None) -> None:
        self._state = state
        self.sigma_rad_s = _check(sigma_rad_s, rng, "gyro")
        self._rng = rng

    def read(self) -> RateReading:
        """ω_0 in Σ_B of the published state."""
        w = self._state.base_body_rate()
        if self.sigma_rad_s > 0.0 and self._rng is not None:
            w = w + self._rng.normal(0.0, self.sigma_rad_s, 3)
        return RateReading(self._state.t_ns, w)


class HandEyeCamera:
    """The camera on EE-k: the pose of handle k relative to the EE frame (Eq. 56); a `CameraWire`."""

    def __init__(
        self,
        state: PlantState,
        arm: str,
        *,
        position_sigma_m: float = 0.0,
        angle_sigma_rad: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        if arm not in ARMS:
            raise ValueError(f"unknown arm {arm!r}: expected one of {ARMS}")
        self._state = state
        self.arm = arm
        self.position_sigma_m = _check(position_sigma_m, rng, f"camera {arm} position")
        self.angle_sigma_rad = _check(angle_sigma_rad, rng, f"camera {arm} angle")
        self._rng = rng

    def read(self) -> CameraReading:
        """r_eh and Ψ_eh of the published state."""
        r_eh, A_eh = self._state.handle_in_ee(self.arm)
        if self.position_sigma_m > 0.0 and self._rng is not None:
            r_eh = r_eh + self._rng.normal(0.0, self.position_sigma_m, 3)
        A_eh = _perturb(A_eh, self.angle_sigma_rad, self._rng)
        return CameraReading(self._state.t_ns, self.arm, r_eh, euler_zyx_from_matrix(A_eh))
