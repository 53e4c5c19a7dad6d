"""The shared-memory wires: seqlock halves, the JointWire over them, the block's life cycle, and a JC on them."""

from __future__ import annotations

import math
import multiprocessing
import time

import pytest

from dualarm_hil.bus import Codec
from dualarm_hil.realtime.shm import RECORD_SIZE, SharedBlockError, WireBlock
from dualarm_hil.realtime.shm_wires import JOINTS, SharedGripperWire, SharedJointWire, SharedWheelWire
from dualarm_hil.wires import JointWire
from firmware_sim import JCConfig, JointController, SingleJointRig, State

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops


@pytest.fixture
def block():
    b = WireBlock.create(None, joints=[(30.0 + i, 1 << 20) for i in range(12)], wheel_torque_limits=[2.0] * 3,
                         grippers=2, nq=29, nv=27)
    yield b
    b.close()


def test_a_half_reads_back_what_its_writer_wrote_with_its_sample_number(block):
    half = block.joint_sensor[4]
    assert half.read()[0] == 0
    assert half.write(0.5, -0.25, 1_000) == 1
    assert half.write(0.75, 0.125, 2_000) == 2
    assert half.read() == (2, (0.75, 0.125, 2_000))
    other = WireBlock.attach(block.name)
    try:
        assert other.joint_sensor[4].read() == (2, (0.75, 0.125, 2_000))
        assert other.joint_sensor[5].read()[0] == 0
    finally:
        other.close()


def test_joint_wire_is_a_jointwire_with_the_plants_ratings_and_nan_before_the_first_sample(block):
    wire = SharedJointWire(block, 2, lambda: 7)
    assert isinstance(wire, JointWire)
    assert (wire.torque_limit_nm, wire.counts_per_rev) == (32.0, 1 << 20)
    q, v = wire.read_encoder()
    assert math.isnan(q) and math.isnan(v)
    block.joint_sensor[2].write(1.25, -0.5, 3_000)
    assert wire.read_encoder() == (1.25, -0.5)
    assert wire.sample() == (1, 1.25, -0.5, 3_000)


def test_joint_wire_saturates_torque_at_the_limit_stamps_it_and_refuses_non_finite(block):
    now = [5_000]
    wire = SharedJointWire(block, 0, lambda: now[0])
    wire.write_torque(100.0)
    assert block.joint_drive[0].read() == (1, (30.0, 5_000))
    now[0] = 6_000
    wire.write_torque(-12.5)
    assert block.joint_drive[0].read() == (2, (-12.5, 6_000))
    with pytest.raises(ValueError, match="finite"):
        wire.write_torque(float("nan"))


def test_wheel_and_gripper_wires_carry_their_signals(block):
    wheel = SharedWheelWire(block, 1, lambda: 1)
    block.wheel_sensor[1].write(0.1, 42.0, 9)
    assert wheel.read_speed() == 42.0
    wheel.write_torque(5.0)
    assert block.wheel_drive[1].read()[1][0] == 2.0
    grip = SharedGripperWire(block, 1, lambda: 3)
    assert not grip.is_closed()
    grip.command(True)
    assert block.gripper_drive[1].read() == (1, (1, 3))
    block.gripper_sensor[1].write(1, 4)
    assert grip.is_closed()
    with pytest.raises(ValueError, match="bool"):
        grip.command(1)  # type: ignore[arg-type]


def test_records_are_128_bytes_apart_and_the_layout_is_checked_on_attach(block):
    assert block.joint_sensor[1]._offset - block.joint_sensor[0]._offset == RECORD_SIZE
    with pytest.raises(SharedBlockError, match="no shared-memory block"):
        WireBlock.attach("dualarm-no-such-block")
    from multiprocessing import shared_memory

    junk = shared_memory.SharedMemory(create=True, size=4096)
    try:
        with pytest.raises(SharedBlockError, match="not a version-1 wire block"):
            WireBlock.attach(junk.name)
    finally:
        junk.close()
        junk.unlink()


