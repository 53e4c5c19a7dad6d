"""The drawing of the plant: visual-only geoms, lights, a background and named cameras (`build_mjcf` adds them
with ``PlantSettings(visual_geoms=True)``; the renderer of `dualarm_hil.render` always does).

Why a module of its own: the shapes are for the eye only. Every geom here has ``contype="0" conaffinity="0"``
(contacts are disabled anyway) and adds no mass or inertia — the compiler runs with ``inertiafromgeom="false"``,
so every body's inertial is the explicit one of Table II — and lights, cameras and textures take no part in
`mj_step`. `tests/test_plant_visuals.py` checks that a model with and without them steps to the same bits.

Gripper fingers come twice, open and closed: the renderer shows one pair by its alpha (`gripper_geoms`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
Num = Callable[[Array | list[float] | tuple[float, ...]], str]

#: The named fixed cameras (``dualarm-hil render --camera``): an overview like the paper's Fig. 3, one per arm,
#: and each arm's hand-eye camera.
CAMERAS: tuple[str, ...] = ("overview", "arm_a", "arm_b", "hand_a", "hand_b")
#: Largest offscreen image the model allows (``<visual><global offwidth offheight>``).
MAX_SIZE: tuple[int, int] = (1920, 1080)

GOLD = "0.85 0.68 0.25 1"
PANEL = "0.15 0.22 0.45 1"
LINK = "0.72 0.74 0.78 1"
LINK_B = "0.60 0.62 0.68 1"
JOINT = "0.25 0.25 0.28 1"
WHEEL = "0.85 0.35 0.10 1"
TARGET = "0.55 0.60 0.68 1"
HANDLE = "0.90 0.15 0.15 1"
CAPTURE_BOX = "0.20 0.90 0.30 0.25"
CAMERA = "0.10 0.10 0.10 1"
FINGER = "0.95 0.95 0.30 1"


def visual(parent: ET.Element, **attrs: str) -> ET.Element:
    """A geom that only draws: no contact, group 1, no mass (the compiler ignores geoms for inertia)."""
    return ET.SubElement(parent, "geom", {"contype": "0", "conaffinity": "0", "group": "1", "mass": "0", **attrs})


def gripper_geoms(arm: str, closed: bool) -> tuple[str, str]:
    """Names of arm ``arm``'s two finger geoms in the ``closed`` (or open) pose."""
    state = "closed" if closed else "open"
    return (f"finger_{state}_{arm}_1", f"finger_{state}_{arm}_2")


def add_scene(root: ET.Element, world: ET.Element) -> None:
    """Lights, a neutral gradient background, the offscreen buffer size and the fixed cameras."""
    vis = ET.SubElement(root, "visual")
    ET.SubElement(vis, "global", offwidth=str(MAX_SIZE[0]), offheight=str(MAX_SIZE[1]))
    ET.SubElement(vis, "map", znear="0.002")  # of the model's extent: ~7 mm, so a hand camera sees its handle
    ET.SubElement(vis, "headlight", ambient="0.35 0.35 0.35", diffuse="0.45 0.45 0.45", specular="0.1 0.1 0.1")
    # no multisampling: software EGL draws a 640x480 frame in ~2.7x less CPU without it (docs/performance.md)
    ET.SubElement(vis, "quality", shadowsize="0", offsamples="0")
    asset = ET.SubElement(root, "asset")
    ET.SubElement(asset, "texture", name="sky", type="skybox", builtin="gradient", rgb1="0.32 0.40 0.58",
                  rgb2="0.04 0.05 0.10", width="64", height="64")
    ET.SubElement(world, "light", name="sun", directional="true", pos="0 -3 4", dir="0.2 0.6 -0.8",
                  diffuse="0.7 0.7 0.7", castshadow="false")
    # From the +y side and 20 degrees above: the target, the base and both arms stay clear of the solar wings in
    # both cases (from −y, the −y wing hid case balance's arm-b, which reaches out beyond the base's −x face).
    _camera(world, "overview", np.array([1.91, 5.36, 2.33]), np.array([0.5, 0.1, 0.35]), fovy=42)
    _camera(world, "arm_a", np.array([1.3, -2.6, 1.6]), np.array([1.3, 0.15, 0.55]), fovy=40)
    _camera(world, "arm_b", np.array([1.3, -2.6, -1.6]), np.array([1.3, 0.15, -0.55]), fovy=40)


