"""The robot and scenario as data, in one place: Table II, Eqs. (81)–(89) and the values the paper leaves out.

Every other module (numpy model, MJCF generator, planner, CLI) reads these objects; nothing restates a number.
Frames: Σ_B is the base body frame with its origin at the base CM (see docs/robot-model.md for why); link vectors
a_i, b_i and inertia tensors are in the body frame of link i, exactly as Table II lists them.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray

Vec3 = NDArray[np.float64]
Mat3 = NDArray[np.float64]
Case = Literal["dual", "balance"]
ARMS: tuple[str, str] = ("a", "b")


def mission_arms(case: str) -> tuple[str, ...]:
    """The arms that capture a handle: both in case dual, arm-a in case balance (arm-b balances, Sect. 3.2)."""
    return ARMS if case == "dual" else ("a",)


def inertia_tensor(ixx: float, iyy: float, izz: float, iyx: float, izx: float, izy: float) -> Mat3:
    """Table II's six numbers as a symmetric tensor: I_yx, I_zx, I_zy are the tensor's off-diagonal entries.

    We read them as tensor entries (not products of inertia, which would enter with a minus sign) because the
    paper uses I_i directly as the matrix in Eq. (16); both readings give physically valid (positive-definite,
    triangle-inequality) tensors for every body of Table II, so the data cannot decide and we take the
    literal one.
    """
    return np.array([[ixx, iyx, izx], [iyx, iyy, izy], [izx, izy, izz]], dtype=float)


@dataclass(frozen=True)
class Link:
    """One rigid link B_i: mass, a_i (J_i → C_i), b_i (C_i → J_{i+1}) and inertia about C_i, in frame i."""

    mass: float
    a: Vec3
    b: Vec3
    inertia: Mat3


@dataclass(frozen=True)
class JointDrive:
    """The electromechanical drive of one joint (values the paper leaves out; see docs/robot-model.md)."""

    torque_limit_nm: float
    gear_ratio: float
    rotor_inertia_kgm2: float
    damping_nms: float
    encoder_counts_per_rev: int

    @property
    def armature(self) -> float:
        """Reflected rotor inertia N²·J_rotor [kg·m²] as MuJoCo's joint armature."""
        return self.gear_ratio**2 * self.rotor_inertia_kgm2


@dataclass(frozen=True)
class Arm:
    """One 6-DOF arm: links, mounting on the base and the joint-axis reconstruction.

    Body i's attitude is A_i = A_{i-1} · C_i · R(k̂_i, θ_i), with C_1 the mounting rotation, and the joint axis k̂_i
    fixed in body i. The end-effector frame Σ_E is A_E = A_6 · C_E, located at the tip of b_6.
    """

    links: tuple[Link, ...]
    mount_position: Vec3
    joint_rotations: tuple[Mat3, ...]
    joint_axes: tuple[Vec3, ...]
    ee_rotation: Mat3
    #: Stacked copies of the link data (filled in __post_init__) for vectorised kinematics.
    link_a: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    link_b: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    link_inertia: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    link_masses: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "link_a", np.array([link.a for link in self.links]))
        object.__setattr__(self, "link_b", np.array([link.b for link in self.links]))
        object.__setattr__(self, "link_inertia", np.array([link.inertia for link in self.links]))
        object.__setattr__(self, "link_masses", np.array([link.mass for link in self.links]))

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.links)

    @functools.cached_property
    def mass(self) -> float:
        """M_k, the arm's total mass (Eq. 75)."""
        return float(sum(link.mass for link in self.links))


@dataclass(frozen=True)
class Target:
    """The malfunctioning satellite: CM pose (Eq. 83), handle poses (Eqs. 84–85), constant velocity (Eq. 86)."""

    position: Vec3
    euler_zyx_rad: Vec3
    handle_positions: dict[str, Vec3]
    handle_euler_zyx_rad: dict[str, Vec3]
    mass: float
    inertia: Mat3
    linear_velocity: Vec3
    angular_velocity: Vec3


@dataclass(frozen=True)
class Limits:
    """Planner limits (Eq. 87) and the capture box (Sect. 3.1.2 step 1)."""

    v_max: float = 0.030
    omega_max: float = np.deg2rad(5.0)
    capture_position: float = 0.020
    capture_angle: float = np.deg2rad(2.0)
    #: θ̇_max of Eq. (87): the planner's joint-rate limit (`PlannerConfig.joint_rate_limit` defaults to it)
    joint_rate_max: float = float(np.deg2rad(5.0))


