"""The numpy robot model: parameters, FK at Θ0, momentum identities and the virtual-link equations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from dualarm_hil.robot.kinematics import ee_velocity, jacobian_manipulator, robot_fk
from dualarm_hil.robot.momentum import base_velocity, generalized_jacobian, momentum, system_momentum
from dualarm_hil.robot.params import BASE_INERTIA, LINKS, build_robot
from dualarm_hil.robot.rotations import rotation_angle
from dualarm_hil.robot.summary import model_summary
from dualarm_hil.robot.virtual_links import ee_position_virtual, virtual_chains, virtual_jacobians


def random_state(rng: np.random.Generator):
    r0 = rng.normal(scale=0.3, size=3)
    A0 = Rotation.random(random_state=int(rng.integers(1 << 31))).as_matrix()
    theta = rng.uniform(-np.pi, np.pi, 12)
    return r0, A0, theta


@pytest.fixture(params=["dual", "balance"])
def robot(request):
    return build_robot(request.param)


def test_table_ii_masses_and_total():
    r = build_robot("dual")
    assert [link.mass for link in LINKS] == [13, 10, 13, 10, 13, 12]
    assert r.total_mass == pytest.approx(1000 + 2 * 71)


def test_every_inertia_tensor_is_physical():
    """Positive definite and principal moments obey the triangle inequality (both readings of I_yx… do)."""
    for tensor in [BASE_INERTIA] + [link.inertia for link in LINKS]:
        principal = np.linalg.eigvalsh(tensor)
        assert principal.min() > 0
        assert principal[0] + principal[1] >= principal[2] - 1e-12


def homogeneous_chain_ee(arm, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The EE pose by 4×4 homogeneous transforms, written here from the parameters alone (not robot_fk's walk):
    T = Trans(b_0) · Π_i [Rot(C_i) · Rot(k̂_i, θ_i) · Trans(a_i + b_i)] · Rot(C_E), base at the origin."""
    def rot(R: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = R
        return T

    def trans(v: np.ndarray) -> np.ndarray:
        T = np.eye(4)
        T[:3, 3] = v
        return T

    T = trans(np.asarray(arm.mount_position))
    for C, axis, link, q in zip(arm.joint_rotations, arm.joint_axes, arm.links, theta, strict=True):
        k = np.asarray(axis, float) / np.linalg.norm(axis)
        T = T @ rot(np.asarray(C)) @ rot(Rotation.from_rotvec(k * q).as_matrix()) @ trans(np.add(link.a, link.b))
    T = T @ rot(np.asarray(arm.ee_rotation))
    return T[:3, 3], T[:3, :3]


@pytest.mark.parametrize("case", ["dual", "balance"])
def test_fk_at_theta0_equals_an_independent_homogeneous_transform_chain(case):
    r = build_robot(case)
    s = model_summary(r)
    for j, k in enumerate(("a", "b")):
        p_e, A_e = homogeneous_chain_ee(r.arms[k], r.theta0[6 * j : 6 * j + 6])
        np.testing.assert_allclose(s["arms"][k]["ee_position_m"], p_e, atol=1e-12)
        # the handle's pose relative to the EE (what the camera sees), from the same independent pose
        r_eh = A_e.T @ (r.target.handle_positions[k] - p_e)
        assert s["arms"][k]["handle_distance_m"] == pytest.approx(float(np.linalg.norm(r_eh)), abs=1e-12)
        A_h = Rotation.from_euler("ZYX", r.target.handle_euler_zyx_rad[k]).as_matrix()
        angle = np.degrees(Rotation.from_matrix(A_e.T @ A_h).magnitude())
        assert s["arms"][k]["handle_relative_angle_deg"] == pytest.approx(angle, abs=1e-9)


def test_fk_at_theta0_gives_documented_ee_poses():
    """docs/robot-model.md's figures (a regression pin of the reconstructed arm: the paper gives no EE pose)."""
    s = model_summary(build_robot("dual"))
    np.testing.assert_allclose(s["arms"]["a"]["ee_position_m"], [2.1474, 0.3106, 0.3550], atol=1e-4)
    np.testing.assert_allclose(s["arms"]["b"]["ee_position_m"], [2.1474, 0.3570, -0.4014], atol=1e-4)
    assert s["arms"]["a"]["handle_distance_m"] == pytest.approx(0.0462, abs=1e-4)
    assert s["arms"]["b"]["handle_distance_m"] == pytest.approx(0.0570, abs=1e-4)
    assert s["arms"]["a"]["handle_relative_angle_deg"] == pytest.approx(47.02, abs=0.01)
    assert s["arms"]["b"]["handle_relative_angle_deg"] == pytest.approx(80.95, abs=0.01)


def test_balance_case_mounts_arm_b_centrosymmetrically():
    r = build_robot("balance")
    np.testing.assert_allclose(r.arms["b"].mount_position, -r.arms["a"].mount_position)


def test_joint_axes_have_the_puma_pattern_at_theta0():
    r = build_robot("dual")
    fk = robot_fk(r, np.zeros(3), np.eye(3), r.theta0).arms["a"]
    k = fk.k
    assert abs(k[0] @ k[1]) < 1e-12 and abs(abs(k[1] @ k[2]) - 1) < 1e-12
    assert all(abs(k[i] @ k[i + 1]) < 1e-12 for i in (2, 3, 4))
    assert np.linalg.svd(jacobian_manipulator(fk), compute_uv=False)[-1] > 0.1


def test_H_s_is_nonsingular_over_random_configurations(robot):
    rng = np.random.default_rng(7)
    for _ in range(200):
        r0, A0, theta = random_state(rng)
        mom = momentum(robot, robot_fk(robot, r0, A0, theta))
        assert np.linalg.cond(mom.H_s) < 1e3
        assert np.all(np.linalg.eigvalsh(mom.H_s) > 0)


def test_eq30_base_velocity_zeroes_system_momentum(robot):
    """Eq. (30)'s [v_0; ω_0] makes P = 0 and L_0 = 0 in Eq. (12)."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        r0, A0, theta = random_state(rng)
        mom = momentum(robot, robot_fk(robot, r0, A0, theta))
        dtheta = rng.normal(size=12)
        xb = base_velocity(mom, dtheta)
        np.testing.assert_allclose(system_momentum(mom, xb[:3], xb[3:], dtheta, 6), 0, atol=1e-10)


def test_gjm_maps_joint_rates_to_ee_velocities_under_zero_momentum(robot):
    """Eq. (34) equals Eq. (4) with the base velocity of Eq. (30)."""
    rng = np.random.default_rng(4)
    for _ in range(50):
        r0, A0, theta = random_state(rng)
        fk = robot_fk(robot, r0, A0, theta)
        mom = momentum(robot, fk)
        dtheta = rng.normal(size=12)
        xb = base_velocity(mom, dtheta)
        direct = np.concatenate([
            ee_velocity(fk.arms["a"], r0, xb[:3], xb[3:], dtheta[:6]),
            ee_velocity(fk.arms["b"], r0, xb[:3], xb[3:], dtheta[6:]),
        ])
        np.testing.assert_allclose(generalized_jacobian(robot, fk, mom) @ dtheta, direct, atol=1e-10)


def test_virtual_links_reach_the_end_effectors(robot):
    """Eqs. (39)–(40): r_g plus the virtual chain lands exactly on p_e."""
    rng = np.random.default_rng(5)
    for _ in range(50):
        r0, A0, theta = random_state(rng)
        fk = robot_fk(robot, r0, A0, theta)
        ch = virtual_chains(robot, fk)
        for k in "ab":
            np.testing.assert_allclose(ee_position_virtual(fk, ch, k), fk.arms[k].p_e, atol=1e-12)


def test_eq51_gives_ee_velocity_for_any_base_rate_when_linear_momentum_is_zero(robot):
    """Eqs. (51)/(55) only need P = 0: ω_0 is free (L ≠ 0 allowed)."""
    rng = np.random.default_rng(6)
    for _ in range(50):
        r0, A0, theta = random_state(rng)
        fk = robot_fk(robot, r0, A0, theta)
        mom = momentum(robot, fk)
        ch = virtual_chains(robot, fk)
        dtheta, w0 = rng.normal(size=12), rng.normal(size=3)
        # v_0 from P = 0 (first rows of Eq. 12)
        v0 = -(mom.H_b[:3, 3:] @ w0 + mom.J_Tw["a"] @ dtheta[:6] + mom.J_Tw["b"] @ dtheta[6:]) / mom.M
        for k, own, other in (("a", dtheta[:6], dtheta[6:]), ("b", dtheta[6:], dtheta[:6])):
            vj = virtual_jacobians(fk, ch, k)
            xe = vj.J_b_hat @ w0 + vj.J_m_hat @ own + vj.J_m_breve @ other
            np.testing.assert_allclose(xe, ee_velocity(fk.arms[k], r0, v0, w0, own), atol=1e-10)


def test_eq76_holds_only_across_the_half_turn_axis_in_case_b():
    """Eq. (77) keeps M_a r_Σ^a + M_b r_Σ^b constant in x and z but not in y (see docs/robot-model.md)."""
    r = build_robot("balance")
    rng = np.random.default_rng(8)
    sums = []
    for _ in range(100):
        th = r.theta0[:6] + rng.uniform(-0.5, 0.5, 6)
        fk = robot_fk(r, np.zeros(3), np.eye(3), np.concatenate([th, th]))
        sums.append(sum(np.array([l.mass for l in LINKS]) @ fk.arms[k].r for k in "ab"))
    sums = np.array(sums)
    spread = sums.max(axis=0) - sums.min(axis=0)
    assert spread[0] < 1e-12 and spread[2] < 1e-12
    assert spread[1] > 1e-2


def test_rotation_angle_of_identity_is_zero():
    assert rotation_angle(np.eye(3)) == 0.0


def test_eq76_holds_exactly_with_the_mirrored_balance_arm():
    """A point-reflected (mirror-image) arm-b keeps M_a r_Σ^a + M_b r_Σ^b fixed; the angular momenta add."""
    r = build_robot("balance", balance_arm="mirrored")
    rng = np.random.default_rng(9)
    masses = np.array([l.mass for l in LINKS])
    sums = []
    for _ in range(50):
        th = r.theta0[:6] + rng.uniform(-0.5, 0.5, 6)
        fk = robot_fk(r, np.zeros(3), np.eye(3), np.concatenate([th, th]))
        sums.append(sum(masses @ fk.arms[k].r for k in "ab"))
    np.testing.assert_allclose(np.ptp(np.array(sums), axis=0), 0, atol=1e-12)
    mom = momentum(r, fk)
    d = rng.normal(size=6)
    np.testing.assert_allclose(mom.H_theta["b"] @ d, mom.H_theta["a"] @ d, atol=1e-12)


def test_unknown_balance_arm_is_rejected():
    with pytest.raises(ValueError, match="balance arm"):
        build_robot("balance", balance_arm="twisted")


def test_fast_rotvec_maps_agree_with_scipy():
    from dualarm_hil.robot.rotations import matrix_from_rotvec, rotvec_from_matrix

    rng = np.random.default_rng(11)
    for v in [np.zeros(3), np.array([1e-9, 0, 0]), np.array([0, 0, np.pi - 1e-8]), *rng.normal(size=(50, 3))]:
        np.testing.assert_allclose(matrix_from_rotvec(v), Rotation.from_rotvec(v).as_matrix(), atol=1e-12)
        A = Rotation.from_rotvec(v).as_matrix()
        np.testing.assert_allclose(matrix_from_rotvec(rotvec_from_matrix(A)), A, atol=1e-9)


def test_translated_fk_equals_a_second_walk_from_the_moved_base():
    from dualarm_hil.robot.kinematics import robot_fk, translated
    from dualarm_hil.robot.params import build_robot
    from dualarm_hil.robot.rotations import matrix_from_euler_zyx

    rng = np.random.default_rng(5)
    for case in ("dual", "balance"):
        robot = build_robot(case)
        theta = rng.uniform(-1.0, 1.0, 12)
        A0 = matrix_from_euler_zyx(rng.uniform(-0.3, 0.3, 3))
        r0, d = rng.normal(size=3), rng.normal(size=3)
        moved, direct = translated(robot_fk(robot, r0, A0, theta), d), robot_fk(robot, r0 + d, A0, theta)
        np.testing.assert_allclose(moved.r0, direct.r0, atol=1e-14)
        np.testing.assert_allclose(moved.r_g, direct.r_g, atol=1e-12)
        for k in ("a", "b"):
            for field in ("A", "k", "p", "r", "p_e", "A_e", "a", "b", "b0", "inertia"):
                np.testing.assert_allclose(getattr(moved.arms[k], field), getattr(direct.arms[k], field), atol=1e-12)
        np.testing.assert_allclose(moved.stack.p, direct.stack.p, atol=1e-12)
        np.testing.assert_allclose(moved.stack.r, direct.stack.r, atol=1e-12)
