"""The start-up ramp of the commanded joint rates (beyond the paper): a common factor rising to 1 over the ramp."""

from __future__ import annotations

import numpy as np
import pytest
from test_planner_core import first_plan, measured

from dualarm_hil.planner.config import PlannerConfig
from dualarm_hil.planner.core import PlanState, plan_cycle
from dualarm_hil.planner.rate_shaping import startup_factor
from dualarm_hil.robot.params import build_robot

MS = 1_000_000
CYCLE = 250 * MS


def test_the_ramp_rises_one_cycle_at_a_time_to_one_and_no_ramp_leaves_the_rates() -> None:
    assert startup_factor(40 * MS, 40 * MS, CYCLE, 2.0) == pytest.approx(0.125)  # the first plan: T / ramp
    assert startup_factor(40 * MS + 3 * CYCLE, 40 * MS, CYCLE, 2.0) == pytest.approx(0.5)
    assert startup_factor(40 * MS + 7 * CYCLE, 40 * MS, CYCLE, 2.0) == 1.0
    assert startup_factor(40 * MS + 70 * CYCLE, 40 * MS, CYCLE, 2.0) == 1.0
    assert startup_factor(40 * MS, 40 * MS, CYCLE, 0.0) == 1.0


@pytest.mark.parametrize("case", ["dual", "balance"])
def test_the_first_plan_commands_its_rates_scaled_by_one_common_factor(case: str) -> None:
    robot = build_robot(case)
    # Eq. (78)'s position-level step re-solves arm-b after the ramp (not linear in the rates): off here
    full = first_plan(robot, PlannerConfig(case=case, balance_feedback=False)).rates
    ramped = first_plan(robot, PlannerConfig(case=case, balance_feedback=False, startup_ramp_s=1.0)).rates
    assert np.abs(full).max() > 0
    np.testing.assert_allclose(ramped, 0.25 * full, rtol=0, atol=1e-15)  # T / ramp = 0.25 s / 1 s


def test_the_ramp_counts_from_the_first_plan_and_ends_after_it() -> None:
    robot = build_robot("dual")
    cfg = PlannerConfig(startup_ramp_s=0.5)
    inputs = measured(robot, cfg)
    first = plan_cycle(inputs, PlanState.initial(cfg.estimator), cfg, robot)
    assert first.state.started_ns == inputs.t_ns
    later = plan_cycle(measured(robot, cfg, t_ns=inputs.t_ns + CYCLE), first.state, cfg, robot)
    assert later.state.started_ns == inputs.t_ns  # carried on: the second plan is at the end of a 0.5 s ramp
    assert startup_factor(inputs.t_ns + CYCLE, later.state.started_ns, CYCLE, 0.5) == 1.0
