"""The MuJoCo plant's physics: momentum and CM conservation, drives (armature, damping), wheels, target, gripper."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from dualarm_hil.plant import Plant
from dualarm_hil.robot.params import build_robot

MS = 1_000_000
KP = np.tile([400.0, 400.0, 300.0, 100.0, 100.0, 100.0], 2)
KD = np.tile([80.0, 80.0, 60.0, 20.0, 20.0, 20.0], 2)


class RandomPD:
    """PD tracking of random joint sinusoids around the start pose, through the plant's joint wires."""

    def __init__(self, plant: Plant, rng: np.random.Generator) -> None:
        self.plant = plant
        self.theta0 = plant.joint_angles()
        self.amp = rng.uniform(0.1, 0.4, 12)
        self.w = 2 * np.pi * rng.uniform(0.05, 0.3, 12)
        self.phase = rng.uniform(0, 2 * np.pi, 12)
        self.wheel_amp = rng.uniform(0.2, 1.0, 3)

    def __call__(self, t_s: float) -> None:
        arg = self.w * t_s + self.phase
        q_d = self.theta0 + self.amp * (np.sin(arg) - np.sin(self.phase))
        qd_d = self.amp * self.w * np.cos(arg)
        for i, wire in enumerate(self.plant.joint_wires):
            q, qd = wire.read_encoder()
            wire.write_torque(KP[i] * (q_d[i] - q) + KD[i] * (qd_d[i] - qd))
        for j, wire in enumerate(self.plant.wheel_wires):
            wire.write_torque(self.wheel_amp[j] * np.sin(0.7 * (j + 1) * t_s))


def lockstep(plant: Plant, controller, seconds: float, every_ms: int = 10):
    """Run plant + controller in 1 ms instants; yield the plant after every ``every_ms`` instants."""
    start = plant.t_ns
    for k in range(1, int(round(seconds * 1000)) + 1):
        t_ns = start + k * MS
        plant.advance(t_ns)
        controller(t_ns * 1e-9)
        plant.latch()
        if k % every_ms == 0:
            yield plant


@pytest.mark.slow  # 20 000 lockstep instants: 5 s on an idle core, up to ~11 s on a loaded one
def test_twenty_seconds_of_random_pd_motion_conserve_momentum_and_cm():
    """Issue #2: |P| ≤ 1e-6 kg·m/s, |L| ≤ 1e-6 N·m·s, CM fixed to 1e-6 m (M r_g from all bodies) over 20 s."""
    plant = Plant(build_robot("dual"))
    cm0 = plant.system_cm()
    P_all0 = plant.linear_momentum(include_target=True)
    L_all0 = plant.angular_momentum(include_target=True)
    worst = np.zeros(3)
    for p in lockstep(plant, RandomPD(plant, np.random.default_rng(20)), 20.0):
        worst = np.maximum(worst, [np.linalg.norm(p.linear_momentum()), np.linalg.norm(p.angular_momentum()),
                                   np.linalg.norm(p.system_cm() - cm0)])
        np.testing.assert_allclose(p.linear_momentum(include_target=True), P_all0, rtol=0, atol=1e-6)
        np.testing.assert_allclose(p.angular_momentum(include_target=True), L_all0, rtol=0, atol=1e-6)
    assert worst[0] <= 1e-6 and worst[1] <= 1e-6 and worst[2] <= 1e-6, worst
    # the run did move the robot: joints, base and wheels
    assert np.abs(plant.joint_angles() - plant.robot.theta0).max() > 0.1
    assert np.linalg.norm(plant.base_pose()[0]) > 1e-3
    assert np.abs(plant.wheel_speeds()).max() > 1.0


def test_body_sums_agree_with_mujoco_subtree_momentum():
    """Our Σ m_i v_i and Σ (I_i ω_i + m_i r_i × v_i) equal MuJoCo's subtree_linvel / subtree_angmom."""
    plant = Plant(build_robot("dual"))
    rng = np.random.default_rng(3)
    plant.reset(joint_rates=rng.normal(scale=0.3, size=12), wheel_speeds=rng.normal(scale=5.0, size=3))
    plant.data.qvel[plant.index.base_qvel : plant.index.base_qvel + 6] += rng.normal(scale=0.05, size=6)
    plant.state.invalidate()
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    mujoco.mj_subtreeVel(m, d)
    b = plant.index.base_body
    np.testing.assert_allclose(plant.linear_momentum(), m.body_subtreemass[b] * d.subtree_linvel[b], atol=1e-10)
    com = d.subtree_com[b]
    np.testing.assert_allclose(plant.angular_momentum(about=com), d.subtree_angmom[b], atol=1e-10)
    np.testing.assert_allclose(plant.system_cm(), com, atol=1e-12)
    assert np.linalg.norm(plant.linear_momentum()) > 1.0  # the base kick made it nonzero
    # the recorder's fast path (MuJoCo's subtree sums, robot and target subtrees) gives the body sums' values
    plant.data.qvel[plant.index.target_qvel : plant.index.target_qvel + 6] = rng.normal(scale=0.05, size=6)
    plant.state.invalidate()
    o = rng.normal(size=3)
    for include_target in (False, True):
        P, L = plant.momentum(include_target, about=o)
        np.testing.assert_allclose(P, plant.linear_momentum(include_target), atol=1e-10)
        np.testing.assert_allclose(L, plant.angular_momentum(include_target, about=o), atol=1e-10)


