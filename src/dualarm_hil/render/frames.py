"""Frames of a run: the drawn model (`plant.visuals`) put in each recorded pose, rendered offscreen, captioned.

Runs in the render worker process (`render.worker`), whose MUJOCO_GL was set before mujoco was imported.
"""

from __future__ import annotations

from collections.abc import Iterator

import mujoco
import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw, ImageFont

from dualarm_hil.plant.mjcf import BASE_BODY, TARGET_BODY, WHEEL_AXES, build_model, link_body, wheel_name
from dualarm_hil.plant.settings import PlantSettings
from dualarm_hil.plant.visuals import gripper_geoms
from dualarm_hil.render.scene import Pose, RunScene
from dualarm_hil.robot.params import ARMS

Array = NDArray[np.float64]


class NoGLContextError(RuntimeError):
    """MuJoCo could not make an offscreen OpenGL context with this process's MUJOCO_GL."""


def _quat(A: Array) -> Array:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(A).ravel())
    return q


class FrameRenderer:
    """Renders poses of one run's robot from one named camera at ``width`` × ``height``."""

    def __init__(self, scene: RunScene, *, camera: str, width: int, height: int) -> None:
        self.scene = scene
        self.model = build_model(scene.robot, PlantSettings(visual_geoms=True))
        self.data = mujoco.MjData(self.model)
        self.camera = camera
        try:
            self.renderer = mujoco.Renderer(self.model, height, width)
        except Exception as exc:  # no EGL/OSMesa library, no display for GLFW, ...
            raise NoGLContextError(f"{type(exc).__name__}: {exc}") from None
        m = self.model
        self._base = m.jnt_qposadr[m.joint(BASE_BODY).id]
        self._target = m.jnt_qposadr[m.joint(TARGET_BODY).id]
        self._joints = {k: [m.jnt_qposadr[m.joint(link_body(k, i)).id] for i in range(1, 7)] for k in ARMS}
        self._wheels = [m.jnt_qposadr[m.joint(wheel_name(a)).id] for a in WHEEL_AXES]
        self._fingers = {(k, c): [m.geom(n).id for n in gripper_geoms(k, c)] for k in ARMS for c in (False, True)}
        self.font = ImageFont.load_default(size=max(11, height // 32))

    def close(self) -> None:
        """Free the GL context."""
        self.renderer.close()

    def pose(self, pose: Pose) -> None:
        """Put the model in ``pose`` (positions only: a picture needs no velocities)."""
        q = self.data.qpos
        q[self._base:self._base + 3] = pose.base_position
        q[self._base + 3:self._base + 7] = _quat(pose.base_attitude)
        q[self._target:self._target + 3] = pose.target_position
        q[self._target + 3:self._target + 7] = _quat(pose.target_attitude)
        for k in ARMS:
            q[self._joints[k]] = pose.joint_angles[k]
        q[self._wheels] = pose.wheel_angles
        for k in ARMS:
            for closed in (False, True):
                alpha = 1.0 if pose.closed[k] == closed else 0.0
                self.model.geom_rgba[self._fingers[(k, closed)], 3] = alpha
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # the cameras and lights follow their bodies

    def image(self, pose: Pose) -> Image.Image:
        """The captioned picture of ``pose``."""
        self.pose(pose)
        self.renderer.update_scene(self.data, camera=self.camera)
        img = Image.fromarray(self.renderer.render())
        self.caption(img, pose.t_s)
        return img

    def caption(self, img: Image.Image, t_s: float) -> None:
        """Sim time, case, each mission arm's pose error and the capture instant, top left."""
        s = self.scene
        lines = [f"case {s.case}   t = {t_s:6.2f} s"]
        for k, (dist, angle) in s.errors(t_s).items():
            lines.append(f"arm {k}: |r_eh| {dist * 1e3:6.1f} mm   angle {angle:5.2f} deg")
        if s.capture_s is None:
            lines.append("no capture")
        else:
            state = "CAPTURED" if t_s >= s.capture_s else "capture"
            lines.append(f"{state} at {s.capture_s:.2f} s")
        draw = ImageDraw.Draw(img)
        draw.multiline_text((8, 6), "\n".join(lines), fill=(255, 255, 255), font=self.font,
                            stroke_width=2, stroke_fill=(0, 0, 0))

    def images(self, times: Array) -> Iterator[Image.Image]:
        """The pictures at ``times``."""
        for t in times:
            yield self.image(self.scene.pose(float(t)))
