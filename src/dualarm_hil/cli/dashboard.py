"""`dualarm-hil dashboard`: the live terminal dashboard of a CAN bus (python-can) or of a recorded log replayed."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

from dualarm_hil.cli import UserError, report_console
from dualarm_hil.cli.arguments import integer, number, retype
from dualarm_hil.cli.inputs import check_replay_log, one_line, read_dbc

HELP = "live terminal dashboard of the joints, arms, base, wheels and bus health, from a CAN bus or a log replay"

#: Namespace keys python-can's bus options fill (can.cli.add_bus_arguments), passed on to can.Bus.
BUS_KEYS = ("channel", "interface", "bitrate", "fd", "data_bitrate", "can_filters", "timing", "bus_kwargs")


#: The fastest paced replay and the largest stale factor (anything faster is 'max').
MAX_SPEED = 1e6
MAX_STALE_FACTOR = 1_000.0
#: Bitrates python-can is asked for (bit/s): from the slowest CAN to CAN FD data phases.
BITRATE = integer(1, 20_000_000, unit="bit/s")


def _speed(text: str) -> float:
    """``--speed``: a factor in [0, 1e6] or 'max' (0: as fast as possible)."""
    if text.strip().lower() == "max":
        return 0.0
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a factor >= 0 or 'max', got {text!r}") from None
    if not (math.isfinite(value) and 0 <= value <= MAX_SPEED):
        raise argparse.ArgumentTypeError(f"expected a factor >= 0 or 'max' (a finite factor up to {MAX_SPEED:g}), "
                                         f"got {text!r}")
    return value


def _add_bus_arguments(p: argparse.ArgumentParser) -> None:
    """python-can's own bus options (-i/-c/-b, --bus-kwargs, ...), or the basic three on an older python-can."""
    try:
        from can.cli import add_bus_arguments
    except ImportError:  # python-can < 4.5
        import can

        g = p.add_argument_group("bus arguments")
        g.add_argument("-c", "--channel", default=argparse.SUPPRESS, help="bus channel, e.g. vcan0, can0")
        g.add_argument("-i", "--interface", default=argparse.SUPPRESS, choices=sorted(can.VALID_INTERFACES),
                       help="python-can interface (default: CAN_INTERFACE or a python-can config file)")
        g.add_argument("-b", "--bitrate", type=BITRATE, default=argparse.SUPPRESS, help="bus bitrate [bit/s]")
        return
    add_bus_arguments(p, filter_arg=True)
    for option in ("--bitrate", "--data-bitrate"):
        retype(p, option, BITRATE)


def add_parser(p: argparse.ArgumentParser) -> None:
    """Declare the options of `dashboard`."""
    p.epilog = ("Without --replay it listens to a python-can bus: the options below, else CAN_INTERFACE / "
                "CAN_CHANNEL / CAN_BITRATE, else a python-can config file (can.util.load_config). "
                "Ctrl-C quits. Exit status: 0 the replay read to its end, 130 Ctrl-C, 2 bad usage or a log that "
                "cannot be replayed (missing, empty, not a log), 1 a replay that broke off (a truncated or "
                "corrupt log, after the frames before the break).")
    g = p.add_argument_group("replay")
    g.add_argument("--replay", type=Path, default=None, metavar="FILE",
                   help="replay a recorded log (candump .log, .blf, .asc, ... as can.LogReader reads them) "
                        "instead of listening to a bus")
    g.add_argument("--speed", type=_speed, default=1.0, metavar="X",
                   help="replay speed factor in [0, 1e6], 0 or 'max' = as fast as possible [%(default)s]")
    g = p.add_argument_group("display")
    g.add_argument("--refresh-hz", type=number(0.1, 100.0, unit="Hz"), default=10.0, metavar="HZ",
                   help="redraws per second, [0.1, 100] [%(default)s]")
    g.add_argument("--stale-factor", type=number(0.0, MAX_STALE_FACTOR, low_open=True), default=2.5, metavar="K",
                   help="a value is stale (a heartbeat missing) when older than K times its DBC cycle time, "
                        "(0, 1000] [%(default)s]")
    g.add_argument("--dbc", type=Path, default=None, help="DBC file (default: dbc/dualarm.dbc)")
    _add_bus_arguments(p)