@dataclass(frozen=True)
class Robot:
    """The whole system of one case: base, two arms, reaction wheels, initial state and target."""

    case: Case
    base_mass: float
    base_inertia: Mat3
    base_a0: Vec3
    arms: dict[str, Arm]
    drives: tuple[JointDrive, ...]
    theta0: NDArray[np.float64]
    base_euler0_rad: Vec3
    wheel_inertia: float
    wheel_transverse_inertia: float
    wheel_mass: float
    wheel_torque_limit_nm: float
    target: Target
    limits: Limits = field(default_factory=Limits)

    @functools.cached_property
    def total_mass(self) -> float:
        """M = m_0 + Σ m_i^a + Σ m_i^b (wheels are part of m_0)."""
        return self.base_mass + sum(arm.mass for arm in self.arms.values())

    def with_target_velocity(self, linear: Vec3, angular: Vec3) -> Robot:
        """A copy with another target velocity (Eq. 86 is a parameter)."""
        t = replace(self.target, linear_velocity=np.asarray(linear, float), angular_velocity=np.asarray(angular, float))
        return replace(self, target=t)


# ---- Table II ------------------------------------------------------------------------------------------------

BASE_MASS = 1000.0
BASE_A0 = np.array([0.6, 0.0, 0.0])  # Table II column B_0, a: kept for the record, see docs/robot-model.md
BASE_B0 = np.array([0.5, 0.0, 0.712])  # Table II column B_0, b: b_0^a, the mount of arm-a (also Eq. 88)
BASE_INERTIA = inertia_tensor(490.0, 520.0, 510.0, 1.341, 0.116, 0.158)

_MASSES = (13.0, 10.0, 13.0, 10.0, 13.0, 12.0)
_A = (
    (0.0, -0.012, 0.097),
    (-0.493, 0.145, 0.0),
    (0.026, -0.070, 0.0),
    (0.391, -0.144, 0.0),
    (-0.026, 0.070, 0.0),
    (-0.189, 0.0, 0.023),
)
_B = (
    (0.0, 0.070, 0.026),
    (-0.357, -0.145, 0.0),
    (0.032, 0.012, 0.0),
    (0.573, 0.086, 0.0),
    (-0.032, -0.012, 0.0),
    (-0.099, 0.0, -0.023),
)
_INERTIA = (  # Ixx, Iyy, Izz, Iyx, Izx, Izy
    (0.113, 0.136, 0.059, 0.0, -0.008, 0.0),
    (0.034, 1.387, 1.382, 0.0, 0.0, 0.0),
    (0.069, 0.226, 0.203, 0.0, -0.006, 0.0),
    (0.633, 0.567, 0.093, 0.0, 0.0, 0.202),
    (0.227, 0.069, 0.203, 0.0, 0.0, 0.008),
    (0.212, 0.210, 0.208, 0.0, 0.0, 0.0),
)
LINKS: tuple[Link, ...] = tuple(
    Link(m, np.array(a, float), np.array(b, float), inertia_tensor(*i))
    for m, a, b, i in zip(_MASSES, _A, _B, _INERTIA, strict=True)
)

#: Eq. (81): the ready-capture configuration, the same for both arms.
THETA0_DEG = np.array([0.0, -130.00, 88.75, -30.0, -218.76, -25.0])

# ---- Joint-axis reconstruction (not in the paper; docs/robot-model.md records the search) -------------------

I3 = np.eye(3)
_X, _Y, _Z = I3
#: Joint axes k̂_i in body frames (all body frames parallel to the mount frame at Θ = 0): the PUMA pattern
#: J1⊥J2, J2∥J3, J3⊥J4, J4⊥J5, J5⊥J6, with the rolls J4 and J6 along their links (Table II's l_4, l_6 lie on x).
JOINT_AXES = (_X, _Z, -_Z, -_X, _Y, _X)
#: Body-to-body constant rotations C_2..C_6: none in this convention.
JOINT_ROTATIONS = (I3, I3, I3, I3, I3)
#: Arm-a's mount: body x → base z, y → x, z → y (a cyclic permutation of the base axes).
MOUNT_ROTATION_A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
#: Case A: arm-b under the base, the one axis-aligned mount that brings EE-b near handle b (Sect. 4.2).
MOUNT_ROTATION_B_DUAL = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
MOUNT_POSITION_B_DUAL = np.array([0.5, 0.0, -0.712])
#: Case B: the centrosymmetric mount b_0^b = −b_0^a (Eq. 88), realised as a half turn about the base y axis,
#: the axis-aligned rigid motion that carries b_0^a onto −b_0^a (a point reflection is not a rotation).
CENTROSYMMETRY = np.diag([-1.0, 1.0, -1.0])  # Ry(180°), exact
#: The EE frame: a half turn about y of body 6, so that x_E points out along the tool (l_6 runs along −x_6).
EE_ROTATION = np.diag([-1.0, 1.0, -1.0])


