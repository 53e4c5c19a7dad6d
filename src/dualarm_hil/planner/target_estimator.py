"""Step 4 of Sect. 3.1.2: predict the handle's motion from camera measurements.

Position: a constant-velocity Kalman filter per handle (state [p, v], white-acceleration process noise).
Attitude: an α-β filter on the rotation vector of the innovation, giving A_h and ω_h. Both accept measurements
at irregular times (stale or dropped frames) and predict forward to any time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dualarm_hil.robot.rotations import matrix_from_rotvec, rotvec_from_matrix

Array = NDArray[np.float64]


@dataclass(frozen=True)
class EstimatorParams:
    """Noise levels of the filter (SI units)."""

    accel_noise: float = 1e-6  # m/s² (white acceleration spectral density, per axis)
    position_noise: float = 5e-4  # m (camera position noise, per axis)
    attitude_alpha: float = 0.5  # α of the attitude α-β filter
    attitude_beta: float = 0.1  # β of the attitude α-β filter


class HandleEstimator:
    """Constant-velocity estimate of one handle's pose in Σ_I."""

    def __init__(self, params: EstimatorParams | None = None) -> None:
        self.params = params or EstimatorParams()
        self.t: float | None = None
        self.x = np.zeros(6)
        self.P = np.eye(6)
        self.A = np.eye(3)
        self.w = np.zeros(3)
        self.updates = 0

    def copy(self) -> HandleEstimator:
        """An independent copy (the planner updates one ahead of its release and adopts it at the release)."""
        other = HandleEstimator(self.params)
        other.t, other.updates = self.t, self.updates
        other.x, other.P, other.A, other.w = self.x.copy(), self.P.copy(), self.A.copy(), self.w.copy()
        return other

    @property
    def initialised(self) -> bool:
        """True once one measurement has been absorbed."""
        return self.t is not None

    def _propagate(self, dt: float) -> tuple[Array, Array]:
        F = np.eye(6)
        F[:3, 3:] = dt * np.eye(3)
        q = self.params.accel_noise
        Q = np.zeros((6, 6))
        Q[:3, :3] = q * dt**3 / 3 * np.eye(3)
        Q[:3, 3:] = Q[3:, :3] = q * dt**2 / 2 * np.eye(3)
        Q[3:, 3:] = q * dt * np.eye(3)
        return F @ self.x, F @ self.P @ F.T + Q

    def update(self, t: float, p_meas: Array, A_meas: Array) -> None:
        """Absorb a measurement of the handle pose taken at time t [s]."""
        if self.t is None:
            self.t = t
            self.x = np.concatenate([p_meas, np.zeros(3)])
            self.P = np.diag([self.params.position_noise**2] * 3 + [0.02**2] * 3)
            self.A = A_meas.copy()
            self.updates = 1
            return
        dt = t - self.t
        if dt <= 0:
            return  # an old or repeated measurement: ignore, never go back in time
        x, P = self._propagate(dt)
        H = np.hstack([np.eye(3), np.zeros((3, 3))])
        R = self.params.position_noise**2 * np.eye(3)
        S = H @ P @ H.T + R
        K = P @ H.T @ np.linalg.inv(S)
        self.x = x + K @ (p_meas - H @ x)
        self.P = (np.eye(6) - K @ H) @ P
        A_pred = matrix_from_rotvec(self.w * dt) @ self.A
        innov = rotvec_from_matrix(A_meas @ A_pred.T)
        self.A = matrix_from_rotvec(self.params.attitude_alpha * innov) @ A_pred
        self.w = self.w + self.params.attitude_beta * innov / dt
        self.t = t
        self.updates += 1

    def predict(self, t: float) -> tuple[Array, Array, Array, Array]:
        """(p_h, v_h, A_h, ω_h) at time t [s] under constant velocity."""
        if self.t is None:
            raise RuntimeError("HandleEstimator.predict before the first measurement")
        dt = t - self.t
        p = self.x[:3] + self.x[3:] * dt
        A = matrix_from_rotvec(self.w * dt) @ self.A
        return p, self.x[3:].copy(), A, self.w.copy()
