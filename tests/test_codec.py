"""The codec: strict encoding with clear errors, round trips, and every rejection counted and never applied."""

from __future__ import annotations

import math

import can
import numpy as np
import pytest
from crccheck.crc import Crc8GsmA

from dualarm_hil.bus import (
    AliveCounter,
    Codec,
    Decoded,
    E2EReceiver,
    E2ESender,
    EncodeError,
    Rejected,
    crc8_j1850,
    e2e_crc,
)

CMD = {"Mode": 1, "AngleSetpoint": -3.8181, "RateSetpoint": 0.0123}


def _values(spec, rng, pick="random"):
    """Physical values for every user signal of ``spec``, on the signal's grid, at min, max or random."""
    out = {}
    for sc in spec.codecs:
        if sc.name not in spec.user_signals:
            continue
        raw = {"min": sc.raw_min, "max": sc.raw_max}.get(pick) or int(rng.integers(sc.raw_min, sc.raw_max + 1))
        out[sc.name] = raw if sc.identity else raw * sc.scale + sc.offset
    return out


def _encode(codec, spec, values, counter=3):
    return codec.encode(spec.name, values, counter=counter if spec.e2e else None)


@pytest.fixture
def codec():
    return Codec()


@pytest.mark.parametrize("pick", ["min", "max", "random"])
def test_every_frame_round_trips(codec, pick):
    rng = np.random.default_rng(7)
    for spec in codec.specs.values():
        for _ in range(5 if pick == "random" else 1):
            values = _values(spec, rng, pick)
            msg = _encode(codec, spec, values)
            assert msg.arbitration_id == spec.frame_id and msg.dlc == spec.length and not msg.is_extended_id
            decoded = Codec().decode(msg)
            assert isinstance(decoded, Decoded), decoded
            assert decoded.name == spec.name
            for sc in spec.codecs:
                if sc.name in values:
                    assert decoded.values[sc.name] == pytest.approx(values[sc.name], abs=sc.scale * 1e-6)


def test_fast_path_packs_the_same_bytes_as_cantools_strict_encode(codec):
    rng = np.random.default_rng(11)
    reference = Codec(fast=False)
    for spec in codec.specs.values():
        for _ in range(20):
            values = _values(spec, rng)
            fast = _encode(codec, spec, values)
            slow = _encode(reference, spec, values)
            assert fast.data == slow.data, spec.name
            full = dict(values)
            if spec.e2e:
                full.update(AliveCounter=3, CRC=fast.data[spec.e2e.crc_byte])
            assert bytes(fast.data) == spec.message.encode(full, strict=True)
            a, b = Codec().decode(fast), Codec(fast=False).decode(fast)
            assert isinstance(a, Decoded) and isinstance(b, Decoded)
            assert a.values == pytest.approx(b.values, abs=1e-12)


def test_values_between_grid_points_round_to_the_nearest(codec):
    msg = codec.encode("JC_TLM_A1", {"Angle": 1.2345678, "Rate": 0, "Torque": -12.345, "State": 2,
                                     "FaultWatchdog": 0, "FaultE2E": 0, "FaultSetpoint": 0, "FaultTorqueSat": 0,
                                     "FaultTracking": 0, "FaultEStop": 0, "FaultEncoder": 0, "Alive": 0})
    values = Codec().decode(msg).values
    assert values["Angle"] == pytest.approx(1.23457, abs=1e-12)
    assert values["Torque"] == pytest.approx(-12.35, abs=1e-9) or values["Torque"] == pytest.approx(-12.34)


def test_choice_names_and_numpy_scalars_encode(codec):
    a = codec.encode("JC_CMD_A1", {"Mode": "TRACK", "AngleSetpoint": np.float64(0.5),
                                   "RateSetpoint": np.float32(0.25)}, counter=0)
    b = codec.encode("JC_CMD_A1", {"Mode": 1, "AngleSetpoint": 0.5, "RateSetpoint": 0.25}, counter=0)
    assert a.data == b.data


def test_decoded_carries_the_frame_timestamp_and_counter(codec):
    msg = codec.encode("JC_CMD_B6", CMD, counter=9, timestamp=12.25)
    decoded = Codec().decode(msg)
    assert isinstance(decoded, Decoded)
    assert (decoded.timestamp, decoded.counter, decoded.frame_id) == (12.25, 9, 0x116)


# --- encode errors ---------------------------------------------------------------------------------------------

def test_unknown_message_is_an_error_naming_close_matches(codec):
    with pytest.raises(EncodeError, match=r"unknown message 'JC_CMD_A7'.*JC_CMD_A"):
        codec.encode("JC_CMD_A7", CMD, counter=0)


