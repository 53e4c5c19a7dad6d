"""Where the dashboard's frames come from: a live python-can bus, a replayed log, or frames handed in by a run.

The receive side only queues: a thread (python-can's Notifier for a bus, a reader thread for a log) appends each
frame to a :class:`FrameFeed`; the display drains the whole queue at every refresh. Each feed also keeps the
"now" of its data's time base, against which ages and staleness are measured:

- a live bus: the wall clock plus the offset of the bus's timestamps to it (estimated from the frames), so a
  value goes stale even when the whole bus falls silent;
- a log replay: the replay cursor (log time up to which frames have been delivered), never the wall time;
- frames pushed by a virtual-time run: the newest frame's timestamp.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import can

#: Clock kinds of a feed (see the module docstring).
WALL, REPLAY, FRAMES = "wall", "replay", "frames"
#: How long the live clock keeps the largest timestamp-minus-wall offset it saw before re-estimating.
OFFSET_WINDOW_S = 2.0


@dataclass(frozen=True, slots=True)
class FeedStatus:
    """The receive side at one refresh: what it is, frames received so far, queue depth, and whether it ended."""

    source: str
    clock: str
    received: int
    queued: int
    max_depth: int
    ended: bool
    error: str | None
    #: Replay only: frames in the log read so far and the speed factor (0 = as fast as possible).
    speed: float | None = None


class FrameFeed:
    """A thread-safe frame queue with counters and the data-time clock; the producer side of the dashboard.

    ``push`` (any thread) appends a frame; ``drain`` (the display) takes every queued frame. ``max_depth`` is the
    largest number of frames found waiting at a drain: how far the display ever fell behind the receiver.
    """

    def __init__(self, source: str, clock: str = FRAMES, *, wall: Callable[[], float] = time.time) -> None:
        """``wall``: the wall clock (float s) a live bus's clock runs on (`time.time`; a test may hand its own)."""
        if clock not in (WALL, FRAMES, REPLAY):
            raise ValueError(f"unknown clock {clock!r} (expected {WALL!r}, {FRAMES!r} or {REPLAY!r})")
        self.source = source
        self.clock = clock
        self._wall = wall
        self._queue: deque[can.Message] = deque()
        self.received = 0
        self.max_depth = 0
        self._ended = threading.Event()
        self.error: str | None = None
        self._latest_t: float | None = None
        self._offset_cur: float | None = None
        self._offset_prev: float | None = None
        self._offset_start = 0.0
        self._closers: list[Callable[[], None]] = []

    # -- producer side --------------------------------------------------------------------------------------
    def push(self, msg: can.Message) -> None:
        """Queue one received frame (called from the receiving thread)."""
        self._queue.append(msg)
        self.received += 1
        t = msg.timestamp
        if self._latest_t is None or t > self._latest_t:
            self._latest_t = t
        if self.clock == WALL:
            self._observe_offset(t)

    def _observe_offset(self, t: float) -> None:
        wall = self._wall()
        d = t - wall
        if self._offset_cur is None or wall - self._offset_start >= OFFSET_WINDOW_S:
            self._offset_prev, self._offset_cur, self._offset_start = self._offset_cur, d, wall
        elif d > self._offset_cur:
            self._offset_cur = d

    def end(self, error: str | None = None) -> None:
        """Mark the source finished (log read to the end, bus failed); queued frames are still drained."""
        if error is not None and self.error is None:
            self.error = error
        self._ended.set()

    # -- consumer side --------------------------------------------------------------------------------------
    def drain(self) -> list[can.Message]:
        """Take every frame queued now (in arrival order)."""
        q = self._queue
        n = len(q)
        if n > self.max_depth:
            self.max_depth = n
        popleft = q.popleft
        return [popleft() for _ in range(n)]

    def now(self) -> float | None:
        """The current instant in the data's time base (None before the first frame on a frames-clocked feed)."""
        if self.clock == WALL:
            offsets = [o for o in (self._offset_cur, self._offset_prev) if o is not None]
            return self._wall() + (max(offsets) if offsets else 0.0)
        return self._latest_t

    @property
    def ended(self) -> bool:
        """Whether the source has finished (more frames may still be queued)."""
        return self._ended.is_set()

    @property
    def queued(self) -> int:
        """Frames waiting for the display."""
        return len(self._queue)

    def status(self) -> FeedStatus:
        """The counters as the status line shows them."""
        return FeedStatus(self.source, self.clock, self.received, len(self._queue), self.max_depth, self.ended,
                          self.error)

    def on_close(self, fn: Callable[[], None]) -> None:
        """Register what :meth:`close` must shut down (a notifier, a bus, a reader thread)."""
        self._closers.append(fn)

    def close(self) -> None:
        """Stop the receiving side and release the bus or file (idempotent)."""
        self._ended.set()
        closers, self._closers = self._closers, []
        for fn in reversed(closers):
            fn()


