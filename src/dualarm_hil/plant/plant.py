"""The MuJoCo plant: the free-floating dual-arm robot and the moving target, stepped by whoever owns time.

`Plant` reads no clock: `advance(t_ns)` integrates the physics up to ``t_ns``. It is also a `Component` (name
"plant", period 1 ms) whose ``step`` does exactly that. Controllers reach it through latched wires (`plant.wires`,
the `dualarm_hil.wires` protocols), which go through its wire API only (`encoder_sample`, `wheel_speed_sample`,
`command_torque`, `latch_joint`/`latch_wheel`, the gripper methods); the executor calls `latch()` after every
instant. Sensors (`plant.sensors`) read the state published by the last latch, stamped with its time.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import can
import mujoco
import numpy as np
from numpy.typing import NDArray

from dualarm_hil.component import NEVER_NS
from dualarm_hil.plant.mjcf import build_mjcf
from dualarm_hil.plant.sensors import Gyro, HandEyeCamera, StarSensor
from dualarm_hil.plant.settings import PlantSettings, SensorNoise
from dualarm_hil.plant.state import ModelIndex, PlantState
from dualarm_hil.plant.wires import PlantGripperWire, PlantJointWire, PlantWheelWire
from dualarm_hil.robot.params import ARMS, Robot
from dualarm_hil.robot.rotations import matrix_from_euler_zyx

Array = NDArray[np.float64]
PLANT_PERIOD_NS = 1_000_000


def _quat_wxyz(R: Array) -> Array:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).ravel())
    return q


def _as_slice(idx: NDArray[np.intp]) -> slice | NDArray[np.intp]:
    """A contiguous index run as a slice (cheaper to read than fancy indexing)."""
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


class Plant:
    """The physical world of the emulator: MuJoCo model + state, wires, sensors and gripper welds."""

    name = "plant"
    #: its step only integrates up to ``t_ns`` (no frames, no wires of others): the lockstep executor may run a
    #: run of its idle instants as one step (`dualarm_hil.executors.lockstep`, ``coalesce=True``); its latch
    #: is a snapshot that the next latch redoes, and the controls it hands to MuJoCo change only at a latch or
    #: at a drive watchdog's instant, which `advance` steps to in either case
    coalescible = True

    def __init__(
        self,
        robot: Robot,
        *,
        timestep: float | None = None,
        rng: np.random.Generator | None = None,
        noise: SensorNoise | None = None,
        settings: PlantSettings | None = None,
        period_ns: int = PLANT_PERIOD_NS,
    ) -> None:
        settings = settings or PlantSettings()
        if timestep is not None or noise is not None:
            settings = dataclasses.replace(settings, timestep_s=settings.timestep_s if timestep is None else timestep,
                                           noise=settings.noise if noise is None else noise)
        if period_ns <= 0 or period_ns % settings.timestep_ns:
            raise ValueError(
                f"plant period {period_ns} ns must be a positive multiple of the physics step {settings.timestep_ns} ns"
            )
        self.robot = robot
        self.settings = settings
        self.period_ns = int(period_ns)
        self.phase_ns = 0
        self.step_ns = settings.timestep_ns
        self.mjcf = build_mjcf(robot, settings)
        self.model = mujoco.MjModel.from_xml_string(self.mjcf)
        self.data = mujoco.MjData(self.model)
        self.index = ModelIndex.of(self.model, robot)
        self.state = PlantState(self.model, self.data, self.index)
        self.published = PlantState(self.model, mujoco.MjData(self.model), self.index)
        self.t_ns = 0
        #: arm -> (t_ns, r_eh, A_eh): the true handle pose in the EE frame when its gripper closed
        self.closed_at: dict[str, tuple[int, Array, Array]] = {}

        self._pending = np.zeros(self.model.nu)
        self._ctrl = self.data.ctrl  # a view: latched commands go straight into MuJoCo's controls
        # the drives' watchdogs: per actuator the instant its output goes off unless its controller writes
        # again (a write refreshes it at the next latch); `advance` switches a drive off at that instant
        self._watchdog_ns = settings.drive_watchdog_ns
        self._written: list[int] = []  # actuators written since the last latch
        self._deadline = [NEVER_NS] * self.model.nu  # armed by a drive's first write
        self._next_deadline = NEVER_NS
        self._actuator_names = [f"actuator_{a}" for a in range(self.model.nu)]
        for i, a in enumerate(self.index.joint_actuators):
            self._actuator_names[int(a)] = f"JC_{'AB'[i // 6]}{i % 6 + 1}"
        for j, a in enumerate(self.index.wheel_actuators):
            self._actuator_names[int(a)] = f"wheel_{'xyz'[j]}"
        #: the drives switched off by their watchdog: {"drive", "t_s"} each, in order
        self.drive_trips: list[dict[str, object]] = []
        self._jq, self._jv, self._wv = (
            _as_slice(self.index.joint_qpos), _as_slice(self.index.joint_qvel), _as_slice(self.index.wheel_qvel)
        )
        n_joints = len(self.index.joint_qpos)
        counts = np.array([robot.drives[i % robot.arms["a"].n].encoder_counts_per_rev for i in range(n_joints)])
        self._enc_quantum = 2.0 * np.pi / counts
        self._enc_per_rad = counts / (2.0 * np.pi)
        # the readings of the last latch as Python floats (a wire read is a list lookup, no numpy scalar)
        self._enc_angle: list[float] = [0.0] * n_joints
        self._enc_rate: list[float] = [0.0] * n_joints
        self._wheel_speed: list[float] = [0.0] * 3
        self._sampled = True  # whether the three lists above hold the published snapshot's readings

        self.joint_wires: tuple[PlantJointWire, ...] = tuple(PlantJointWire(self, i) for i in range(n_joints))
        self.wheel_wires: tuple[PlantWheelWire, ...] = tuple(PlantWheelWire(self, j) for j in range(3))
        self.gripper_wires: dict[str, PlantGripperWire] = {k: PlantGripperWire(self, k) for k in ARMS}
        self._gripper_list = tuple(self.gripper_wires.values())

        nz = settings.noise
        needs_rng = any(v > 0 for v in vars(nz).values())
        if needs_rng and rng is None:
            raise ValueError("sensor noise is on but no rng was given: pass a seeded numpy Generator")
        streams = rng.spawn(4) if rng is not None else [None] * 4
        self.star_sensor = StarSensor(self.published, sigma_rad=nz.star_sensor_rad, rng=streams[0])
        self.gyro = Gyro(self.published, sigma_rad_s=nz.gyro_rad_s, rng=streams[1])
        self.cameras: dict[str, HandEyeCamera] = {
            k: HandEyeCamera(self.published, k, position_sigma_m=nz.camera_position_m,
                             angle_sigma_rad=nz.camera_angle_rad, rng=streams[2 + j])
            for j, k in enumerate(ARMS)
        }
        self.reset()

    # ---- set-up -----------------------------------------------------------------------------------------------

    def reset(
        self,
        theta0: Array | None = None,
        *,
        base_euler_zyx: Array | None = None,
        joint_rates: Array | None = None,
        wheel_speeds: Array | None = None,
    ) -> None:
        """Start again at t = 0: base CM at the origin with attitude Ψ_b0, joints at Θ0, robot momentum zero.

        With ``joint_rates``/``wheel_speeds`` the base gets the velocity that keeps the robot's momentum zero
        (solved from MuJoCo's mass matrix). The target starts at its Eq. (83) pose with its constant velocity.
        """
        m, d, ix = self.model, self.data, self.index
        n = len(ix.joint_qpos)
        theta = self._vector(self.robot.theta0 if theta0 is None else theta0, n, "theta0")
        euler = self._vector(self.robot.base_euler0_rad if base_euler_zyx is None else base_euler_zyx, 3,
                             "base_euler_zyx")
        rates = self._vector(np.zeros(n) if joint_rates is None else joint_rates, n, "joint_rates")
        wheels = self._vector(np.zeros(3) if wheel_speeds is None else wheel_speeds, 3, "wheel_speeds")

        mujoco.mj_resetData(m, d)
        d.qpos[ix.base_qpos : ix.base_qpos + 3] = 0.0
        d.qpos[ix.base_qpos + 3 : ix.base_qpos + 7] = _quat_wxyz(matrix_from_euler_zyx(euler))
        d.qpos[ix.joint_qpos] = theta
        d.qpos[ix.wheel_qpos] = 0.0
        tgt = self.robot.target
        A_t = matrix_from_euler_zyx(tgt.euler_zyx_rad)
        d.qpos[ix.target_qpos : ix.target_qpos + 3] = tgt.position
        d.qpos[ix.target_qpos + 3 : ix.target_qpos + 7] = _quat_wxyz(A_t)
        d.qvel[:] = 0.0
        d.qvel[ix.joint_qvel] = rates
        d.qvel[ix.wheel_qvel] = wheels
        d.qvel[ix.target_qvel : ix.target_qvel + 3] = tgt.linear_velocity
        d.qvel[ix.target_qvel + 3 : ix.target_qvel + 6] = A_t.T @ tgt.angular_velocity
        if np.any(rates) or np.any(wheels):
            d.qvel[ix.base_qvel : ix.base_qvel + 6] = self._zero_momentum_base_velocity()
        d.eq_active[:] = False
        self._update_constraint_flag()
        self._pending[:] = 0.0
        self._ctrl[:] = 0.0
        self._written.clear()
        self._deadline[:] = [NEVER_NS] * len(self._deadline)
        self._next_deadline = NEVER_NS
        self.drive_trips.clear()
        self.t_ns = 0
        self.closed_at.clear()
        self.state.t_ns = 0
        self.state.invalidate()
        for wire in self._gripper_list:
            wire.discard()
        self.latch()

    @staticmethod
    def _vector(values: Array, n: int, what: str) -> Array:
        v = np.asarray(values, dtype=float)
        if v.shape != (n,) or not np.all(np.isfinite(v)):
            raise ValueError(f"{what} must be {n} finite numbers, got shape {v.shape}")
        return v

    def _zero_momentum_base_velocity(self) -> Array:
        """The base velocity (MuJoCo free-joint coordinates) that makes the robot's momentum zero."""
        m, d, ix = self.model, self.data, self.index
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)
        mujoco.mj_crb(m, d)
        M = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, M)
        b = slice(ix.base_qvel, ix.base_qvel + 6)
        qvel = d.qvel.copy()
        qvel[b] = 0.0
        return np.linalg.solve(M[b, b], -M[b, :] @ qvel)

    # ---- time -------------------------------------------------------------------------------------------------

    def advance(self, t_ns: int) -> None:
        """Integrate the physics from the current time up to ``t_ns`` with the torques latched last."""
        if not isinstance(t_ns, int | np.integer):
            raise ValueError(f"time must be integer nanoseconds, got {t_ns!r}")
        dt = int(t_ns) - self.t_ns
        if dt < 0:
            raise ValueError(f"cannot advance backwards: plant is at {self.t_ns} ns, asked for {t_ns} ns")
        if dt % self.step_ns:
            raise ValueError(f"{t_ns} ns is not on the physics grid (step {self.step_ns} ns from {self.t_ns} ns)")
        while self._next_deadline < t_ns:  # a drive's watchdog runs out on the way: step there, switch it off
            self._integrate(self._next_deadline)
            self._trip(self._next_deadline)
        if int(t_ns) > self.t_ns:
            self._integrate(int(t_ns))

    def _integrate(self, t_ns: int) -> None:
        """MuJoCo steps from the current time to ``t_ns`` (on the grid, not before now)."""
        n = (t_ns - self.t_ns) // self.step_ns
        if n:
            mujoco.mj_step(self.model, self.data, n)
            self.t_ns = int(t_ns)
            self.state.t_ns = self.t_ns
            self.state.invalidate()

    def _trip(self, t_ns: int) -> None:
        """Switch off every drive whose watchdog runs out at ``t_ns`` (its pending torque too, so a latch without
        a new write keeps it off)."""
        for a, deadline in enumerate(self._deadline):
            if deadline == t_ns:
                self._pending[a] = self._ctrl[a] = 0.0
                self._deadline[a] = NEVER_NS
                self.drive_trips.append({"drive": self._actuator_names[a], "t_s": t_ns / 1e9})
        self._next_deadline = min(self._deadline)

    def _refresh_drives(self) -> None:
        """At a latch: every drive written since the last one runs until now + the watchdog."""
        if self._watchdog_ns and self._written:
            until = self.t_ns + self._watchdog_ns
            for a in self._written:
                self._deadline[a] = until
            self._next_deadline = min(self._deadline)
        self._written.clear()

    def advance_by(self, dt_ns: int) -> None:
        """Integrate the physics for ``dt_ns`` more nanoseconds."""
        self.advance(self.t_ns + int(dt_ns))

    def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        """Component step: advance the physics to ``t_ns``; the plant is not on the bus, so it sends nothing."""
        self.advance(t_ns)
        return []

    def latch(self) -> None:
        """Hand pending commands to the physics and publish the current state to wires and sensors.

        The published snapshot is copied now; the encoder and wheel readings derived from it are computed on the
        first read after the latch (the JCs read every fifth instant), which gives the same values.
        """
        d = self.data
        self._ctrl[:] = self._pending
        self._refresh_drives()
        for wire in self._gripper_list:
            wire.latch()
        pub = self.published
        pub.data.qpos[:] = d.qpos
        pub.data.qvel[:] = d.qvel
        pub.data.time = self.t_ns * 1e-9
        pub.t_ns = self.t_ns
        pub.invalidate()
        self._sampled = False

    def _sample_wires(self) -> None:
        """Encoder angles and rates (whole counts) and wheel speeds from the published snapshot."""
        pd = self.published.data
        q, per = self._enc_quantum, self._enc_per_rad
        self._enc_angle = (np.rint(pd.qpos[self._jq] * per) * q).tolist()
        self._enc_rate = (np.rint(pd.qvel[self._jv] * per) * q).tolist()
        self._wheel_speed = pd.qvel[self._wv].tolist()
        self._sampled = True

    # ---- the wires' side: what `plant.wires` reads and writes between latches -----------------------------------

    def encoder_sample(self, i: int) -> tuple[float, float]:
        """Joint ``i``'s encoder at the last latch: angle [rad] and rate [rad/s] in whole counts (per second)."""
        if not self._sampled:
            self._sample_wires()
        return self._enc_angle[i], self._enc_rate[i]

    def wheel_speed_sample(self, j: int) -> float:
        """Wheel ``j``'s speed relative to the base [rad/s] at the last latch."""
        if not self._sampled:
            self._sample_wires()
        return self._wheel_speed[j]

    def command_torque(self, actuator: int, torque_nm: float) -> None:
        """Set MuJoCo actuator ``actuator``'s torque [N·m] (saturated by the wire); the next latch applies it."""
        self._pending[actuator] = torque_nm
        self._written.append(actuator)

    def latch_joint(self, i: int) -> None:
        """Latch joint ``i`` alone: hand its pending torque to the physics, sample its encoder from the live state."""
        if not self._sampled:
            self._sample_wires()
        a = self.index.joint_actuators[i]
        self._ctrl[a] = self._pending[a]
        self._refresh_drives()
        q, per = self._enc_quantum[i], self._enc_per_rad[i]
        self._enc_angle[i] = float(np.rint(self.data.qpos[self.index.joint_qpos[i]] * per) * q)
        self._enc_rate[i] = float(np.rint(self.data.qvel[self.index.joint_qvel[i]] * per) * q)

    def latch_wheel(self, j: int) -> None:
        """Latch wheel ``j`` alone: hand its pending torque to the physics, sample its speed from the live state."""
        if not self._sampled:
            self._sample_wires()
        a = self.index.wheel_actuators[j]
        self._ctrl[a] = self._pending[a]
        self._refresh_drives()
        self._wheel_speed[j] = float(self.data.qvel[self.index.wheel_qvel[j]])

    def joint_wire(self, arm: str, joint: int) -> PlantJointWire:
        """The wire of joint ``joint`` (1-based) of arm ``arm``."""
        n = self.robot.arms["a"].n
        if arm not in ARMS or not 1 <= joint <= n:
            raise ValueError(f"no joint {arm}{joint}: arms are {ARMS}, joints 1..{n}")
        return self.joint_wires[(0 if arm == "a" else n) + joint - 1]

    # ---- gripper ----------------------------------------------------------------------------------------------

    def close_gripper(self, arm: str) -> None:
        """Weld arm ``arm``'s last link to the target holding their current relative pose (nothing jumps)."""
        if arm not in ARMS:
            raise ValueError(f"unknown arm {arm!r}: expected one of {ARMS}")
        m, ix = self.model, self.index
        d = self.state._kin()
        b1, b2 = ix.last_links[arm], ix.target_body
        eq = ix.welds[arm]
        handle = ix.handle_sites[arm]
        R1 = d.xmat[b1].reshape(3, 3)
        q1_inv = np.empty(4)
        mujoco.mju_negQuat(q1_inv, d.xquat[b1])
        rel_q = np.empty(4)
        mujoco.mju_mulQuat(rel_q, q1_inv, d.xquat[b2])
        m.eq_data[eq, 0:3] = m.site_pos[handle]  # weld point: the handle, in the target frame
        m.eq_data[eq, 3:6] = R1.T @ (d.site_xpos[handle] - d.xpos[b1])  # the same point in the link frame
        m.eq_data[eq, 6:10] = rel_q
        d.eq_active[eq] = True
        self.published.data.eq_active[eq] = True
        self._update_constraint_flag()
        # the true pose of the handle in the EE frame at the moment the gripper closed (what the capture was worth)
        r_eh, A_eh = self.state.handle_in_ee(arm)
        self.closed_at[arm] = (self.t_ns, r_eh.copy(), A_eh.copy())

    def open_gripper(self, arm: str) -> None:
        """Release arm ``arm``'s weld."""
        if arm not in ARMS:
            raise ValueError(f"unknown arm {arm!r}: expected one of {ARMS}")
        self.data.eq_active[self.index.welds[arm]] = False
        self.published.data.eq_active[self.index.welds[arm]] = False
        self._update_constraint_flag()

    def _update_constraint_flag(self) -> None:
        """Skip MuJoCo's constraint stage while no weld is active (the model has no other constraints)."""
        bit = int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
        if np.any(self.data.eq_active):
            self.model.opt.disableflags &= ~bit
        else:
            self.model.opt.disableflags |= bit

    def gripper_closed(self, arm: str) -> bool:
        """Whether arm ``arm``'s gripper weld is active."""
        return bool(self.data.eq_active[self.index.welds[arm]])

    # ---- state (live, for analysis; controllers use the wires, sensors the published state) --------------------

    def base_pose(self) -> tuple[Array, Array]:
        """(r_0, A_0)."""
        return self.state.base_position(), self.state.base_attitude()

    def base_twist(self) -> tuple[Array, Array]:
        """(v_0, ω_0) in Σ_I."""
        return self.state.base_velocity(), self.state.base_angular_velocity()

    def joint_angles(self) -> Array:
        """Θ (12, exact)."""
        return self.state.joint_angles()

    def joint_rates(self) -> Array:
        """Θ̇ (12, exact)."""
        return self.state.joint_rates()

    def wheel_speeds(self) -> Array:
        """Reaction-wheel speeds (rad/s)."""
        return self.state.wheel_speeds()

    def ee_pose(self, arm: str) -> tuple[Array, Array]:
        """(p_e, A_e) of arm ``arm``."""
        return self.state.ee_pose(arm)

    def handle_pose(self, arm: str) -> tuple[Array, Array]:
        """(p_h, A_h) of handle ``arm``."""
        return self.state.handle_pose(arm)

    def handle_in_ee(self, arm: str) -> tuple[Array, Array]:
        """(r_eh, A_eh): handle ``arm`` in the EE frame (Eq. 56), exact."""
        return self.state.handle_in_ee(arm)

    def linear_momentum(self, include_target: bool = False) -> Array:
        """Total linear momentum of the robot (and target)."""
        return self.state.linear_momentum(include_target)

    def angular_momentum(self, include_target: bool = False, about: Array | None = None) -> Array:
        """Total angular momentum of the robot (and target) about ``about`` (default the origin of Σ_I)."""
        return self.state.angular_momentum(include_target, about)

    def momentum(self, include_target: bool = False, about: Array | None = None) -> tuple[Array, Array]:
        """(linear, angular) momentum of the robot (and target) in one call; angular about ``about``."""
        return self.state.momentum(include_target, about)

    def system_cm(self, include_target: bool = False) -> Array:
        """CM of the robot (and target)."""
        return self.state.system_cm(include_target)