def test_unknown_signal_is_an_error_naming_it(codec):
    with pytest.raises(EncodeError, match=r"JC_CMD_A1: unknown signal\(s\) 'Angle'"):
        codec.encode("JC_CMD_A1", {"Mode": 1, "Angle": 0.1, "RateSetpoint": 0.0}, counter=0)


def test_missing_signal_is_an_error_naming_it(codec):
    with pytest.raises(EncodeError, match=r"JC_CMD_A1: missing signal\(s\) 'RateSetpoint'"):
        codec.encode("JC_CMD_A1", {"Mode": 1, "AngleSetpoint": 0.1}, counter=0)


@pytest.mark.parametrize("value", [0.50001, -0.7, math.nan, math.inf])
def test_out_of_range_value_is_an_error_naming_signal_and_range(codec, value):
    with pytest.raises(EncodeError, match=r"JC_CMD_A1\.RateSetpoint = .* rad/s out of range \[-0\.5, 0\.5\]"):
        codec.encode("JC_CMD_A1", dict(CMD, RateSetpoint=value), counter=0)


def test_range_bounds_themselves_encode_and_decode_back_to_the_bound(codec):
    for v in (-0.5, 0.5):
        msg = codec.encode("JC_CMD_A1", dict(CMD, RateSetpoint=v), counter=0)
        assert Codec(node="JC_A1").decode(msg).values["RateSetpoint"] == pytest.approx(v, abs=1e-12)


def test_e2e_frame_needs_a_counter_and_refuses_a_hand_made_crc(codec):
    with pytest.raises(EncodeError, match="pass counter="):
        codec.encode("JC_CMD_A1", CMD)
    with pytest.raises(EncodeError, match="outside 0..15"):
        codec.encode("JC_CMD_A1", CMD, counter=16)
    with pytest.raises(EncodeError, match="filled in by the codec"):
        codec.encode("JC_CMD_A1", dict(CMD, CRC=0, AliveCounter=1), counter=1)
    with pytest.raises(EncodeError, match="not E2E protected"):
        codec.encode("SYNC", {"CycleCounter": 1, "PlannerTime": 0.25}, counter=1)


def test_bad_choice_name_and_non_number_are_errors(codec):
    with pytest.raises(EncodeError, match=r"JC_CMD_A1\.Mode = 'FLY' is not one of IDLE, TRACK, HOLD, RESET"):
        codec.encode("JC_CMD_A1", dict(CMD, Mode="FLY"), counter=0)
    with pytest.raises(EncodeError, match=r"AngleSetpoint = 'x': expected a number"):
        codec.encode("JC_CMD_A1", dict(CMD, AngleSetpoint="x"), counter=0)


# --- E2E ---------------------------------------------------------------------------------------------------------

def test_crc_is_sae_j1850_polynomial_with_zero_start_and_no_final_xor():
    assert crc8_j1850(b"123456789") == 0x37  # CRC-8/GSM-A catalogue check value (poly 0x1D, init 0, xorout 0)
    rng = np.random.default_rng(3)
    for _ in range(50):
        data = bytes(rng.integers(0, 256, size=int(rng.integers(1, 12)), dtype=np.uint8))
        assert crc8_j1850(data) == Crc8GsmA.calc(data)


def test_e2e_crc_covers_data_id_low_then_high_then_payload_without_crc_byte():
    payload = bytes([0xAA, 0x13, 0x37, 0x00, 0xFF, 0x10, 0x20, 0x30])
    assert e2e_crc(0x1101, payload, 0) == crc8_j1850(bytes([0x01, 0x11]) + payload[1:])
    assert e2e_crc(0x1101, payload, 2) == crc8_j1850(bytes([0x01, 0x11]) + payload[:2] + payload[3:])


def test_e2e_sender_numbers_frames_mod_16_and_skips_failed_encodes(codec):
    sender = E2ESender(codec, "JC_CMD_A1")
    counters = [Codec().decode(sender.encode(CMD)).counter for _ in range(3)]
    with pytest.raises(EncodeError):
        sender.encode(dict(CMD, RateSetpoint=2.0))
    counters += [Codec(check_counters=False).decode(sender.encode(CMD)).counter for _ in range(15)]
    assert counters == [0, 1, 2, *range(3, 16), 0, 1]
    with pytest.raises(EncodeError, match="not E2E protected"):
        E2ESender(codec, "SYNC")


def test_alive_counter_and_receiver_reject_bad_settings():
    with pytest.raises(ValueError):
        AliveCounter(16)
    with pytest.raises(ValueError):
        E2EReceiver(0)
    with pytest.raises(ValueError):
        Codec(counter_tolerance=15)


