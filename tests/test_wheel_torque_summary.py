"""The summary gives case balance's wheel torques over the whole run and up to the capture time."""

from __future__ import annotations

import numpy as np

from dualarm_hil.system.recorder import COLUMNS
from dualarm_hil.system.summary import wheel_torque_range


def table(t: list[float], tau_y: list[float]) -> np.ndarray:
    out = np.zeros((len(t), len(COLUMNS)))
    out[:, COLUMNS.index("t_s")] = t
    out[:, COLUMNS.index("wheel_torque_y_nm")] = tau_y
    return out


def test_the_torque_up_to_capture_leaves_out_the_samples_from_the_capture_on() -> None:
    tab = table([0.0, 0.05, 0.1, 0.15], [0.3, -0.4, 2.0, -1.5])
    assert wheel_torque_range(tab, "balance") == [-1.5, 2.0]
    assert wheel_torque_range(tab, "balance", until_s=0.1) == [-0.4, 0.3]
    assert wheel_torque_range(tab, "balance", until_s=0.0) is None
    assert wheel_torque_range(tab, "dual", until_s=0.1) is None
