"""Files a run folder must never hold half of: written whole or not at all, and not cut short by a signal.

A file is written to ``NAME.tmp`` beside it and renamed over it (`os.replace` is atomic on one file system), so a
reader finds the old file or the new one. `deferred_interrupts` holds SIGINT and SIGTERM while such files are
written and acts on the first that came once they are: Ctrl-C during the write still ends the run, after it.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

HELD_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def replace_atomically(path: Path, write: Callable[[Path], object]) -> Path:
    """Have ``write(tmp)`` write the file beside ``path``, then rename it over ``path``; a failed write leaves
    ``path`` as it was and no ``.tmp`` behind."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        write(tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def write_text_atomically(path: Path, text: str) -> Path:
    """``path`` holds ``text`` whole, or what it held before."""
    return replace_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


@contextmanager
def deferred_interrupts() -> Iterator[list[int]]:
    """Hold SIGINT and SIGTERM for the block, then raise the first that came again, to the handler that was in
    place (KeyboardInterrupt for SIGINT). Signals reach only the main thread: elsewhere nothing is held. Yields
    the list of the signals held so far."""
    caught: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield caught
        return

    def hold(signum: int, _frame: object) -> None:
        caught.append(signum)

    before = {s: signal.signal(s, hold) for s in HELD_SIGNALS}
    try:
        yield caught
    finally:
        for s, handler in before.items():
            signal.signal(s, handler)
        if caught:
            signal.raise_signal(caught[0])