# --- rejections ----------------------------------------------------------------------------------------------------

def _frames(n, name="JC_CMD_A1"):
    sender = E2ESender(Codec(), name)
    return [sender.encode(dict(CMD, AngleSetpoint=0.001 * i)) for i in range(n)]


def _copy(msg, **changes):
    fields = dict(arbitration_id=msg.arbitration_id, data=bytearray(msg.data), dlc=msg.dlc,
                  is_extended_id=msg.is_extended_id, timestamp=msg.timestamp)
    fields.update(changes)
    return can.Message(**fields)


def test_wrong_crc_is_rejected_counted_and_leaves_the_counter_state_alone():
    rx = Codec(node="JC_A1")
    f0, f1 = _frames(2)
    assert isinstance(rx.decode(f0), Decoded)
    bad = _copy(f1)
    bad.data[4] ^= 0x01
    result = rx.decode(bad)
    assert isinstance(result, Rejected) and result.reason == "bad_crc" and result.name == "JC_CMD_A1"
    assert isinstance(rx.decode(f1), Decoded)  # the genuine frame with the same counter still passes
    assert rx.rejections == {"bad_crc": 1}


def test_corrupted_crc_byte_is_rejected():
    rx = Codec()
    (f0,) = _frames(1)
    bad = _copy(f0)
    bad.data[0] ^= 0x80
    assert rx.decode(bad).reason == "bad_crc"


def test_repeated_counter_is_rejected_and_counted():
    rx = Codec(node="JC_A1")
    f0, f1 = _frames(2)
    assert isinstance(rx.decode(f0), Decoded)
    assert rx.decode(f0).reason == "repeated_counter"
    assert isinstance(rx.decode(f1), Decoded)
    assert rx.rejections == {"repeated_counter": 1}


def test_skipped_counter_is_rejected_then_the_stream_resynchronises():
    rx = Codec(node="JC_A1")
    frames = _frames(5)
    assert isinstance(rx.decode(frames[0]), Decoded)
    assert rx.decode(frames[2]).reason == "skipped_counter"
    assert isinstance(rx.decode(frames[3]), Decoded)
    assert rx.rejections == {"skipped_counter": 1}


def test_counter_tolerance_accepts_that_many_lost_frames():
    rx = Codec(node="JC_A1", counter_tolerance=3)
    frames = _frames(10)
    assert isinstance(rx.decode(frames[0]), Decoded)
    assert isinstance(rx.decode(frames[3]), Decoded)  # two lost: advance 3
    assert rx.decode(frames[7]).reason == "skipped_counter"  # three lost: advance 4
    assert rx.rejections == {"skipped_counter": 1}


def test_counter_wraps_from_15_to_0():
    rx = Codec()
    frames = _frames(20)
    assert all(isinstance(rx.decode(f), Decoded) for f in frames)


def test_wrong_dlc_is_rejected_and_counted():
    rx = Codec()
    (f0,) = _frames(1)
    short = can.Message(arbitration_id=f0.arbitration_id, data=f0.data[:7], is_extended_id=False)
    long_ = _copy(Codec().encode("HB_GNC", {"State": 2, "FaultActive": 0}))
    long_.data.append(0)
    long_.dlc = 2
    assert rx.decode(short).reason == "wrong_dlc"
    assert rx.decode(long_).reason == "wrong_dlc"
    assert rx.rejections == {"wrong_dlc": 2}


def test_foreign_ids_are_rejected_and_counted():
    rx = Codec(node="JC_A1")
    (other,) = _frames(1, "JC_CMD_A2")
    unknown = can.Message(arbitration_id=0x555, data=bytes(8), is_extended_id=False)
    extended = can.Message(arbitration_id=0x101, data=bytes(8), is_extended_id=True)
    own = Codec().encode("JC_TLM_A1", {"Angle": 0, "Rate": 0, "Torque": 0, "State": 2, "FaultWatchdog": 0,
                                       "FaultE2E": 0, "FaultSetpoint": 0, "FaultTorqueSat": 0,
                                       "FaultTracking": 0, "FaultEStop": 0, "FaultEncoder": 0, "Alive": 0})
    reasons = [rx.decode(m).reason for m in (other, unknown, extended, own)]
    assert reasons == ["not_addressed", "unknown_id", "extended_id", "own_id"]
    assert rx.rejections == {"not_addressed": 1, "unknown_id": 1, "extended_id": 1, "own_id": 1}
    assert rx.accepts(0x101) and not rx.accepts(0x102) and not rx.accepts(0x555)


