"""End-effector velocity planning, Eqs. (56)–(59), with the limits of Eq. (87)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dualarm_hil.robot.kinematics import cross
from dualarm_hil.robot.params import VELOCITY_GAIN

Array = NDArray[np.float64]


def orientation_error(A_e: Array, A_h: Array) -> Array:
    """Eq. (58): ΔO = ½ (n_e × n_h + o_e × o_h + a_e × a_h), in the frame A_e and A_h are written in.

    For a small relative rotation this is the rotation vector that carries Σ_e onto Σ_h. The printed matrix form
    ½[A(2,3) − A(3,2), A(3,1) − A(1,3), A(1,2) − A(2,1)] equals it when A is read as the attitude of Σ_e seen
    from Σ_h (A_h^T A_e, expressed in Σ_h); we use the cross-product definition, which is unambiguous.
    """
    return 0.5 * cross(A_e.T, A_h.T).sum(axis=0)


def pose_errors(r_eh: Array, dO: Array) -> tuple[float, float]:
    """Eq. (59): e_p = ‖r_eh‖, e_o = ‖ΔO‖."""
    return float(np.linalg.norm(r_eh)), float(np.linalg.norm(dO))


def in_capture_box(r_eh: Array, dO: Array, eps_p: float, eps_o: float) -> bool:
    """Step 3: the target is in the capture box when ‖e_p‖ ≤ ε_p and ‖e_o‖ ≤ ε_o.

    ‖ΔO‖ is sin(angle) for the cross-product form, so it is compared with sin(ε_o).
    """
    e_p, e_o = pose_errors(r_eh, dO)
    return e_p <= eps_p and e_o <= np.sin(eps_o)


def clip_norm(v: Array, limit: float) -> Array:
    """Scale v down to norm ``limit`` if it is longer (direction kept)."""
    n = float(np.linalg.norm(v))
    return v if n <= limit or n == 0.0 else v * (limit / n)


@dataclass(frozen=True)
class VelocityGains:
    """K^k of Eq. (57): proportional gains on position [1/s] and orientation [1/s] error.

    Both default to the calibrated K of `dualarm_hil.robot.params.VELOCITY_GAIN`, the value a run uses.
    """

    k_position: float = VELOCITY_GAIN
    k_orientation: float = VELOCITY_GAIN


def plan_ee_velocity(
    r_eh: Array, dO: Array, v_h: Array, w_h: Array, gains: VelocityGains, v_max: float, w_max: float
) -> Array:
    """Eq. (57): ẋ_ed = K [r_eh; ΔO] + [v_h; ω_h], each part limited to Eq. (87)'s bounds (all in Σ_I)."""
    v = clip_norm(gains.k_position * r_eh + v_h, v_max)
    w = clip_norm(gains.k_orientation * dO + w_h, w_max)
    return np.concatenate([v, w])
