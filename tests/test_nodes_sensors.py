"""The SYNC-sampled sensor nodes (hand-eye cameras, GNC) on fake sensors: wrap, clip, Valid, Seq, latency, Age."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import cast

import can
import numpy as np
import pytest

from dualarm_hil.bus import Codec, Decoded
from dualarm_hil.nodes.sensors import CameraNode, GncNode
from dualarm_hil.plant.sensors import (
    AttitudeReading,
    CameraReading,
    Gyro,
    HandEyeCamera,
    RateReading,
    StarSensor,
)

MS = 1_000_000
CYCLE = 250 * MS
CAM_LATENCY = 20 * MS  # CameraNode's default
GNC_LATENCY = 5 * MS  # GncNode's default
CAM_ANGLE_LSB = 1e-4  # CAM_k_ATT.Rel* scale
CAM_POS_LSB = 1e-4  # CAM_k_POS.RelPos* scale
GNC_ANGLE_LSB = 1e-5  # GNC_ATT scale
GNC_RATE_LSB = 1e-6  # GNC_RATE scale


class FakeCamera:
    """A hand-eye camera that returns the readings the test queues, stamped with the state time it is given."""

    def __init__(self, arm: str) -> None:
        self.arm = arm
        self.queue: list[CameraReading] = []

    def push(self, position: Sequence[float], euler: Sequence[float], t_ns: int = 0) -> None:
        self.queue.append(CameraReading(t_ns, self.arm, np.array(position, float), np.array(euler, float)))

    def read(self) -> CameraReading:
        return self.queue.pop(0)


class FakeStar:
    def __init__(self, euler: Sequence[float], t_ns: int = 0) -> None:
        self.reading = AttitudeReading(t_ns, np.array(euler, float))

    def read(self) -> AttitudeReading:
        return self.reading


class FakeGyro:
    def __init__(self, rate: Sequence[float], t_ns: int = 0) -> None:
        self.reading = RateReading(t_ns, np.array(rate, float))

    def read(self) -> RateReading:
        return self.reading


def sync(t_ns: int, cycle: int = 0) -> can.Message:
    return Codec(node="PLANNER").encode("SYNC", {"CycleCounter": cycle, "PlannerTime": t_ns / 1e9},
                                        timestamp=t_ns / 1e9)


def decode(frames: Sequence[can.Message]) -> dict[str, Mapping[str, float | int]]:
    """What the planner receives: values by message name, heartbeats left out."""
    rx = Codec(node="PLANNER")
    out: dict[str, Mapping[str, float | int]] = {}
    for f in frames:
        d = rx.decode(f)
        assert isinstance(d, Decoded), d
        if not d.name.startswith("HB_"):
            assert d.name not in out
            out[d.name] = d.values
    return out


def camera_node(arm: str = "a") -> tuple[CameraNode, FakeCamera]:
    cam = FakeCamera(arm)
    return CameraNode(cast(HandEyeCamera, cam), codec=Codec(node=f"CAM_{arm.upper()}")), cam


def one_camera_sample(position: Sequence[float], euler: Sequence[float], arm: str = "a") \
        -> dict[str, Mapping[str, float | int]]:
    """SYNC at 0, the camera's frames at the default latency."""
    node, cam = camera_node(arm)
    cam.push(position, euler)
    assert decode(node.step(0, [sync(0)])) == {}  # sampled, not yet sent
    return decode(node.step(CAM_LATENCY, []))


def gnc_sample(euler: Sequence[float], rate: Sequence[float]) -> dict[str, Mapping[str, float | int]]:
    node = GncNode(cast(StarSensor, FakeStar(euler)), cast(Gyro, FakeGyro(rate)), codec=Codec(node="GNC"))
    node.step(0, [sync(0)])
    return decode(node.step(GNC_LATENCY, []))


# -- cameras -----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("arm", ["a", "b"])
def test_camera_wraps_yaw_and_roll_outside_plus_minus_pi_instead_of_clipping_them(arm: str) -> None:
    # yaw π + 0.5 → π + 0.5 − 2π = −2.6415927; roll −π − 0.25 → −π − 0.25 + 2π = 2.8915927 (a clip would give
    # ∓3.1416, the DBC bounds).
    att = one_camera_sample([0.1, 0.2, 0.3], [math.pi + 0.5, 0.2, -math.pi - 0.25], arm)[f"CAM_{arm.upper()}_ATT"]
    assert att["RelYaw"] == pytest.approx(0.5 - math.pi, abs=CAM_ANGLE_LSB / 2)
    assert att["RelPitch"] == pytest.approx(0.2, abs=CAM_ANGLE_LSB / 2)
    assert att["RelRoll"] == pytest.approx(math.pi - 0.25, abs=CAM_ANGLE_LSB / 2)


