"""Every implementation of a `dualarm_hil.wires` protocol behaves as the protocol says, not only in its shape.

The joint, wheel and gripper wires are checked on both sides the nodes can be handed: the plant's latched wires
(lockstep: an instant is ``advance`` then ``latch``) and the shared-memory wires behind a `PlantHost` (real time:
an instant is the host's step). The sensor wires are checked on the plant itself and on a sensor process's spare
plant fed by a `StateMirror`. A write must be what the plant applies from the next instant on; a read must be the
state of the last instant, whatever the physics did since.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np
import pytest

from dualarm_hil.plant import Plant
from dualarm_hil.plant.wires import quantise_angle, quantise_rate
from dualarm_hil.realtime.plant_host import PlantHost, StateMirror, block_for_plant
from dualarm_hil.realtime.shm_wires import SharedGripperWire, SharedJointWire, SharedWheelWire
from dualarm_hil.robot.params import ARMS, build_robot
from dualarm_hil.robot.rotations import euler_zyx_from_matrix
from dualarm_hil.wires import CameraWire, GripperWire, GyroWire, JointWire, StarSensorWire, WheelWire
from firmware_sim import SingleJointRig

MS = 1_000_000
JOINT = 3  # A4
WHEEL = 2  # z


class Rig:
    """A plant and one kind of wires to it; ``instant()`` moves 1 ms on as an executor would, latching the wires."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.plant = plant = Plant(build_robot("dual"))
        self.t_ns = 0
        self.sensor_plant = plant  # whose star sensor, gyro and cameras the sensor nodes read
        self.block = None
        self.joints: Sequence[JointWire]
        self.wheels: Sequence[WheelWire]
        self.grippers: Sequence[GripperWire]
        if kind == "lockstep":
            self.joints, self.wheels = plant.joint_wires, plant.wheel_wires
            self.grippers = [plant.gripper_wires[k] for k in ARMS]
            return
        self.block = block = block_for_plant(plant)
        self.host = PlantHost(plant, block)
        self.sensor_plant = Plant(build_robot("dual"))
        self.mirror = StateMirror(self.sensor_plant, block)

        def now() -> int:
            return self.t_ns

        self.joints = [SharedJointWire(block, i, now) for i in range(len(plant.joint_wires))]
        self.wheels = [SharedWheelWire(block, j, now) for j in range(len(plant.wheel_wires))]
        self.grippers = [SharedGripperWire(block, k, now) for k in range(len(ARMS))]

    def instant(self, n: int = 1) -> None:
        """``n`` plant periods: advance, take the writes, latch (and, in real time, publish and mirror)."""
        for _ in range(n):
            self.t_ns = self.plant.t_ns + MS
            if self.block is None:
                self.plant.advance(self.t_ns)
                self.plant.latch()
            else:
                self.host.step(self.t_ns, [])
                self.mirror.refresh()

    def close(self) -> None:
        if self.block is not None:
            self.block.close()


@pytest.fixture(params=["lockstep", "shm"])
def rig(request: pytest.FixtureRequest) -> Iterator[Rig]:
    r = Rig(request.param)
    yield r
    r.close()


def test_every_implementation_has_its_protocols_shape(rig: Rig) -> None:
    assert all(isinstance(w, JointWire) for w in rig.joints)
    assert all(isinstance(w, WheelWire) for w in rig.wheels)
    assert all(isinstance(w, GripperWire) for w in rig.grippers)
    sp = rig.sensor_plant
    assert isinstance(sp.star_sensor, StarSensorWire) and isinstance(sp.gyro, GyroWire)
    assert all(isinstance(sp.cameras[k], CameraWire) and sp.cameras[k].arm == k for k in ARMS)
    assert isinstance(SingleJointRig(), JointWire)


def test_a_joint_torque_written_is_the_one_the_plant_applies_from_the_next_instant(rig: Rig) -> None:
    plant, wire = rig.plant, rig.joints[JOINT]
    force = plant.data.actuator_force
    act = plant.index.joint_actuators[JOINT]
    wire.write_torque(2.5)
    rig.instant()
    assert force[act] == 0.0  # the physics up to this instant ran with the torque latched before the write
    rig.instant()
    assert force[act] == 2.5
    wire.write_torque(-1.5)
    rig.instant()
    assert force[act] == 2.5
    rig.instant()
    assert force[act] == -1.5
    limit = plant.robot.drives[JOINT].torque_limit_nm
    wire.write_torque(10 * limit)
    rig.instant(2)
    assert force[act] == limit  # saturated at the drive's limit
    assert all(force[a] == 0.0 for i, a in enumerate(plant.index.joint_actuators) if i != JOINT)
    with pytest.raises(ValueError, match="finite"):
        wire.write_torque(float("nan"))


