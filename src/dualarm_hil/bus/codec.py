"""The codec: DBC frames to and from ``can.Message`` through cantools, with strict checks both ways.

Encoding checks every signal is known, present and inside its DBC [min|max] before cantools packs it, and fills in
the alive counter and CRC of E2E frames. Decoding checks the frame kind, ID, DLC, CRC, every value's range and the
alive counter, and returns :class:`Decoded` or :class:`Rejected`; rejections are counted by reason, never applied.

Speed: by default the bits are packed by the compiled bitstruct formats cantools builds for each message
(``cantools.database.utils.create_encode_decode_formats``), with the scaling and range checks done in one pass
here; ``Codec(fast=False)`` runs cantools' ``Message.encode(strict=True)`` / ``Message.decode`` instead. Tests pin
the two paths to identical bytes and values for every message.
"""

from __future__ import annotations

import difflib
import functools
import numbers
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum
from typing import NamedTuple, NoReturn

import can
from cantools.database.can import Database, Message
from cantools.database.errors import DecodeError
from cantools.database.utils import create_encode_decode_formats

from dualarm_hil.bus.dbc import load_database
from dualarm_hil.bus.e2e import COUNTER_MODULO, AliveCounter, E2EReceiver, e2e_crc
from dualarm_hil.bus.validate import (
    COUNTER_SIGNAL,
    CRC_SIGNAL,
    attribute,
    check_database,
    frame_class,
    is_e2e,
    raw_bounds,
)

SignalValue = float | int
#: The largest timestamp [s] a received frame may carry: every receiver turns it into integer nanoseconds
#: (``int(round(t * 1e9))``), which NaN, ±inf and a finite stamp beyond ~1.8e299 s (×1e9 overflows) make raise;
#: the bound is that of an int64 nanosecond time (2**63 ns, year 2262 as a Unix time), far above any bus clock.
MAX_TIMESTAMP_S = 2**63 / 1e9


class EncodeError(ValueError):
    """A frame could not be encoded: unknown message or signal, missing signal, or a value out of range."""


class Reason(StrEnum):
    """Why a received frame was rejected (the keys of :attr:`Codec.rejections`)."""

    ERROR_FRAME = "error_frame"
    REMOTE_FRAME = "remote_frame"
    EXTENDED_ID = "extended_id"
    FD_FRAME = "fd_frame"
    UNKNOWN_ID = "unknown_id"
    NOT_ADDRESSED = "not_addressed"
    OWN_ID = "own_id"
    WRONG_DLC = "wrong_dlc"
    BAD_CRC = "bad_crc"
    UNDECODABLE = "undecodable"
    OUT_OF_RANGE = "out_of_range"
    REPEATED_COUNTER = "repeated_counter"
    SKIPPED_COUNTER = "skipped_counter"
    BAD_TIMESTAMP = "bad_timestamp"


class Decoded(NamedTuple):
    """A frame that passed every check: its message name, ID, physical values, alive counter and timestamp.

    Immutable (a NamedTuple rather than a frozen dataclass: it is built for every frame and is 5x cheaper).
    """

    name: str
    frame_id: int
    values: Mapping[str, SignalValue]
    timestamp: float
    counter: int | None = None


@dataclass(frozen=True, slots=True)
class Rejected:
    """A frame that failed a check: why, which frame, and a human-readable detail."""

    reason: Reason
    frame_id: int
    name: str | None
    detail: str
    timestamp: float


@dataclass(frozen=True, slots=True)
class E2ELayout:
    """Where an E2E frame keeps its CRC byte and counter, and its data ID (all read from the DBC)."""

    data_id: int
    crc_byte: int


@dataclass(frozen=True, slots=True)
class SignalCodec:
    """One signal's physical range, raw range and linear scaling, as the fast path uses them.

    ``minimum``/``maximum`` are the DBC bounds widened by a millionth of an LSB, so that a decoded bound
    (e.g. 314160 * 1e-5 = 3.1416000000000004) encodes again; raw values still round inside the DBC range.
    """

    name: str
    minimum: float
    maximum: float
    unit: str
    scale: float
    offset: float
    raw_min: int
    raw_max: int
    identity: bool


