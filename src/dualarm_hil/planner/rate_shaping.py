"""Beyond the paper: a start-up shaping of the commanded joint rates.

The paper does not say how its arms start. Without shaping the first plan asks for the full planned rates at
once, and the joints (and, in case balance, the reaction wheels of Eq. 80 that carry the arms' momentum) get
there within one 250 ms spline. With a start-up ramp of ``ramp_s`` the planned rates of the plans in the first
``ramp_s`` after the first one are scaled by one common factor rising linearly to 1, (t − t_0 + T)/``ramp_s``
for the plan at t (t_0 the first plan's time, T the cycle), so the first plan commands T/``ramp_s`` of its rates.
The factor is common to all 12 rates: the direction of the motion is kept, and in case balance Eq. (77)'s
Θ̇^b = Θ̇^a and Eq. (78)'s linear relation hold for the scaled rates as for the planned ones.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def startup_factor(t_ns: int, started_ns: int, cycle_ns: int, ramp_s: float) -> float:
    """The scale of the rates planned at ``t_ns``: 1 once ``ramp_s`` has passed since ``started_ns`` (0: no ramp)."""
    if ramp_s <= 0.0:
        return 1.0
    return min(1.0, (t_ns - started_ns + cycle_ns) / 1e9 / ramp_s)


def startup_shaped(d: Array, t_ns: int, started_ns: int, cycle_ns: int, ramp_s: float) -> Array:
    """``d`` scaled by `startup_factor` (the same array when the factor is 1)."""
    s = startup_factor(t_ns, started_ns, cycle_ns, ramp_s)
    return d if s >= 1.0 else d * s
