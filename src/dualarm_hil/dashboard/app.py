"""The display loop: at a steady rate, drain every queued frame into the model and redraw with rich Live.

The receive side (:mod:`dualarm_hil.dashboard.source`) only queues; this loop never waits on the bus, so a fast
bus cannot stall the screen, and it absorbs the whole queue at every refresh, so a slow screen drops no frame
(it only shows them later: the status line counts frames received, absorbed and the deepest queue seen).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import replace
from types import TracebackType

import can
from rich.console import Console
from rich.live import Live

from dualarm_hil.dashboard.model import DashboardModel, DashboardView
from dualarm_hil.dashboard.render import LoopStatus, Screen, render
from dualarm_hil.dashboard.source import FRAMES, DashboardListener, FrameFeed, ReplayFeed, bus_feed

DEFAULT_REFRESH_HZ = 10.0
SAMPLES_KEPT = 100_000


class Dashboard:
    """The Live loop over one feed and one model; ``run()`` blocks, ``start()``/``stop()`` run it in a thread.

    ``alt_screen=False`` redraws in the normal screen instead (rich erases and reprints the lines each time).
    """

    def __init__(self, feed: FrameFeed, model: DashboardModel | None = None, *, console: Console | None = None,
                 refresh_hz: float = DEFAULT_REFRESH_HZ, alt_screen: bool = True) -> None:
        if not 0.1 <= refresh_hz <= 100:
            raise ValueError(f"refresh rate must be 0.1..100 Hz, got {refresh_hz!r}")
        self.feed = feed
        self.model = model if model is not None else DashboardModel()
        self.console = console if console is not None else Console()
        self.refresh_hz = float(refresh_hz)
        self.alt_screen = alt_screen
        self.refreshes = 0
        self.render_ms = 0.0
        self.render_ms_max = 0.0
        self.last_batch = 0
        #: Recent refreshes as (frames absorbed, absorb ms, whole refresh ms incl. drawing): for the benchmark.
        self.samples: deque[tuple[int, float, float]] = deque(maxlen=SAMPLES_KEPT)
        self._absorb_ms = 0.0
        self.finished = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @property
    def listener(self) -> can.Listener:
        """A python-can Listener that queues frames into this dashboard (for a Notifier or a channel log)."""
        return DashboardListener(self.feed)

    def frame(self, footer: str | None = None) -> tuple[Screen, DashboardView]:
        """Absorb every queued frame and build the screen at the feed's "now" (one refresh, without drawing)."""
        now = self.feed.now()  # read first: every frame stamped up to now is already queued
        t0 = time.perf_counter()
        batch = self.feed.drain()
        self.model.absorb_all(batch)
        self._absorb_ms = (time.perf_counter() - t0) * 1e3
        self.last_batch = len(batch)
        view = self.model.view(now)
        loop = LoopStatus(self.refresh_hz, self.render_ms, self.render_ms_max, self.last_batch)
        return render(view, self.feed.status(), loop, footer), view

    def _end_line(self) -> str:
        feed = self.feed
        if feed.error:
            return f"stopped: {feed.error} — last state shown"
        if isinstance(feed, ReplayFeed):
            t0, t1 = self.model.first_t, self.model.last_t
            span = f", log time {t0:.3f}–{t1:.3f} s" if t0 is not None and t1 is not None else ""
            return f"replay finished: {feed.received} frames from {feed.path.name}{span} — final state shown"
        return f"feed ended after {feed.received} frames — final state shown"

    def run(self) -> DashboardView:
        """Redraw at ``refresh_hz`` until the feed ends (then once more, with a closing line) or :meth:`stop`.

        On a terminal the screen is drawn on the alternate screen (redrawn in place, no flicker) and the last
        state is printed to the normal screen when the loop ends, with a line saying why. Ctrl-C
        (KeyboardInterrupt) leaves the Live display cleanly (terminal restored) and propagates; the caller
        closes the feed (bus, reader thread).
        """
        period = 1.0 / self.refresh_hz
        view: DashboardView | None = None
        alt = self.alt_screen and self.console.is_terminal
        last: Screen | None = None
        why = None
        try:
            with Live(console=self.console, auto_refresh=False, transient=False, redirect_stdout=False,
                      redirect_stderr=False, vertical_overflow="crop", screen=alt) as live:
                next_t = time.monotonic()
                while True:
                    t0 = time.perf_counter()
                    final = self._stop.is_set() or (self.feed.ended and self.feed.queued == 0)
                    last, view = self.frame(self._end_line() if final else None)
                    live.update(last, refresh=True)
                    self.refreshes += 1
                    self.render_ms = (time.perf_counter() - t0) * 1e3
                    self.render_ms_max = max(self.render_ms_max, self.render_ms)
                    self.samples.append((self.last_batch, self._absorb_ms, self.render_ms))
                    if final:
                        break
                    next_t += period
                    wait = next_t - time.monotonic()
                    if wait > 0:
                        self._stop.wait(wait)
                    else:  # fell behind (slow terminal): skip the missed refreshes rather than burst
                        next_t = time.monotonic()
        except KeyboardInterrupt:
            why = "interrupted (Ctrl-C) — last state shown"
            raise
        finally:
            if alt and last is not None:  # the alternate screen is gone: leave the last state on the normal one
                self.console.print(replace(last, footer=why) if why else last)
        if not self.console.is_terminal:
            self.console.line()  # Live ends a file's or pipe's final screen without a newline
        self.finished = True
        return view

    # -- background use (a run that shows its bus) ----------------------------------------------------------
    def start(self) -> Dashboard:
        """Run the display loop in a background thread (returns self)."""
        if self._thread is not None:
            raise RuntimeError("dashboard already started")
        self._thread = threading.Thread(target=self.run, name="dashboard", daemon=True)
        self._thread.start()
        return self

    def stop(self, *, close_feed: bool = True) -> None:
        """Close the feed (unless told not to), draw the final state once more, and end the display loop.

        The feed is closed first, so that the final refresh absorbs every frame its receiving side queued: none
        can come in after the last drain."""
        if close_feed:
            self.feed.close()
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=5.0)

    def __enter__(self) -> Dashboard:
        return self if self._thread is not None else self.start()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.stop()


def attach(source: can.BusABC | FrameFeed | None = None, *, console: Console | None = None,
           refresh_hz: float = DEFAULT_REFRESH_HZ, model: DashboardModel | None = None) -> Dashboard:
    """Show a bus on the dashboard from inside another program, in a background thread; returns the Dashboard.

    ``source`` is a python-can bus (listened to through a Notifier; the bus is not shut down on stop), a
    :class:`FrameFeed`, or None: then frames are pushed by the caller through ``dashboard.listener`` (e.g. a
    lockstep run's channel log) and ages are measured against the newest frame's (virtual) time. Use it as a
    context manager, or call ``stop()``.
    """
    if isinstance(source, can.BusABC):
        feed = bus_feed(source, shutdown_bus=False)
    elif isinstance(source, FrameFeed):
        feed = source
    elif source is None:
        feed = FrameFeed("run", FRAMES)
    else:
        raise TypeError(f"attach() takes a can.BusABC, a FrameFeed or None, not {type(source).__name__}")
    return Dashboard(feed, model, console=console, refresh_hz=refresh_hz).start()
