"""The MJCF of the plant, generated from `dualarm_hil.robot.params` (never kept by hand beside it).

The chain follows the numpy model exactly: link body i sits at joint p_i with the constant rotation C_i, turns about
k̂_i, has its CM at a_i and carries link i+1 at a_i + b_i; the EE site is at the tip of b_6 with attitude C_E.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from dualarm_hil.plant import visuals
from dualarm_hil.plant.settings import PlantSettings
from dualarm_hil.robot.params import ARMS, Robot
from dualarm_hil.robot.rotations import matrix_from_euler_zyx

Array = NDArray[np.float64]

BASE_BODY = "base"
TARGET_BODY = "target"
WHEEL_AXES: tuple[str, str, str] = ("x", "y", "z")


def link_body(arm: str, i: int) -> str:
    """Name of link i (1-based) of arm ``arm``; joints and motors share the same name in their own namespace."""
    return f"{arm}{i}"


def ee_site(arm: str) -> str:
    """Name of the EE-frame site of arm ``arm``."""
    return f"ee_{arm}"


def handle_site(arm: str) -> str:
    """Name of the handle site on the target that arm ``arm`` grasps (its frame is the handle frame Σ_h)."""
    return f"handle_{arm}"


def wheel_name(axis: str) -> str:
    """Name of the reaction wheel (body, joint, motor) spinning about base axis ``axis``."""
    return f"wheel_{axis}"


def weld_name(arm: str) -> str:
    """Name of the gripper weld between arm ``arm``'s last link and its handle."""
    return f"grip_{arm}"


def _num(values: Array | list[float] | tuple[float, ...]) -> str:
    """Full-precision numbers for an MJCF attribute (repr round-trips a double exactly)."""
    return " ".join(repr(float(v)) for v in np.ravel(values))


def _quat(R: Array) -> str:
    """MuJoCo quaternion (w, x, y, z) of a rotation matrix."""
    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return _num([w, x, y, z])


def _fullinertia(I: Array) -> str:
    """MuJoCo's fullinertia order: Ixx, Iyy, Izz, Ixy, Ixz, Iyz."""
    return _num([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])


def wheel_inertia(robot: Robot, axis: int) -> Array:
    """Diagonal inertia of one wheel about its CM in the base frame: spin inertia on ``axis``, transverse elsewhere."""
    d = np.full(3, robot.wheel_transverse_inertia)
    d[axis] = robot.wheel_inertia
    return np.diag(d)


def base_body_mass_and_inertia(robot: Robot) -> tuple[float, Array]:
    """The base body without its wheels: Table II's m_0 and I_0 minus the three wheels at the base CM."""
    mass = robot.base_mass - 3 * robot.wheel_mass
    inertia = robot.base_inertia - sum(wheel_inertia(robot, j) for j in range(3))
    if mass <= 0 or np.linalg.eigvalsh(inertia).min() <= 0:
        raise ValueError("wheel mass/inertia exceed the base's Table II mass/inertia: check params.WHEEL_*")
    return mass, inertia


def _sub(parent: ET.Element, tag: str, **attrs: str) -> ET.Element:
    return ET.SubElement(parent, tag, {k: v for k, v in attrs.items()})