def test_camera_wraps_a_full_turn_and_leaves_angles_inside_plus_minus_pi_alone() -> None:
    att = one_camera_sample([0.0, 0.0, 0.0], [2 * math.pi + 0.1, -1.0, 3.0])["CAM_A_ATT"]
    assert att["RelYaw"] == pytest.approx(0.1, abs=CAM_ANGLE_LSB / 2)  # 2π + 0.1 − 2π
    assert att["RelRoll"] == pytest.approx(3.0, abs=CAM_ANGLE_LSB / 2)
    assert att["RelPitch"] == pytest.approx(-1.0, abs=CAM_ANGLE_LSB / 2)


def test_camera_clips_a_position_outside_the_dbc_range_and_marks_it_invalid() -> None:
    pos = one_camera_sample([1.5, -2.0, 0.3], [0.0, 0.0, 0.0])["CAM_A_POS"]
    # CAM_A_POS.RelPos* is [−1, 1] m in the DBC: x and y are clipped to the bounds, z is sent as it is.
    assert [pos["RelPosX"], pos["RelPosY"], pos["RelPosZ"]] == pytest.approx([1.0, -1.0, 0.3], abs=CAM_POS_LSB / 2)
    assert pos["Valid"] == 0


def test_camera_position_inside_the_dbc_range_is_sent_as_it_is_and_valid() -> None:
    pos = one_camera_sample([0.9999, -0.25, 0.0123], [0.0, 0.0, 0.0])["CAM_A_POS"]
    assert [pos["RelPosX"], pos["RelPosY"], pos["RelPosZ"]] == pytest.approx([0.9999, -0.25, 0.0123],
                                                                            abs=CAM_POS_LSB / 2)
    assert pos["Valid"] == 1


def test_camera_seq_counts_mod_16_and_is_the_same_in_the_pos_and_att_frames() -> None:
    node, cam = camera_node("b")
    seqs: list[tuple[int, int]] = []
    for k in range(18):
        t = k * CYCLE
        cam.push([0.01 * k, 0.0, 0.0], [0.0, 0.0, 0.0], t)
        node.step(t, [sync(t, k)])
        out = decode(node.step(t + CAM_LATENCY, []))
        seqs.append((int(out["CAM_B_POS"]["Seq"]), int(out["CAM_B_ATT"]["Seq"])))
        # the frame carries the reading taken at this SYNC (0.01·k m), not an older one
        assert out["CAM_B_POS"]["RelPosX"] == pytest.approx(0.01 * k, abs=CAM_POS_LSB / 2)
    assert seqs == [(k % 16, k % 16) for k in range(18)]  # 0, 1, …, 15, 0, 1


def test_camera_sends_after_its_latency_with_the_age_since_the_sampled_state() -> None:
    """The state the camera read is 10 ms older than the SYNC: Age = 10 + 20 ms latency = 30 ms."""
    node, cam = camera_node("a")
    cam.push([0.1, 0.0, 0.0], [0.0, 0.0, 0.0], t_ns=990 * MS)
    assert decode(node.step(1000 * MS, [sync(1000 * MS)])) == {}
    assert decode(node.step(1019 * MS, [])) == {}
    frames = node.step(1020 * MS, [])
    out = decode(frames)
    assert out["CAM_A_POS"]["Age"] == pytest.approx(0.030, abs=1e-3 / 2)
    assert out["CAM_A_ATT"]["Age"] == pytest.approx(0.030, abs=1e-3 / 2)
    assert sorted(out) == ["CAM_A_ATT", "CAM_A_POS"] and len(frames) == 2  # no heartbeat due at 1.02 s
    assert [f.timestamp for f in frames] == [1.020, 1.020]


def test_camera_measurement_older_than_the_age_range_is_sent_invalid() -> None:
    node, cam = camera_node("a")
    cam.push([0.1, 0.0, 0.0], [0.0, 0.0, 0.0], t_ns=0)  # a state 10 s old at the SYNC
    node.step(10_000 * MS, [sync(10_000 * MS)])
    pos = decode(node.step(10_000 * MS + CAM_LATENCY, []))["CAM_A_POS"]
    assert pos["Valid"] == 0


# -- GNC ---------------------------------------------------------------------------------------------------------

def test_gnc_wraps_yaw_and_roll_outside_plus_minus_pi() -> None:
    # yaw −π − 0.3 → π − 0.3 = 2.8415927; roll 3π/2 → −π/2; pitch 0.7 as it is.
    att = gnc_sample([-math.pi - 0.3, 0.7, 1.5 * math.pi], [0.0, 0.0, 0.0])["GNC_ATT"]
    assert att["Yaw"] == pytest.approx(math.pi - 0.3, abs=GNC_ANGLE_LSB / 2)
    assert att["Pitch"] == pytest.approx(0.7, abs=GNC_ANGLE_LSB / 2)
    assert att["Roll"] == pytest.approx(-math.pi / 2, abs=GNC_ANGLE_LSB / 2)
    assert att["Valid"] == 1