class DashboardListener(can.Listener):
    """A python-can Listener that queues every frame into a :class:`FrameFeed` (nothing else on its thread).

    Hand it to a ``can.Notifier``, or to anything that calls ``on_message_received`` (the lockstep channel's
    frame log accepts a Listener): that is how a run shows its bus on the dashboard.
    """

    def __init__(self, feed: FrameFeed) -> None:
        self.feed = feed

    def on_message_received(self, msg: can.Message) -> None:
        """Queue the frame."""
        self.feed.push(msg)

    def on_error(self, exc: Exception) -> None:
        """A bus error ends the feed with the error shown on screen."""
        self.feed.end(f"{type(exc).__name__}: {exc}")

    def stop(self) -> None:
        """Nothing to release: the feed's owner closes it."""


def bus_feed(bus: can.BusABC, *, shutdown_bus: bool = True, name: str | None = None) -> FrameFeed:
    """Listen to a live python-can bus: a Notifier thread queues every frame; ``close`` stops it (and the bus).

    ``name`` is what the header shows (default: the bus's ``channel_info``).
    """
    feed = FrameFeed(name or f"bus {bus.channel_info}", WALL)
    notifier = can.Notifier(bus, [DashboardListener(feed)], timeout=0.1)
    if shutdown_bus:
        feed.on_close(bus.shutdown)
    feed.on_close(notifier.stop)
    return feed


class ReplayFeed(FrameFeed):
    """Replay a recorded log (any format ``can.LogReader`` reads: candump .log, .blf, .asc, …) into the queue.

    ``speed`` is the replay rate relative to the log's time (1 = as recorded, 0 = as fast as possible). The clock
    is the replay cursor: log time up to which every frame has been queued, advancing between frames at
    ``speed`` but never past a frame not yet queued.
    """

    def __init__(self, path: str | Path, speed: float = 1.0) -> None:
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"no such log file: {path}")
        if not speed >= 0:
            raise ValueError(f"replay speed must be >= 0 (0 = as fast as possible), got {speed!r}")
        try:
            reader = can.LogReader(path)
        except ValueError as exc:  # unknown suffix
            raise ValueError(f"cannot read {path}: {exc}") from None
        super().__init__(f"replay {path.name}", REPLAY)
        self.path = path
        self.speed = float(speed)
        self._reader = reader
        self._stop = threading.Event()
        self._t0: float | None = None
        self._m0 = 0.0
        self._next_t: float | None = None
        self._thread = threading.Thread(target=self._run, name="dashboard-replay", daemon=True)
        self.on_close(self._shutdown)

    def start(self) -> ReplayFeed:
        """Start the reader thread (returns self)."""
        self._thread.start()
        return self

    def _run(self) -> None:
        try:
            for msg in self._reader:
                if self._stop.is_set():
                    return
                t = msg.timestamp
                if self._t0 is None:
                    self._t0, self._m0 = t, time.monotonic()
                if self.speed > 0:
                    self._next_t = t
                    due = self._m0 + (t - self._t0) / self.speed
                    while (wait := due - time.monotonic()) > 0:
                        if self._stop.wait(min(wait, 0.05)):
                            return
                self.push(msg)
            self._next_t = None
            self.end()
        except Exception as exc:  # a corrupt line, an unreadable file: shown on screen, the replay ends
            self._next_t = None
            self.end(f"{self.path.name}: {type(exc).__name__}: {exc}")
        finally:
            self._reader.stop()

    def now(self) -> float | None:
        """Log time up to which the replay has delivered (the newest frame's once the log is read)."""
        latest = self._latest_t
        if self.speed == 0 or self._t0 is None or self.ended:
            return latest
        cursor = self._t0 + (time.monotonic() - self._m0) * self.speed
        nxt = self._next_t
        if nxt is not None and cursor > nxt:
            cursor = nxt
        return max(cursor, latest) if latest is not None else cursor

    def status(self) -> FeedStatus:
        """The counters, with the replay speed."""
        s = super().status()
        return FeedStatus(s.source, s.clock, s.received, s.queued, s.max_depth, s.ended, s.error, self.speed)

    def _shutdown(self) -> None:
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
