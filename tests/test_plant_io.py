"""The plant's I/O: latched joint/wheel wires, encoder quantisation, time stepping, the Component contract, sensors."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_hil.component import Component
from dualarm_hil.plant import Plant, SensorNoise
from dualarm_hil.plant.wires import quantise_angle
from dualarm_hil.robot.params import ARMS, build_robot
from dualarm_hil.robot.rotations import euler_zyx_from_matrix, matrix_from_euler_zyx
from dualarm_hil.robot.summary import model_summary
from dualarm_hil.wires import JointWire

MS = 1_000_000


@pytest.fixture
def plant() -> Plant:
    return Plant(build_robot("dual"))


def test_plant_is_a_component_stepping_to_the_given_time(plant: Plant):
    assert isinstance(plant, Component)
    assert (plant.name, plant.period_ns, plant.phase_ns) == ("plant", MS, 0)
    assert plant.step(3 * MS, []) == []
    assert plant.t_ns == 3 * MS
    assert plant.step(3 * MS, []) == [] and plant.t_ns == 3 * MS  # same instant: nothing to do


def test_advance_rejects_backwards_off_grid_and_float_times(plant: Plant):
    plant.advance(2 * MS)
    with pytest.raises(ValueError, match="backwards"):
        plant.advance(MS)
    with pytest.raises(ValueError, match="grid"):
        plant.advance(2 * MS + 1)
    with pytest.raises(ValueError, match="integer"):
        plant.advance(0.003)  # type: ignore[arg-type]


def test_timestep_must_divide_the_period():
    with pytest.raises(ValueError, match="multiple"):
        Plant(build_robot("dual"), timestep=3e-4)
    p = Plant(build_robot("dual"), timestep=2.5e-4)
    p.advance(MS)
    assert p.data.time == pytest.approx(1e-3)


def test_joint_wires_are_joint_wires_in_arm_order(plant: Plant):
    assert len(plant.joint_wires) == 12
    assert all(isinstance(w, JointWire) for w in plant.joint_wires)
    assert plant.joint_wire("b", 1) is plant.joint_wires[6]
    assert (plant.joint_wire("a", 6).arm, plant.joint_wire("a", 6).joint) == ("a", 5)
    with pytest.raises(ValueError, match="no joint"):
        plant.joint_wire("c", 1)
    with pytest.raises(ValueError, match="no joint"):
        plant.joint_wire("a", 7)


def test_encoder_reads_the_latched_quantised_sample(plant: Plant):
    wire = plant.joint_wire("a", 2)
    cpr = wire.counts_per_rev
    q0, _ = wire.read_encoder()
    assert q0 == quantise_angle(plant.robot.theta0[1], cpr)
    assert abs(q0 - plant.robot.theta0[1]) <= np.pi / cpr
    counts = q0 / (2 * np.pi / cpr)
    assert counts == pytest.approx(round(counts), abs=1e-6)
    wire.write_torque(50.0)
    plant.latch()
    plant.advance(100 * MS)
    assert wire.read_encoder() == (q0, 0.0)  # not latched yet: still the old sample
    plant.latch()
    q1, qd1 = wire.read_encoder()
    live_q, live_qd = plant.joint_angles()[1], plant.joint_rates()[1]
    assert q1 != q0 and abs(q1 - live_q) <= np.pi / cpr and abs(qd1 - live_qd) <= np.pi / cpr


def test_torque_acts_only_from_the_next_latch():
    a, b = Plant(build_robot("dual")), Plant(build_robot("dual"))
    a.joint_wires[0].write_torque(20.0)  # written, never latched
    a.advance(50 * MS)
    b.advance(50 * MS)
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    a.latch()
    a.advance(60 * MS)
    assert a.data.ctrl[a.index.joint_actuators[0]] == 20.0
    assert a.joint_rates()[0] > 1e-3


def test_write_torque_saturates_and_rejects_non_finite(plant: Plant):
    wire = plant.joint_wire("a", 4)
    wire.write_torque(1e6)
    wire.latch()
    assert plant._ctrl[plant.index.joint_actuators[3]] == wire.torque_limit_nm == plant.robot.drives[3].torque_limit_nm
    wire.write_torque(-1e6)
    plant.latch()
    assert plant._ctrl[plant.index.joint_actuators[3]] == -wire.torque_limit_nm
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="finite"):
            wire.write_torque(bad)
    wheel = plant.wheel_wires[0]
    wheel.write_torque(99.0)
    wheel.latch()
    assert plant._ctrl[plant.index.wheel_actuators[0]] == plant.robot.wheel_torque_limit_nm
    with pytest.raises(ValueError, match="finite"):
        wheel.write_torque(float("nan"))


def _run(read_before_step: bool) -> np.ndarray:
    """A PD joint loop in lockstep, stepping the controller before or after the plant at each instant."""
    plant = Plant(build_robot("dual"))
    target = plant.robot.theta0 + 0.05

    def control() -> None:
        for i, w in enumerate(plant.joint_wires):
            q, qd = w.read_encoder()
            w.write_torque(200.0 * (target[i] - q) - 40.0 * qd)

    for k in range(1, 301):
        if read_before_step:
            control()
            plant.step(k * MS, [])
        else:
            plant.step(k * MS, [])
            control()
        plant.latch()
    return plant.data.qpos.copy()


def test_lockstep_result_does_not_depend_on_component_order():
    """Latching makes each instant see the state as it was before it, whichever component steps first."""
    np.testing.assert_array_equal(_run(True), _run(False))


def test_wheel_wire_reads_the_latched_speed(plant: Plant):
    wheel = plant.wheel_wires[1]
    wheel.write_torque(1.0)
    plant.latch()
    plant.advance(200 * MS)
    assert wheel.read_speed() == 0.0
    wheel.latch()
    assert wheel.read_speed() == plant.wheel_speeds()[1] > 1.0


def test_reset_with_joint_rates_starts_the_robot_at_zero_momentum(plant: Plant):
    rng = np.random.default_rng(1)
    plant.advance(10 * MS)
    plant.reset(rng.uniform(-1, 1, 12), joint_rates=rng.normal(size=12), base_euler_zyx=np.array([0.1, 0.2, 0.3]))
    assert plant.t_ns == 0
    assert np.linalg.norm(plant.linear_momentum()) < 1e-10
    assert np.linalg.norm(plant.angular_momentum()) < 1e-10
    assert np.linalg.norm(plant.base_twist()[1]) > 1e-3
    np.testing.assert_allclose(plant.base_pose()[1], matrix_from_euler_zyx([0.1, 0.2, 0.3]), atol=1e-12)
    with pytest.raises(ValueError, match="theta0"):
        plant.reset(np.zeros(11))


# ---- sensors --------------------------------------------------------------------------------------------------


def test_sensors_read_the_published_state_with_its_time(plant: Plant):
    rng = np.random.default_rng(2)
    plant.reset(joint_rates=rng.normal(scale=0.3, size=12))
    plant.advance(40 * MS)
    plant.latch()
    star, gyro, cam = plant.star_sensor.read(), plant.gyro.read(), plant.cameras["a"].read()
    assert star.t_ns == gyro.t_ns == cam.t_ns == 40 * MS
    np.testing.assert_allclose(star.euler_zyx_rad, euler_zyx_from_matrix(plant.base_pose()[1]), atol=1e-12)
    np.testing.assert_allclose(gyro.body_rate_rad_s, plant.state.base_body_rate(), atol=1e-15)
    r_eh, A_eh = plant.handle_in_ee("a")
    np.testing.assert_allclose(cam.position_m, r_eh, atol=1e-12)
    np.testing.assert_allclose(matrix_from_euler_zyx(cam.euler_zyx_rad), A_eh, atol=1e-12)
    plant.advance(80 * MS)  # no latch: the sensors still see the instant-40 state
    assert plant.star_sensor.read().t_ns == 40 * MS
    np.testing.assert_array_equal(plant.cameras["a"].read().position_m, cam.position_m)


def test_cameras_at_theta0_see_the_documented_relative_poses(plant: Plant):
    """Hand-eye camera k reports Eq. (56) exactly as the numpy model summary has it at Θ0."""
    summary = model_summary(plant.robot)
    for k in ARMS:
        reading = plant.cameras[k].read()
        assert reading.t_ns == 0 and reading.arm == k
        np.testing.assert_allclose(reading.position_m, summary["arms"][k]["handle_relative_position_m"], atol=1e-9)
        np.testing.assert_allclose(
            np.rad2deg(reading.euler_zyx_rad), summary["arms"][k]["handle_relative_euler_zyx_deg"], atol=1e-7
        )


def _noisy(seed: int) -> Plant:
    noise = SensorNoise(star_sensor_rad=1e-4, gyro_rad_s=1e-5, camera_position_m=1e-3, camera_angle_rad=1e-3)
    return Plant(build_robot("dual"), rng=np.random.default_rng(seed), noise=noise)


def test_sensor_noise_is_seeded_and_has_the_given_spread():
    a, b, c = _noisy(11), _noisy(11), _noisy(12)
    exact = a.handle_in_ee("b")[0]
    samples = np.array([a.cameras["b"].read().position_m for _ in range(1500)])
    again = np.array([b.cameras["b"].read().position_m for _ in range(1500)])
    np.testing.assert_array_equal(samples, again)
    assert not np.array_equal(samples[0], c.cameras["b"].read().position_m)
    err = samples - exact
    assert np.abs(err.mean(axis=0)).max() < 1e-4
    np.testing.assert_allclose(err.std(axis=0), 1e-3, rtol=0.08)  # sample std of 1500 draws: ±1.8 % (1 sigma)
    rates = np.array([a.gyro.read().body_rate_rad_s for _ in range(1500)])
    np.testing.assert_allclose(rates.std(axis=0), 1e-5, rtol=0.08)
    A_true = a.base_pose()[1]
    angles = [
        np.linalg.norm(euler_zyx_from_matrix(A_true.T @ matrix_from_euler_zyx(a.star_sensor.read().euler_zyx_rad)))
        for _ in range(800)
    ]
    assert 0.5e-4 < np.mean(angles) < 3e-4  # |rotation vector| of a 3-axis N(0, σ²) has mean ≈ 1.6 σ


def test_noise_without_a_generator_or_negative_noise_is_refused():
    with pytest.raises(ValueError, match="rng"):
        Plant(build_robot("dual"), noise=SensorNoise(gyro_rad_s=1e-5))
    with pytest.raises(ValueError, match="non-negative"):
        SensorNoise(camera_position_m=-1.0)