def _bus_config(args: argparse.Namespace) -> dict[str, Any]:
    config: dict[str, Any] = {}
    for key in BUS_KEYS:
        if key in args:
            value = getattr(args, key)
            if key == "bus_kwargs":
                config.update(value)
            else:
                config[key] = value
    return config


def _configured_bitrate(config: dict[str, Any]) -> int | None:
    """The bitrate the bus is opened with: given on the command line, else from python-can's env/config files."""
    if "bitrate" in config:
        return int(config["bitrate"])
    import can

    try:
        resolved = can.util.load_config(config=dict(config))
    except Exception:  # noqa: BLE001 - no usable config: the DBC's nominal bitrate will be used
        return None
    bitrate = resolved.get("bitrate")
    return int(bitrate) if bitrate else None


def _bus_name(bus: Any, config: dict[str, Any]) -> str:
    """Interface and channel for the header (python-can's channel_info is "unknown" on some interfaces)."""
    import can

    try:
        resolved = can.util.load_config(config=dict(config))
    except Exception:  # noqa: BLE001 - only a label
        resolved = config
    iface = resolved.get("interface") or type(bus).__name__
    channel = resolved.get("channel")
    info = getattr(bus, "channel_info", "unknown")
    detail = channel if channel is not None else info
    return f"bus {iface} {detail}" if detail not in (None, "unknown") else f"bus {iface}"


def run(args: argparse.Namespace) -> int:
    """Open the bus or the log, then run the Live display until the replay ends or Ctrl-C."""
    import can

    from dualarm_hil.bus import Codec
    from dualarm_hil.dashboard import Dashboard, DashboardModel, ReplayFeed, bus_feed
    from dualarm_hil.dashboard.render import SCREEN_WIDTH

    config = _bus_config(args)
    if args.replay is not None and set(config) - {"bitrate"}:
        raise UserError("--replay reads a log: the bus options " +
                        ", ".join(f"--{k.replace('_', '-')}" for k in sorted(set(config) - {"bitrate"})) +
                        " do not apply (--bitrate does: the recorded bus's bitrate, for the load)")
    db = read_dbc(args.dbc)
    bitrate = config.get("bitrate") if args.replay is not None else _configured_bitrate(config)
    try:
        model = DashboardModel(Codec(db), bitrate=bitrate, stale_factor=args.stale_factor)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    truncated = None
    if args.replay is not None:
        truncated = check_replay_log(args.replay)
        try:
            feed = ReplayFeed(args.replay, args.speed).start()
        except (FileNotFoundError, ValueError, OSError) as exc:
            raise UserError(str(exc)) from None
    else:
        try:
            bus = can.Bus(**config)
        except Exception as exc:  # noqa: BLE001 - python-can raises many kinds; all mean "cannot open this bus"
            shown = ", ".join(f"{k}={v!r}" for k, v in config.items()) or "none given"
            raise UserError(f"cannot open the CAN bus (options: {shown}; see also CAN_INTERFACE/CAN_CHANNEL "
                            f"and python-can config files): {type(exc).__name__}: {exc}") from None
        feed = bus_feed(bus, name=_bus_name(bus, config))
    console = report_console(SCREEN_WIDTH)  # a pipe or file gets the screen as laid out, not squeezed to 80
    dash = Dashboard(feed, model, console=console, refresh_hz=args.refresh_hz)
    try:
        dash.run()
    finally:
        feed.close()  # stops the reader thread / Notifier and shuts the bus down, also on Ctrl-C
    error = feed.status().error
    if args.replay is not None and (error or truncated):
        print(f"dualarm-hil dashboard: error: the replay of {args.replay} broke off after {feed.received} frames: "
              f"{one_line(error or truncated, 200)}", file=sys.stderr)
        return 1
    return 0
