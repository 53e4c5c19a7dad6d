"""Fuzzing the frame paths: 100 000 random and mutated frames into a JC and into the planner, and property tests of
the codec (issue 13, item 9).

What must keep holding, whatever arrives on the bus: no exception escapes a node's ``step``; every frame a node
does not take is counted by reason (its books balance: frames received = frames taken + frames counted); a JC's
reference and torque stay finite and inside its limits; every command the planner sends encodes and decodes back
inside the DBC ranges; the supervisor's detections name DBC nodes and known kinds. The fuzz loops are seeded
(numpy ``default_rng``), so a failure replays exactly; the property tests use hypothesis with modest example counts.

Frames are built three ways: valid through the codec (``E2ESender`` keeps CRC and counter right); valid, then
mutated (bit flips, DLC, length, counter, CRC, flags, timestamp); and raw, packed bit by bit here from the DBC's
signal layout (`pack_raw`, itself checked against the codec), so that a frame can carry a value outside the DBC
range, or the bits of a NaN, with a correct CRC and reach the checks behind the CRC.
"""

from __future__ import annotations

import math
import struct
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import get_args

import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dualarm_hil.bus import Codec, Decoded, E2ESender, EncodeError, MessageSpec, Reason, Rejected, e2e_crc
from dualarm_hil.bus.validate import COUNTER_SIGNAL, CRC_SIGNAL
from dualarm_hil.planner.node import PlannerConfig, PlannerNode
from dualarm_hil.planner.supervision import DetectionKind, SupervisionConfig
from dualarm_hil.robot.params import build_robot
from firmware_sim import JointController, SingleJointRig, State

MS = 1_000_000
JC_TICK = 5 * MS
CYCLE = 250 * MS
S = 1_000_000_000
CODEC = Codec()  # a listener: every message, no node
SPECS = CODEC.specs
NODES = frozenset(n.name for n in CODEC.db.nodes)
NAN_BITS = (float("nan"), float("inf"), float("-inf"), -float("nan"))
#: reasons decided by a frame's flags, timestamp and length alone, before any CRC, range or counter check: a frame
#: built to fail one of them (on an ID the node listens to) is rejected for exactly that reason
STRUCTURAL = (Reason.BAD_TIMESTAMP, Reason.ERROR_FRAME, Reason.REMOTE_FRAME, Reason.EXTENDED_ID, Reason.FD_FRAME,
              Reason.WRONG_DLC)


# --- raw frames ---------------------------------------------------------------------------------------------------

def pack_raw(spec: MessageSpec, raw: Mapping[str, int]) -> bytearray:
    """The payload of ``spec`` with each signal's raw integer (two's complement when signed) at its bits; signals
    not given are 0. The DBC is little-endian (Intel) throughout, which this checks."""
    acc = 0
    for sig in spec.message.signals:
        assert sig.byte_order == "little_endian", sig.name
        mask = (1 << sig.length) - 1
        acc |= (int(raw.get(sig.name, 0)) & mask) << sig.start
    return bytearray(acc.to_bytes(spec.length, "little"))


def seal(spec: MessageSpec, payload: bytearray) -> bytearray:
    """``payload`` with its E2E CRC made right (E2E frames only; others are returned as they are)."""
    if spec.e2e is not None:
        payload[spec.e2e.crc_byte] = e2e_crc(spec.e2e.data_id, payload, spec.e2e.crc_byte)
    return payload


def frame(arbitration_id: int, data: bytes | bytearray, *, timestamp: float = 0.0, dlc: int | None = None,
          is_extended_id: bool = False, is_remote_frame: bool = False, is_error_frame: bool = False,
          is_fd: bool = False) -> can.Message:
    """A CAN frame as a bus might deliver it, unchecked (python-can's ``check=False``): any DLC, any length."""
    return can.Message(arbitration_id=arbitration_id, data=bytes(data), timestamp=timestamp,
                       dlc=len(data) if dlc is None else dlc, is_extended_id=is_extended_id,
                       is_remote_frame=is_remote_frame, is_error_frame=is_error_frame, is_fd=is_fd, check=False)


