"""candump `.log` logging of channel traffic through python-can's writers, stamped with virtual time."""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

import can

from dualarm_hil.component import NS_PER_S

#: Default interface name written into candump logs (the lockstep bus pretends to be SocketCAN vcan0).
DEFAULT_CHANNEL_NAME = "vcan0"

LogTarget = str | Path | TextIO | can.Listener | None


def stamped_copy(frame: can.Message, t_ns: int, channel_name: str) -> can.Message:
    """A received copy of ``frame`` stamped with virtual time ``t_ns``; the sender's object stays untouched.

    Built without ``can.Message.__init__`` (which re-validates and costs ~5x more): every slot is set here,
    which a test checks against python-can's own constructor.
    """
    msg = _new_message(can.Message)
    msg.timestamp = t_ns / NS_PER_S
    msg.arbitration_id = frame.arbitration_id
    msg.is_extended_id = frame.is_extended_id
    msg.is_remote_frame = frame.is_remote_frame
    msg.is_error_frame = frame.is_error_frame
    msg.channel = channel_name
    msg.dlc = frame.dlc
    msg.data = bytearray(frame.data)
    msg.is_fd = frame.is_fd
    msg.is_rx = True
    msg.bitrate_switch = frame.bitrate_switch
    msg.error_state_indicator = frame.error_state_indicator
    return msg


_new_message = object.__new__


def error_frame(t_ns: int, channel_name: str) -> can.Message:
    """An error frame as candump shows it, stamped with the virtual time the error flag started."""
    return can.Message(timestamp=t_ns / NS_PER_S, is_error_frame=True, channel=channel_name, is_rx=True)


class FrameLog:
    """Writes every frame seen on a channel to a python-can writer (candump `.log` for a path or text file).

    Pass a path or an open text file for a :class:`can.io.CanutilsLogWriter`, any :class:`can.Listener` (for
    example ``can.Logger("run.asc")``) to choose another format, or ``None`` to log nothing. A path or listener
    is owned (closed by :meth:`close`); an open file handed in is only flushed, the caller closes it.
    """

    def __init__(self, target: LogTarget, channel_name: str = DEFAULT_CHANNEL_NAME) -> None:
        self.channel_name = channel_name
        self._writer: can.Listener | None
        self._owned = isinstance(target, str | Path | can.Listener)
        if target is None or isinstance(target, can.Listener):
            self._writer = target
        else:
            self._writer = can.CanutilsLogWriter(target, channel=channel_name)

    @property
    def enabled(self) -> bool:
        """Whether frames are written anywhere."""
        return self._writer is not None

    def write(self, msg: can.Message) -> None:
        """Log one frame (already stamped with virtual time)."""
        if self._writer is not None:
            self._writer.on_message_received(msg)

    def flush(self) -> None:
        """Push buffered lines to the file, so a crash or Ctrl-C leaves a complete log up to now."""
        file = getattr(self._writer, "file", None)
        if file is not None and not file.closed:
            file.flush()

    def close(self) -> None:
        """Flush and close the writer; further writes are dropped."""
        if self._writer is not None:
            self.flush()
            if self._owned:
                self._writer.stop()
            self._writer = None


class TeeListener(can.Listener):
    """Hands every logged frame to a writer and to extra listeners (a live dashboard, a test probe).

    Only the writer is owned: ``stop`` closes it, the extra listeners are their owners' to stop. ``file`` is
    the writer's, so :meth:`FrameLog.flush` still reaches the log file.
    """

    def __init__(self, writer: can.Listener | None, extra: list[can.Listener]) -> None:
        self.writer = writer
        self.extra = list(extra)

    @property
    def file(self) -> TextIO | None:
        """The writer's open file, if it has one."""
        return getattr(self.writer, "file", None)

    def on_message_received(self, msg: can.Message) -> None:
        """Forward one frame."""
        if self.writer is not None:
            self.writer.on_message_received(msg)
        for listener in self.extra:
            listener.on_message_received(msg)

    def stop(self) -> None:
        """Close the writer."""
        if self.writer is not None:
            self.writer.stop()
