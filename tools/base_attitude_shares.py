#!/usr/bin/env python3
"""Each arm's share of a case-dual run's base attitude change (issue 14, item 5: case A's roll sign).

With zero momentum the free-floating base turns as ẋ_b = −H_b⁻¹ (H_bm^a Θ̇^a + H_bm^b Θ̇^b) (Eq. 70 read for
ẋ_b), so the base rotation splits into one part per arm, ω_0^k = [−H_b⁻¹ H_bm^k Θ̇^k]_ω. This integrates both
parts (trapezoidal, small-angle, in Σ_I) over a run's trajectories.csv up to T_END, at the recorded base pose,
joint angles and measured joint rates, and prints them beside the recorded change.
Run: PYTHONPATH=src:. python3 tools/base_attitude_shares.py RUN_DIR/trajectories.csv T_END
"""

from __future__ import annotations

import argparse
import csv

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dualarm_hil.robot.kinematics import robot_fk
from dualarm_hil.robot.momentum import momentum
from dualarm_hil.robot.params import build_robot

Array = NDArray[np.float64]
ARMS = (("a", slice(0, 6)), ("b", slice(6, 12)))


def shares(table: Array, header: list[str], t_end: float) -> tuple[dict[str, Array], Array, Array]:
    """Per arm the integrated base rotation [rad] up to ``t_end``, the recorded rotation vector of the base's
    change, and the recorded z-y-x Euler change [deg]."""
    def cols(*names: str) -> Array:
        return table[:, [header.index(n) for n in names]]

    t = table[:, header.index("t_s")]
    rows = np.flatnonzero(t <= t_end + 1e-9)
    robot = build_robot("dual")
    pos = cols("base_x_m", "base_y_m", "base_z_m")
    eul = cols("base_yaw_deg", "base_pitch_deg", "base_roll_deg")
    theta = cols(*[f"theta_{k}{i}_rad" for k in "ab" for i in range(1, 7)])
    rate = cols(*[f"rate_{k}{i}_rad_s" for k in "ab" for i in range(1, 7)])
    R = Rotation.from_euler("ZYX", eul, degrees=True)
    w = {}
    for j in rows:
        mom = momentum(robot, robot_fk(robot, pos[j], R[j].as_matrix(), theta[j]))
        Hb_inv = np.linalg.inv(mom.H_b)
        w[j] = {k: -(Hb_inv @ (mom.H_bm[k] @ rate[j, sl]))[3:] for k, sl in ARMS}
    out = {k: np.zeros(3) for k, _ in ARMS}
    for j0, j1 in zip(rows[:-1], rows[1:], strict=True):
        for k, _ in ARMS:
            out[k] += 0.5 * (t[j1] - t[j0]) * (w[j0][k] + w[j1][k])
    recorded = (R[rows[-1]] * R[rows[0]].inv()).as_rotvec()
    return out, recorded, eul[rows[-1]] - eul[rows[0]]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("trajectories", help="a case-dual run's trajectories.csv")
    p.add_argument("t_end", type=float, help="integrate up to this time [s] (the capture time)")
    args = p.parse_args()
    with open(args.trajectories) as f:
        rows = list(csv.reader(f))
    per_arm, recorded, euler = shares(np.array(rows[1:], float), rows[0], args.t_end)
    deg = np.rad2deg
    print(f"recorded base rotation vector [deg] (Σ_I x, y, z): {deg(recorded).round(3)}")
    for k, v in per_arm.items():
        print(f"arm-{k} share [deg]:                            {deg(v).round(3)}")
    print(f"sum of the shares [deg]:                        {deg(per_arm['a'] + per_arm['b']).round(3)}")
    print(f"recorded z-y-x change [yaw, pitch, roll] [deg]: {euler.round(3)}")


if __name__ == "__main__":
    main()
