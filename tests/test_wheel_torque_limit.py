"""The reaction wheels' torque limit is a run parameter: the robot, the plant and the RWC all take it."""

from __future__ import annotations

from dualarm_hil.system.assembly import build_system, robot_for
from dualarm_hil.system.config import RunConfig


def test_a_run_builds_its_wheels_with_its_torque_limit() -> None:
    cfg = RunConfig(case="balance", wheel_torque_limit_nm=0.6)
    assert robot_for(cfg).wheel_torque_limit_nm == 0.6
    system = build_system(cfg)
    assert system.rwc.tau_max == 0.6
    assert all(w.torque_limit_nm == 0.6 for w in system.plant.wheel_wires)


def test_the_default_run_keeps_the_robots_wheel_torque_limit() -> None:
    cfg = RunConfig(case="balance")
    assert robot_for(cfg).wheel_torque_limit_nm == cfg.wheel_torque_limit_nm