def test_robot_starts_at_rest_with_the_table_ii_mass():
    plant = Plant(build_robot("dual"))
    assert plant.state.total_mass() == pytest.approx(1142.0)
    assert plant.state.total_mass(include_target=True) == pytest.approx(1142.0 + plant.robot.target.mass)
    assert np.abs(plant.linear_momentum()).max() == 0.0
    assert np.abs(plant.angular_momentum()).max() == 0.0


def kinetic_energy(plant: Plant) -> float:
    """½ q̇ᵀ M q̇ of the whole plant (robot, wheels, target), with MuJoCo's mass matrix (armature included)."""
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    Mq = np.zeros(m.nv)
    mujoco.mj_mulM(m, d, Mq, d.qvel)
    return 0.5 * float(d.qvel @ Mq)


@pytest.mark.parametrize("damped", [True, False])
def test_joint_damping_dissipates_energy_but_conserves_momentum(damped: bool):
    """Damping is an internal torque between parent and child links: the kinetic energy it drains equals
    ∫ Σ d_i θ̇_i² dt (and without damping energy is kept), while the robot's momentum stays zero."""
    robot = build_robot("dual")
    if not damped:
        robot = replace(robot, drives=tuple(replace(dr, damping_nms=0.0) for dr in robot.drives))
    plant = Plant(robot)
    plant.reset(joint_rates=np.full(12, 0.2))
    d = np.array([robot.drives[i % 6].damping_nms for i in range(12)])
    e0 = kinetic_energy(plant)
    power = [float(d @ plant.joint_rates() ** 2)]
    for p in lockstep(plant, lambda t: None, 3.0, every_ms=1):
        power.append(float(d @ p.joint_rates() ** 2))
        if len(power) % 100 == 0:
            assert np.linalg.norm(p.linear_momentum()) < 1e-9
            assert np.linalg.norm(p.angular_momentum()) < 1e-9
    dissipated = (sum(power) - 0.5 * (power[0] + power[-1])) * 1e-3  # trapezoid rule
    np.testing.assert_allclose(e0 - kinetic_energy(plant), dissipated, rtol=1e-5, atol=1e-9)
    assert dissipated > (0.1 * e0 if damped else -1.0)


def test_armature_adds_rotor_inertia_only_on_the_joint_diagonal():
    """MuJoCo's armature gear²·J_rotor is on M's joint diagonal only: no coupling to the base, so it cannot carry
    momentum (a real rotor's gyroscopic coupling to the base is not modelled)."""
    robot = build_robot("dual")
    no_rotor = replace(robot, drives=tuple(replace(dr, rotor_inertia_kgm2=0.0) for dr in robot.drives))
    mats = []
    for r in (robot, no_rotor):
        plant = Plant(r)
        mujoco.mj_forward(plant.model, plant.data)
        M = np.zeros((plant.model.nv, plant.model.nv))
        mujoco.mj_fullM(plant.model, plant.data, M)
        mats.append(M)
    diff = mats[0] - mats[1]
    ix = Plant(robot).index
    expected = np.zeros(diff.shape[0])
    expected[ix.joint_qvel] = [robot.drives[i % 6].armature for i in range(12)]
    np.testing.assert_allclose(np.diag(diff), expected, rtol=1e-12)
    np.testing.assert_allclose(diff - np.diag(np.diag(diff)), 0.0, atol=1e-12)
    assert expected[ix.joint_qvel].min() > 0.09


