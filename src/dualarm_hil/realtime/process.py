"""What every process of a real-time run does to itself: stop on signals, die with its parent, tune scheduling.

Linux-specific parts (prctl through ctypes) are skipped quietly elsewhere.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os
import signal
import sys
import time
from collections.abc import Callable

PR_SET_PDEATHSIG = 1
PR_SET_TIMERSLACK = 29
#: Environment variables the launcher sets in every process it starts: the run's id and the launcher's pid.
ENV_RUN_ID = "DUALARM_RT_RUN"
ENV_PARENT_PID = "DUALARM_RT_PARENT"

_libc: ctypes.CDLL | None = None


def _prctl(option: int, arg: int) -> bool:
    global _libc
    if not sys.platform.startswith("linux"):
        return False
    if _libc is None:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    return _libc.prctl(option, ctypes.c_ulong(arg), 0, 0, 0) == 0


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """Get ``sig`` when the launcher dies (even by SIGKILL), and exit now if it is already gone."""
    _prctl(PR_SET_PDEATHSIG, int(sig))
    expected = os.environ.get(ENV_PARENT_PID)
    if expected and os.getppid() != int(expected):
        sys.exit(f"{os.path.basename(sys.argv[0])}: the launcher (pid {expected}) is gone; not starting")


class StopFlag:
    """Set by SIGINT, SIGTERM or SIGHUP (or by hand): the loop finishes its step, stops and reports."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self._set = False

    def __call__(self) -> bool:
        return self._set

    def set(self, signum: int | None = None) -> None:
        """Request the stop (``signum``: the signal that asked for it, if any)."""
        if self.signal is None and signum is not None:
            self.signal = signum
        self._set = True

    def install(self) -> Callable[[], None]:
        """Handle SIGINT, SIGTERM and SIGHUP by setting the flag; returns a function restoring the old handlers."""
        old = {}
        for s in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            old[s] = signal.signal(s, lambda signum, _frame: self.set(signum))

        def restore() -> None:
            for s, handler in old.items():
                signal.signal(s, handler)

        return restore


#: The SCHED_FIFO base priority a real-time run uses by default where the system permits it: above the kernel's
#: default threaded IRQ handlers (50) would be wrong for a simulator; 10 leaves the machine's own RT work first.
DEFAULT_RT_PRIORITY = 10
#: The range POSIX guarantees SCHED_FIFO on Linux.
RT_PRIORITY_MIN, RT_PRIORITY_MAX = 1, 99


def fifo_refusal(priority: int) -> str | None:
    """None when this process may switch to SCHED_FIFO at ``priority`` (tried, then undone); else why not."""
    if not hasattr(os, "sched_setscheduler"):
        return f"SCHED_FIFO is not available on {sys.platform}"
    try:
        policy, param = os.sched_getscheduler(0), os.sched_getparam(0)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except OSError as exc:
        return f"SCHED_FIFO {priority} refused: {exc.strerror or exc} (needs root or CAP_SYS_NICE, or an " \
               f"RLIMIT_RTPRIO of at least {priority})"
    os.sched_setscheduler(0, policy, param)
    return None


def resolve_rt_priority(choice: int | str | None, top_offset: int) -> tuple[int | None, str]:
    """The SCHED_FIFO base priority a run uses for ``choice`` (``"auto"``, ``None``/``"off"``, or a priority whose
    processes run up to ``top_offset`` above it), and a line saying which scheduling and why.

    ``"auto"`` takes `DEFAULT_RT_PRIORITY` when the system permits it and normal scheduling otherwise; an explicit
    priority is checked the same way, so a run never starts with loops silently on the wrong policy.
    """
    if choice is None or choice == "off":
        return None, "scheduling: normal (SCHED_OTHER), as asked; the loop targets need SCHED_FIFO (docs/realtime.md)"
    if choice == "auto":
        base = DEFAULT_RT_PRIORITY
        refused = fifo_refusal(base + top_offset)
        if refused is not None:
            return None, (f"scheduling: normal (SCHED_OTHER) (default: {refused}); the loop targets need "
                          "SCHED_FIFO (docs/realtime.md)")
        return base, (f"scheduling: SCHED_FIFO {base}-{base + top_offset} (default: permitted here; "
                      "--rt-priority off for normal scheduling)")
    if isinstance(choice, bool) or not isinstance(choice, int):
        raise ValueError(f"rt priority must be 'auto', 'off' or an int, got {choice!r}")
    if not RT_PRIORITY_MIN <= choice <= RT_PRIORITY_MAX - top_offset:
        raise ValueError(f"rt priority must be {RT_PRIORITY_MIN}..{RT_PRIORITY_MAX - top_offset} (its processes "
                         f"run up to {top_offset} above it, SCHED_FIFO ends at {RT_PRIORITY_MAX}), got {choice}")
    refused = fifo_refusal(choice + top_offset)
    if refused is not None:
        raise ValueError(f"--rt-priority {choice}: {refused}")
    return choice, f"scheduling: SCHED_FIFO {choice}-{choice + top_offset} (--rt-priority {choice})"


def tune_for_real_time(rt_priority: int | None = None) -> list[str]:
    """Timer slack 1 µs, optional SCHED_FIFO at ``rt_priority``, and a frozen GC heap; returns notes on what failed."""
    notes = []
    if sys.platform.startswith("linux") and not _prctl(PR_SET_TIMERSLACK, 1000):
        notes.append("could not set the timer slack")
    if rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(rt_priority)))
        except (AttributeError, OSError, ValueError) as exc:
            notes.append(f"SCHED_FIFO {rt_priority} refused ({exc}); running SCHED_OTHER")
    gc.collect()
    gc.freeze()  # what set-up allocated is never scanned again: shorter collector pauses in the loop
    return notes


class GcWatch:
    """Counts the collector's runs per generation in this process and their longest pause (a loop's stall that
    is the interpreter's, not the machine's)."""

    def __init__(self) -> None:
        self.collections = [0, 0, 0]
        self.max_pause_ns = [0, 0, 0]
        self._t0 = 0

    def __enter__(self) -> GcWatch:
        gc.callbacks.append(self._callback)
        return self

    def __exit__(self, *_exc: object) -> None:
        if self._callback in gc.callbacks:
            gc.callbacks.remove(self._callback)

    def _callback(self, phase: str, info: dict) -> None:
        if phase == "start":
            self._t0 = time.perf_counter_ns()
            return
        g = int(info.get("generation", 0))
        self.collections[g] += 1
        self.max_pause_ns[g] = max(self.max_pause_ns[g], time.perf_counter_ns() - self._t0)

    def report(self) -> dict[str, list[float]]:
        """Collections and the longest pause [µs] per generation."""
        return {"collections": list(self.collections), "max_pause_us": [v / 1e3 for v in self.max_pause_ns]}


def leave_real_time() -> None:
    """Back to normal scheduling, so that what a node does after its loop (reports, files, interpreter exit)
    never delays the loops still running."""
    try:
        if os.sched_getscheduler(0) != os.SCHED_OTHER:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (AttributeError, OSError):
        pass
