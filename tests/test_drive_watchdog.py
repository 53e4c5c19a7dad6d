"""The drives' watchdogs (`PlantSettings.drive_watchdog_ms`): a drive whose controller stops writing switches
its output off at a defined instant, the same whether the plant is stepped 1 ms at a time or in one call."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_hil.plant import Plant
from dualarm_hil.plant.settings import PlantSettings
from dualarm_hil.robot.params import build_robot

MS = 1_000_000


def plant(watchdog_ms: float = 20.0) -> Plant:
    return Plant(build_robot("dual"), settings=PlantSettings(drive_watchdog_ms=watchdog_ms))


def write_and_latch(p: Plant, torque_nm: float = 2.0) -> None:
    p.joint_wires[2].write_torque(torque_nm)
    p.latch()


def test_a_drive_not_written_for_its_watchdog_goes_off_at_that_instant() -> None:
    p = plant()
    a = int(p.index.joint_actuators[2])
    p.advance(5 * MS)
    write_and_latch(p)  # the last write: at 5 ms
    p.advance(25 * MS)
    assert p.data.ctrl[a] == 2.0 and p.drive_trips == []  # 20 ms: still on
    p.advance(26 * MS)
    assert p.data.ctrl[a] == 0.0 and p.drive_trips == [{"drive": "JC_A3", "t_s": 0.025}]
    p.latch()  # a latch without a new write keeps it off
    p.advance(40 * MS)
    assert p.data.ctrl[a] == 0.0
    write_and_latch(p, -1.0)  # the controller is back: the drive with it
    assert p.data.ctrl[a] == -1.0


def test_a_drive_written_every_tick_never_goes_off() -> None:
    p = plant()
    for t in range(5, 1000, 5):
        p.advance(t * MS)
        write_and_latch(p)
    assert p.drive_trips == [] and p.data.ctrl[int(p.index.joint_actuators[2])] == 2.0


def test_one_advance_over_the_trip_equals_stepping_each_millisecond() -> None:
    stepped, jumped = plant(), plant()
    for p in (stepped, jumped):
        write_and_latch(p)
    for t in range(1, 61):
        stepped.advance(t * MS)
    jumped.advance(60 * MS)
    assert stepped.drive_trips == jumped.drive_trips == [{"drive": "JC_A3", "t_s": 0.02}]
    assert np.array_equal(stepped.data.qpos, jumped.data.qpos) and np.array_equal(stepped.data.qvel, jumped.data.qvel)


def test_without_a_watchdog_a_written_torque_is_held_for_good() -> None:
    p = plant(0.0)
    write_and_latch(p)
    p.advance(2000 * MS)
    assert p.drive_trips == [] and p.data.ctrl[int(p.index.joint_actuators[2])] == 2.0
    assert PlantSettings().drive_watchdog_ms == 0.0  # the plant alone: none; a run sets one (RunConfig)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), 0.5])
def test_a_watchdog_below_zero_infinite_or_off_the_physics_grid_is_refused(bad: float) -> None:
    with pytest.raises(ValueError, match="drive_watchdog_ms"):
        PlantSettings(drive_watchdog_ms=bad)


def test_a_run_reports_its_drive_watchdog_and_trips() -> None:
    from dualarm_hil.system.config import RunConfig
    from dualarm_hil.system.lockstep_run import run_capture

    assert RunConfig().drive_watchdog_ms == 250.0
    s = run_capture(RunConfig(case="dual", t_max_s=1.0, drive_watchdog_ms=100.0)).summary
    assert s["faults"]["drive_watchdog_trips"] == [] and s["config"]["drive_watchdog_ms"] == 100.0
