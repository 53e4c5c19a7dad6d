"""The real-time transport: which python-can bus a run uses, and one process's port on it.

Bus options follow python-can's own conventions: the flags of ``python -m can.logger`` (``-i/--interface``,
``-c/--channel``, ``-b/--bitrate``, ``--bus-kwargs``), the environment (``CAN_INTERFACE``, ``CAN_CHANNEL``,
``CAN_BITRATE``, ``CAN_CONFIG``) and its configuration files, merged by ``can.util.load_config``. When none of
them names an interface the default is SocketCAN ``vcan0`` if the host has it, else ``udp_multicast`` (which
needs no kernel support), and :attr:`BusSpec.reason` says which and why in one line. ``udp_multicast`` stays on
this host (TTL 0) unless a ``hop_limit`` is given.

:class:`BusPort` is what an executor sees: ``send`` and a non-blocking ``poll`` that restamps every received
frame with bus time, drops the echoes of the process's own frames (``udp_multicast`` loops them back), and
applies the process's acceptance filter (in the kernel on SocketCAN, in Python elsewhere).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can
import can.util

from dualarm_hil.executors.clock import RunClock

VCAN = "vcan0"
#: python-can's IPv4 multicast group for udp_multicast (its IPv6 default needs IPv6 multicast, often absent).
UDP_GROUP = "239.74.163.2"
UDP_PORT = 43113
#: udp_multicast's TTL here: 0 keeps every frame on this host (Linux loops it back to the local sockets, then
#: drops it), where python-can's 1 also sends each one out of the default route's network interface: on the
#: 2-vCPU VM that cut the planner's step by about a quarter (docs/realtime.md) and kept our bus off the LAN.
UDP_HOP_LIMIT = 0
#: Interfaces whose buses reach other processes (the python-can 'virtual' bus lives inside one process).
IN_PROCESS_INTERFACES = frozenset({"virtual"})
#: Interfaces that let several processes hold a handle on one channel at once, as a real-time run needs: every
#: node process and the launcher's bus logger open their own.
MULTI_HANDLE_INTERFACES = frozenset({"socketcan", "udp_multicast", "socketcand"})


def net_interface_exists(name: str, sys_class_net: Path = Path("/sys/class/net")) -> bool:
    """True when the kernel has a network interface ``name`` (e.g. ``vcan0``)."""
    return (sys_class_net / name).exists()


@dataclass(frozen=True)
class BusSpec:
    """A resolved python-can bus configuration and the reason it was chosen."""

    interface: str
    channel: str | int | None
    bitrate: int | None = None
    kwargs: dict[str, Any] = field(default_factory=dict)
    reason: str = ""

    def describe(self) -> str:
        """One line: which bus and why."""
        rate = f" at {self.bitrate} bit/s" if self.bitrate else ""
        extra = "".join(f" {k}={v}" for k, v in sorted(self.kwargs.items()))
        return f"bus: {self.interface} {self.channel}{rate}{extra} ({self.reason})"

    def open(self, **overrides: Any) -> can.BusABC:
        """A new python-can bus on this configuration (``overrides``: e.g. ``receive_own_messages``)."""
        kwargs = {**self.kwargs, **overrides}
        if self.bitrate is not None:
            kwargs.setdefault("bitrate", self.bitrate)
        try:
            return can.Bus(interface=self.interface, channel=self.channel, **kwargs)
        except (can.CanError, OSError, ValueError, TypeError) as exc:
            raise BusError(f"cannot open {self.interface} {self.channel}: {exc}") from exc

    def cli_args(self) -> list[str]:
        """The python-can flags that make another process open the same bus."""
        args = ["--interface", self.interface]
        if self.channel is not None:
            args += ["--channel", str(self.channel)]
        if self.bitrate is not None:
            args += ["--bitrate", str(self.bitrate)]
        if self.kwargs:
            args += ["--bus-kwargs", *(f"{k}={v}" for k, v in sorted(self.kwargs.items()))]
        return args

    def as_dict(self) -> dict[str, Any]:
        """Plain data for summary.json."""
        return {"interface": self.interface, "channel": self.channel, "bitrate": self.bitrate,
                "kwargs": dict(self.kwargs), "reason": self.reason}


class BusError(RuntimeError):
    """The bus could not be configured or opened (the message names the interface and what failed)."""


def one_handle_hint(spec: BusSpec) -> str:
    """Why a node process may fail to open a bus the launcher's logger could open: the adapter's one handle."""
    if spec.interface in MULTI_HANDLE_INTERFACES:
        return ""
    return (f"; every node process and the bus logger open their own handle on {spec.interface} {spec.channel}: "
            "where its driver admits one handle only, use the adapter's SocketCAN driver (Linux), or bridge it to "
            "vcan0 with python -m can.bridge and run on vcan0 (docs/real-hardware.md)")


def resolve_bus(interface: str | None = None, channel: str | int | None = None, bitrate: int | None = None,
                bus_kwargs: dict[str, Any] | None = None, *, config_file: str | Path | None = None,
                context: str | None = None, sys_class_net: Path = Path("/sys/class/net")) -> BusSpec:
    """The bus of a run: explicit options, else python-can's environment and config files, else the default."""
    given: dict[str, Any] = dict(bus_kwargs or {})
    for key, value in (("interface", interface), ("channel", channel), ("bitrate", bitrate)):
        if value is not None:
            given[key] = value
    if config_file is not None and not Path(config_file).is_file():
        raise BusError(f"python-can config file {config_file} does not exist")
    if interface is not None:
        reason = "from --interface"
    else:
        env = can.util.load_environment_config(context)
        files = can.util.load_file_config(config_file, context or "default")
        if env.get("interface"):
            reason = "from CAN_INTERFACE" if os.environ.get("CAN_INTERFACE") else "from CAN_CONFIG"
        elif files.get("interface") or files.get("bustype"):
            reason = f"from python-can config file {config_file}" if config_file else "from a python-can config file"
        elif net_interface_exists(VCAN, sys_class_net):
            given.setdefault("interface", "socketcan")
            given.setdefault("channel", VCAN)
            reason = f"default: {sys_class_net / VCAN} exists"
        else:
            given["interface"] = "udp_multicast"
            given.setdefault("channel", UDP_GROUP)
            reason = f"default: no {VCAN} on this host ({sys_class_net / VCAN} missing), so UDP multicast"
    try:
        cfg = dict(can.util.load_config(path=config_file, config=given, context=context))
    except (can.CanInterfaceNotImplementedError, ValueError, TypeError) as exc:
        raise BusError(f"bad bus configuration {given}: {exc}") from exc
    iface = cfg.pop("interface")
    chan = cfg.pop("channel", None)
    rate = cfg.pop("bitrate", None)
    if iface == "udp_multicast":
        if chan is None:
            chan = UDP_GROUP
        if "hop_limit" not in cfg:
            cfg["hop_limit"] = UDP_HOP_LIMIT
            reason += "; host-local: hop_limit=0 (--bus-kwargs hop_limit=1 reaches other hosts)"
    if rate is not None:
        try:
            rate = int(rate)
        except (TypeError, ValueError):
            raise BusError(f"bitrate must be a whole number of bit/s, got {rate!r}") from None
        if rate <= 0:
            raise BusError(f"bitrate must be positive, got {rate}")
    cfg.pop("single_handle", None)
    return BusSpec(str(iface), chan, rate, cfg, reason)