@dataclass(frozen=True)
class Frames:
    """One joint-axis and frame reconstruction (the paper gives none; docs/robot-model.md records the searches).

    ``origin`` is where Σ_B's origin lies seen from the base CM: the target and handle poses of Eqs. (83)–(85)
    are given in Σ_B, so they lie at X + ``origin`` from the CM; the mounts b_0 stay measured from the CM.
    """

    joint_axes: tuple[Vec3, ...]
    joint_rotations: tuple[Mat3, ...]
    mount_rotation_a: Mat3
    mount_rotation_b_dual: Mat3
    ee_rotation: Mat3
    origin: Vec3

    def __post_init__(self) -> None:
        """Refuse a reconstruction the kinematics cannot use, with every problem named: six unit joint axes, five
        body-to-body rotations C_2..C_6, proper rotations (orthonormal, det +1) for the mounts and C_E, and a
        finite 3-vector origin. A run built on a bad frame would fail deep in the planner, or silently plan nonsense."""
        problems = []
        axes = [np.asarray(k, float) for k in self.joint_axes]
        if len(axes) != 6:
            problems.append(f"joint_axes must hold 6 axes (k̂_1..k̂_6), got {len(axes)}")
        for i, k in enumerate(axes, 1):
            if k.shape != (3,) or not np.all(np.isfinite(k)) or abs(float(np.linalg.norm(k)) - 1.0) > 1e-9:
                problems.append(f"joint axis k̂_{i} must be a unit 3-vector, got {k.tolist()}")
        rots = [np.asarray(m, float) for m in self.joint_rotations]
        if len(rots) != 5:
            problems.append(f"joint_rotations must hold 5 rotations (C_2..C_6), got {len(rots)}")
        named = [(f"joint rotation C_{i}", m) for i, m in enumerate(rots, 2)]
        named += [(name, np.asarray(getattr(self, name), float))
                  for name in ("mount_rotation_a", "mount_rotation_b_dual", "ee_rotation")]
        for name, m in named:
            if not _is_rotation(m):
                problems.append(f"{name} must be a 3×3 rotation matrix (orthonormal, det +1), got {m.tolist()}")
        origin = np.asarray(self.origin, float)
        if origin.shape != (3,) or not np.all(np.isfinite(origin)):
            problems.append(f"origin must be a finite 3-vector, got {origin.tolist()}")
        if problems:
            raise ValueError("bad frames: " + "; ".join(problems))

    def __eq__(self, other: object) -> bool:
        """Equal when every axis, rotation and the origin are equal (the generated ``==`` cannot compare arrays)."""
        if not isinstance(other, Frames):
            return NotImplemented
        a, b = self.as_dict(), other.as_dict()
        return all(np.array_equal(np.asarray(a[k]), np.asarray(b[k])) for k in a)

    def as_dict(self) -> dict[str, list]:
        """Plain lists (summary.json's ``config.frames`` for a run on a reconstruction that has no name)."""
        return {"joint_axes": [np.asarray(k, float).tolist() for k in self.joint_axes],
                "joint_rotations": [np.asarray(m, float).tolist() for m in self.joint_rotations],
                "mount_rotation_a": np.asarray(self.mount_rotation_a, float).tolist(),
                "mount_rotation_b_dual": np.asarray(self.mount_rotation_b_dual, float).tolist(),
                "ee_rotation": np.asarray(self.ee_rotation, float).tolist(),
                "origin": np.asarray(self.origin, float).tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> Frames:
        """The inverse of `as_dict` (a run folder's ``config.frames`` back into the model, e.g. to render it)."""
        try:
            return cls(tuple(np.asarray(k, float) for k in d["joint_axes"]),
                       tuple(np.asarray(m, float) for m in d["joint_rotations"]),
                       np.asarray(d["mount_rotation_a"], float), np.asarray(d["mount_rotation_b_dual"], float),
                       np.asarray(d["ee_rotation"], float), np.asarray(d["origin"], float))
        except (KeyError, TypeError) as exc:
            raise ValueError(f"bad frames: not a Frames dict ({type(exc).__name__}: {exc})") from None


def _is_rotation(m: NDArray[np.float64]) -> bool:
    """Whether ``m`` is a proper 3×3 rotation (to 1e-9)."""
    return (m.shape == (3, 3) and bool(np.all(np.isfinite(m))) and np.allclose(m @ m.T, np.eye(3), atol=1e-9)
            and abs(float(np.linalg.det(m)) - 1.0) < 1e-9)


FrameSet = Literal["2026-12", "2026-12-17"]
#: The reconstructions by name. "2026-12": the position search of docs/robot-model.md (Σ_B at the base CM), the
#: default, which every earlier result used. "2026-12-17": issue 14's alignment search (`tools/
#: joint_axes_search.py --criterion alignment --origin all`): Σ_B at the PAF, the CM at a_0 from it (SpaceDyn's
#: reading of Table II's B_0 column), the PUMA chain with the smallest larger EE-to-handle angle at Θ0.
FRAMES: dict[str, Frames] = {
    "2026-12": Frames(JOINT_AXES, JOINT_ROTATIONS, MOUNT_ROTATION_A, MOUNT_ROTATION_B_DUAL, EE_ROTATION,
                      np.zeros(3)),
    "2026-12-17": Frames((_X, -_Z, -_Z, -_Y, -_X, -_Y), JOINT_ROTATIONS,
                         np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
                         np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]), I3, -BASE_A0),
}
DEFAULT_FRAMES: FrameSet = "2026-12"

