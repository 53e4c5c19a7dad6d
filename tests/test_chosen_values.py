"""Every value the paper leaves out and we chose has one source: the run, the planner and the robot agree on it."""

from __future__ import annotations

import numpy as np

from dualarm_hil.planner.config import PlannerConfig
from dualarm_hil.planner.velocity import VelocityGains
from dualarm_hil.robot.params import build_robot
from dualarm_hil.system.assembly import robot_for
from dualarm_hil.system.config import RunConfig


def test_the_robot_and_the_run_default_to_the_same_target_velocity() -> None:
    cfg = RunConfig()
    for case in ("dual", "balance"):
        built, run = build_robot(case).target, robot_for(RunConfig(case=case)).target
        np.testing.assert_array_equal(built.linear_velocity, run.linear_velocity)
        np.testing.assert_array_equal(built.angular_velocity, run.angular_velocity)
    np.testing.assert_array_equal(build_robot().target.linear_velocity, cfg.target_velocity)
    np.testing.assert_allclose(np.rad2deg(build_robot().target.angular_velocity), cfg.target_angular_velocity_deg,
                               rtol=0, atol=1e-15)


def test_the_planner_defaults_to_the_calibrated_gains_a_run_uses() -> None:
    cfg = RunConfig()
    assert (VelocityGains().k_position, VelocityGains().k_orientation) == (cfg.k_position, cfg.k_orientation)
    assert PlannerConfig().gains == VelocityGains(cfg.k_position, cfg.k_orientation)


def test_the_planner_joint_rate_limit_is_the_robots_eq87_limit() -> None:
    assert PlannerConfig().joint_rate_limit == build_robot().limits.joint_rate_max == np.deg2rad(5.0)