@dataclass(frozen=True, slots=True)
class MessageSpec:
    """What the codec needs of one DBC message, precomputed once per database."""

    message: Message
    name: str
    frame_id: int
    length: int
    frame_class: str
    senders: frozenset[str]
    receivers: frozenset[str]
    signals: tuple[str, ...]
    #: Signals the caller supplies on encode (all of them, less CRC and AliveCounter for E2E frames).
    user_signals: frozenset[str]
    #: (signal, min, max, unit) for every signal, from the DBC.
    ranges: tuple[tuple[str, float, float, str], ...]
    #: (signal, min - tol, max + tol) with tol far below one LSB, to absorb float rounding on decode.
    decode_bounds: tuple[tuple[str, float, float], ...]
    choices: Mapping[str, Mapping[str, int]]
    e2e: E2ELayout | None
    #: Per-signal scaling in DBC order and the compiled bitstruct format cantools builds for the message.
    codecs: tuple[SignalCodec, ...]
    packer: object
    #: The same as plain tuples for the hot loops: (name, min, max, scale, offset, identity) of user signals, and
    #: (name, raw_min, raw_max, scale, offset, identity) of the signals whose DBC range is narrower than their
    #: bits can carry or that need scaling (a 1-bit flag with range [0|1] needs neither).
    encode_table: tuple[tuple[str, float, float, float, float, bool], ...]
    decode_table: tuple[tuple[str, int, int, float, float, bool], ...]

    def range_of(self, signal: str) -> tuple[float, float]:
        """The DBC [min, max] of one signal of this message."""
        for name, lo, hi, _unit in self.ranges:
            if name == signal:
                return lo, hi
        raise EncodeError(f"{self.name}: unknown signal {signal!r} (signals: {', '.join(self.signals)})")