def acceptance_filters(ids: Iterable[int]) -> list[dict[str, Any]]:
    """python-can filters passing exactly these standard IDs."""
    return [{"can_id": int(i), "can_mask": 0x7FF, "extended": False} for i in sorted(set(ids))]


class BusPort:
    """One process's connection to the bus, as its executor uses it.

    ``own_ids``: the IDs the process's nodes send (their echoes are dropped; a frame with such an ID sent by
    another process is counted in ``foreign_own_ids`` and dropped too, since CAN IDs have one sender).
    ``accept_ids``: the IDs its nodes receive (None: all); on SocketCAN they become kernel filters.
    """

    def __init__(self, bus: can.BusABC, clock: RunClock, *, own_ids: Iterable[int] = (),
                 accept_ids: Iterable[int] | None = None, kernel_filters: bool | None = None) -> None:
        self.bus = bus
        self.clock = clock
        self.own_ids = frozenset(own_ids)
        self.accept_ids = None if accept_ids is None else frozenset(accept_ids) - self.own_ids
        socketcan = type(bus).__name__ == "SocketcanBus"
        #: udp_multicast loops every frame back to its sender; SocketCAN does not (by default).
        self.echoes_expected = not socketcan
        if kernel_filters is None:
            kernel_filters = socketcan
        if kernel_filters and self.accept_ids is not None:
            # Only where the driver filters below python-can: its software fallback makes recv(0) return None
            # after a rejected frame even when more are queued, which would delay them to the next poll.
            bus.set_filters(acceptance_filters(self.accept_ids))
        self.closed = False
        self.sent = 0
        self.received = 0
        self.echoes = 0
        self.foreign_own_ids = 0
        self.filtered = 0
        self.error_frames = 0
        self.send_errors = 0

    def send(self, msg: can.Message) -> None:
        """Put one frame on the bus; a failed send is counted and re-raised as :class:`BusError`.

        Interfaces fail differently (a shut-down SocketCAN bus raises ValueError, others CanError); the port
        turns every failure into one error, and refuses to send once closed.
        """
        if self.closed:
            raise BusError(f"send of {msg.arbitration_id:#05x} on a closed port")
        try:
            self.bus.send(msg)
        except (can.CanError, OSError, ValueError) as exc:
            self.send_errors += 1
            raise BusError(f"send of {msg.arbitration_id:#05x} failed: {exc}") from exc
        self.sent += 1

    def poll(self) -> list[can.Message]:
        """Every frame waiting now (never blocks), each restamped with its bus time of arrival, in arrival order."""
        out: list[can.Message] = []
        recv, own, accept = self.bus.recv, self.own_ids, self.accept_ids
        bus_from_wall = self.clock.bus_from_wall_s
        while True:
            msg = recv(0.0)
            if msg is None:
                return out
            if msg.is_error_frame:
                self.error_frames += 1
                continue
            fid = msg.arbitration_id
            if fid in own:
                if self.echoes_expected:
                    self.echoes += 1
                else:
                    self.foreign_own_ids += 1
                continue
            if accept is not None and fid not in accept:
                self.filtered += 1
                continue
            ts = msg.timestamp
            msg.timestamp = bus_from_wall(ts if ts > 0 else time.time()) / 1e9
            self.received += 1
            out.append(msg)

    def close(self) -> None:
        """Shut the bus down (idempotent)."""
        self.closed = True
        self.bus.shutdown()


def node_ids(db: Any, nodes: Sequence[str]) -> tuple[set[int], set[int]]:
    """(IDs the nodes send, IDs the nodes receive) according to the DBC's senders and receivers."""
    sends: set[int] = set()
    receives: set[int] = set()
    wanted = set(nodes)
    for m in db.messages:
        senders, receivers = set(m.senders), set(m.receivers)
        if senders & wanted:
            sends.add(m.frame_id)
        if receivers & wanted:
            receives.add(m.frame_id)
    return sends, receives - sends
