"""The fault options `run` shares with the real-time run: ``--fault SPEC`` (repeatable) and the supervision
knobs (docs/faults.md)."""

from __future__ import annotations

import argparse
from typing import Any

from dualarm_hil.cli.arguments import integer, number
from dualarm_hil.system.fault_spec import KIND_HELP, FaultSpec, parse_fault

#: The most windows in a row supervision may let a frame miss (beyond that a loss goes unnoticed for seconds).
MAX_SUPERVISION_MISSES = 40
#: The longest drive watchdog --drive-watchdog-ms takes [ms] (a minute: beyond any run's interest)
MAX_DRIVE_WATCHDOG_MS = 60_000.0


def fault_spec(text: str) -> FaultSpec:
    """``--fault``'s argparse type: a `FaultSpec` from ``NODE:KIND@ONSET_S[+DURATION_S]``."""
    try:
        return parse_fault(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _misses(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number of planner cycles, got {text!r}") from None
    if not 1 <= value <= MAX_SUPERVISION_MISSES:
        raise argparse.ArgumentTypeError(f"must be in 1..{MAX_SUPERVISION_MISSES}, got {value}")
    return value


def add_fault_arguments(p: argparse.ArgumentParser) -> None:
    """Declare ``--fault``, ``--fault-reaction``, ``--supervision-misses``, ``--no-supervision`` and
    ``--drive-watchdog-ms``."""
    from dualarm_hil.system.config import RunConfig

    d = RunConfig()
    kinds = "; ".join(f"{k}: {v}" for k, v in KIND_HELP.items())
    g = p.add_argument_group("faults and supervision (docs/faults.md)")
    g.add_argument("--fault", type=fault_spec, action="append", default=None, metavar="SPEC",
                   help="inject a fault, NODE:KIND@ONSET_S[+DURATION_S] with NODE a DBC node (JC_A1..JC_B6, CAM_A, "
                        f"CAM_B, GNC, RWC, EEC_A, EEC_B, PLANNER) and KIND one of: {kinds}. E.g. JC_A3:silent@10, "
                        "CAM_A:babble@10+5, JC_B2:corrupt=0.3@8 (repeatable)")
    g.add_argument("--fault-reaction", choices=("stop", "degrade", "report"), default=d.fault_reaction,
                   help="on a detected fault: stop (ESTOP, every live joint to rest; exit 4), degrade (the other "
                        "arm captures alone where the fault leaves one whole, else stop), or report only "
                        "[%(default)s]")
    g.add_argument("--supervision-misses", type=_misses, default=d.supervision_misses, metavar="N",
                   help="planner cycles in a row a node's frame may be missing before the node is lost "
                        "(raise it to study frame loss without stopping) [%(default)s]")
    g.add_argument("--heartbeat-misses", type=integer(1, MAX_SUPERVISION_MISSES, unit="heartbeats"),
                   default=d.heartbeat_misses, metavar="N",
                   help="heartbeats in a row a node may miss before it is lost (its timeout: N + 0.5 periods) "
                        "[%(default)s]")
    g.add_argument("--no-supervision", dest="supervise", action="store_false",
                   help="the planner watches no node (no detection, no reaction: the emulator before #13)")
    g.add_argument("--drive-watchdog-ms", type=number(0.0, MAX_DRIVE_WATCHDOG_MS, unit="ms"),
                   default=d.drive_watchdog_ms, metavar="MS",
                   help="a motor driver (joint or wheel) whose controller wrote no torque for MS switches its output "
                        "off until the next write, as a real amplifier does; 0 = none [%(default)s]")


def fault_options(args: argparse.Namespace) -> dict[str, Any]:
    """The RunConfig fields of the fault options."""
    return {"faults": tuple(args.fault or ()), "fault_reaction": args.fault_reaction,
            "supervision_misses": args.supervision_misses, "heartbeat_misses": args.heartbeat_misses,
            "supervise": args.supervise,
            "drive_watchdog_ms": args.drive_watchdog_ms}
