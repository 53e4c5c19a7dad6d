"""A frame reconstruction given as a `Frames` object, not by name: what `tools/joint_axes_search.py --criterion
capture` hands each candidate's runs (issue 14). The named sets and the default must stay as they were."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dualarm_hil.render.scene import RunScene
from dualarm_hil.robot.params import EE_ROTATION, FRAMES, Frames, build_robot
from dualarm_hil.sweep.grid import sweepable_fields
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture


def test_frames_survive_their_plain_data_form() -> None:
    for frames in FRAMES.values():
        assert Frames.from_dict(frames.as_dict()) == frames
    assert FRAMES["2026-12"] != FRAMES["2026-12-17"]


def test_a_run_with_an_explicit_frames_object_is_the_run_with_its_name(tmp_path: Path) -> None:
    """Byte-identical bus logs over 1 s: a Frames object runs exactly what its name runs; its folder reloads."""
    copy = Frames.from_dict(FRAMES["2026-12"].as_dict())
    logs = []
    for name, frames in (("named", "2026-12"), ("object", copy)):
        out = tmp_path / name
        result = run_capture(RunConfig(frames=frames, t_max_s=1.0), out_dir=out, plots=False)  # type: ignore[arg-type]
        assert result.summary["status"] == "completed"
        logs.append((out / "bus.log").read_bytes())
    assert logs[0] == logs[1] and logs[0]
    assert result.summary["config"]["frames"] == FRAMES["2026-12"].as_dict()
    scene = RunScene.load(tmp_path / "object")
    np.testing.assert_array_equal(scene.robot.arms["b"].ee_rotation, EE_ROTATION)
    assert RunConfig().frames == "2026-12" and RunConfig().as_dict()["frames"] == "2026-12"


def test_bad_frames_are_refused_with_the_problem_named() -> None:
    good = FRAMES["2026-12"]
    with pytest.raises(ValueError, match="joint_axes must hold 6 axes"):
        Frames(good.joint_axes[:5], good.joint_rotations, good.mount_rotation_a, good.mount_rotation_b_dual,
               good.ee_rotation, good.origin)
    with pytest.raises(ValueError, match="joint axis k̂_2 must be a unit 3-vector"):
        Frames((good.joint_axes[0], 2 * good.joint_axes[1], *good.joint_axes[2:]), good.joint_rotations,
               good.mount_rotation_a, good.mount_rotation_b_dual, good.ee_rotation, good.origin)
    with pytest.raises(ValueError, match="ee_rotation must be a 3×3 rotation matrix"):
        Frames(good.joint_axes, good.joint_rotations, good.mount_rotation_a, good.mount_rotation_b_dual,
               np.diag([1.0, 1.0, -1.0]), good.origin)  # a reflection, det −1
    with pytest.raises(ValueError, match="origin must be a finite 3-vector"):
        Frames(good.joint_axes, good.joint_rotations, good.mount_rotation_a, good.mount_rotation_b_dual,
               good.ee_rotation, np.array([0.0, np.nan, 0.0]))
    with pytest.raises(ValueError, match="not a Frames dict"):
        Frames.from_dict({"joint_axes": []})
    with pytest.raises(ValueError, match="frames must be one of 2026-12, 2026-12-17 or a Frames object"):
        RunConfig(frames="2026-13")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="unknown frames"):
        build_robot("dual", frames={"joint_axes": []})  # type: ignore[arg-type]


def test_a_sweep_still_sweeps_the_named_frames() -> None:
    assert sweepable_fields()["frames"].choices == ("2026-12", "2026-12-17")
