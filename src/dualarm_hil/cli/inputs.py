"""The files an option names (``--dbc``, ``dashboard --replay``), read or checked so that a bad one is one line.

Why: cantools raises its parse error with the offending line quoted (raw bytes and all) and python-can's log
readers fail in their own ways on an empty, truncated or garbage file (``struct.error``, ``BLFParseError``,
``UnicodeDecodeError``) or read nothing without a word; here each becomes a `UserError` (exit 2) that names the
file and what is wrong with it, or, for a log truncated after frames that replay, a note the command reports
after the replay (exit 1).
"""

from __future__ import annotations

import re
from itertools import islice
from pathlib import Path
from typing import Any

from dualarm_hil.cli import UserError

#: How much of a foreign message a line quotes.
QUOTE = 120


def one_line(text: str, limit: int = QUOTE) -> str:
    """``text`` on one printable line of at most ``limit`` characters."""
    flat = " ".join("".join(c if c.isprintable() else " " for c in text).split())
    return flat if len(flat) <= limit else flat[: limit - 1] + "…"


def read_dbc(path: Path | None) -> Any:
    """The database of ``path`` (None: the project's DBC), or a one-line `UserError` naming the parse error."""
    from cantools.database import UnsupportedDatabaseFormatError

    from dualarm_hil.bus import load_database

    try:
        return load_database(path)
    except (FileNotFoundError, OSError) as exc:
        raise UserError(f"cannot read the DBC: {exc}") from exc
    except UnsupportedDatabaseFormatError as exc:
        where = re.search(r"line (\d+), column (\d+)", str(exc))
        what = f"invalid syntax at line {where[1]}, column {where[2]}" if where else one_line(str(exc))
        raise UserError(f"--dbc {str(path)!r} is not a DBC file: {what}") from None
    except (UnicodeDecodeError, ValueError, KeyError) as exc:  # parses, but not as a usable DBC
        raise UserError(f"--dbc {str(path)!r} is not a usable DBC file: {type(exc).__name__}: "
                        f"{one_line(str(exc))}") from None


def check_replay_log(path: Path) -> str | None:
    """Refuse a log that cannot be replayed at all (missing, empty, not a log, no frame in it) with a one-line
    `UserError`; return a note when it holds frames but was cut short (BLF smaller than its header says, ASC
    without its ``End TriggerBlock``), else None."""
    import can

    if not path.is_file():
        raise UserError(f"--replay: no such log file: {path}")
    size = path.stat().st_size
    if size == 0:
        raise UserError(f"--replay {str(path)!r} is empty (0 bytes): no frames to replay")
    try:
        reader = can.LogReader(path)
    except ValueError as exc:  # unknown suffix
        raise UserError(f"--replay: cannot read {path}: {one_line(str(exc))}") from None
    except Exception as exc:  # noqa: BLE001 - each reader fails its own way on a file that is not its format
        raise UserError(f"--replay {str(path)!r} is not a readable {path.suffix} log file: {type(exc).__name__}: "
                        f"{one_line(str(exc))}") from None
    try:
        first = list(islice(iter(reader), 1))
    except Exception as exc:  # noqa: BLE001 - as above, on the first record
        raise UserError(f"--replay {str(path)!r} is not a readable {path.suffix} log file: {type(exc).__name__}: "
                        f"{one_line(str(exc))}") from None
    finally:
        reader.stop()
    if not first:
        raise UserError(f"--replay {str(path)!r} holds no CAN frames that {type(reader).__name__} reads")
    declared = getattr(reader, "file_size", None)
    if isinstance(declared, int) and declared > size:
        return f"truncated: {size} of the {declared} bytes its header declares"
    if path.suffix.lower() == ".asc":
        with path.open("rb") as f:
            f.seek(max(0, size - 4096))
            if b"end triggerblock" not in f.read().lower():
                return "truncated: no 'End TriggerBlock' at its end"
    return None