def signal_raw_bounds(spec: MessageSpec, name: str) -> tuple[int, int]:
    """The raw integer range a signal's bits can carry (signed or not)."""
    sig = spec.message.get_signal_by_name(name)
    return (-(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1) if sig.is_signed else (0, (1 << sig.length) - 1)


def raw_outside(spec: MessageSpec, name: str, rng: np.random.Generator) -> int | None:
    """A raw value of signal ``name`` its bits can carry but the DBC range excludes (None if there is none)."""
    c = next(c for c in spec.codecs if c.name == name)
    lo, hi = signal_raw_bounds(spec, name)
    choices = []
    if c.raw_min > lo:
        choices.append(int(rng.integers(lo, c.raw_min)))
    if c.raw_max < hi:
        choices.append(int(rng.integers(c.raw_max + 1, hi + 1)))
    return choices[int(rng.integers(len(choices)))] if choices else None


def flip_bits(data: bytes | bytearray, rng: np.random.Generator, n: int) -> bytearray:
    """``data`` with ``n`` distinct bits flipped."""
    out = bytearray(data)
    for bit in rng.choice(len(out) * 8, size=n, replace=False):
        out[int(bit) // 8] ^= 1 << (int(bit) % 8)
    return out


def nan_payload(length: int, rng: np.random.Generator) -> bytearray:
    """The bits of a NaN or infinity, as a float64 or two float32s, where a float could appear (cut to length)."""
    value = NAN_BITS[int(rng.integers(len(NAN_BITS)))]
    bits = struct.pack("<d", value) if rng.random() < 0.5 else struct.pack("<ff", value, float(rng.normal()))
    return bytearray(bits[:length].ljust(length, b"\0"))


def odd_timestamp(rng: np.random.Generator) -> float:
    """A timestamp no receiver can turn into a time: NaN, an infinity, or finite beyond an int64 ns time (1e300 s
    overflowed ``int(round(t * 1e9))`` in every node before the codec refused it)."""
    return (float("nan"), float("inf"), float("-inf"), 1e300, -1e300, 1e10)[int(rng.integers(6))]


# --- the JC fuzz ----------------------------------------------------------------------------------------------------

@dataclass
class Tally:
    """What the fuzzer sent: frames by category, and the rejections it built in (by reason, when certain)."""

    sent: int = 0
    categories: Counter[str] = field(default_factory=Counter)
    #: frames built so that their rejection reason is certain, by reason
    certain: Counter[str] = field(default_factory=Counter)
    #: frames on IDs the node does not listen to (its acceptance filter drops them)
    foreign: int = 0


class JCFuzzer:
    """A JC (on a one-joint rig that follows its torque) fed a handful of fuzzed frames every 5 ms tick.

    Valid traffic keeps the JC working (SYNC every cycle, setpoints wandering between the angle limits and
    beyond, RESET after a SAFE_HOLD, RELEASE after a STOP) so that the mutations meet every state."""

    def __init__(self, seed: int, node: str = "JC_B3") -> None:
        self.rng = np.random.default_rng(seed)
        self.rig = SingleJointRig(inertia=1.0, damping=0.5, torque_limit_nm=30.0, q0=5.8)
        self.jc = JointController(node, self.rig)
        self.planner = Codec(node="PLANNER")
        joint = node[3:]
        self.cmd_name = f"JC_CMD_{joint}"
        self.cmd_spec = SPECS[self.cmd_name]
        self.cmd = E2ESender(self.planner, self.cmd_name)
        self.estop = E2ESender(self.planner, "ESTOP")
        self.listened = {self.cmd_spec.frame_id, SPECS["SYNC"].frame_id, SPECS["ESTOP"].frame_id}
        self.others = [s for s in SPECS.values() if s.frame_id not in self.listened]
        self.lo, self.hi = self.jc.config.angle_limits_rad
        self.vmax = self.jc.config.rate_limit_rad_s
        self.target = self.hi + 0.5
        self.cycle = 0
        self.last_cmd: can.Message | None = None
        self.tally = Tally()
        self.states: Counter[State] = Counter()
        self.violations: list[str] = []
        #: the fastest the reference moved between two ticks [rad/s]
        self.fastest = 0.0
        self.outputs: list[can.Message] = []
        self.t_ns = 0
        self._categories: tuple[tuple[str, float, Callable[[float], can.Message]], ...] = (
            ("track", 0.20, self.track), ("mode", 0.03, self.mode), ("policy", 0.03, self.policy),
            ("flip", 0.05, self.flip), ("flip_many", 0.02, self.flip_many), ("dlc", 0.03, self.dlc),
            ("truncated", 0.02, self.truncated), ("extended_data", 0.02, self.extended_data),
            ("repeat", 0.03, self.repeat), ("skip", 0.02, self.skip), ("crc", 0.03, self.crc),
            ("out_of_range", 0.04, self.out_of_range), ("nan_bits", 0.03, self.nan_bits),
            ("bad_timestamp", 0.02, self.bad_timestamp), ("flags", 0.06, self.flags),
            ("sync", 0.03, self.sync_frame), ("sync_damaged", 0.02, self.sync_damaged),
            ("estop", 0.02, self.estop_frame), ("estop_damaged", 0.03, self.estop_damaged),
            ("other_id", 0.08, self.other_id), ("random", 0.10, self.random_frame),
            ("random_listened", 0.05, self.random_listened),
        )
        weights = np.array([w for _n, w, _f in self._categories])
        self._p = weights / weights.sum()

    # the categories: each returns one frame and notes what it is certain to be rejected for
    def _certain(self, reason: Reason) -> None:
        self.tally.certain[reason.value] += 1

    def _setpoint(self) -> tuple[float, float]:
        q_ref = self.jc.q_ref
        step = float(np.clip(self.target - q_ref, -0.2, 0.2)) * float(self.rng.random())
        q = min(max(q_ref + step + float(self.rng.normal(0.0, 0.01)), self.lo), self.hi)
        return q, float(self.rng.uniform(-self.vmax, self.vmax))

    def _valid_cmd(self, mode: str, q: float, v: float, ts: float) -> can.Message:
        msg = self.cmd.encode({"Mode": mode, "AngleSetpoint": q, "RateSetpoint": v}, timestamp=ts)
        self.last_cmd = msg
        return msg

    def track(self, ts: float) -> can.Message:
        """A valid command: TRACK near the reference; RESET in SAFE_HOLD (RELEASE first after a STOP)."""
        if self.jc.state is State.SAFE_HOLD:
            if self.jc.estop_active:
                return self.estop.encode({"Reason": 0, "Active": "RELEASE"}, timestamp=ts)
            return self._valid_cmd("RESET", min(max(self.jc.q_ref, self.lo), self.hi), 0.0, ts)
        return self._valid_cmd("TRACK", *self._setpoint(), ts)

    def mode(self, ts: float) -> can.Message:
        """A valid HOLD, IDLE or RESET."""
        mode = ("HOLD", "IDLE", "RESET")[int(self.rng.integers(3))]
        return self._valid_cmd(mode, *self._setpoint(), ts)

    def policy(self, ts: float) -> can.Message:
        """A valid frame whose setpoint the JC's policy refuses: a jump, or an angle the DBC allows beyond 2π."""
        if self.rng.random() < 0.5:
            q = self.jc.q_ref + float(self.rng.choice([-1.0, 1.0])) * float(self.rng.uniform(0.3, 2.0))
            q = min(max(q, -6.2832), 6.2832)
        else:
            q = float(self.rng.choice([-1.0, 1.0])) * float(self.rng.uniform(2 * math.pi + 1e-6, 6.2832))
        return self._valid_cmd("TRACK", q, 0.0, ts)

    def flip(self, ts: float) -> can.Message:
        """A valid command with 1 or 2 bits flipped: CRC-8 (0x1D) over 64 bits catches every one of them."""
        msg = self._valid_cmd("TRACK", *self._setpoint(), ts)
        self._certain(Reason.BAD_CRC)
        return frame(msg.arbitration_id, flip_bits(msg.data, self.rng, int(self.rng.integers(1, 3))), timestamp=ts)

    def flip_many(self, ts: float) -> can.Message:
        """A valid command with 3 to 8 bits flipped (some pass a CRC-8: the outcome is not certain)."""
        msg = self._valid_cmd("TRACK", *self._setpoint(), ts)
        return frame(msg.arbitration_id, flip_bits(msg.data, self.rng, int(self.rng.integers(3, 9))), timestamp=ts)

    def _listened_spec(self) -> MessageSpec:
        return (self.cmd_spec, SPECS["SYNC"], SPECS["ESTOP"])[int(self.rng.choice(3, p=[0.6, 0.2, 0.2]))]

    def _valid_of(self, spec: MessageSpec, ts: float) -> can.Message:
        if spec.name == "SYNC":
            return self.sync_frame(ts)
        if spec.name == "ESTOP":
            return self.estop.encode({"Reason": int(self.rng.integers(8)), "Active": "RELEASE"}, timestamp=ts)
        return self._valid_cmd("TRACK", *self._setpoint(), ts)

    def dlc(self, ts: float) -> can.Message:
        """A valid frame of a listened ID with its DLC field wrong (the data intact)."""
        msg = self._valid_of(self._listened_spec(), ts)
        wrong = int(self.rng.integers(0, 16))
        wrong = wrong if wrong != len(msg.data) else (wrong + 1) % 16
        self._certain(Reason.WRONG_DLC)
        return frame(msg.arbitration_id, msg.data, timestamp=ts, dlc=wrong)

    def truncated(self, ts: float) -> can.Message:
        """A valid frame of a listened ID cut short."""
        msg = self._valid_of(self._listened_spec(), ts)
        self._certain(Reason.WRONG_DLC)
        return frame(msg.arbitration_id, msg.data[:int(self.rng.integers(0, len(msg.data)))], timestamp=ts)

    def extended_data(self, ts: float) -> can.Message:
        """A valid frame of a listened ID with extra bytes (up to 64)."""
        msg = self._valid_of(self._listened_spec(), ts)
        extra = self.rng.integers(0, 256, int(self.rng.integers(1, 65 - len(msg.data)))).astype(np.uint8).tobytes()
        self._certain(Reason.WRONG_DLC)
        return frame(msg.arbitration_id, bytes(msg.data) + extra, timestamp=ts)

    def repeat(self, ts: float) -> can.Message:
        """The last valid command again (a repeated counter, mostly)."""
        if self.last_cmd is None:
            return self.track(ts)
        return frame(self.last_cmd.arbitration_id, self.last_cmd.data, timestamp=ts)

    def skip(self, ts: float) -> can.Message:
        """A valid command after 1 to 14 counter values left out (a skipped counter, mostly)."""
        for _ in range(int(self.rng.integers(1, 15))):
            self.cmd.counter.next()
        return self._valid_cmd("TRACK", *self._setpoint(), ts)

    def crc(self, ts: float) -> can.Message:
        """A valid E2E frame (command or ESTOP) with its CRC byte damaged."""
        spec = self.cmd_spec if self.rng.random() < 0.7 else SPECS["ESTOP"]
        msg = self._valid_of(spec, ts)
        data = bytearray(msg.data)
        assert spec.e2e is not None
        data[spec.e2e.crc_byte] ^= int(self.rng.integers(1, 256))
        self._certain(Reason.BAD_CRC)
        return frame(msg.arbitration_id, data, timestamp=ts)

    def out_of_range(self, ts: float) -> can.Message:
        """A command (or ESTOP) with a correct CRC and next counter, one signal's raw value outside its DBC range:
        a setpoint beyond ±6.2832 rad or ±0.5 rad/s, a Mode above 3."""
        spec = self.cmd_spec
        sig = ("AngleSetpoint", "RateSetpoint", "Mode")[int(self.rng.integers(3))]
        raw = {"Mode": 1, "AngleSetpoint": int(self.rng.integers(-6_000_000, 6_000_000)),
               "RateSetpoint": int(self.rng.integers(-500_000, 500_000)), COUNTER_SIGNAL: self.cmd.counter.next()}
        bad = raw_outside(spec, sig, self.rng)
        assert bad is not None
        raw[sig] = bad
        self._certain(Reason.OUT_OF_RANGE)
        return frame(spec.frame_id, seal(spec, pack_raw(spec, raw)), timestamp=ts)

    def nan_bits(self, ts: float) -> can.Message:
        """The bits of a NaN or infinity as the payload of a listened ID, its CRC made right or not."""
        spec = self._listened_spec()
        data = nan_payload(spec.length, self.rng)
        if self.rng.random() < 0.5:
            data = seal(spec, data)
        return frame(spec.frame_id, data, timestamp=ts)

    def bad_timestamp(self, ts: float) -> can.Message:
        """A valid frame of a listened ID stamped NaN or ±inf."""
        msg = self._valid_of(self._listened_spec(), ts)
        msg.timestamp = odd_timestamp(self.rng)
        self._certain(Reason.BAD_TIMESTAMP)
        return msg

    def flags(self, ts: float) -> can.Message:
        """A valid frame of a listened ID as an error, remote, 29-bit or CAN FD frame (FD: up to 64 bytes)."""
        msg = self._valid_of(self._listened_spec(), ts)
        kind = int(self.rng.integers(4))
        data = bytes(msg.data)
        if kind == 0:
            self._certain(Reason.ERROR_FRAME)
            return frame(msg.arbitration_id, data, timestamp=ts, is_error_frame=True)
        if kind == 1:
            self._certain(Reason.REMOTE_FRAME)
            return frame(msg.arbitration_id, b"", timestamp=ts, dlc=len(data), is_remote_frame=True)
        if kind == 2:
            self._certain(Reason.EXTENDED_ID)
            return frame(msg.arbitration_id, data, timestamp=ts, is_extended_id=True)
        self._certain(Reason.FD_FRAME)
        size = (8, 12, 16, 20, 24, 32, 48, 64)[int(self.rng.integers(8))]
        return frame(msg.arbitration_id, data.ljust(size, b"\0"), timestamp=ts, is_fd=True)

    def sync_frame(self, ts: float) -> can.Message:
        """A valid SYNC (any cycle counter and planner time within range)."""
        self.cycle += 1
        return self.planner.encode("SYNC", {"CycleCounter": self.cycle % (1 << 24),
                                            "PlannerTime": float(self.rng.uniform(0, 1e6))}, timestamp=ts)

    def sync_damaged(self, ts: float) -> can.Message:
        """A SYNC with bits flipped (no CRC: it decodes, to another counter and time)."""
        msg = self.sync_frame(ts)
        return frame(msg.arbitration_id, flip_bits(msg.data, self.rng, int(self.rng.integers(1, 9))), timestamp=ts)

    def estop_frame(self, ts: float) -> can.Message:
        """A valid ESTOP: mostly RELEASE, a STOP one time in ten (then valid traffic releases and resets)."""
        active = "STOP" if self.rng.random() < 0.1 else "RELEASE"
        return self.estop.encode({"Reason": int(self.rng.integers(8)), "Active": active}, timestamp=ts)

    def estop_damaged(self, ts: float) -> can.Message:
        """An ESTOP with 1 or 2 bits flipped (CRC-8 over 16 bits catches them), or cut short."""
        msg = self.estop.encode({"Reason": 1, "Active": "STOP"}, timestamp=ts)
        if self.rng.random() < 0.7:
            self._certain(Reason.BAD_CRC)
            return frame(msg.arbitration_id, flip_bits(msg.data, self.rng, int(self.rng.integers(1, 3))),
                         timestamp=ts)
        self._certain(Reason.WRONG_DLC)
        return frame(msg.arbitration_id, msg.data[:1], timestamp=ts)

    def other_id(self, ts: float) -> can.Message:
        """A frame of another DBC message (another JC's command, telemetry, heartbeats, …), random data."""
        spec = self.others[int(self.rng.integers(len(self.others)))]
        self.tally.foreign += 1
        return frame(spec.frame_id, self.rng.integers(0, 256, spec.length).astype(np.uint8).tobytes(), timestamp=ts)

    def random_frame(self, ts: float) -> can.Message:
        """Any 11-bit ID (or, one in five, 29-bit), random flags and 0 to 8 random bytes."""
        extended = self.rng.random() < 0.2
        fid = int(self.rng.integers(0, 1 << 29 if extended else 1 << 11))
        data = self.rng.integers(0, 256, int(self.rng.integers(0, 9))).astype(np.uint8).tobytes()
        if fid in self.listened:
            if extended:
                self._certain(Reason.EXTENDED_ID)
            elif len(data) != (SPECS["SYNC"] if fid == SPECS["SYNC"].frame_id else
                               SPECS["ESTOP"] if fid == SPECS["ESTOP"].frame_id else self.cmd_spec).length:
                self._certain(Reason.WRONG_DLC)
        else:
            self.tally.foreign += 1
        return frame(fid, data, timestamp=ts, is_extended_id=extended)

    def random_listened(self, ts: float) -> can.Message:
        """Random data of the right length on a listened ID, its CRC made right half the time."""
        spec = self._listened_spec()
        data = bytearray(self.rng.integers(0, 256, spec.length).astype(np.uint8).tobytes())
        if self.rng.random() < 0.5:
            data = seal(spec, data)
        return frame(spec.frame_id, data, timestamp=ts)

    # the loop
    def tick(self) -> None:
        """One 5 ms tick: SYNC at each cycle start, 0 to 7 fuzzed frames, the JC's step, the joint moves on."""
        t = self.t_ns
        ts = t / 1e9
        rx: list[can.Message] = []
        if t % CYCLE == 0:
            rx.append(self.sync_frame(ts))
            self.tally.categories["sync"] += 1
            if t % (8 * CYCLE) == 0:  # the wandering target crosses to the other limit and beyond every 2 s
                self.target = -self.target
        picks = self.rng.choice(len(self._categories), size=int(self.rng.integers(0, 8)), p=self._p)
        for i in picks:
            name, _w, make = self._categories[int(i)]
            rx.append(make(ts))
            self.tally.categories[name] += 1
        self.tally.sent += len(rx)
        jc = self.jc
        q_before, booting = jc.q_ref, jc.state is State.BOOT
        self.outputs += jc.step(t, rx)
        self.states[jc.state] += 1
        if not (self.lo <= jc.q_ref <= self.hi and -self.vmax <= jc.v_ref <= self.vmax
                and -jc.torque_limit_nm <= jc.torque <= jc.torque_limit_nm):  # false for NaN too
            self.violations.append(f"t={ts:.3f} s: q_ref={jc.q_ref!r} v_ref={jc.v_ref!r} torque={jc.torque!r}")
        # the reference's motion too, not only the rate it reports (from BOOT it starts where the encoder is)
        if not booting and not abs(jc.q_ref - q_before) <= self.vmax * JC_TICK * 1e-9 * (1 + 1e-9) + 1e-15:
            self.violations.append(f"t={ts:.3f} s: q_ref moved {jc.q_ref - q_before!r} rad in one tick")
        self.fastest = max(self.fastest, abs(jc.q_ref - q_before) / (JC_TICK * 1e-9) if not booting else 0.0)
        self.rig.advance(JC_TICK * 1e-9)
        self.t_ns = t + JC_TICK

    def run(self, frames: int) -> None:
        while self.tally.sent < frames:
            self.tick()


def jc_books(jc: JointController) -> dict[str, int]:
    """Every frame a JC received, by where it went (each exactly once, docs/firmware.md)."""
    st_ = jc.stats
    return {"accepted": st_.accepted,
            "setpoint_rejected": sum(st_.rejected[p] for p in ("rate_limit", "angle_limit", "jump")),
            "ignored": sum(st_.ignored.values()), "taken": sum(st_.taken.values()), "filtered": st_.filtered,
            "codec_rejected": sum(jc.codec.rejections.values()),
            "estop_rejected": sum(jc._estop_codec.rejections.values())}


JC_FRAMES = 100_000


@pytest.fixture(scope="module")
def jc_fuzz() -> JCFuzzer:
    fuzz = JCFuzzer(seed=20_261_213)
    start = time.perf_counter()
    fuzz.run(JC_FRAMES)
    fuzz.seconds = time.perf_counter() - start  # type: ignore[attr-defined]
    return fuzz


def test_a_jc_fed_100_000_fuzzed_frames_raises_nothing_and_its_books_balance(jc_fuzz: JCFuzzer) -> None:
    """Every frame is accounted for exactly once: taken (a setpoint, SYNC, ESTOP, HOLD/IDLE/RESET), ignored for the
    JC's state, refused by the setpoint policy, rejected by a codec with a reason, or dropped by the acceptance
    filter; frames on IDs the JC does not listen to are exactly the filtered ones."""
    jc, tally = jc_fuzz.jc, jc_fuzz.tally
    assert tally.sent >= JC_FRAMES
    books = jc_books(jc)
    assert sum(books.values()) == tally.sent, books
    assert jc.stats.filtered == tally.foreign
    # the codec reasons the JC also counts are the command's own: never more than the codec's
    for reason, n in jc.stats.rejected.items():
        if reason.startswith("ESTOP "):
            assert jc._estop_codec.rejections[reason[6:]] == n
        elif reason not in ("rate_limit", "angle_limit", "jump"):
            assert n <= jc.codec.rejections[reason]


def test_every_frame_built_to_fail_a_check_is_rejected_for_that_reason(jc_fuzz: JCFuzzer) -> None:
    """Flags, timestamp and length decide alone: exactly the frames built to fail them are rejected for them. A
    CRC or range failure built in is always caught (other frames may fail the same check by chance: at least)."""
    jc, tally = jc_fuzz.jc, jc_fuzz.tally
    rejections = jc.codec.rejections + jc._estop_codec.rejections
    for reason in STRUCTURAL:
        assert rejections[reason.value] == tally.certain[reason.value], reason
    for reason in (Reason.BAD_CRC, Reason.OUT_OF_RANGE):
        assert rejections[reason.value] >= tally.certain[reason.value] > 0, reason
    assert rejections[Reason.REPEATED_COUNTER.value] > 0 and rejections[Reason.SKIPPED_COUNTER.value] > 0
    assert set(rejections) <= {r.value for r in Reason}


def test_a_fuzzed_jc_keeps_its_reference_and_torque_finite_and_within_its_limits(jc_fuzz: JCFuzzer) -> None:
    """At every tick: |torque| ≤ the torque limit, the reference inside the angle limits, |v_ref| ≤ the rate limit
    and the reference moved no more than the rate limit allows in a tick (the checks fail for NaN too). The fuzz is
    not vacuous: the JC spent ticks in every working state, took setpoints, had its reference cut at a limit and
    moved at the rate limit, and its telemetry always encoded and decodes."""
    jc = jc_fuzz.jc
    assert jc_fuzz.violations == []
    assert jc_fuzz.fastest == pytest.approx(jc_fuzz.vmax, rel=1e-6)
    assert jc.stats.accepted > 0.05 * jc_fuzz.tally.sent
    assert jc.stats.reference_limited > 0
    for state in (State.PRE_OPERATIONAL, State.OPERATIONAL, State.SAFE_HOLD):
        assert jc_fuzz.states[state] > 100, jc_fuzz.states
    listener = Codec(check_counters=False)
    assert all(isinstance(listener.decode(m), Decoded) for m in jc_fuzz.outputs)
    assert jc_fuzz.seconds < 120  # type: ignore[attr-defined]  # ~8 s here; a hang would show


# --- the planner fuzz -----------------------------------------------------------------------------------------------

#: what the planner receives: every message addressed to it (it sends none of them)
PLANNER_INPUTS = tuple(s for s in SPECS.values() if "PLANNER" in s.receivers and "PLANNER" not in s.senders)
CYCLIC = tuple(s for s in PLANNER_INPUTS if not s.name.startswith("HB_"))
HEARTBEATS = tuple(s for s in PLANNER_INPUTS if s.name.startswith("HB_"))
COUNTERS = ("Alive", "Seq")


class PlannerFuzzer:
    """A planner stepped at its 1 ms tick, fed each cycle the frames of every node it hears (values drawn near the
    robot's start or anywhere in their DBC range, counters counting or stuck), mutated, and garbage between."""

    def __init__(self, seed: int, config: PlannerConfig) -> None:
        self.rng = np.random.default_rng(seed)
        self.robot = build_robot(config.case)
        self.node = PlannerNode(self.robot, config)
        self.config = config
        self.senders = {s.name: Codec(node=next(iter(s.senders))) for s in PLANNER_INPUTS}
        self.accepted_ids = {s.frame_id for s in PLANNER_INPUTS}
        self.counters: Counter[str] = Counter()
        self.theta = np.array(self.robot.theta0, dtype=float)
        self.tally = Tally()
        self.valid = 0
        self.outputs: list[can.Message] = []
        self.pending: dict[int, list[can.Message]] = {}
        self.t_ns = 0
        #: every frame handed to the planner, with the tick it was handed over at
        self.delivered: list[tuple[int, can.Message]] = []

    def values(self, spec: MessageSpec, plausible: bool) -> dict[str, float | int]:
        """Values for every user signal: near the start pose (plausible) or uniform in the DBC range."""
        out: dict[str, float | int] = {}
        for name, lo, hi, _unit in spec.ranges:
            if name not in spec.user_signals:
                continue
            c = next(c for c in spec.codecs if c.name == name)
            if name in COUNTERS:
                self.counters[spec.name] += 0 if self.rng.random() < 0.05 else 1  # now and then stuck
                value: float | int = self.counters[spec.name] % 16
            elif c.identity:
                value = int(self.rng.integers(int(lo), int(hi) + 1))
            else:
                value = float(self.rng.uniform(lo, hi))
            out[name] = value
        if plausible:
            if spec.name.startswith("JC_TLM_"):
                i = [f"JC_TLM_{a}{k}" for a in "AB" for k in range(1, 7)].index(spec.name)
                out.update(Angle=float(self.theta[i]), Rate=0.0, State=2)
            elif spec.name == "GNC_ATT":
                out.update(Yaw=0.0, Pitch=0.0, Roll=0.0, Valid=1)
            elif spec.name == "GNC_RATE":
                out.update(RateX=0.0, RateY=0.0, RateZ=0.0, Valid=1)
            elif spec.name.endswith("_POS"):
                out.update(RelPosX=float(self.rng.uniform(-0.3, 0.3)), RelPosY=float(self.rng.uniform(-0.3, 0.3)),
                           RelPosZ=float(self.rng.uniform(-0.3, 0.3)), Valid=1, Age=0.03)
            elif spec.name.endswith("_ATT"):
                out.update(Age=0.03)
        return out

    def mutate(self, msg: can.Message, spec: MessageSpec) -> can.Message:
        """One mutation of a valid input frame, noting the reason where it is certain."""
        kind = int(self.rng.integers(10))
        ts, data = msg.timestamp, bytes(msg.data)
        certain = self.tally.certain
        if kind == 9:  # a valid frame stamped far in the past or future (a clock gone wrong): it decodes
            return frame(msg.arbitration_id, data, timestamp=ts + float(self.rng.choice([-1.0, 1.0]))
                         * float(10 ** self.rng.uniform(-3, 9)))
        if kind == 0:
            return frame(msg.arbitration_id, flip_bits(data, self.rng, int(self.rng.integers(1, 9))), timestamp=ts)
        if kind == 1:
            wrong = int(self.rng.integers(0, 16))
            certain[Reason.WRONG_DLC.value] += 1
            return frame(msg.arbitration_id, data, timestamp=ts, dlc=wrong if wrong != len(data) else 15)
        if kind == 2:
            cut = data[:int(self.rng.integers(0, len(data)))] if self.rng.random() < 0.5 else data + bytes(
                int(self.rng.integers(1, 57)))
            certain[Reason.WRONG_DLC.value] += 1
            return frame(msg.arbitration_id, cut, timestamp=ts)
        if kind == 3:
            certain[Reason.BAD_TIMESTAMP.value] += 1
            return frame(msg.arbitration_id, data, timestamp=odd_timestamp(self.rng))
        if kind == 4:
            certain[Reason.ERROR_FRAME.value] += 1
            return frame(msg.arbitration_id, data, timestamp=ts, is_error_frame=True)
        if kind == 5:
            certain[Reason.REMOTE_FRAME.value] += 1
            return frame(msg.arbitration_id, b"", timestamp=ts, dlc=len(data), is_remote_frame=True)
        if kind == 6:
            certain[Reason.EXTENDED_ID.value] += 1
            return frame(msg.arbitration_id, data, timestamp=ts, is_extended_id=True)
        if kind == 7:
            certain[Reason.FD_FRAME.value] += 1
            return frame(msg.arbitration_id, data.ljust(64, b"\0"), timestamp=ts, is_fd=True)
        # a raw value outside the DBC range, or the bits of a NaN
        sig = spec.message.signals[int(self.rng.integers(len(spec.message.signals)))]
        bad = raw_outside(spec, sig.name, self.rng)
        if bad is None or self.rng.random() < 0.3:
            return frame(msg.arbitration_id, nan_payload(spec.length, self.rng), timestamp=ts)
        raw = {s.name: 0 for s in spec.message.signals}
        raw[sig.name] = bad
        certain[Reason.OUT_OF_RANGE.value] += 1
        return frame(msg.arbitration_id, pack_raw(spec, raw), timestamp=ts)

    def garbage(self, ts: float) -> can.Message:
        """Random ID (DBC or not, 11 or 29 bits) and random bytes."""
        if self.rng.random() < 0.5:
            spec = list(SPECS.values())[int(self.rng.integers(len(SPECS)))]
            fid, n, ext = spec.frame_id, spec.length if self.rng.random() < 0.8 else int(self.rng.integers(9)), False
        else:
            ext = self.rng.random() < 0.2
            fid, n = int(self.rng.integers(0, 1 << 29 if ext else 1 << 11)), int(self.rng.integers(9))
        data = self.rng.integers(0, 256, n).astype(np.uint8).tobytes()
        if fid not in self.accepted_ids:
            self.tally.foreign += 1
        elif ext:
            self.tally.certain[Reason.EXTENDED_ID.value] += 1
        elif n != CODEC._by_id[fid].length:
            self.tally.certain[Reason.WRONG_DLC.value] += 1
        return frame(fid, data, timestamp=ts, is_extended_id=ext)

    def schedule(self, cycle_start: int) -> None:
        """This cycle's input frames, each due at a tick of the cycle (telemetry first, cameras last)."""
        plausible = self.rng.random() < 0.6
        if plausible:  # the robot drifts a little from cycle to cycle
            self.theta = np.clip(self.theta + self.rng.normal(0.0, 0.005, 12), -6.2, 6.2)
        specs = list(CYCLIC)
        if cycle_start % 1_000_000_000 == 0:
            specs += HEARTBEATS
        for spec in specs:
            if self.rng.random() < 0.02:
                continue  # lost
            at = cycle_start + MS * int(self.rng.integers(1, 35))
            ts = at / 1e9
            msg = self.senders[spec.name].encode(spec.name, self.values(spec, plausible), timestamp=ts)
            if self.rng.random() < 0.25:
                msg = self.mutate(msg, spec)
            else:
                self.valid += 1
            self.pending.setdefault(at, []).append(msg)
        for _ in range(int(self.rng.integers(0, 30))):
            at = cycle_start + MS * int(self.rng.integers(0, self.config.cycle_ns // MS))
            self.pending.setdefault(at, []).append(self.garbage(at / 1e9))
        if self.rng.random() < 0.02:  # now and then a node babbles: a burst of one of its frames
            spec = CYCLIC[int(self.rng.integers(len(CYCLIC)))]
            for _ in range(int(self.rng.integers(5, 60))):
                at = cycle_start + MS * int(self.rng.integers(0, self.config.cycle_ns // MS))
                msg = self.senders[spec.name].encode(spec.name, self.values(spec, plausible), timestamp=at / 1e9)
                self.valid += 1
                self.pending.setdefault(at, []).append(msg)

    def run(self, frames: int) -> None:
        cycle_ns = self.config.cycle_ns
        node, step = self.node, self.node.step
        while True:  # whole cycles: every frame scheduled (and tallied) is delivered
            t = self.t_ns
            if t % cycle_ns == 0:
                if self.tally.sent >= frames:
                    assert not self.pending
                    return
                self.schedule(t)
            rx = self.pending.pop(t, [])
            self.tally.sent += len(rx)
            self.delivered += [(t, m) for m in rx]
            self.outputs += step(t, rx)
            self.t_ns = t + node.period_ns


PLANNER_FRAMES = 100_000
REASONS = frozenset(r.value for r in Reason)


def run_planner(seed: int, config: PlannerConfig) -> PlannerFuzzer:
    fuzz = PlannerFuzzer(seed, config)
    start = time.perf_counter()
    fuzz.run(PLANNER_FRAMES)
    fuzz.seconds = time.perf_counter() - start  # type: ignore[attr-defined]
    return fuzz


def check_planner(fuzz: PlannerFuzzer) -> None:
    """What every fuzzed planner must show: books balanced, reasons right, commands inside the DBC, detections
    well-formed."""
    node, tally = fuzz.node, fuzz.tally
    rejections = node.codec.rejections
    assert set(rejections) <= REASONS
    assert node.filtered == tally.foreign  # its acceptance filter drops exactly the IDs it does not hear
    for reason in STRUCTURAL:
        assert rejections[reason.value] == tally.certain[reason.value], reason
    assert rejections[Reason.OUT_OF_RANGE.value] >= tally.certain[Reason.OUT_OF_RANGE.value] > 0
    decoded = tally.sent - node.filtered - sum(rejections.values())
    assert decoded >= fuzz.valid  # every valid frame was taken (bad ones may decode: no CRC on telemetry)
    listener = Codec(check_counters=False)
    for msg in fuzz.outputs:
        res = listener.decode(msg)
        assert isinstance(res, Decoded), res
        spec = SPECS[res.name]
        for name, lo, hi, _unit in spec.ranges:
            assert lo - 1e-9 <= res.values[name] <= hi + 1e-9, (res.name, name, res.values[name])
    kinds = set(get_args(DetectionKind))
    for d in node.supervisor.detections:
        assert d.node in NODES and d.kind in kinds and d.detail, d
        assert d.t_ns % fuzz.config.cycle_ns == fuzz.config.compute_ns  # made at a planning release
    assert fuzz.seconds < 180  # type: ignore[attr-defined]


def expected_detections(fuzz: PlannerFuzzer, until_ns: int) -> set[tuple[str, str, int]]:
    """(node, kind, release) for the first release at which each rule of docs/faults.md holds on the frames the
    fuzzer handed over, read from the frames alone (not from the Supervisor's counters): a watched frame whose
    latest timestamp lies before the start of two windows in a row (or none by 2 s), a heartbeat older than
    2.5 s (two missed, or none by then), a counter repeated twice, a frame count over 4 × the node's frames + 4,
    a JC's reported angle at 2π less 1 mrad or rate over 0.5 rad/s; the planner when every node turns lost at
    once."""
    cycle, compute = fuzz.config.cycle_ns, fuzz.config.compute_ns
    listener, sender = Codec(node="PLANNER"), {}
    for spec in PLANNER_INPUTS:
        sender[spec.frame_id] = next(iter(spec.senders))
    watched = {s.name: next(iter(s.senders)) for s in CYCLIC}
    beats = {s.name: next(iter(s.senders)) for s in HEARTBEATS}
    nodes = set(watched.values())
    budget = {n: 4 * (sum(1 for v in watched.values() if v == n) + 1) + 4 for n in nodes}
    found: dict[tuple[str, str], int] = {}
    last_rx: dict[str, int] = {}
    beat: dict[str, int] = {}
    counter: dict[str, list[int]] = {}
    missed_before: set[str] = set()
    frames = iter(fuzz.delivered)
    pending = next(frames, None)
    release, prev = compute, 0
    while release <= until_ns:
        seen: Counter[str] = Counter()
        flags: set[tuple[str, str]] = set()
        while pending is not None and pending[0] <= release:
            _t, msg = pending
            pending = next(frames, None)
            if msg.arbitration_id in sender:
                seen[sender[msg.arbitration_id]] += 1
            if not listener.accepts(msg.arbitration_id):
                continue
            res = listener.decode(msg)
            if not isinstance(res, Decoded):
                continue
            t_rx, v = int(round(msg.timestamp * 1e9)), res.values
            if res.name in beats:
                beat[beats[res.name]] = t_rx
            if res.name not in watched:
                continue
            node = watched[res.name]
            last_rx[res.name] = t_rx
            signal = next((c for c in COUNTERS if c in v), None)
            if signal is not None:
                history = counter.setdefault(res.name, [])
                history.append(int(v[signal]))
                if len(history) >= 3 and history[-1] == history[-2] == history[-3]:
                    flags.add((node, "frozen"))
            if res.name.startswith("JC_TLM_") and (abs(v["Angle"]) >= 2 * math.pi - 1e-3 or abs(v["Rate"]) > 0.5):
                flags.add((node, "out_of_limits"))
        missed_now = {name for name, t in last_rx.items() if t <= prev}
        for name, node in watched.items():
            if (name not in last_rx and release >= 2 * S) or (name in missed_now and name in missed_before):
                flags.add((node, "lost"))
        missed_before = missed_now
        for node in nodes:
            if seen[node] > budget[node]:
                flags.add((node, "babbling"))
            if (node not in beat and release >= 2.5 * S) or (node in beat and release - beat[node] > 2.5 * S):
                flags.add((node, "lost"))
        new = {f for f in flags if f not in found}
        if {n for n, k in new if k == "lost"} == nodes and ("PLANNER", "lost") not in found:
            new.add(("PLANNER", "lost"))
        for f in new:
            found[f] = release
        prev, release = release, release + cycle
    return {(n, k, t) for (n, k), t in found.items()}


def test_a_supervised_planner_fed_100_000_fuzzed_frames_raises_nothing_and_stops_on_what_it_detects() -> None:
    """With supervision on (the product's default), garbage telemetry is detected (out of limits, frozen
    counters, lost frames, babbling) and the planner stops: ESTOP, then SYNC and ESTOP every cycle. The frame
    path keeps being fuzzed all the while. Each detection is the one the frames call for, at the release they
    call for it (`expected_detections`), and none is missing up to the stop."""
    fuzz = run_planner(7, PlannerConfig(case="dual"))
    check_planner(fuzz)
    node = fuzz.node
    assert node.stop_cause is not None and node.supervisor.detections
    made = {(d.node, d.kind, d.t_ns) for d in node.supervisor.detections}
    assert made == expected_detections(fuzz, node.stopped_ns)
    names = Counter(CODEC.name_of(m.arbitration_id) for m in fuzz.outputs)
    assert names["ESTOP"] > 0


def test_a_reporting_planner_fed_100_000_fuzzed_frames_makes_exactly_the_detections_the_frames_call_for() -> None:
    """With ``report`` the planner never stops, so its supervision judges the whole fuzz: every detection of every
    kind is the one `expected_detections` reads off the frames, at the same release, and none is missing."""
    fuzz = run_planner(7, PlannerConfig(case="dual", fault_reaction="report"))
    check_planner(fuzz)
    made = {(d.node, d.kind, d.t_ns) for d in fuzz.node.supervisor.detections}
    assert {k for _n, k, _t in made} == set(get_args(DetectionKind))  # each kind met, so each rule was judged
    assert made == expected_detections(fuzz, fuzz.t_ns)
    assert not any(CODEC.name_of(m.arbitration_id) == "ESTOP" for m in fuzz.outputs)  # it only reports


@pytest.mark.parametrize("case", ["dual", "balance"])
def test_an_unsupervised_planner_plans_through_100_000_fuzzed_frames_inside_the_dbc_ranges(case: str) -> None:
    """Supervision off, so that the planning path itself meets the fuzzed telemetry, attitudes and camera poses
    past any first detection: every cycle with all its inputs plans, and every joint (and wheel) command it
    sends encodes and decodes inside the DBC ranges, whatever the telemetry said."""
    fuzz = run_planner(11, PlannerConfig(case=case, supervision=SupervisionConfig(enabled=False)))
    check_planner(fuzz)
    node = fuzz.node
    assert node.stats.planned > 0.3 * node.stats.cycles
    names = Counter(CODEC.name_of(m.arbitration_id) for m in fuzz.outputs)
    assert names["JC_CMD_A1"] == node.stats.planned
    if case == "balance":
        assert names["RW_CMD"] == node.stats.planned


# --- property tests of the codec ------------------------------------------------------------------------------------

MESSAGES = sorted(SPECS)


@st.composite
def message_values(draw: st.DrawFn, names: list[str] = MESSAGES) -> tuple[str, dict[str, float | int]]:
    """A DBC message of ``names`` and values for its user signals, each inside its range (integers for unscaled
    signals)."""
    name = draw(st.sampled_from(names))
    spec = SPECS[name]
    values: dict[str, float | int] = {}
    for sig, lo, hi, _unit in spec.ranges:
        if sig not in spec.user_signals:
            continue
        c = next(c for c in spec.codecs if c.name == sig)
        if c.identity:
            values[sig] = draw(st.integers(int(lo), int(hi)))
        else:
            values[sig] = draw(st.floats(lo, hi, allow_nan=False, allow_infinity=False))
    return name, values


def _lsb(spec: MessageSpec, sig: str) -> float:
    return abs(next(c for c in spec.codecs if c.name == sig).scale)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(message_values(), st.integers(0, 15))
def test_every_message_round_trips_within_one_lsb_for_values_inside_its_range(
        mv: tuple[str, dict[str, float | int]], counter: int) -> None:
    """encode → decode gives back every value within one LSB (half an LSB of rounding, and the widening of the
    bounds), the counter as given, a correct CRC; the test's own bit packer agrees with the codec's bytes."""
    name, values = mv
    spec = SPECS[name]
    codec = Codec(check_counters=False)
    e2e = spec.e2e is not None
    msg = codec.encode(name, values, counter=counter if e2e else None, timestamp=1.5)
    res = codec.decode(msg)
    assert isinstance(res, Decoded), res
    for sig, v in values.items():
        assert abs(res.values[sig] - v) <= _lsb(spec, sig), (sig, v, res.values[sig])
    raw = {c.name: round((res.values[c.name] - c.offset) / c.scale) for c in spec.codecs}
    assert pack_raw(spec, raw) == msg.data
    if e2e:
        assert res.counter == counter and res.values[COUNTER_SIGNAL] == counter
        assert res.values[CRC_SIGNAL] == e2e_crc(spec.e2e.data_id, msg.data, spec.e2e.crc_byte)  # type: ignore[union-attr]


BAD_NUMBERS = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308]),
                        st.floats(allow_nan=True, allow_infinity=True))


@settings(max_examples=300, deadline=None)
@given(message_values(), st.data())
def test_encode_refuses_out_of_range_and_non_finite_values_with_an_encode_error(
        mv: tuple[str, dict[str, float | int]], data: st.DataObject) -> None:
    """One signal set to NaN, ±inf, or any float outside its range: `EncodeError`, never another exception (and
    never a frame)."""
    name, values = mv
    spec = SPECS[name]
    sig = data.draw(st.sampled_from(sorted(values)))
    lo, hi = next((lo, hi) for n, lo, hi, _u in spec.ranges if n == sig)
    tol = _lsb(spec, sig) * 1e-6
    bad = data.draw(BAD_NUMBERS.filter(lambda x: not (lo - tol <= x <= hi + tol)))
    values = {**values, sig: bad}
    with pytest.raises(EncodeError):
        Codec().encode(name, values, counter=0 if spec.e2e is not None else None)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, (1 << 29) - 1), st.binary(max_size=64), st.integers(0, 64), st.booleans(), st.booleans(),
       st.booleans(), st.booleans(), st.one_of(st.floats(), st.just(0.0)),
       st.sampled_from([None, *sorted(NODES)]), st.booleans())
def test_decode_of_any_frame_returns_decoded_or_a_counted_rejection(
        fid: int, data: bytes, dlc: int, extended: bool, remote: bool, error: bool, fd: bool, ts: float,
        node: str | None, on_dbc_id: bool) -> None:
    """Any ID, bytes, DLC, flags and timestamp, for any node: `Decoded` or `Rejected`, never an exception; a
    rejection is counted under its reason; a decoded frame's values lie inside their DBC ranges."""
    if on_dbc_id:  # half the frames on DBC IDs, with their length, so that they reach the deeper checks
        spec = SPECS[MESSAGES[fid % len(MESSAGES)]]
        fid, data, dlc = spec.frame_id, (data + bytes(8))[:spec.length], spec.length
    for fast in (True, False):
        codec = Codec(node=node, fast=fast)
        msg = frame(fid if extended or fid < 2048 else fid & 0x7FF, data, timestamp=ts, dlc=dlc,
                    is_extended_id=extended, is_remote_frame=remote, is_error_frame=error, is_fd=fd)
        res = codec.decode(msg)
        assert isinstance(res, Decoded | Rejected)
        if isinstance(res, Rejected):
            assert codec.rejections == {res.reason.value: 1}
        else:
            assert not codec.rejections
            for name, lo, hi, _unit in SPECS[res.name].ranges:
                tol = _lsb(SPECS[res.name], name) * 1e-6
                assert lo - tol <= res.values[name] <= hi + tol


E2E_MESSAGES = [m for m in MESSAGES if SPECS[m].e2e is not None]


@settings(max_examples=200, deadline=None)
@given(message_values(E2E_MESSAGES), st.lists(st.integers(0, 15), min_size=1, max_size=20))
def test_a_receiver_takes_an_e2e_frame_only_with_a_correct_crc_and_the_next_counter(
        mv: tuple[str, dict[str, float | int]], counters: list[int]) -> None:
    """Frames of in-range values sealed with a correct CRC and any counter sequence: each is taken iff its
    counter advances by exactly 1 (tolerance 1) from the last one the receiver took, else rejected as repeated or
    skipped; every frame drawn is judged (none is out of range)."""
    name, values = mv
    sender, receiver = Codec(check_counters=False), Codec()
    last: int | None = None
    for counter in counters:
        res = receiver.decode(sender.encode(name, values, counter=counter))
        delta = None if last is None else (counter - last) % 16
        if delta is None or delta == 1:
            assert isinstance(res, Decoded) and res.counter == counter, res
            last = counter
        else:
            assert isinstance(res, Rejected)
            assert res.reason == (Reason.REPEATED_COUNTER if delta == 0 else Reason.SKIPPED_COUNTER)
            if delta != 0:
                last = counter  # a skip resynchronises on the frame it rejected