def test_gnc_clips_body_rates_to_the_dbc_range() -> None:
    rate = gnc_sample([0.0, 0.0, 0.0], [0.35, -0.2001, 0.05])["GNC_RATE"]
    # GNC_RATE.Rate* is [−0.2, 0.2] rad/s in the DBC.
    assert [rate["RateX"], rate["RateY"], rate["RateZ"]] == pytest.approx([0.2, -0.2, 0.05], abs=GNC_RATE_LSB / 2)


def test_gnc_rates_inside_the_dbc_range_are_sent_valid() -> None:
    rate = gnc_sample([0.0, 0.0, 0.0], [0.1999, -0.01, 0.0])["GNC_RATE"]
    assert [rate["RateX"], rate["RateY"], rate["RateZ"]] == pytest.approx([0.1999, -0.01, 0.0], abs=GNC_RATE_LSB / 2)
    assert rate["Valid"] == 1


def test_gnc_rate_clipped_to_the_dbc_range_is_sent_invalid() -> None:
    rate = gnc_sample([0.0, 0.0, 0.0], [0.35, 0.0, 0.0])["GNC_RATE"]
    assert rate["Valid"] == 0


def test_gnc_seq_counts_mod_16_in_both_frames() -> None:
    node = GncNode(cast(StarSensor, FakeStar([0.0, 0.0, 0.0])), cast(Gyro, FakeGyro([0.0, 0.0, 0.0])),
                   codec=Codec(node="GNC"))
    seqs = []
    for k in range(17):
        t = k * CYCLE
        node.step(t, [sync(t, k)])
        out = decode(node.step(t + GNC_LATENCY, []))
        seqs.append((int(out["GNC_ATT"]["Seq"]), int(out["GNC_RATE"]["Seq"])))
    assert seqs == [(k % 16, k % 16) for k in range(17)]


def test_gnc_pitch_outside_the_dbc_range_is_sent_clipped_and_invalid_and_inside_it_valid() -> None:
    # pitch 1.6 rad > the DBC's 1.5708: sent as 1.5708 with Valid=0; 1.5 rad is inside: Valid=1
    outside = gnc_sample([0.0, 1.6, 0.0], [0.0, 0.0, 0.0])["GNC_ATT"]
    assert outside["Pitch"] == pytest.approx(1.5708, abs=1e-5) and outside["Valid"] == 0
    inside = gnc_sample([0.0, 1.5, 0.0], [0.0, 0.0, 0.0])["GNC_ATT"]
    assert inside["Pitch"] == pytest.approx(1.5, abs=1e-5) and inside["Valid"] == 1


# -- jobs --------------------------------------------------------------------------------------------------------

def test_a_sensor_declares_its_heartbeat_and_wakes_for_its_report_its_latency_after_the_sync() -> None:
    from dualarm_hil.component import Job, Wakeup

    node, cam = camera_node("a")
    assert node.jobs() == (Job("heartbeat", 1000 * MS, 0),) and node.wakeup() is None
    cam.push([0.1, 0.0, 0.0], [0.0, 0.0, 0.0], t_ns=990 * MS)
    node.step(1000 * MS, [sync(1000 * MS)])
    assert node.wakeup() == Wakeup("report", 1020 * MS)
    node.step(1020 * MS, [])
    assert node.wakeup() is None


def test_a_sensor_in_lockstep_is_stepped_only_at_a_sync_its_report_and_its_heartbeats() -> None:
    from dualarm_hil.bus.channel import IdealChannel
    from dualarm_hil.executors.lockstep import LockstepExecutor

    class Planner:
        """SYNC at each 250 ms cycle start."""

        name, period_ns, phase_ns = "PLANNER", CYCLE, 0

        def step(self, t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
            return [sync(t_ns, t_ns // CYCLE)]

    gnc = GncNode(cast(StarSensor, FakeStar([0.0, 0.0, 0.0])), cast(Gyro, FakeGyro([0.0, 0.0, 0.0])),
                  codec=Codec(node="GNC"))
    steps: list[int] = []
    step = gnc.step

    def counted(t_ns: int, rx: Sequence[can.Message]) -> list[can.Message]:
        steps.append(t_ns)
        return step(t_ns, rx)

    gnc.step = counted  # type: ignore[method-assign]
    ex = LockstepExecutor(IdealChannel())
    ex.add(Planner())
    ex.add(gnc)
    stats = ex.run_until(1000 * MS)
    syncs = [k * CYCLE + MS for k in range(4)]  # each SYNC taken in at the next 1 ms tick
    assert steps == sorted({0, 1000 * MS, *syncs, *(t + GNC_LATENCY for t in syncs)})
    assert gnc.sent == 4 and stats.idle == 1001 - len(steps)