def test_the_encoder_reads_the_joint_at_the_last_instant_in_whole_counts(rig: Rig) -> None:
    plant, wire = rig.plant, rig.joints[JOINT]
    wire.write_torque(20.0)
    rig.instant(30)
    q, v = plant.joint_angles()[JOINT], plant.joint_rates()[JOINT]
    cpr = plant.robot.drives[JOINT].encoder_counts_per_rev
    expected = (quantise_angle(q, cpr), quantise_rate(v, cpr))
    assert abs(v) > 0.01 and abs(q - plant.robot.theta0[JOINT]) > 1e-4  # the joint did move
    reading = wire.read_encoder()
    assert reading == expected and all(type(x) is float for x in reading)
    plant.advance(plant.t_ns + 10 * MS)  # the physics moves on without an instant: the encoder keeps its sample
    assert plant.joint_angles()[JOINT] != q
    assert wire.read_encoder() == expected


def test_a_wheel_torque_is_applied_and_its_speed_read_at_the_last_instant(rig: Rig) -> None:
    plant, wire = rig.plant, rig.wheels[WHEEL]
    act = plant.index.wheel_actuators[WHEEL]
    wire.write_torque(0.05)
    rig.instant()
    assert plant.data.actuator_force[act] == 0.0
    rig.instant(20)
    assert plant.data.actuator_force[act] == 0.05
    speed = float(plant.wheel_speeds()[WHEEL])
    assert speed > 0.0
    assert wire.read_speed() == speed
    plant.advance(plant.t_ns + 10 * MS)
    assert float(plant.wheel_speeds()[WHEEL]) != speed and wire.read_speed() == speed
    wire.write_torque(-1e3)
    rig.instant(2)
    assert plant.data.actuator_force[act] == -plant.robot.wheel_torque_limit_nm


def test_a_gripper_command_shows_in_the_plants_gripper_state_from_the_next_instant(rig: Rig) -> None:
    plant, wire = rig.plant, rig.grippers[0]
    wire.command(True)
    assert not wire.is_closed() and not plant.gripper_closed("a")
    rig.instant()
    assert plant.gripper_closed("a") and wire.is_closed()
    assert plant.closed_at["a"][0] == rig.t_ns and not plant.gripper_closed("b") and not rig.grippers[1].is_closed()
    wire.command(False)
    assert wire.is_closed()
    rig.instant()
    assert not plant.gripper_closed("a") and not wire.is_closed()
    with pytest.raises(ValueError, match="bool"):
        wire.command(1)  # type: ignore[arg-type]


def test_the_sensor_wires_read_the_state_of_the_last_instant_stamped_with_its_time(rig: Rig) -> None:
    plant = rig.plant
    for w in rig.joints:
        w.write_torque(10.0)
    rig.instant(30)
    t = rig.t_ns
    attitude = euler_zyx_from_matrix(plant.state.base_attitude())
    rate = plant.state.base_body_rate().copy()
    handles = {k: tuple(x.copy() for x in plant.handle_in_ee(k)) for k in ARMS}
    assert np.linalg.norm(rate) > 1e-4  # the arms' torques turned the base
    plant.advance(t + 10 * MS)  # the physics moves on without an instant: the sensors keep the last instant's state
    assert not np.allclose(plant.state.base_body_rate(), rate, rtol=0, atol=1e-9)
    sp = rig.sensor_plant
    att, gyro = sp.star_sensor.read(), sp.gyro.read()
    assert att.t_ns == gyro.t_ns == t
    np.testing.assert_allclose(att.euler_zyx_rad, attitude, rtol=0, atol=1e-12)
    np.testing.assert_allclose(gyro.body_rate_rad_s, rate, rtol=0, atol=1e-12)
    for k in ARMS:
        cam = sp.cameras[k].read()
        r_eh, A_eh = handles[k]
        assert (cam.t_ns, cam.arm) == (t, k)
        np.testing.assert_allclose(cam.position_m, r_eh, rtol=0, atol=1e-12)
        np.testing.assert_allclose(cam.euler_zyx_rad, euler_zyx_from_matrix(A_eh), rtol=0, atol=1e-12)