def test_reaction_wheel_torque_turns_the_base_the_other_way():
    """A wheel motor torque is internal: the wheel spins up, the base counter-rotates, momentum stays zero."""
    plant = Plant(build_robot("dual"))

    def spin_z(_t: float) -> None:
        plant.wheel_wires[2].write_torque(0.5)  # below the wheel's 0.8 N·m limit

    for p in lockstep(plant, spin_z, 1.0, every_ms=100):
        assert np.linalg.norm(p.angular_momentum()) < 1e-9
    w_wheel = plant.wheel_speeds()[2]
    w_base = plant.state.base_body_rate()[2]
    assert w_wheel == pytest.approx(0.5 / plant.robot.wheel_inertia, rel=0.02)  # ≈ τ t / J_w (base is heavy)
    assert w_base < 0 and abs(w_base) < 1e-3 * w_wheel


def test_target_drifts_at_its_constant_velocity():
    """The free target moves at its linear velocity, and an angular velocity along a principal axis stays constant.

    The run's ω (params.TARGET_ANGULAR_VELOCITY_DEG) is not along a principal axis, so it precesses (Euler's
    equations); this test turns the target about its z axis instead, at 0.5°/s.
    """
    robot = build_robot("dual")
    plant = Plant(robot.with_target_velocity(robot.target.linear_velocity, np.deg2rad([0.0, 0.0, 0.5])))
    tgt = plant.robot.target
    plant.advance(5000 * MS)
    r_t, A_t = plant.state.target_pose()
    np.testing.assert_allclose(r_t, tgt.position + 5.0 * tgt.linear_velocity, atol=1e-9)
    b = plant.index.target_body
    w_world = A_t @ plant.data.qvel[plant.index.target_qvel + 3 : plant.index.target_qvel + 6]
    np.testing.assert_allclose(w_world, tgt.angular_velocity, atol=1e-12)
    assert b >= 0 and np.linalg.norm(tgt.linear_velocity) > 0


class HoldStill:
    """PD holding the joints where they are (what a JC does when the capture closes the gripper)."""

    def __init__(self, plant: Plant) -> None:
        self.plant = plant
        self.hold = plant.joint_angles()

    def __call__(self, _t: float) -> None:
        for i, wire in enumerate(self.plant.joint_wires):
            q, qd = wire.read_encoder()
            wire.write_torque(KP[i] * (self.hold[i] - q) - KD[i] * qd)


def test_closing_the_gripper_holds_the_current_relative_pose():
    """close_gripper welds EE and handle where they are (zero constraint error, nothing jumps) and they stay so;
    the target's momentum flows into the robot while the whole system's momentum is kept.

    MuJoCo applies the weld force at the two bodies' anchor points, which part by the weld's small violation, so
    angular momentum is kept only to |violation| × |force| (≈ 2e-6 N·m·s for a capture at the target's 11 mm/s
    drift with the 5 ms weld); linear momentum is kept exactly.
    """
    plant = Plant(build_robot("dual"))
    hold = HoldStill(plant)
    for _ in lockstep(plant, hold, 0.5, every_ms=500):
        pass
    r_eh0, A_eh0 = plant.handle_in_ee("a")
    P0 = plant.linear_momentum(include_target=True)
    L0 = plant.angular_momentum(include_target=True)
    plant.close_gripper("a")
    assert plant.gripper_closed("a") and not plant.gripper_closed("b")
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    rows = d.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    assert rows.sum() == 6 and np.abs(d.efc_pos[rows]).max() < 1e-12
    worst = np.zeros(3)
    for p in lockstep(plant, hold, 3.0, every_ms=10):
        r_eh, A_eh = p.handle_in_ee("a")
        worst = np.maximum(worst, [np.linalg.norm(r_eh - r_eh0), np.abs(A_eh - A_eh0).max(),
                                   np.linalg.norm(p.angular_momentum(include_target=True) - L0)])
        np.testing.assert_allclose(p.linear_momentum(include_target=True), P0, rtol=0, atol=1e-6)
    assert worst[0] < 1e-4 and worst[1] < 1e-4, worst
    assert worst[2] < 1e-5, worst
    assert np.linalg.norm(plant.linear_momentum()) > 1.0  # the robot now carries part of the target's momentum
    plant.open_gripper("a")
    assert not plant.gripper_closed("a")


def test_gripper_wire_closes_at_the_next_latch():
    plant = Plant(build_robot("dual"))
    wire = plant.gripper_wires["b"]
    wire.command(True)
    assert not plant.gripper_closed("b") and not wire.is_closed()
    plant.latch()
    assert plant.gripper_closed("b") and wire.is_closed()
    wire.command(False)
    plant.latch()
    assert not wire.is_closed()
    with pytest.raises(ValueError, match="bool"):
        wire.command("yes")  # type: ignore[arg-type]