def build_mjcf(robot: Robot, settings: PlantSettings | None = None) -> str:
    """The plant as MJCF text: free base with wheels and two arms, the free target with two handles."""
    settings = settings or PlantSettings()
    root = ET.Element("mujoco", model=f"dualarm_{robot.case}")
    _sub(root, "compiler", angle="radian", inertiafromgeom="false", autolimits="true", alignfree="false")
    option = _sub(
        root, "option", timestep=repr(settings.timestep_s), integrator=settings.integrator, gravity="0 0 0"
    )
    _sub(option, "flag", contact="disable", gravity="disable")
    world = _sub(root, "worldbody")

    base = _sub(
        world, "body", name=BASE_BODY, pos="0 0 0", quat=_quat(matrix_from_euler_zyx(robot.base_euler0_rad))
    )
    _sub(base, "freejoint", name=BASE_BODY, align="false")
    m_base, I_base = base_body_mass_and_inertia(robot)
    _sub(base, "inertial", pos="0 0 0", mass=repr(m_base), fullinertia=_fullinertia(I_base))
    if settings.visual_geoms:
        visuals.add_scene(root, world)
        visuals.add_base(base, _num)

    for j, axis in enumerate(WHEEL_AXES):
        wheel = _sub(base, "body", name=wheel_name(axis), pos="0 0 0")
        unit = np.eye(3)[j]
        _sub(wheel, "joint", name=wheel_name(axis), type="hinge", axis=_num(unit))
        _sub(wheel, "inertial", pos="0 0 0", mass=repr(robot.wheel_mass),
             diaginertia=_num(np.diag(wheel_inertia(robot, j))))
        if settings.visual_geoms:
            visuals.add_wheel(wheel, unit, _num)

    for k in ARMS:
        arm = robot.arms[k]
        parent = base
        pos: Array = arm.mount_position
        for i, link in enumerate(arm.links):
            name = link_body(k, i + 1)
            body = _sub(parent, "body", name=name, pos=_num(pos), quat=_quat(arm.joint_rotations[i]))
            drive = robot.drives[i]
            _sub(body, "joint", name=name, type="hinge", pos="0 0 0", axis=_num(arm.joint_axes[i]),
                 armature=repr(drive.armature), damping=repr(drive.damping_nms))
            _sub(body, "inertial", pos=_num(link.a), mass=repr(link.mass), fullinertia=_fullinertia(link.inertia))
            if settings.visual_geoms:
                visuals.add_link(body, link.a, link.b, arm.joint_axes[i], k, _num)
            parent = body
            pos = link.a + link.b
        _sub(parent, "site", name=ee_site(k), pos=_num(pos), quat=_quat(arm.ee_rotation), size="0.02")
        if settings.visual_geoms:
            visuals.add_end_effector(parent, k, _num(pos), _quat(arm.ee_rotation))

    tgt = robot.target
    A_t = matrix_from_euler_zyx(tgt.euler_zyx_rad)
    target = _sub(world, "body", name=TARGET_BODY, pos=_num(tgt.position), quat=_quat(A_t))
    _sub(target, "freejoint", name=TARGET_BODY, align="false")
    _sub(target, "inertial", pos="0 0 0", mass=repr(tgt.mass), fullinertia=_fullinertia(tgt.inertia))
    handles: dict[str, tuple[Array, str]] = {}
    for k in ARMS:
        A_h = matrix_from_euler_zyx(tgt.handle_euler_zyx_rad[k])
        _sub(target, "site", name=handle_site(k), pos=_num(A_t.T @ (tgt.handle_positions[k] - tgt.position)),
             quat=_quat(A_t.T @ A_h), size="0.02")
        handles[k] = (A_t.T @ (tgt.handle_positions[k] - tgt.position), _quat(A_t.T @ A_h))
    if settings.visual_geoms:
        visuals.add_target(target, handles, robot.limits.capture_position, _num)

    equality = _sub(root, "equality")
    for k in ARMS:
        _sub(equality, "weld", name=weld_name(k), body1=link_body(k, robot.arms[k].n), body2=TARGET_BODY,
             relpose="0 0 0 1 0 0 0", active="false", solref=_num(settings.weld_solref),
             solimp=_num(settings.weld_solimp))

    actuator = _sub(root, "actuator")
    for k in ARMS:
        for i in range(robot.arms[k].n):
            limit = robot.drives[i].torque_limit_nm
            _sub(actuator, "motor", name=link_body(k, i + 1), joint=link_body(k, i + 1), gear="1",
                 ctrlrange=_num([-limit, limit]))
    for axis in WHEEL_AXES:
        limit = robot.wheel_torque_limit_nm
        _sub(actuator, "motor", name=wheel_name(axis), joint=wheel_name(axis), gear="1",
             ctrlrange=_num([-limit, limit]))

    ET.indent(root)
    return ET.tostring(root, encoding="unicode")


def build_model(robot: Robot, settings: PlantSettings | None = None) -> mujoco.MjModel:
    """Compile the generated MJCF into a MuJoCo model."""
    return mujoco.MjModel.from_xml_string(build_mjcf(robot, settings))
