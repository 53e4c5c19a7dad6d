"""The drawing geoms, lights and cameras of `dualarm_hil.plant.visuals` change nothing the physics computes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dualarm_hil.plant.mjcf import build_model
from dualarm_hil.plant.settings import PlantSettings
from dualarm_hil.plant.visuals import CAMERAS
from dualarm_hil.robot.params import build_robot


def _stepped(model: mujoco.MjModel, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """qpos and qvel after ``steps`` RK4 steps from Θ0 with random joint/wheel rates, torques and one weld on."""
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    data.qpos[14:] = rng.normal(0.0, 1.0, model.nq - 14)  # joints (after both free joints' 7 + 7)
    data.qvel[:] = rng.normal(0.0, 0.05, model.nv)
    data.ctrl[:] = rng.uniform(-1.0, 1.0, model.nu)
    data.eq_active[0] = 1
    for _ in range(steps):
        mujoco.mj_step(model, data)
    return data.qpos.copy(), data.qvel.copy()


@pytest.mark.parametrize("case", ["dual", "balance"])
def test_visual_geoms_change_no_mj_step_result(case: str) -> None:
    robot = build_robot(case)
    bare = build_model(robot)
    drawn = build_model(robot, PlantSettings(visual_geoms=True))
    assert drawn.ngeom > 50 and bare.ngeom == 0  # the drawing is really there, and only there
    for name in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "dof_armature", "dof_damping"):
        np.testing.assert_array_equal(getattr(drawn, name), getattr(bare, name), err_msg=name)
    q0, v0 = _stepped(bare, 300)
    q1, v1 = _stepped(drawn, 300)
    np.testing.assert_array_equal(q1, q0)  # bit for bit
    np.testing.assert_array_equal(v1, v0)


def test_drawn_model_has_every_named_camera_and_both_grippers_poses() -> None:
    model = build_model(build_robot("dual"), PlantSettings(visual_geoms=True))
    assert [model.camera(i).name for i in range(model.ncam)] == list(CAMERAS)
    names = {model.geom(i).name for i in range(model.ngeom)}
    assert {"finger_open_a_1", "finger_closed_b_2", "base_box", "target_box"} <= names
    assert (model.geom_contype == 0).all() and (model.geom_conaffinity == 0).all()
