"""Records the plant's true state at a fixed rate during a run (the trajectories of a run folder)."""

from __future__ import annotations

from collections.abc import Sequence

import can
import numpy as np
from numpy.typing import NDArray

from dualarm_hil.planner.velocity import orientation_error
from dualarm_hil.plant.plant import Plant
from dualarm_hil.robot.params import ARMS
from dualarm_hil.robot.rotations import euler_zyx_from_matrix, rotation_angle

Array = NDArray[np.float64]
_EYE3 = np.eye(3)

#: Column names of trajectories.csv, in order (docs/run-output.md describes each).
COLUMNS: tuple[str, ...] = (
    "t_s",
    "base_x_m", "base_y_m", "base_z_m",
    "base_yaw_deg", "base_pitch_deg", "base_roll_deg",
    *[f"theta_{k}{i}_rad" for k in ARMS for i in range(1, 7)],
    *[f"rate_{k}{i}_rad_s" for k in ARMS for i in range(1, 7)],
    *[f"torque_{k}{i}_nm" for k in ARMS for i in range(1, 7)],
    *[f"rel_{c}_{k}_m" for k in ARMS for c in "xyz"],
    *[f"rel_angle_{k}_deg" for k in ARMS],
    *[f"e_o_{k}" for k in ARMS],
    "wheel_x_rad_s", "wheel_y_rad_s", "wheel_z_rad_s",
    "wheel_torque_x_nm", "wheel_torque_y_nm", "wheel_torque_z_nm",
    "P_x", "P_y", "P_z", "L_x", "L_y", "L_z",
    # last, so that the columns before keep their places: the target's pose, for the pictures (dualarm_hil.render)
    "target_x_m", "target_y_m", "target_z_m", "target_yaw_deg", "target_pitch_deg", "target_roll_deg",
)


class Recorder:
    """A wire-less component that samples the plant every ``period_ns`` (not on the bus)."""

    def __init__(self, plant: Plant, *, period_ns: int = 50_000_000) -> None:
        self.name = "recorder"
        self.period_ns = int(period_ns)
        self.phase_ns = 0
        self.plant = plant
        self.rows: list[Array] = []

    def sample(self, t_ns: int) -> Array:
        """One row of COLUMNS from the plant's current state.

        Built with one ``np.concatenate`` of the arrays the plant returns: a list of ~100 numpy scalars turned
        into an array cost more than all the kinematics of a sample (the values are the same floats)."""
        p = self.plant
        ix = p.index
        r0, A0 = p.base_pose()
        force = p.data.actuator_force
        rel, ang, eo = [], [], []
        for k in ARMS:
            r_eh, A_eh = p.handle_in_ee(k)
            rel.append(r_eh)
            ang.append(float(np.rad2deg(rotation_angle(A_eh))))
            eo.append(float(np.linalg.norm(orientation_error(_EYE3, A_eh))))
        P, L = p.momentum(include_target=True)
        r_t, A_t = p.state.target_pose()
        return np.concatenate((
            (t_ns / 1e9,), r0, np.rad2deg(euler_zyx_from_matrix(A0)),
            p.joint_angles(), p.joint_rates(), force[ix.joint_actuators],
            *rel, ang, eo,
            p.wheel_speeds(), force[ix.wheel_actuators],
            P, L, r_t, np.rad2deg(euler_zyx_from_matrix(A_t)),
        ), dtype=float)

    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """Sample; the recorder sends nothing."""
        self.rows.append(self.sample(t_ns))
        return []

    def table(self) -> Array:
        """All rows as one (n, len(COLUMNS)) array."""
        return np.array(self.rows) if self.rows else np.zeros((0, len(COLUMNS)))

