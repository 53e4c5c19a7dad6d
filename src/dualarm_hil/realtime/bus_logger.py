"""The bus logger of a real-time run: a thread of the launcher that writes every frame through python-can.

It opens its own bus (so it sees every node's frames), writes candump ``.log`` (and ``.blf`` if asked) with
python-can's writers, flushes every half second, and on :meth:`BusLogger.stop` drains what is still queued,
flushes and closes the files, which the launcher does on normal exit, on SIGINT and on SIGTERM. It also watches
for the planner's gripper CLOSE commands, the bus-side sign that a capture decision was taken.
"""

from __future__ import annotations

import copy
import threading
import time
from collections.abc import Sequence
from pathlib import Path

import can

from dualarm_hil.bus import Codec, Decoded
from dualarm_hil.realtime.transport import BusSpec

CLOSE = 2  # GRIPPER_CMD Command = CLOSE (dbc/dualarm.dbc)
FLUSH_EVERY_S = 0.5


def log_channel_name(spec: BusSpec) -> str:
    """The candump log's channel column for frames whose driver names no channel (udp_multicast): the SocketCAN
    interface, else the python-can interface name. Frames that carry a channel (SocketCAN) are logged with it."""
    if spec.interface == "socketcan" and spec.channel:
        return str(spec.channel)
    return spec.interface


class OneChannelBLF(can.Listener):
    """python-can's BLF writer for the one bus a run logs, as BLF channel 1.

    BLFWriter numbers a frame's channel from the trailing digits of ``msg.channel`` (a ushort): a channel name
    such as ``239.74.163.2`` or ``virtual-…12345678`` gives an arbitrary or out-of-range number, and the latter
    stopped the logger with a struct error. One bus is one channel, so frames reach the writer without one.
    """

    def __init__(self, path: Path) -> None:
        self.writer = can.BLFWriter(path, channel=1)
        self.file = self.writer.file

    def on_message_received(self, msg: can.Message) -> None:
        if msg.channel is not None:
            msg = copy.copy(msg)
            msg.channel = None
        self.writer.on_message_received(msg)

    def stop(self) -> None:
        self.writer.stop()


class BusLogger:
    """Logs the bus to ``paths`` (suffix .log: candump; .blf: Vector BLF) from a background thread."""

    def __init__(self, spec: BusSpec, paths: Sequence[Path], listeners: Sequence[can.Listener] = ()) -> None:
        self.spec = spec
        self.paths = list(paths)
        self.bus = spec.open()
        channel = log_channel_name(spec)
        self.writers: list[can.Listener] = []
        for path in self.paths:
            if path.suffix == ".log":
                self.writers.append(can.CanutilsLogWriter(path, channel=channel))
            elif path.suffix == ".blf":
                self.writers.append(OneChannelBLF(path))
            else:
                self.writers.append(can.Logger(path))
        #: Listeners that see every frame too (a live dashboard); their owners stop them.
        self.listeners = list(listeners)
        self.frames = 0
        self.codec = Codec()
        self._grippers = {self.codec.frame_id(f"GRIPPER_CMD_{k}"): k.lower() for k in ("A", "B")}
        #: arm -> wall timestamp [s] of the first gripper CLOSE command seen on the bus
        self.close_seen: dict[str, float] = {}
        #: wall timestamp [s] of the first active ESTOP seen on the bus (the planner stopped on a fault)
        self.estop_seen: float | None = None
        self._estop_id = self.codec.frame_id("ESTOP")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="bus-logger", daemon=True)
        self.error: str | None = None

    def start(self) -> BusLogger:
        """Start logging."""
        self._thread.start()
        return self

    def _write(self, msg: can.Message) -> None:
        for w in self.writers:
            w.on_message_received(msg)
        for listener in self.listeners:
            listener.on_message_received(msg)
        self.frames += 1
        if msg.arbitration_id == self._estop_id and self.estop_seen is None:
            res = self.codec.decode(msg)
            if isinstance(res, Decoded) and int(res.values["Active"]):
                self.estop_seen = msg.timestamp
        arm = self._grippers.get(msg.arbitration_id)
        if arm is not None and arm not in self.close_seen:
            res = self.codec.decode(msg)
            if isinstance(res, Decoded) and int(res.values["Command"]) == CLOSE:
                self.close_seen[arm] = msg.timestamp

    def _flush(self) -> None:
        for w in self.writers:
            file = getattr(w, "file", None)
            if file is not None:
                file.flush()

    def _loop(self) -> None:
        last_flush = time.monotonic()
        try:
            while not self._stop.is_set():
                msg = self.bus.recv(0.05)
                if msg is not None and not msg.is_error_frame:
                    self._write(msg)
                if time.monotonic() - last_flush > FLUSH_EVERY_S:
                    self._flush()
                    last_flush = time.monotonic()
        except Exception as exc:  # report, never kill the launcher
            self.error = f"{type(exc).__name__}: {exc}"

    def stop(self, *, drain_s: float = 0.2) -> None:
        """Stop the thread, log what is still queued (until ``drain_s`` without a frame), close the files."""
        self._stop.set()
        self._thread.join(timeout=5.0)
        try:
            while (msg := self.bus.recv(drain_s)) is not None:
                if not msg.is_error_frame:
                    self._write(msg)
        except Exception as exc:
            self.error = self.error or f"{type(exc).__name__}: {exc}"
        for w in self.writers:
            w.stop()
        self.bus.shutdown()