def _spec(message: Message) -> MessageSpec:
    ranges = []
    bounds = []
    codecs = []
    choices: dict[str, dict[str, int]] = {}
    for s in message.signals:
        lo, hi = float(s.minimum), float(s.maximum)  # check_database guarantees both are set
        ranges.append((s.name, lo, hi, s.unit or ""))
        tol = abs(s.scale) * 1e-6
        bounds.append((s.name, lo - tol, hi + tol))
        identity = s.scale == 1 and s.offset == 0
        codecs.append(SignalCodec(s.name, lo - tol, hi + tol, s.unit or "", s.scale, s.offset,
                                  round((lo - s.offset) / s.scale), round((hi - s.offset) / s.scale), identity))
        if s.choices:
            choices[s.name] = {str(v): int(k) for k, v in sorted(s.choices.items())}
    e2e = None
    names = [s.name for s in message.signals]
    user = set(names)
    if is_e2e(message):
        crc = message.get_signal_by_name(CRC_SIGNAL)
        data_id = attribute(message, "E2EDataID")
        assert isinstance(data_id, int)
        e2e = E2ELayout(data_id=data_id, crc_byte=crc.start // 8)
        user -= {CRC_SIGNAL, COUNTER_SIGNAL}
    receivers = set()
    for s in message.signals:
        receivers |= set(s.receivers)
    return MessageSpec(message=message, name=message.name, frame_id=message.frame_id, length=message.length,
                       frame_class=frame_class(message), senders=frozenset(message.senders),
                       receivers=frozenset(receivers), signals=tuple(names), user_signals=frozenset(user),
                       ranges=tuple(ranges), decode_bounds=tuple(bounds), choices=choices, e2e=e2e,
                       codecs=tuple(codecs),
                       encode_table=tuple((c.name, c.minimum, c.maximum, c.scale, c.offset, c.identity)
                                          for c in codecs if c.name in user),
                       decode_table=tuple((c.name, c.raw_min, c.raw_max, c.scale, c.offset, c.identity)
                                          for c, sig in zip(codecs, message.signals, strict=True)
                                          if not c.identity or (c.raw_min, c.raw_max) != raw_bounds(sig)),
                       packer=create_encode_decode_formats(message.signals, message.length).little_endian)


@functools.lru_cache(maxsize=8)
def message_specs(db: Database) -> dict[str, MessageSpec]:
    """The specs of every message of ``db`` by name, after checking the database obeys the wire rules."""
    problems = check_database(db)
    if problems:
        raise ValueError("the DBC breaks the wire rules:\n  " + "\n  ".join(problems))
    return {m.name: _spec(m) for m in db.messages}


class Codec:
    """Encode and decode this bus's frames for one node (or for a listener, ``node=None``).

    ``node`` names the DBC node this codec serves: frames not addressed to it, and frames carrying an ID it sends
    itself, are rejected. ``counter_tolerance`` is the largest alive-counter advance accepted on E2E frames (1 =
    no frame may be lost); ``check_counters=False`` checks only the CRC (for passive listeners that join late).
    ``fast=False`` packs and unpacks with cantools' Message.encode(strict=True)/decode (the reference path).
    """

    def __init__(self, db: Database | None = None, *, node: str | None = None, counter_tolerance: int = 1,
                 check_counters: bool = True, fast: bool = True) -> None:
        self.db = db if db is not None else load_database()
        self.specs = message_specs(self.db)
        self._by_id = {spec.frame_id: spec for spec in self.specs.values()}
        if node is not None and node not in {n.name for n in self.db.nodes}:
            raise ValueError(f"unknown node {node!r} (nodes: {', '.join(n.name for n in self.db.nodes)})")
        self.node = node
        E2EReceiver(counter_tolerance)  # validates the tolerance now, not at the first frame
        self.counter_tolerance = counter_tolerance
        self.check_counters = check_counters
        self.fast = fast
        self.receivers: dict[str, E2EReceiver] = {}
        #: Rejected frames counted by :class:`Reason`.
        self.rejections: Counter[str] = Counter()

    # -- lookup ---------------------------------------------------------------------------------------------
    def spec(self, name: str) -> MessageSpec:
        """The spec of message ``name``; raises :class:`EncodeError` naming close matches if unknown."""
        try:
            return self.specs[name]
        except KeyError:
            close = difflib.get_close_matches(name, self.specs, n=3)
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise EncodeError(f"unknown message {name!r}{hint}") from None

    def frame_id(self, name: str) -> int:
        """The CAN ID of message ``name``."""
        return self.spec(name).frame_id

    def name_of(self, frame_id: int) -> str | None:
        """The message name of a CAN ID, or None if the DBC does not define it."""
        spec = self._by_id.get(frame_id)
        return spec.name if spec is not None else None

    def receiver(self, name: str) -> E2EReceiver:
        """The receive-side counter state of E2E message ``name`` (created on first use)."""
        rx = self.receivers.get(name)
        if rx is None:
            rx = self.receivers[name] = E2EReceiver(self.counter_tolerance)
        return rx

    # -- encode ---------------------------------------------------------------------------------------------
    def encode(self, name: str, values: Mapping[str, SignalValue | str], *, counter: int | None = None,
               timestamp: float = 0.0) -> can.Message:
        """Encode message ``name`` from physical ``values`` (choice names allowed for enum signals).

        E2E frames need ``counter`` (0..15; keep it with :class:`E2ESender` or :class:`AliveCounter`) and get their
        CRC computed here; their ``values`` must not hold CRC or AliveCounter.
        """
        spec = self.specs.get(name) or self.spec(name)
        if len(values) != len(spec.user_signals):
            self._raise_signal_set(spec, values, counter)
        e2e = spec.e2e
        if e2e is not None:
            if counter is None:
                raise EncodeError(f"{name} is E2E protected: pass counter= (0..15), e.g. from an E2ESender")
            if type(counter) is not int or not 0 <= counter < COUNTER_MODULO:
                raise EncodeError(f"{name}: alive counter {counter!r} outside 0..{COUNTER_MODULO - 1}")
        elif counter is not None:
            raise EncodeError(f"{name} has no alive counter (not E2E protected); do not pass counter=")
        raw: dict[str, int | None] = {}
        problem = None
        try:
            for sig, lo, hi, scale, offset, identity in spec.encode_table:
                v = values[sig]
                if not lo <= v <= hi:  # type: ignore[operator]
                    problem = self._range_message(spec, sig, v)
                    break
                raw[sig] = round(v) if identity else round((v - offset) / scale)  # type: ignore[operator]
        except TypeError:  # a choice name (or junk): convert, then encode the numbers
            problem = "convert"
        except KeyError:
            problem = "signals"
        if problem is not None:
            if problem == "convert":
                return self.encode(name, self._choices_to_numbers(spec, values), counter=counter,
                                   timestamp=timestamp)
            if problem == "signals":
                self._raise_signal_set(spec, values, counter)
            raise EncodeError(problem)
        if e2e is not None:
            raw[COUNTER_SIGNAL] = counter
            raw[CRC_SIGNAL] = 0  # computed below over the packed bytes
        if self.fast:
            payload = bytearray(spec.packer.pack(raw)[::-1])  # type: ignore[attr-defined]
        else:
            physical = dict(values)
            if e2e is not None:
                physical[COUNTER_SIGNAL] = counter  # type: ignore[assignment]
                physical[CRC_SIGNAL] = 0
            payload = bytearray(spec.message.encode(physical, strict=True))
        if e2e is not None:
            payload[e2e.crc_byte] = e2e_crc(e2e.data_id, payload, e2e.crc_byte)
        return can.Message(arbitration_id=spec.frame_id, data=payload, is_extended_id=False, dlc=spec.length,
                           timestamp=timestamp)

    def _raise_signal_set(self, spec: MessageSpec, values: Mapping[str, object], counter: int | None) -> NoReturn:
        given = set(values)
        unknown = given - set(spec.signals)
        if unknown:
            raise EncodeError(f"{spec.name}: unknown signal(s) {', '.join(sorted(map(repr, unknown)))} "
                              f"(signals: {', '.join(sorted(spec.user_signals))})")
        filled = given - spec.user_signals
        if filled:
            raise EncodeError(f"{spec.name}: {', '.join(sorted(filled))} are filled in by the codec "
                              "(pass counter= instead)")
        missing = spec.user_signals - given
        raise EncodeError(f"{spec.name}: missing signal(s) {', '.join(sorted(map(repr, missing)))}")

    @staticmethod
    def _range_message(spec: MessageSpec, sig: str, value: object) -> str:
        lo, hi = spec.range_of(sig)
        unit = next(u for n, _lo, _hi, u in spec.ranges if n == sig)
        unit = f" {unit}" if unit else ""
        return f"{spec.name}.{sig} = {value!r}{unit} out of range [{lo:g}, {hi:g}]{unit}"

    @staticmethod
    def _choices_to_numbers(spec: MessageSpec, values: Mapping[str, SignalValue | str]) -> dict[str, SignalValue]:
        """Replace choice names (e.g. Mode="TRACK") by their numbers; anything else not a number is an error."""
        out: dict[str, SignalValue] = {}
        for sig, value in values.items():
            if isinstance(value, numbers.Real):
                out[sig] = value  # type: ignore[assignment]
                continue
            table = spec.choices.get(sig)
            if isinstance(value, str) and table is not None:
                if value not in table:
                    raise EncodeError(f"{spec.name}.{sig} = {value!r} is not one of {', '.join(table)}") from None
                out[sig] = table[value]
            else:
                raise EncodeError(f"{spec.name}.{sig} = {value!r}: expected a number") from None
        return out

    # -- decode ---------------------------------------------------------------------------------------------
    def _reject(self, reason: Reason, msg: can.Message, spec: MessageSpec | None, detail: str) -> Rejected:
        self.rejections[reason.value] += 1
        return Rejected(reason, msg.arbitration_id, spec.name if spec is not None else None, detail, msg.timestamp)

    def accepts(self, frame_id: int) -> bool:
        """Whether a frame with this standard ID is one this codec's node receives (an acceptance filter)."""
        spec = self._by_id.get(frame_id)
        if spec is None:
            return False
        node = self.node
        return node is None or (node in spec.receivers and node not in spec.senders)

    def decode(self, msg: can.Message) -> Decoded | Rejected:
        """Check and decode one received frame; a :class:`Rejected` is also counted in :attr:`rejections`."""
        if not -MAX_TIMESTAMP_S < msg.timestamp < MAX_TIMESTAMP_S:  # NaN fails the comparison too
            return self._reject(Reason.BAD_TIMESTAMP, msg, None, f"timestamp {msg.timestamp!r} is not a time "
                                f"(finite, within ±{MAX_TIMESTAMP_S:.4g} s)")
        if msg.is_error_frame:
            return self._reject(Reason.ERROR_FRAME, msg, None, "error frame")
        if msg.is_remote_frame:
            return self._reject(Reason.REMOTE_FRAME, msg, None, "remote frame")
        if msg.is_extended_id:
            return self._reject(Reason.EXTENDED_ID, msg, None, f"29-bit ID {msg.arbitration_id:#x}")
        if msg.is_fd:
            return self._reject(Reason.FD_FRAME, msg, None, "CAN FD frame on a classic bus")
        spec = self._by_id.get(msg.arbitration_id)
        if spec is None:
            return self._reject(Reason.UNKNOWN_ID, msg, None, f"ID {msg.arbitration_id:#05x} not in the DBC")
        node = self.node
        if node is not None:
            if node in spec.senders:
                return self._reject(Reason.OWN_ID, msg, spec, f"{spec.name} is sent by {node} itself")
            if node not in spec.receivers:
                return self._reject(Reason.NOT_ADDRESSED, msg, spec, f"{spec.name} is not addressed to {node}")
        data = msg.data
        if msg.dlc != spec.length or len(data) != spec.length:
            return self._reject(Reason.WRONG_DLC, msg, spec,
                                f"{spec.name}: DLC {msg.dlc} / {len(data)} data bytes, DBC says {spec.length}")
        e2e = spec.e2e
        if e2e is not None:
            crc = e2e_crc(e2e.data_id, data, e2e.crc_byte)
            if crc != data[e2e.crc_byte]:
                return self._reject(Reason.BAD_CRC, msg, spec,
                                    f"{spec.name}: CRC {data[e2e.crc_byte]:#04x}, computed {crc:#04x}")
        if self.fast:
            try:
                raw = spec.packer.unpack(data[::-1])  # type: ignore[attr-defined]
            except Exception as exc:  # bitstruct raises different errors in CPython and PyPy
                return self._reject(Reason.UNDECODABLE, msg, spec, f"{spec.name}: {exc}")
            values: dict[str, SignalValue] = raw
            for sig, rlo, rhi, scale, offset, identity in spec.decode_table:
                r = raw[sig]
                if not rlo <= r <= rhi:
                    return self._out_of_range(msg, spec, sig, r * scale + offset)
                if not identity:
                    values[sig] = r * scale + offset
        else:
            try:
                values = spec.message.decode(bytes(data), decode_choices=False)  # type: ignore[assignment]
            except (DecodeError, ValueError) as exc:
                return self._reject(Reason.UNDECODABLE, msg, spec, f"{spec.name}: {exc}")
            for sig, lo, hi in spec.decode_bounds:
                v = values[sig]
                if not lo <= v <= hi:
                    return self._out_of_range(msg, spec, sig, v)
        counter = None
        if e2e is not None:
            counter = int(values[COUNTER_SIGNAL])
            if self.check_counters:
                rx = self.receivers.get(spec.name) or self.receiver(spec.name)
                last = rx.last
                problem = rx.check(counter)
                if problem is not None:
                    return self._reject(Reason(problem), msg, spec,
                                        f"{spec.name}: counter {counter} after {last}")
        return Decoded(spec.name, spec.frame_id, values, msg.timestamp, counter)

    def _out_of_range(self, msg: can.Message, spec: MessageSpec, sig: str, value: SignalValue) -> Rejected:
        lo, hi = spec.range_of(sig)
        return self._reject(Reason.OUT_OF_RANGE, msg, spec,
                            f"{spec.name}.{sig} = {value!r} outside the DBC range [{lo:g}, {hi:g}]")

    def reset_counters(self) -> None:
        """Forget every receive-side counter (e.g. after the node restarts)."""
        for rx in self.receivers.values():
            rx.reset()


class E2ESender:
    """A sender of one E2E message that keeps its own alive counter: ``encode(values)`` numbers frames 0, 1, …"""

    __slots__ = ("codec", "name", "counter")

    def __init__(self, codec: Codec, name: str, start: int = 0) -> None:
        if codec.spec(name).e2e is None:
            raise EncodeError(f"{name} is not E2E protected; use Codec.encode without a counter")
        self.codec = codec
        self.name = name
        self.counter = AliveCounter(start)

    def encode(self, values: Mapping[str, SignalValue | str], *, timestamp: float = 0.0) -> can.Message:
        """Encode the next frame (counter advanced only when encoding succeeds)."""
        msg = self.codec.encode(self.name, values, counter=self.counter.value, timestamp=timestamp)
        self.counter.next()
        return msg
