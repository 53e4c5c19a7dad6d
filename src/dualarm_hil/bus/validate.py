"""Rules the DBC itself must obey (checked once on load): classic 11-bit frames, sane ranges, E2E layout, ID order."""

from __future__ import annotations

import math

from cantools.database.can import Database, Message, Signal

#: Frame classes in priority order (lowest IDs first), as the DBC attribute FrameClass names them.
FRAME_CLASS_ORDER = ("EStop", "Sync", "Command", "Measurement", "Telemetry", "Diagnostic", "Heartbeat")
CRC_SIGNAL = "CRC"
COUNTER_SIGNAL = "AliveCounter"


def attribute(message: Message, name: str) -> object | None:
    """A message's DBC attribute value, with enum attributes given by their choice name; None if unset."""
    attrs = message.dbc.attributes if message.dbc is not None else {}
    if name not in attrs:
        return None
    attr = attrs[name]
    choices = getattr(attr.definition, "choices", None)
    if choices and isinstance(attr.value, int):
        return choices[attr.value]
    return attr.value


def frame_class(message: Message) -> str:
    """The message's FrameClass attribute (EStop, Sync, Command, Measurement, Telemetry, Diagnostic or
    Heartbeat)."""
    value = attribute(message, "FrameClass")
    if value is None:
        raise ValueError(f"{message.name}: no FrameClass attribute")
    return str(value)


def is_e2e(message: Message) -> bool:
    """Whether the message is E2E protected (attribute E2EProfile = P01Style)."""
    return attribute(message, "E2EProfile") == "P01Style"


def raw_bounds(signal: Signal) -> tuple[int, int]:
    """The raw integer range the signal's bit width can carry."""
    if signal.is_signed:
        return -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    return 0, (1 << signal.length) - 1


def _on_grid(value: float, signal: Signal) -> bool:
    steps = (value - signal.offset) / signal.scale
    return abs(steps - round(steps)) <= max(1e-6, 1e-12 * abs(steps))


def _signal_problems(message: Message, signal: Signal) -> list[str]:
    where = f"{message.name}.{signal.name}"
    if signal.minimum is None or signal.maximum is None:
        return [f"{where}: no [min|max] range"]
    problems = []
    lo, hi = float(signal.minimum), float(signal.maximum)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        problems.append(f"{where}: range [{lo}, {hi}] is empty or not finite")
    if signal.is_float:
        return problems + [f"{where}: float signals are not used on this bus"]
    if signal.byte_order != "little_endian":
        problems.append(f"{where}: Motorola byte order; this bus uses Intel (little-endian) signals only")
    if not signal.scale > 0:
        problems.append(f"{where}: scale {signal.scale} is not positive")
        return problems
    for bound in (lo, hi):
        if not _on_grid(bound, signal):
            problems.append(f"{where}: range bound {bound} is not a multiple of the scale {signal.scale}")
    rlo, rhi = raw_bounds(signal)
    raw_lo = round((lo - signal.offset) / signal.scale)
    raw_hi = round((hi - signal.offset) / signal.scale)
    if signal.scale < 0:
        raw_lo, raw_hi = raw_hi, raw_lo
    if raw_lo < rlo or raw_hi > rhi:
        problems.append(f"{where}: range [{lo}, {hi}] needs raw {raw_lo}..{raw_hi}, {signal.length} bits "
                        f"carry {rlo}..{rhi}")
    return problems


def _e2e_problems(message: Message) -> list[str]:
    names = {s.name: s for s in message.signals}
    problems = []
    crc = names.get(CRC_SIGNAL)
    if crc is None or crc.length != 8 or crc.start % 8 or crc.is_signed or crc.scale != 1 or crc.offset != 0:
        problems.append(f"{message.name}: E2E frame needs an unsigned, unscaled, byte-aligned 8-bit {CRC_SIGNAL}")
    cnt = names.get(COUNTER_SIGNAL)
    if cnt is None or cnt.length != 4 or cnt.is_signed or cnt.scale != 1 or cnt.offset != 0:
        problems.append(f"{message.name}: E2E frame needs an unsigned, unscaled 4-bit {COUNTER_SIGNAL}")
    data_id = attribute(message, "E2EDataID")
    if not isinstance(data_id, int) or not 0 < data_id <= 0xFFFF:
        problems.append(f"{message.name}: E2E frame needs an E2EDataID attribute in 1..65535")
    return problems


def check_database(db: Database) -> list[str]:
    """Every way the database breaks this project's wire rules; an empty list when it obeys them all."""
    problems: list[str] = []
    nodes = {n.name for n in db.nodes}
    data_ids: dict[int, str] = {}
    by_class: dict[str, list[int]] = {c: [] for c in FRAME_CLASS_ORDER}
    for m in db.messages:
        if m.is_extended_frame or m.frame_id > 0x7FF:
            problems.append(f"{m.name}: not an 11-bit standard frame")
        if m.is_fd or m.length > 8:
            problems.append(f"{m.name}: not a classic CAN frame of at most 8 bytes")
        for attr in ("GenMsgCycleTime", "GenMsgSendType", "FrameClass"):
            if attribute(m, attr) is None:
                problems.append(f"{m.name}: attribute {attr} not set")
        cls = attribute(m, "FrameClass")
        if cls in by_class:
            by_class[str(cls)].append(m.frame_id)
        if set(m.senders) - nodes or not m.senders:
            problems.append(f"{m.name}: sender {m.senders} not in the node list")
        for s in m.signals:
            problems += _signal_problems(m, s)
            if set(s.receivers) - nodes:
                problems.append(f"{m.name}.{s.name}: receivers {set(s.receivers) - nodes} not in the node list")
        if is_e2e(m):
            problems += _e2e_problems(m)
            data_id = attribute(m, "E2EDataID")
            if isinstance(data_id, int):
                if data_id in data_ids:
                    problems.append(f"{m.name}: E2EDataID {data_id:#06x} also used by {data_ids[data_id]}")
                data_ids[data_id] = m.name
    previous: tuple[str, int] | None = None
    for cls in FRAME_CLASS_ORDER:
        ids = by_class[cls]
        if not ids:
            continue
        if previous is not None and min(ids) <= previous[1]:
            problems.append(f"ID order: {cls} frames start at {min(ids):#05x}, not above the {previous[0]} "
                            f"frames (up to {previous[1]:#05x})")
        previous = (cls, max(ids))
    return problems