def _camera(world: ET.Element, name: str, pos: Array, look_at: Array, *, fovy: float) -> None:
    """A fixed camera at ``pos`` looking at ``look_at`` with the world z up (MuJoCo looks along −z_cam)."""
    forward = (look_at - pos) / np.linalg.norm(look_at - pos)
    x = np.cross(forward, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    y = np.cross(x, forward)
    ET.SubElement(world, "camera", name=name, pos=" ".join(repr(float(v)) for v in pos),
                  xyaxes=" ".join(repr(float(v)) for v in (*x, *y)), fovy=str(fovy))


def add_base(base: ET.Element, num: Num) -> None:
    """The base box (gold foil), two solar-panel wings on booms along ±y, the arm pedestals."""
    visual(base, name="base_box", type="box", size="0.5 0.5 0.65", rgba=GOLD)
    for side in (1.0, -1.0):
        visual(base, type="capsule", size="0.02", fromto=num([0, side * 0.5, 0, 0, side * 0.75, 0]), rgba=JOINT)
        visual(base, type="box", size="0.4 0.45 0.01", pos=num([0, side * 1.2, 0]), rgba=PANEL)
    for z in (1.0, -1.0):
        visual(base, type="cylinder", size="0.07 0.035", pos=num([0.5, 0, z * 0.68]), rgba=JOINT)


def add_wheel(wheel: ET.Element, axis: Array, num: Num) -> None:
    """A reaction wheel drawn outside the box on its spin axis, with a spoke so that its spin shows."""
    where = 0.5 * axis + np.array([-0.25, -0.25, 0.0]) * (axis[2] != 0) + np.array([0, 0, -0.35]) * (axis[2] == 0)
    tip = where + 0.03 * axis
    visual(wheel, type="cylinder", size="0.12", fromto=num(np.concatenate([where, tip])), rgba=WHEEL)
    spoke = np.cross(axis, [1.0, 1.0, 1.0] if axis[0] == 0 else [0.0, 1.0, 0.0])
    spoke = 0.11 * spoke / np.linalg.norm(spoke)
    visual(wheel, type="capsule", size="0.012", fromto=num(np.concatenate([tip - spoke, tip + spoke])),
           rgba=JOINT)


def add_link(body: ET.Element, a: Array, b: Array, axis: Array, arm: str, num: Num) -> None:
    """Link i: a joint drum along k̂_i at the joint, capsules along a_i (joint to CM) and b_i (CM to next joint)."""
    visual(body, type="cylinder", size="0.055", fromto=num(np.concatenate([-0.05 * axis, 0.05 * axis])), rgba=JOINT)
    colour = LINK if arm == "a" else LINK_B
    if np.linalg.norm(a) > 1e-6:
        visual(body, type="capsule", size="0.04", fromto=num(np.concatenate([np.zeros(3), a])), rgba=colour)
    if np.linalg.norm(b) > 1e-6:
        visual(body, type="capsule", size="0.035", fromto=num(np.concatenate([a, a + b])), rgba=colour)


def add_end_effector(last: ET.Element, arm: str, pos: str, quat: str) -> None:
    """In the EE frame: a wrist plate, the fingers open and closed (along EE z), the hand-eye camera and its view."""
    frame = ET.SubElement(last, "frame", pos=pos, quat=quat)
    visual(frame, type="cylinder", size="0.06 0.01", pos="0 0 -0.03", rgba=JOINT)
    for closed, gap in ((False, 0.045), (True, 0.012)):
        for name, side in zip(gripper_geoms(arm, closed), (1.0, -1.0), strict=True):
            visual(frame, name=name, type="box", size="0.008 0.012 0.035", pos=f"{side * gap!r} 0 0.01",
                   rgba=FINGER if not closed else "0.95 0.95 0.30 0")
    visual(frame, type="box", size="0.025 0.02 0.02", pos="0 0.07 -0.02", rgba=CAMERA)
    # on the wrist's axis in front of its plate, looking along +z_E at the handle (Eq. 56: the handle is ahead
    # on +z_E while the hand approaches); MuJoCo cameras look along their −z
    ET.SubElement(frame, "camera", name=f"hand_{arm}", pos="0 0 -0.015", quat="0 1 0 0", fovy="80")


def add_target(target: ET.Element, handles: dict[str, tuple[Array, str]], capture_half: float, num: Num) -> None:
    """The target box, each handle (a bar on a stalk towards the target's centre) and its capture box, translucent;
    ``handles`` holds each handle's position in the target frame and its frame's quaternion."""
    visual(target, name="target_box", type="box", size="0.25 0.25 0.3", rgba=TARGET)
    for pos, quat in handles.values():
        visual(target, type="capsule", size="0.012", fromto=num(np.concatenate([pos, 0.7 * pos])), rgba=JOINT)
        frame = ET.SubElement(target, "frame", pos=num(pos), quat=quat)
        visual(frame, type="capsule", size="0.015", fromto="-0.05 0 0 0.05 0 0", rgba=HANDLE)
        visual(frame, type="box", size=" ".join([repr(capture_half)] * 3), rgba=CAPTURE_BOX)
