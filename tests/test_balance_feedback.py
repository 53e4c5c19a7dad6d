"""Case balance: Eq. (78) held at position level with feedback on the base offset (issue 14, item 4).

The paper's case B keeps the base CM within 6e-5 m; the rate laws alone (Eq. 77 with the half-turned arm, Eq. 78
in rate form) let it drift by millimetres (docs/reproduction.md). These tests pin the step itself and what it
does to a short run.
"""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_hil.planner.config import PlannerConfig
from dualarm_hil.planner.inverse import arms_first_moment, position_level_balance
from dualarm_hil.robot.params import build_robot
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture

#: the paper's bound on case B's base position variation (Sect. 4.3)
PAPER_BOUND_M = 6e-5
DT = 0.25
RATES_A = np.array([0.05, -0.03, 0.06, 0.08, -0.05, 0.04])  # rad/s, larger than a capture's so the step matters


def test_the_step_keeps_the_arms_first_moment_at_the_next_knot() -> None:
    """Eq. (77)'s step (Θ̇^b = Θ̇^a) moves c along y; the position-level step keeps all of c to 1e-9 kg·m."""
    r = build_robot("balance")
    c0, _ = arms_first_moment(r, r.theta0)
    d77 = np.concatenate([RATES_A, RATES_A])
    drift77 = arms_first_moment(r, r.theta0 + d77 * DT)[0] - c0
    assert abs(drift77[1]) > 1e-2 and np.abs(drift77[[0, 2]]).max() < 1e-9  # Eq. (76) fails across y only
    d = position_level_balance(r, r.theta0, d77, DT, np.zeros(3), gain=0.0, limit=1.0)
    np.testing.assert_array_equal(d[:6], RATES_A)  # the mission arm is left as planned
    np.testing.assert_allclose(arms_first_moment(r, r.theta0 + d * DT)[0], c0, atol=1e-9)


def test_the_feedback_moves_the_first_moment_against_the_base_offset() -> None:
    """c* = c(Θ_d) + K_b Δt M A_0ᵀ Δr_0: a base 1 mm off along +x asks the arms' moment to move by +K_b Δt M mm."""
    r = build_robot("balance")
    c0, _ = arms_first_moment(r, r.theta0)
    d77 = np.concatenate([RATES_A, RATES_A])
    offset = np.array([1e-3, 0.0, 0.0])
    d = position_level_balance(r, r.theta0, d77, DT, offset, gain=2.0, limit=1.0)
    moved = arms_first_moment(r, r.theta0 + d * DT)[0] - c0
    np.testing.assert_allclose(moved, 2.0 * DT * r.total_mass * offset, atol=1e-9)


def test_the_correction_never_takes_a_rate_past_the_limit() -> None:
    """A wild offset (10 m, as fuzzed telemetry can give) or a tight limit: arm-b's rates stay within θ̇_max,
    the correction cut down along its own direction, and a non-finite one dropped."""
    r = build_robot("balance")
    d77 = np.concatenate([RATES_A, RATES_A])
    limit = float(np.abs(RATES_A).max()) * 1.01
    d = position_level_balance(r, r.theta0, d77, DT, np.array([10.0, 0.0, 0.0]), gain=2.0, limit=limit)
    assert np.abs(d[6:]).max() <= limit + 1e-12 and not np.array_equal(d[6:], RATES_A)
    d = position_level_balance(r, r.theta0, d77, DT, np.array([np.nan, 0.0, 0.0]), gain=2.0, limit=limit)
    np.testing.assert_array_equal(d, d77)


def test_the_feedback_gain_is_validated() -> None:
    with pytest.raises(ValueError, match="base_feedback_gain"):
        PlannerConfig(case="balance", base_feedback_gain=-1.0)
    with pytest.raises(ValueError, match="base_feedback_gain"):
        RunConfig(case="balance", base_feedback_gain=-1.0)


@pytest.mark.parametrize("law", ["eq77", "eq78"])
def test_a_short_case_balance_run_keeps_the_base_within_the_papers_bound_only_with_the_feedback(law: str) -> None:
    """4 s of case B: with the feedback (the default) the base CM stays within 6e-5 m (measured 8.6 µm, at the
    start); without it the rate law alone lets it drift past the bound (Eq. 77: 1.3 mm by 4 s, Eq. 78: 0.8 mm)."""
    on = run_capture(RunConfig(case="balance", balance_law=law, t_max_s=4.0)).summary
    off = run_capture(RunConfig(case="balance", balance_law=law, balance_feedback=False, t_max_s=4.0)).summary
    assert on["config"]["balance_feedback"] is True
    assert on["max_base_position_deviation_m"] < PAPER_BOUND_M
    assert off["max_base_position_deviation_m"] > PAPER_BOUND_M