# ---- Drives (not in the paper): harmonic-drive joints of a ~70 kg space arm -------------------------------

DRIVES: tuple[JointDrive, ...] = (
    JointDrive(80.0, 160.0, 1.2e-5, 0.5, 1 << 20),
    JointDrive(80.0, 160.0, 1.2e-5, 0.5, 1 << 20),
    JointDrive(60.0, 160.0, 1.0e-5, 0.4, 1 << 20),
    JointDrive(30.0, 100.0, 1.0e-5, 0.2, 1 << 20),
    JointDrive(30.0, 100.0, 1.0e-5, 0.2, 1 << 20),
    JointDrive(30.0, 100.0, 1.0e-5, 0.2, 1 << 20),
)

# ---- Reaction wheels (Eq. 89) ------------------------------------------------------------------------------

WHEEL_INERTIA = 2.86e-2  # spin-axis inertia, kg·m² (Eq. 89)
WHEEL_TRANSVERSE_INERTIA = 1.5e-2  # not in the paper: a thin rotor's transverse inertia ≈ half the spin one
WHEEL_MASS = 5.0  # not in the paper: part of m_0, placed at the base CM
#: N·m, not in the paper: the largest round symmetric limit inside the band its Fig. 15 shows ([−0.75, 0.85]
#: N·m, ±10 %: [−0.83, 0.94]); case balance then stays in that band and still captures at 15.04 s, the wheels
#: at their limit in 15 % of the samples before capture (docs/reproduction.md). Case dual uses no wheel.
WHEEL_TORQUE_LIMIT = 0.8

# ---- Target (Eqs. 83–86) ------------------------------------------------------------------------------------

TARGET_POSITION = np.array([2.1480, 0.30, 0.0])
HANDLE_POSITIONS = {"a": np.array([2.1480, 0.30, 0.4]), "b": np.array([2.1480, 0.30, -0.4])}
#: Eq. (86) is missing from the paper: our target drift, moving away from the base (+x) [m/s] and its angular
#: velocity [°/s] (docs/reproduction.md says why these values). The one source: `RunConfig` and `build_robot`
#: both take them from here.
TARGET_LINEAR_VELOCITY = (0.015, 0.005, 0.005)
TARGET_ANGULAR_VELOCITY_DEG = (0.5, -0.5, 1.0)

# ---- Planner gain (not in the paper) ----------------------------------------------------------------------

#: K of Eq. (57), k_p = k_o [1/s]: the one value fitted, on case A's capture time of 22.5 s
#: (docs/reproduction.md). `VelocityGains` and `RunConfig` default to it.
VELOCITY_GAIN = 0.28
TARGET_MASS = 300.0  # not in the paper
TARGET_INERTIA = np.diag([60.0, 55.0, 50.0])  # not in the paper