def test_remote_error_and_fd_frames_are_rejected():
    rx = Codec()
    frames = [can.Message(arbitration_id=0x101, is_remote_frame=True, dlc=8, is_extended_id=False),
              can.Message(is_error_frame=True),
              can.Message(arbitration_id=0x101, data=bytes(8), is_fd=True, is_extended_id=False)]
    assert [rx.decode(m).reason for m in frames] == ["remote_frame", "error_frame", "fd_frame"]


def test_value_outside_the_dbc_range_is_rejected_on_decode():
    spec = Codec().specs["JC_CMD_A1"]
    raw = {"CRC": 0, "AliveCounter": 0, "Mode": 1, "AngleSetpoint": 0, "RateSetpoint": 520_000}  # 0.52 rad/s
    data = bytearray(spec.message.encode(raw, scaling=False, strict=False))
    data[0] = e2e_crc(spec.e2e.data_id, data, 0)
    rx = Codec(node="JC_A1")
    result = rx.decode(can.Message(arbitration_id=0x101, data=data, is_extended_id=False))
    assert isinstance(result, Rejected) and result.reason == "out_of_range"
    assert "RateSetpoint" in result.detail and "[-0.5, 0.5]" in result.detail
    assert rx.receiver("JC_CMD_A1").last is None  # a rejected frame does not advance the counter state
    mode = dict(raw, Mode=7, RateSetpoint=0)
    data = bytearray(spec.message.encode(mode, scaling=False, strict=False))
    data[0] = e2e_crc(spec.e2e.data_id, data, 0)
    assert rx.decode(can.Message(arbitration_id=0x101, data=data, is_extended_id=False)).reason == "out_of_range"
    reference = Codec(node="JC_A1", fast=False)
    assert reference.decode(can.Message(arbitration_id=0x101, data=data, is_extended_id=False)).reason == \
        "out_of_range"


def test_listener_without_counter_checks_still_checks_the_crc():
    rx = Codec(check_counters=False)
    (f0,) = _frames(1)
    assert isinstance(rx.decode(f0), Decoded) and isinstance(rx.decode(f0), Decoded)
    bad = _copy(f0)
    bad.data[3] ^= 0x10
    assert rx.decode(bad).reason == "bad_crc"


def test_unknown_node_is_refused():
    with pytest.raises(ValueError, match="unknown node 'JC_C1'"):
        Codec(node="JC_C1")


def test_the_e2e_example_of_the_protocol_doc_holds():
    msg = Codec().encode("JC_CMD_A1", {"Mode": "TRACK", "AngleSetpoint": -3.8, "RateSetpoint": 0.0123}, counter=0)
    assert bytes(msg.data).hex(" ") == "fc 10 40 04 c6 0c 30 00"
    assert crc8_j1850(bytes.fromhex("01 11 10 40 04 c6 0c 30 00")) == 0xFC


@pytest.mark.parametrize("stamp", [math.nan, math.inf, -math.inf, 1e300, -1e300, 2**63 / 1e9])
def test_a_frame_with_a_non_finite_timestamp_is_refused_and_counted(codec, stamp):
    """Every receiver turns the timestamp into integer ns; NaN, ±inf, or a finite stamp whose ns overflow to inf
    (1e300 s: an OverflowError out of every node's step) would raise there, so the codec refuses anything beyond
    an int64 nanosecond time."""
    from dualarm_hil.bus import Rejected

    msg = codec.encode("SYNC", {"CycleCounter": 1, "PlannerTime": 0.25}, timestamp=0.25)
    msg.timestamp = stamp
    rx = Codec(node="JC_A1")
    result = rx.decode(msg)
    assert isinstance(result, Rejected) and result.reason == "bad_timestamp"
    assert rx.rejections == {"bad_timestamp": 1}
    msg.timestamp = 0.25
    assert not isinstance(rx.decode(msg), Rejected)  # the same frame with a finite stamp passes
    msg.timestamp = 1.8e9
    assert not isinstance(rx.decode(msg), Rejected)  # and with a Unix time (a real bus's clock)


def test_a_planner_given_a_frame_stamped_1e300_s_refuses_it_and_raises_nothing():
    """A finite but absurd stamp reached the planner's int(round(t * 1e9)) and raised OverflowError out of step."""
    from dualarm_hil.planner.node import PlannerNode
    from dualarm_hil.robot.params import build_robot

    msg = Codec(node="GNC").encode("GNC_ATT", {"Yaw": 0.0, "Pitch": 0.0, "Roll": 0.0, "Valid": 1, "Seq": 0},
                                   timestamp=1e300)
    node = PlannerNode(build_robot("dual"))
    node.step(1_000_000, [msg])
    assert node.gnc_att is None and node.codec.rejections == {"bad_timestamp": 1}
