"""What a frame shows, from a run folder: the trajectories table, read by column name, and the summary.

Why by name: the renderer sits below `dualarm_hil.system` (it is called by the run-folder writer) and so cannot
import the recorder's ``COLUMNS``; reading trajectories.csv's header also lets an older run folder, whose table
has no target columns yet, be rendered: its target is then moved on from its initial pose at the run's constant
velocity (as the plant does until a gripper closes; after the capture it drifts on in the picture).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dualarm_hil.robot.params import ARMS, Frames, Robot, build_robot, mission_arms
from dualarm_hil.robot.rotations import matrix_from_euler_zyx

Array = NDArray[np.float64]

TARGET_COLUMNS = ("target_x_m", "target_y_m", "target_z_m", "target_yaw_deg", "target_pitch_deg", "target_roll_deg")


class RunFolderError(ValueError):
    """The folder holds no trajectories.csv (or summary.json) this module can read: one line says why."""


@dataclass(frozen=True)
class Pose:
    """Everything the model needs at one instant: base and target poses, joint and wheel angles, grippers."""

    t_s: float
    base_position: Array
    base_attitude: Array
    joint_angles: dict[str, Array]
    wheel_angles: Array
    target_position: Array
    target_attitude: Array
    closed: dict[str, bool]


@dataclass
class RunScene:
    """A run folder's trajectories as arrays by column name, with its case and capture instants."""

    columns: dict[str, int]
    table: Array
    case: str
    capture_by_arm_s: dict[str, float]
    capture_s: float | None
    config: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_table(cls, table: Array, columns: Sequence[str], summary: dict[str, Any]) -> RunScene:
        """From a table in memory (the run-folder writer) and the run's summary object."""
        if table.ndim != 2 or len(table) == 0:
            raise RunFolderError("the trajectories table is empty")
        return cls({name: i for i, name in enumerate(columns)}, np.asarray(table, float), str(summary["case"]),
                   {k: float(v) for k, v in (summary.get("capture_time_by_arm_s") or {}).items()},
                   summary.get("capture_time_s"), summary.get("config") or {})

    @classmethod
    def load(cls, run_dir: Path) -> RunScene:
        """From a run folder's trajectories.csv and summary.json."""
        traj, summ = run_dir / "trajectories.csv", run_dir / "summary.json"
        for path in (traj, summ):
            if not path.is_file():
                raise RunFolderError(f"{str(run_dir)!r} has no {path.name}: not a run folder")
        try:
            header = traj.read_text().split("\n", 1)[0].strip().split(",")
            table = np.loadtxt(traj, delimiter=",", skiprows=1, ndmin=2)
            summary = json.loads(summ.read_text())
        except (OSError, ValueError) as exc:
            raise RunFolderError(f"cannot read {str(run_dir)!r}: {exc}") from None
        if "t_s" not in header or "theta_a1_rad" not in header or table.shape[1:] != (len(header),):
            raise RunFolderError(f"{str(traj)!r} is not a trajectories table")
        return cls.from_table(table, header, summary)

    @property
    def robot(self) -> Robot:
        """The robot of the run's case (and balance-arm mounting and frame reconstruction)."""
        frames = self.config.get("frames", "2026-12")
        if isinstance(frames, dict):  # a run on a reconstruction that has no name (RunConfig.as_dict)
            frames = Frames.from_dict(frames)
        return build_robot(self.case, balance_arm=self.config.get("balance_arm", "half-turn"),  # type: ignore[arg-type]
                           frames=frames)

    @property
    def t_end(self) -> float:
        """The last sample's time [s]."""
        return float(self.table[-1, self.columns["t_s"]])

    def column(self, name: str) -> Array:
        """One column over the run."""
        return self.table[:, self.columns[name]]

    def at(self, t_s: float) -> Array:
        """One row, linearly interpolated between samples at time ``t_s`` (clipped to the run)."""
        t = self.column("t_s")
        return np.array([np.interp(t_s, t, self.table[:, j]) for j in range(self.table.shape[1])])

    def pose(self, t_s: float) -> Pose:
        """The state at ``t_s``."""
        row = self.at(t_s)
        col = self.columns

        def vec(names: Sequence[str]) -> Array:
            return np.array([row[col[n]] for n in names])

        base_r = vec(("base_x_m", "base_y_m", "base_z_m"))
        base_A = matrix_from_euler_zyx(np.deg2rad(vec(("base_yaw_deg", "base_pitch_deg", "base_roll_deg"))))
        joints = {k: vec([f"theta_{k}{i}_rad" for i in range(1, 7)]) for k in ARMS}
        wheels = self._wheel_angles(t_s)
        if all(name in col for name in TARGET_COLUMNS):
            tgt_r = vec(TARGET_COLUMNS[:3])
            tgt_A = matrix_from_euler_zyx(np.deg2rad(vec(TARGET_COLUMNS[3:])))
        else:
            tgt_r, tgt_A = self._target_drift(t_s)
        closed = {k: k in self.capture_by_arm_s and t_s >= self.capture_by_arm_s[k] for k in ARMS}
        return Pose(t_s, base_r, base_A, joints, wheels, tgt_r, tgt_A, closed)

    def _wheel_angles(self, t_s: float) -> Array:
        """Wheel angles relative to the base: the recorded speeds integrated (trapezoid), so the spokes turn."""
        t = self.column("t_s")
        out = np.zeros(3)
        upto = t <= t_s
        for j, axis in enumerate("xyz"):
            name = f"wheel_{axis}_rad_s"
            if name in self.columns and upto.sum() > 1:
                w = self.column(name)[upto]
                out[j] = float(np.sum(0.5 * (w[1:] + w[:-1]) * np.diff(t[upto])))
        return out

    def _target_drift(self, t_s: float) -> tuple[Array, Array]:
        """The target moved on from its Eq. (83) pose at the run's constant velocity (older tables)."""
        tgt = self.robot.target
        v = np.asarray(self.config.get("target_velocity", tgt.linear_velocity), float)
        w_deg = self.config.get("target_angular_velocity_deg")
        w = np.deg2rad(np.asarray(w_deg, float)) if w_deg is not None else tgt.angular_velocity
        A0 = matrix_from_euler_zyx(tgt.euler_zyx_rad)
        return tgt.position + v * t_s, Rotation.from_rotvec(w * t_s).as_matrix() @ A0

    def errors(self, t_s: float) -> dict[str, tuple[float, float]]:
        """Per mission arm, the handle's distance from the EE [m] and the relative angle [deg] at ``t_s``."""
        row = self.at(t_s)
        col = self.columns
        out = {}
        for k in mission_arms(self.case):
            names = [f"rel_{c}_{k}_m" for c in "xyz"]
            if all(n in col for n in names) and f"rel_angle_{k}_deg" in col:
                dist = math.sqrt(sum(row[col[n]] ** 2 for n in names))
                out[k] = (dist, float(row[col[f"rel_angle_{k}_deg"]]))
        return out

    def frame_times(self, fps: float) -> Array:
        """The frame instants at ``fps`` from 0 to the end, the last sample always included."""
        times = np.arange(0.0, self.t_end, 1.0 / fps)
        return np.append(times, self.t_end) if not len(times) or times[-1] < self.t_end - 1e-9 else times