BalanceArm = Literal["half-turn", "mirrored"]


def mirrored_links(links: tuple[Link, ...]) -> tuple[Link, ...]:
    """The point reflection of an arm's links: a_i, b_i negated, inertia unchanged (I(−r) = I(r)).

    A point reflection flips handedness, so this is a mirror-image build of the arm, not the same arm turned.
    """
    return tuple(Link(link.mass, -link.a, -link.b, link.inertia.copy()) for link in links)


def _arm(mount_position: Vec3, mount_rotation: Mat3, frames: Frames, links: tuple[Link, ...] = LINKS) -> Arm:
    return Arm(
        links=links,
        mount_position=np.asarray(mount_position, float),
        joint_rotations=(mount_rotation, *frames.joint_rotations),
        joint_axes=frames.joint_axes,
        ee_rotation=frames.ee_rotation,
    )


def resolve_frames(frames: FrameSet | Frames) -> Frames:
    """A reconstruction by name (`FRAMES`) or given as it is: a `Frames` object, e.g. a candidate of
    ``tools/joint_axes_search.py --criterion capture``, which has no name."""
    if isinstance(frames, Frames):
        return frames
    if isinstance(frames, str) and frames in FRAMES:
        return FRAMES[frames]
    raise ValueError(f"unknown frames {frames!r}: expected one of {', '.join(FRAMES)} or a Frames object")


def build_robot(case: Case = "dual", *, balance_arm: BalanceArm = "half-turn",
                frames: FrameSet | Frames = DEFAULT_FRAMES) -> Robot:
    """The robot of Sect. 4.2 (case ``dual``, arm-b reaching handle b) or Sect. 4.3 (case ``balance``).

    In case ``balance`` arm-b sits at b_0^b = −b_0^a (Eq. 88): ``half-turn`` mounts an identical arm turned by
    R_y(180°) (the paper's "two full identical arms"; Eq. 76 then holds in x and z only), ``mirrored`` mounts
    the point-reflected, mirror-image arm (Eq. 76 holds exactly; see docs/robot-model.md). ``frames`` names the
    joint-axis and frame reconstruction (`FRAMES`), or is one (a `Frames`).
    """
    fr = resolve_frames(frames)
    arm_a = _arm(BASE_B0, fr.mount_rotation_a, fr)
    if case == "dual":
        arm_b = _arm(MOUNT_POSITION_B_DUAL, fr.mount_rotation_b_dual, fr)
    elif case == "balance":
        if balance_arm == "half-turn":
            arm_b = _arm(CENTROSYMMETRY @ BASE_B0, CENTROSYMMETRY @ fr.mount_rotation_a, fr)
        elif balance_arm == "mirrored":
            arm_b = _arm(-BASE_B0, fr.mount_rotation_a, fr, mirrored_links(LINKS))
        else:
            raise ValueError(f"unknown balance arm {balance_arm!r}: expected 'half-turn' or 'mirrored'")
    else:
        raise ValueError(f"unknown case {case!r}: expected 'dual' or 'balance'")
    zero3 = np.zeros(3)
    target = Target(
        position=TARGET_POSITION + fr.origin,
        euler_zyx_rad=zero3.copy(),
        handle_positions={k: v + fr.origin for k, v in HANDLE_POSITIONS.items()},
        handle_euler_zyx_rad={"a": zero3.copy(), "b": zero3.copy()},
        mass=TARGET_MASS,
        inertia=TARGET_INERTIA.copy(),
        linear_velocity=np.array(TARGET_LINEAR_VELOCITY, float),
        angular_velocity=np.deg2rad(np.array(TARGET_ANGULAR_VELOCITY_DEG, float)),
    )
    return Robot(
        case=case,
        base_mass=BASE_MASS,
        base_inertia=BASE_INERTIA.copy(),
        base_a0=BASE_A0.copy(),
        arms={"a": arm_a, "b": arm_b},
        drives=DRIVES,
        theta0=np.concatenate([np.deg2rad(THETA0_DEG), np.deg2rad(THETA0_DEG)]),
        base_euler0_rad=zero3.copy(),
        wheel_inertia=WHEEL_INERTIA,
        wheel_transverse_inertia=WHEEL_TRANSVERSE_INERTIA,
        wheel_mass=WHEEL_MASS,
        wheel_torque_limit_nm=WHEEL_TORQUE_LIMIT,
        target=target,
    )