def test_the_owner_unlinks_the_block_and_an_attached_process_does_not():
    owner = WireBlock.create(None, joints=[(1.0, 1)], wheel_torque_limits=[], grippers=0, nq=1, nv=1)
    reader = WireBlock.attach(owner.name)
    reader.close()
    again = WireBlock.attach(owner.name)  # still there: only the owner unlinks
    again.close()
    owner.close()
    with pytest.raises(SharedBlockError):
        WireBlock.attach(owner.name)


def _hammer(name: str, seconds: float) -> None:
    b = WireBlock.attach(name)
    half = b.joint_sensor[0]
    deadline = time.monotonic() + seconds
    k = 0
    while time.monotonic() < deadline:
        k += 1
        half.write(float(k), -float(k), k)
    b.close()


def test_a_concurrent_reader_never_sees_a_torn_or_vanished_sample(block):
    """A writer process rewrites one half as fast as it can; every read must be one whole write, in order."""
    ctx = multiprocessing.get_context("fork")
    writer = ctx.Process(target=_hammer, args=(block.name, 1.0))
    writer.start()
    half = block.joint_sensor[0]
    last, reads, torn = 0, 0, []
    try:
        while writer.is_alive() or reads == 0:
            seq, (angle, rate, t) = half.read()
            reads += 1
            if last and seq == 0:
                torn.append(("vanished", seq, angle, rate, t))
            if seq and not (angle == -rate == float(t)):
                torn.append(("torn", seq, angle, rate, t))
            if seq < last:
                torn.append(("backwards", seq, last))
            last = max(last, seq)
    finally:
        writer.join()
    assert last > 1000, "the writer barely ran: the test proves nothing"
    assert not torn[:5]


def test_joint_controller_runs_unchanged_on_a_shared_memory_wire(block):
    """The firmware tracks 4 Hz setpoints through shared memory as it does on the in-process rig."""
    rig = SingleJointRig(inertia=1.0)
    wire = SharedJointWire(block, JOINTS.index("A1"), lambda: 0)
    jc = JointController("JC_A1", wire, JCConfig())
    planner = Codec(node="PLANNER")
    from dualarm_hil.bus import E2ESender

    cmd = E2ESender(planner, "JC_CMD_A1")
    q_d, worst = 0.0, 0.0
    for k in range(800):  # 4 s of 5 ms ticks, the rig stepped in between as the plant would be
        t = k * 5_000_000
        q, v = rig.read_encoder()
        block.joint_sensor[0].write(q, v, t)
        rx = []
        if k % 50 == 0 and k > 2:
            q_d += 0.02
            rx.append(cmd.encode({"Mode": "TRACK", "AngleSetpoint": q_d, "RateSetpoint": 0.08}, timestamp=t / 1e9))
        jc.step(t, rx)
        rig.write_torque(block.joint_drive[0].read()[1][0])
        rig.advance(0.005)
        if k > 400:
            worst = max(worst, abs(jc.q_ref - rig.q))
    assert jc.state is State.OPERATIONAL
    assert worst < 5e-3


def test_a_block_attached_while_its_creator_writes_it_is_waited_for_until_its_magic_is_written():
    """The creator writes the magic last; an attach that finds it still zero retries within its timeout."""
    import threading
    from multiprocessing import shared_memory

    raw = shared_memory.SharedMemory(create=True, size=4096)  # a block created, its header not written yet
    real = WireBlock.create(None, joints=[(1.0, 1)], wheel_torque_limits=[], grippers=0, nq=1, nv=1)
    header = bytes(real.shm.buf[:64])
    real.close()
    done = threading.Event()

    def finish_writing() -> None:
        done.wait()
        raw.buf[8:64] = header[8:]
        raw.buf[:8] = header[:8]  # the magic last, as WireBlock.create writes it

    writer = threading.Thread(target=finish_writing)
    writer.start()
    try:
        with pytest.raises(SharedBlockError, match="its magic is still zero"):
            WireBlock.attach(raw.name, timeout_s=0.0)
        done.set()
        attached = WireBlock.attach(raw.name, timeout_s=60.0)  # returns as soon as the magic is there
        assert attached.layout.joints == 1
        attached.close()
    finally:
        writer.join()
        raw.close()
        raw.unlink()
