"""The plant behind shared-memory wires: drives taken, samples published, the sensor mirror, a followed joint."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_hil.bus import Codec
from dualarm_hil.realtime.follow import TelemetryFollower
from dualarm_hil.realtime.plant_host import PlantHost, StateMirror, StateSampler, block_for_plant, replay_rows
from dualarm_hil.realtime.shm_wires import JOINTS
from dualarm_hil.system.assembly import build_system
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.recorder import COLUMNS, Recorder

MS = 1_000_000


@pytest.fixture(scope="module")
def systems():
    """Two assemblies of one config: one stepped as the plant, one as a sensor process's spare model."""
    cfg = RunConfig(camera_position_noise_m=0.0, camera_angle_noise_deg=0.0, star_sensor_noise_deg=0.0,
                    gyro_noise_rad_s=0.0)
    return build_system(cfg), build_system(cfg)


@pytest.fixture
def host(systems):
    plant_sys, _ = systems
    plant_sys.plant.reset()
    block = block_for_plant(plant_sys.plant)
    yield PlantHost(plant_sys.plant, block), block
    block.close()


def test_initial_samples_are_published_before_the_first_step(host):
    h, block = host
    seq, (angle, rate, t) = block.joint_sensor[0].read()
    assert seq == 1 and t == 0
    assert angle == pytest.approx(h.plant.robot.theta0[0], abs=1e-5) and rate == 0.0
    assert block.state.read()[0] == 1


def test_a_torque_in_shared_memory_reaches_the_motor_from_the_next_latch(host):
    h, block = host
    i = JOINTS.index("A4")
    block.joint_drive[i].write(3.5, 0)
    h.step(1 * MS, [])
    act = h.plant.index.joint_actuators[i]
    assert h.plant.data.ctrl[act] == 3.5
    block.joint_drive[i].write(500.0, 0)  # beyond the drive's limit: the plant's own wire saturates it
    h.step(2 * MS, [])
    assert h.plant.data.ctrl[act] == h.plant.joint_wires[i].torque_limit_nm
    seq, (_a, _r, t) = block.joint_sensor[i].read()
    assert seq == 3 and t == 2 * MS


def test_a_gripper_command_in_shared_memory_closes_the_gripper_and_reports_it(host):
    h, block = host
    block.gripper_drive[0].write(1, 0)
    h.step(1 * MS, [])
    assert h.plant.gripper_closed("a") and not h.plant.gripper_closed("b")
    assert block.gripper_sensor[0].read()[1][0] == 1


def test_the_sensor_mirror_gives_a_spare_plant_the_published_state_on_sync(host, systems):
    h, block = host
    _, spare = systems
    block.joint_drive[0].write(20.0, 0)
    for k in range(1, 51):
        h.step(k * MS, [])
    import can

    sync_id = Codec().frame_id("SYNC")
    mirror = StateMirror(spare.plant, block, sync_id=sync_id)  # takes the state published so far
    pub = spare.plant.published
    assert pub.t_ns == 50 * MS
    h.step(51 * MS, [])
    mirror.step(51 * MS, [])
    assert pub.t_ns == 50 * MS  # no SYNC, no new sample: every sensor of a cycle sees one state
    mirror.step(52 * MS, [can.Message(arbitration_id=sync_id, data=bytes(8), is_extended_id=False)])
    assert pub.t_ns == 51 * MS
    assert np.allclose(pub.data.qpos, h.plant.data.qpos)
    r_live, _ = h.plant.state.handle_in_ee("a")
    r_cam = spare.plant.cameras["a"].read().position_m  # noise off: the camera sees the plant's state
    assert np.allclose(r_cam, r_live, atol=1e-12)


def test_raw_samples_replay_into_the_lockstep_recorder_columns(host, systems):
    h, block = host
    _, spare = systems
    sampler = StateSampler(h.plant, period_ns=10 * MS)
    block.joint_drive[2].write(5.0, 0)
    direct = []
    for k in range(1, 31):
        if k % 10 == 0:
            sampler.step(k * MS, [])
            direct.append(Recorder(h.plant).sample(k * MS))
        h.step(k * MS, [])
    table = replay_rows(spare.plant, sampler.table())
    assert table.shape == (3, len(COLUMNS))
    assert np.allclose(table, np.array(direct), rtol=1e-12, atol=1e-12)


def test_a_followed_joint_tracks_the_boards_telemetry_and_momentum_is_kept(systems):
    plant_sys, _ = systems
    plant = plant_sys.plant
    plant.reset()
    block = block_for_plant(plant)
    try:
        follower = TelemetryFollower(plant, ["A2"])
        h = PlantHost(plant, block, follower=follower)
        assert h.can_node and h.followed == {JOINTS.index("A2")}
        board = Codec(node="JC_A2")
        i = JOINTS.index("A2")
        q0 = float(plant.joint_angles()[i])
        target = q0 + 0.02
        block.joint_drive[i].write(50.0, 0)  # ignored: a followed joint takes no torque from its wire
        for k in range(1, 1501):
            rx = []
            if k % 5 == 0:  # the board streams telemetry every 5 ms: angle ramping to the target
                q = q0 + min(k / 1000.0, 1.0) * 0.02
                rx.append(board.encode("JC_TLM_A2", {"Angle": q, "Rate": 0.02 if k < 1000 else 0.0, "Torque": 0.0,
                                                     "State": 2, "FaultWatchdog": 0, "FaultE2E": 0,
                                                     "FaultSetpoint": 0, "FaultTorqueSat": 0, "FaultTracking": 0,
                                                     "FaultEStop": 0, "FaultEncoder": 0, "Alive": k % 16},
                                        timestamp=k / 1000))
            h.step(k * MS, rx)
        assert follower.frames == 300
        assert plant.joint_angles()[i] == pytest.approx(target, abs=2e-4)
        assert np.linalg.norm(plant.linear_momentum(include_target=False)) < 1e-9
    finally:
        block.close()
    with pytest.raises(ValueError, match="joints to follow"):
        TelemetryFollower(plant, ["Z9"])
