"""`realtime.recording.check_recording` on candump logs: candump -d's drop lines, and telling a frame the
recorder lost from one the bus lacked (`RecordingCheck.holds`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from dualarm_hil.bus import load_database
from dualarm_hil.realtime.recording import check_recording
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture


@pytest.fixture(scope="module")
def bus_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 3 s case dual run's bus log (candump -L format, as python-can writes it)."""
    out = tmp_path_factory.mktemp("recording")
    run_capture(RunConfig(case="dual", t_max_s=3.0), out_dir=out, plots=False)
    return out / "bus.log"


def _without_cycle(src: Path, dst: Path, cycle: int, frame_ids: set[int]) -> None:
    """``src`` without the frames ``frame_ids`` of its ``cycle``-th SYNC cycle (0: before the first SYNC)."""
    sync = f"{load_database().get_message_by_name('SYNC').frame_id:03X}#"
    k, kept = 0, []
    for line in src.read_text().splitlines(keepends=True):
        frame = line.split()[2]
        k += frame.startswith(sync)
        if not (k == cycle and int(frame.split("#")[0], 16) in frame_ids):
            kept.append(line)
    dst.write_text("".join(kept))


def test_complete_log_has_no_missing_cycle_and_no_drops(bus_log: Path) -> None:
    check = check_recording(bus_log)
    assert check.complete_cycles >= 10 and check.decoded == check.frames
    assert check.missing_cycles() == [] and check.recorder_drops == 0


def test_candump_drop_lines_are_counted_not_parsed(bus_log: Path, tmp_path: Path) -> None:
    lines = bus_log.read_text().splitlines(keepends=True)
    mid = len(lines) // 2
    log = tmp_path / "candump.log"
    log.write_text("".join([*lines[:mid], "DROPCOUNT: dropped 3 CAN frames on 'vcan0' socket (total drops 3)\n",
                            *lines[mid:], "DROPCOUNT: dropped 1 CAN frame on 'vcan0' socket (total drops 4)\n"]))
    check, plain = check_recording(log), check_recording(bus_log)
    assert check.recorder_drops == 4 and check.as_dict()["recorder_drops"] == 4
    assert (check.frames, check.decoded, check.missing) == (plain.frames, plain.decoded, plain.missing)


def test_a_cycle_one_recording_lacks_is_told_held_or_not_by_another(bus_log: Path, tmp_path: Path) -> None:
    db = load_database()
    jc_cmd = {m.frame_id for m in db.messages if m.name.startswith("JC_CMD")}
    lossy = tmp_path / "lossy.log"
    _without_cycle(bus_log, lossy, 5, jc_cmd)
    lacking = check_recording(lossy).missing_cycles()
    assert len(lacking) == 1 and lacking[0][2] == {db.get_message_by_frame_id(i).name for i in jc_cmd}
    assert check_recording(bus_log).holds(lacking[0])  # the whole log has that cycle's commands
    other = tmp_path / "other.log"
    _without_cycle(bus_log, other, 5, {min(jc_cmd)})
    assert not check_recording(other).holds(lacking[0])  # one command missing there too
    assert not check_recording(lossy).holds(lacking[0])
