"""`dualarm-hil node`: some nodes of the real-time HIL in this process, so real hardware can stand in for the rest.

``dualarm-hil node planner`` on a planner computer, ``dualarm-hil node plant,sensors --shm W --follow A1`` beside
a real JC board for joint A1, ``dualarm-hil node joints --joints A2,A3`` for emulated boards (docs/real-hardware.md).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable

from dualarm_hil.cli import UserError
from dualarm_hil.cli.arguments import integer, number, retype
from dualarm_hil.cli.dashboard import BITRATE
from dualarm_hil.cli.run_realtime import MAX_TIME_SCALE

HELP = "run nodes of the real-time HIL (plant, planner, sensors, joints) in this process on a python-can bus"


def add_parser(p: argparse.ArgumentParser) -> None:
    """Declare the options of `node`."""
    from dualarm_hil.realtime.node_main import add_node_arguments

    p.add_argument("roles", metavar="ROLE[,ROLE...]",
                   help="what this process hosts: plant, planner, sensors (cameras, GNC, reaction-wheel and "
                        "end-effector controllers), joints (JC firmware)")
    p.add_argument("--joints", metavar="A1,...", default=None, help="joints role: which JCs [all twelve]")
    p.add_argument("--follow", metavar="A1,...", default=None,
                   help="plant role: joints whose torque is not taken from a wire; the plant drives them to follow "
                        "the JC_TLM angle and rate a real JC board sends on the bus")
    p.add_argument("--jc-config", metavar="FILE", default=None,
                   help="joints role: jc_config.json (each JC's firmware configuration) instead of deriving it "
                        "from --config through the model")
    add_node_arguments(p)
    _validate_numbers(p)


#: The ranges of the numeric options `dualarm_hil.realtime.node_main` declares (its --duration is the run's
#: t_max + 5 s when the launcher starts the node).
NODE_RANGES: dict[str, Callable[[str], object]] = {
    "--shm-timeout": number(0.0, 3_600.0, low_open=True, unit="s"),
    "--time-scale": number(1.0, MAX_TIME_SCALE),
    "--epoch-ns": integer(0, 2**63 - 1, unit="ns"),
    "--duration": number(0.0, 1e6, low_open=True, unit="s"),
    "--rt-priority": integer(1, 99),
    "--rt-priority-background": integer(1, 99),
    "--prepoll-us": number(0.0, 1e6, unit="µs"),
    "--jc-offset-us": number(0.0, 1e6, unit="µs"),
    "--bitrate": BITRATE,
    "--data-bitrate": BITRATE,
}


def _validate_numbers(p: argparse.ArgumentParser) -> None:
    """Give node_main's plain ``float``/``int`` options the range checks of every other subcommand."""
    for option, parse in NODE_RANGES.items():
        if option in p._option_string_actions:  # noqa: SLF001 - --data-bitrate only on a newer python-can
            retype(p, option, parse)


def run(args: argparse.Namespace) -> int:
    """Build the roles, run them until a signal (or --duration), write --results."""
    from dualarm_hil.realtime.node_main import NodeProcess, builder_for
    from dualarm_hil.realtime.roles import parse_joints

    roles = [r.strip() for r in args.roles.split(",") if r.strip()]
    try:
        joints = parse_joints(args.joints) if args.joints else None
        follow = parse_joints(args.follow) if args.follow else None
        build, needs_shm = builder_for(roles, joints=joints, follow=follow, config=args.config,
                                       jc_config=args.jc_config, shm_name=args.shm,
                                       jc_offset_ns=int(round(args.jc_offset_us * 1e3)))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    return NodeProcess(args, args.name or "+".join(roles)).run(build, needs_shm=needs_shm,
                                                                creates_shm="plant" in roles)
