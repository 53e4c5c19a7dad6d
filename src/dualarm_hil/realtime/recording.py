"""Check a bus recording (candump ``-L`` log, python-can .log/.blf/.asc) against the DBC and the schedule.

Every frame is decoded with cantools against ``dbc/dualarm.dbc``; the recording is cut into planner cycles at
each SYNC, and every complete cycle is checked for the frames the schedule (the DBC's ``GenMsgSendType`` and
``GenMsgCycleTime`` attributes) puts in every cycle. Useful for any recording: of an emulated run, or of a bus
where real hardware stands in for some nodes. A ``candump -L -d`` log may hold ``DROPCOUNT:`` lines where
candump's socket overflowed (candump starved of CPU): they are counted in ``recorder_drops``, not parsed as
frames, so a frame missing there can be told from one missing on the bus (`RecordingCheck.holds`).
"""

from __future__ import annotations

import io
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
from can.io.canutils import CanutilsLogReader

from dualarm_hil.bus import load_database
from dualarm_hil.bus.schedule import CYCLIC, ON_SYNC, schedule_from_database

#: Cycle-locked frames the planner sends only on an event although the DBC lists them as cyclic: the gripper
#: commands (at capture) and, in case dual, the reaction-wheel command (the wheels are idle).
NOT_EVERY_CYCLE = {"dual": {"GRIPPER_CMD_A", "GRIPPER_CMD_B", "RW_CMD"}, "balance": {"GRIPPER_CMD_A",
                                                                                       "GRIPPER_CMD_B"}}


@dataclass
class RecordingCheck:
    """What a recording holds, cycle by cycle."""

    frames: int = 0
    decoded: int = 0
    undecodable: Counter[str] = field(default_factory=Counter)
    cycles: list[Counter[str]] = field(default_factory=list)
    expected: frozenset[str] = frozenset()
    #: For each complete cycle (between two SYNCs) the expected frames it lacks.
    missing: list[set[str]] = field(default_factory=list)
    #: The recorded timestamp (s) of every SYNC, in order: checked cycle i runs from ``sync_times_s[skip + i]``
    #: to the next one, ``skip`` being the cycles left unchecked at the start.
    sync_times_s: list[float] = field(default_factory=list)
    skipped_cycles: int = 0
    #: Frames the recorder itself says it lost (candump -d's ``total drops``); 0 where it says nothing.
    recorder_drops: int = 0

    def holds(self, cycle: tuple[float, float, set[str]]) -> bool:
        """Whether this recording has every frame that ``cycle`` (start, end, missing: another recording's
        `missing_cycles` entry of the same bus) lacks, in its checked cycle whose SYNC is nearest, within a
        quarter of a cycle."""
        start, end, missing = cycle
        k0 = self.skipped_cycles
        for i, lacks in enumerate(self.missing):
            if abs(self.sync_times_s[k0 + i] - start) < 0.25 * (end - start):
                return not (lacks & missing)
        return False

    def missing_cycles(self) -> list[tuple[float, float, set[str]]]:
        """(start, end, frames missing) of each checked cycle that lacks a frame, in recorded time (s)."""
        k0 = self.skipped_cycles
        return [(self.sync_times_s[k0 + i], self.sync_times_s[k0 + i + 1], m)
                for i, m in enumerate(self.missing) if m]

    @property
    def complete_cycles(self) -> int:
        """Cycles with a SYNC at both ends."""
        return len(self.missing)

    def as_dict(self) -> dict[str, Any]:
        """Plain data."""
        return {"frames": self.frames, "decoded": self.decoded, "undecodable": dict(self.undecodable),
                "complete_cycles": self.complete_cycles,
                "cycles_missing_frames": sum(bool(m) for m in self.missing),
                "missing": sorted({n for m in self.missing for n in m}), "recorder_drops": self.recorder_drops}


def _messages(path: Path, check: RecordingCheck) -> Iterator[can.Message]:
    """The recording's frames; a candump log's ``DROPCOUNT:`` lines go to ``check.recorder_drops``."""
    if path.suffix.lower() != ".log":
        yield from can.LogReader(str(path))
        return
    lines = []
    with open(path) as f:
        for line in f:
            if line.startswith("DROPCOUNT:"):  # "... (total drops M)": the running total
                total = line.rpartition("total drops")[2].strip(" )\n")
                check.recorder_drops = max(check.recorder_drops, int(total) if total.isdigit() else 0)
            else:
                lines.append(line)
    yield from CanutilsLogReader(io.StringIO("".join(lines)))


def expected_every_cycle(db: Any, case: str = "dual", cycle_hz: float = 4.0) -> frozenset[str]:
    """The frames the schedule puts in every planner cycle of ``case``."""
    schedule = schedule_from_database(db, cycle_hz=cycle_hz)
    frames = {f.name for f in schedule.frames if f.cycle_locked and f.send_type in (CYCLIC, ON_SYNC)}
    return frozenset(frames - NOT_EVERY_CYCLE[case])


def check_recording(path: str | Path, *, case: str = "dual", db: Any = None, cycle_hz: float = 4.0,
                    skip_first_cycles: int = 1) -> RecordingCheck:
    """Decode every frame of the recording with cantools and check each complete cycle against the schedule.

    The first ``skip_first_cycles`` cycles are not checked (the planner has no inputs yet in its first one).
    """
    db = db or load_database()
    check = RecordingCheck(expected=expected_every_cycle(db, case, cycle_hz))
    sync_id = db.get_message_by_name("SYNC").frame_id
    current: Counter[str] | None = None
    for msg in _messages(Path(path), check):
        if msg.is_error_frame:
            continue
        check.frames += 1
        try:
            message = db.get_message_by_frame_id(msg.arbitration_id)
            message.decode(bytes(msg.data), decode_choices=False)
        except Exception as exc:  # unknown ID, wrong length, bad data: counted by reason
            check.undecodable[type(exc).__name__] += 1
            continue
        check.decoded += 1
        if msg.arbitration_id == sync_id:
            check.sync_times_s.append(msg.timestamp)
            if current is not None:
                check.cycles.append(current)
            current = Counter()
        if current is not None:
            current[message.name] += 1
    check.skipped_cycles = skip_first_cycles
    for cycle in check.cycles[skip_first_cycles:]:
        check.missing.append(set(check.expected - set(cycle)))
    return check
