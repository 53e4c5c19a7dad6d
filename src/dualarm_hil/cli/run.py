"""`dualarm-hil run`: one capture run of Sect. 4 in lockstep virtual time, with a run folder and a summary."""

from __future__ import annotations

import argparse
import json
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from dualarm_hil.cli import UserError, report_console
from dualarm_hil.cli.arguments import fmt, integer, make_out_dir, number, output_dir, probability, seed, t_max
from dualarm_hil.cli.summary_table import EXIT_STATUS_HELP, exit_status, print_summary

HELP = "run a capture (case dual: Sect. 4.2, case balance: Sect. 4.3) and write a run folder"


#: The ranges of the options are RunConfig's (`dualarm_hil.system.config`: MAX_GAIN, MAX_LATENCY_MS, ...), so that
#: --set and a sweep's values meet the same bounds; RunConfig also checks what depends on several of them
#: (compute_ms shorter than the cycle, a whole-millisecond cycle, a whole-nanosecond bit time). --pace is the
#: command line's own.
MAX_PACE = 1e6


def _triple(limit: float, unit: str) -> Callable[[str], tuple[float, float, float]]:
    """Three comma-separated finite numbers, each within ±``limit``."""
    component = number(-limit, limit, unit=unit)

    def parse(text: str) -> tuple[float, float, float]:
        parts = text.split(",")
        try:
            if len(parts) != 3:
                raise argparse.ArgumentTypeError
            x, y, z = (component(v) for v in parts)
        except argparse.ArgumentTypeError:
            raise argparse.ArgumentTypeError(f"expected three comma-separated finite numbers, each in "
                                             f"[{-limit:g}, {limit:g}] {unit}, got {text!r}") from None
        return x, y, z

    return parse


def _bitrate(text: str) -> int:
    """A bitrate in bit/s, 125k..1M: ``500000``, ``500k`` or ``1M``."""
    from dualarm_hil.system.config import MAX_BITRATE, MIN_BITRATE

    t = text.strip().lower()
    scale = {"k": 1_000, "m": 1_000_000}.get(t[-1:], 1)
    try:
        value = float(t[:-1] if scale > 1 else t) * scale
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a bitrate such as 500000, 500k or 1M, got {text!r}") from None
    if not (math.isfinite(value) and MIN_BITRATE <= value <= MAX_BITRATE):
        raise argparse.ArgumentTypeError(f"must be a bitrate in {MIN_BITRATE}..{MAX_BITRATE} bit/s "
                                         f"(125k..1M), got {text!r}")
    if value != int(value):
        raise argparse.ArgumentTypeError(f"a bitrate is a whole number of bit/s, got {text!r}")
    return int(value)


def _jitter(text: str) -> tuple[str | None, float]:
    """``US`` (every node) or ``NODE=US`` (one node), US in [0, 1e6] µs."""
    from dualarm_hil.system.config import MAX_US

    node, _, us = text.rpartition("=")
    try:
        value = number(0.0, MAX_US, unit="µs")(us)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected US or NODE=US, US a number of microseconds in "
                                         f"[0, {fmt(MAX_US)}], got {text!r}") from None
    if "=" in text and not node:
        raise argparse.ArgumentTypeError(f"expected US or NODE=US, got {text!r} (no node before '=')")
    return (node or None) if "=" in text else None, value


def add_parser(p: argparse.ArgumentParser) -> None:
    """Declare the options of `run`."""
    from dualarm_hil.robot.params import FRAMES
    from dualarm_hil.system.config import (
        COUNTER_TOLERANCE_RANGE,
        MAX_BASE_FEEDBACK,
        MAX_CYCLE_HZ,
        MAX_DRIFT_PPM,
        MAX_GAIN,
        MAX_LATENCY_MS,
        MAX_OMEGA_DEG_S,
        MAX_RAMP_S,
        MAX_SPEED_M_S,
        MAX_US,
        MAX_WHEEL_TORQUE_NM,
        RunConfig,
    )

    gain = number(0.0, MAX_GAIN, low_open=True, unit="1/s")
    latency_ms = number(0.0, MAX_LATENCY_MS, unit="ms")
    microseconds = number(0.0, MAX_US, unit="µs")

    d = RunConfig()
    p.epilog = EXIT_STATUS_HELP
    g = p.add_argument_group("scenario")
    g.add_argument("--case", choices=("dual", "balance"), default=d.case,
                   help="dual: both arms capture, base free-floating (Sect. 4.2); balance: arm-a captures, arm-b "
                        "and the wheels keep the base still (Sect. 4.3) [%(default)s]")
    g.add_argument("--seed", type=seed, default=d.seed, metavar="N",
                   help="seed of every random stream (sensor noise), 0..2**32-1 [%(default)s]")
    g.add_argument("--t-max", type=t_max, default=d.t_max_s, metavar="S",
                   help="give up after S simulated seconds (step 9's t_max), (0, 86400] [%(default)s]")
    g.add_argument("--target-velocity", type=_triple(MAX_SPEED_M_S, "m/s"), default=d.target_velocity,
                   metavar="VX,VY,VZ",
                   help="target CM velocity in m/s, each within ±10 (Eq. 86, missing from the paper) [%(default)s]")
    g.add_argument("--target-omega", type=_triple(MAX_OMEGA_DEG_S, "deg/s"), default=d.target_angular_velocity_deg,
                   metavar="WX,WY,WZ", help="target angular velocity in deg/s, each within ±360 [%(default)s]")
    g.add_argument("--balance-arm", choices=("half-turn", "mirrored"), default=d.balance_arm,
                   help="case balance: arm-b as the same arm turned by R_y(180°), or its mirror image "
                        "(docs/robot-model.md) [%(default)s]")
    g.add_argument("--frames", choices=tuple(FRAMES), default=d.frames,
                   help="the joint-axis and frame reconstruction (docs/robot-model.md) [%(default)s]")
    g = p.add_argument_group("planner")
    g.add_argument("--k-position", type=gain, default=d.k_position, metavar="K",
                   help="Eq. (57) position gain, (0, 1000] 1/s [%(default)s]")
    g.add_argument("--k-orientation", type=gain, default=d.k_orientation, metavar="K",
                   help="Eq. (57) orientation gain, (0, 1000] 1/s [%(default)s]")
    g.add_argument("--method", choices=("decomposed", "gjm"), default=d.method,
                   help="joint rates by the decomposed Eqs. (62)–(69) or the full GJM of Eq. (35) [%(default)s]")
    g.add_argument("--balance-law", choices=("eq77", "eq78"), default=d.balance_law,
                   help="case balance: arm-b by Eq. (77) or the general Eq. (78) [%(default)s]")
    g.add_argument("--balance-feedback", action=argparse.BooleanOptionalAction, default=d.balance_feedback,
                   help="case balance: hold Eq. (78) at position level with feedback on the base CM's measured "
                        "offset, on top of --balance-law (docs/planner.md) [%(default)s]")
    g.add_argument("--base-feedback-gain", type=number(0.0, MAX_BASE_FEEDBACK, unit="1/s"),
                   default=d.base_feedback_gain, metavar="K",
                   help="case balance: that feedback's gain, [0, 100] 1/s [%(default)s]")
    g.add_argument("--capture-policy", choices=("together", "each"), default=d.capture_policy,
                   help="case dual: close both grippers in the first cycle both arms are in their boxes, or each "
                        "as soon as it is [%(default)s]")
    g.add_argument("--startup-ramp", type=number(0.0, MAX_RAMP_S, unit="s"), default=d.startup_ramp_s,
                   metavar="S", help="beyond the paper: the planned joint rates rise linearly to their full value "
                                     "over S seconds from the first plan, [0, 60] s; 0: as planned "
                                     "(docs/planner.md) [%(default)s]")
    g.add_argument("--wheel-torque-limit", type=number(0.0, MAX_WHEEL_TORQUE_NM, low_open=True, unit="N·m"),
                   default=d.wheel_torque_limit_nm, metavar="NM",
                   help="reaction-wheel motor torque limit, (0, 100] N·m (not in the paper) [%(default)s]")
    g = p.add_argument_group("schedule and latency")
    g.add_argument("--cycle-hz", type=number(0.0, MAX_CYCLE_HZ, low_open=True, unit="Hz"), default=d.cycle_hz,
                   metavar="HZ", help="planner cycle rate, (0, 1000] Hz, a period of whole ms [%(default)s]")
    g.add_argument("--compute-ms", type=latency_ms, default=d.compute_ms, metavar="MS",
                   help="planner compute time: commands leave this long after SYNC; whole ms, shorter than the "
                        "cycle [%(default)s]")
    g.add_argument("--camera-latency-ms", type=latency_ms, default=d.camera_latency_ms, metavar="MS",
                   help="hand-eye camera processing latency, [0, 60000] ms [%(default)s]")
    g.add_argument("--gnc-latency-ms", type=latency_ms, default=d.gnc_latency_ms, metavar="MS",
                   help="GNC latency, [0, 60000] ms [%(default)s]")
    g.add_argument("--activation", choices=("on_receipt", "next_sync"), default=d.activation,
                   help="when a JC starts the spline to a new setpoint [%(default)s]")
    g.add_argument("--compensate-latency", action="store_true",
                   help="predict the target and the arms to the time the command acts (beyond the paper)")
    g = p.add_argument_group("bus (docs/bus-model.md, docs/sweep.md)")
    g.add_argument("--bus", choices=("model", "ideal"), default=d.bus,
                   help="model: the bit-level CAN bus (bit timing, arbitration, queues, injection); ideal: every "
                        "frame delivered after --channel-latency-us [%(default)s]")
    g.add_argument("--bitrate", type=_bitrate, default=d.bitrate, metavar="N",
                   help="bus bitrate, 125k..1M bit/s (e.g. 500000, 500k, 1M) [%(default)s]")
    g.add_argument("--queue-policy", choices=("priority", "fifo"), default=d.queue_policy,
                   help="every node's transmit queue: lowest ID first, or in the order sent [%(default)s]")
    g.add_argument("--worst-case-stuffing", action="store_true",
                   help="every frame as long as the worst stuffing allows (what the WCRT analysis assumes)")
    g.add_argument("--jitter-us", type=_jitter, action="append", default=None, metavar="[NODE=]US",
                   help="uniform random delay in [0, US] between a node's send and its transmit queue, US in "
                        "[0, 1e6], seeded from --seed: on every node, or NODE=US for one node (repeatable; adds "
                        "to the all-node value)")
    g.add_argument("--loss", type=probability, default=d.loss, metavar="P",
                   help="probability in [0, 1] that a frame (any node's) is lost before its transmit queue "
                        "[%(default)s]")
    g.add_argument("--channel-latency-us", type=microseconds, default=d.channel_latency_us, metavar="US",
                   help="fixed delay on every frame (both channels), [0, 1e6] µs [%(default)s]")
    g.add_argument("--jc-drift-ppm", type=number(-MAX_DRIFT_PPM, MAX_DRIFT_PPM, low_open=True, high_open=True,
                                                 unit="ppm"), default=d.jc_drift_ppm, metavar="PPM",
                   help="crystal error of every JC (its 5 ms tick is 5 ms·(1 + PPM·1e-6) of bus time); "
                        "|PPM| + the spread below 1e5 [%(default)s]")
    g.add_argument("--jc-drift-spread-ppm", type=number(0.0, MAX_DRIFT_PPM, high_open=True, unit="ppm"),
                   default=d.jc_drift_spread_ppm, metavar="PPM",
                   help="plus a seeded uniform draw in ±PPM per JC [%(default)s]")
    g.add_argument("--counter-tolerance", type=integer(*COUNTER_TOLERANCE_RANGE), default=d.counter_tolerance,
                   metavar="N",
                   help="largest alive-counter advance a command receiver accepts, 1..14 (1: none may be lost; "
                        "N: N-1 consecutive losses pass) [%(default)s]")
    g.add_argument("--jc-watchdog-periods", type=number(0.0, MAX_GAIN, low_open=True),
                   default=d.jc_watchdog_periods, metavar="K",
                   help="a JC without an accepted command for K planner periods latches SAFE_HOLD, (0, 1000] "
                        "[%(default)s]")
    g.add_argument("--no-bus-off-recovery", dest="bus_off_recovery", action="store_false",
                   help="a node that goes bus-off (TEC > 255) stays off; by default it recovers after 128 × 11 "
                        "recessive bits, as ISO 11898-1 allows (docs/bus-model.md)")
    g.add_argument("--no-recover-safe-hold", dest="recover_safe_hold", action="store_false",
                   help="the planner does not RESET a JC that reports SAFE_HOLD (it stays stopped)")
    g = p.add_argument_group("output")
    g.add_argument("--out", type=output_dir, default=None, metavar="DIR",
                   help="run folder, a folder or a new path under a writable folder (default: "
                        "runs/<case>-seed<N>-<time>)")
    g.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    g.add_argument("--no-render", action="store_true",
                   help="skip the pictures (initial.png, final.png, capture.gif; docs/run-output.md)")
    g.add_argument("--dashboard", action="store_true",
                   help="show the live joint-state dashboard of the bus while the run goes (docs/dashboard.md)")
    g.add_argument("--pace", type=number(0.0, MAX_PACE, low_open=True), default=None, metavar="X",
                   help="hold the lockstep run to X times real time, (0, 1e6] (e.g. 1 to watch it with "
                        "--dashboard)")
    g.add_argument("--json", action="store_true", help="print the summary as one JSON object on stdout")
    g = p.add_argument_group("any setting")
    g.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", dest="fixed",
                   help="set any RunConfig field by the name `sweep --param` takes (repeatable), e.g. --set "
                        "telemetry_stream_hz=200, --set target_velocity_y=0; --set fault=SPEC adds a fault; a field "
                        "an option above also set to a value other than its default is refused")
    from dualarm_hil.cli.fault_options import add_fault_arguments
    from dualarm_hil.cli.run_realtime import add_realtime_arguments

    add_fault_arguments(p)
    add_realtime_arguments(p)


def config_from_args(args: argparse.Namespace):
    """The RunConfig the options describe (its validation errors become one-line user errors)."""
    from dualarm_hil.cli.fault_options import fault_options
    from dualarm_hil.system.config import RunConfig

    kwargs: dict[str, Any] = dict(
        target_velocity=args.target_velocity, target_angular_velocity_deg=args.target_omega,
        k_position=args.k_position, k_orientation=args.k_orientation, method=args.method,
        balance_law=args.balance_law, balance_feedback=args.balance_feedback,
        base_feedback_gain=args.base_feedback_gain, balance_arm=args.balance_arm, frames=args.frames,
        capture_policy=args.capture_policy, startup_ramp_s=args.startup_ramp,
        wheel_torque_limit_nm=args.wheel_torque_limit, cycle_hz=args.cycle_hz, compute_ms=args.compute_ms,
        camera_latency_ms=args.camera_latency_ms, gnc_latency_ms=args.gnc_latency_ms, activation=args.activation,
        compensate_latency=args.compensate_latency, **bus_options(args), **fault_options(args))
    if args.fixed:
        kwargs = with_assignments(kwargs, args.fixed)
    try:
        return RunConfig(case=args.case, seed=args.seed, t_max_s=args.t_max, **kwargs)
    except ValueError as exc:
        raise UserError(str(exc)) from None


def with_assignments(kwargs: dict[str, Any], texts: list[str]) -> dict[str, Any]:
    """The RunConfig keywords of the options with every ``--set NAME=VALUE`` applied (`sweep`'s names and
    values, `dualarm_hil.sweep.grid`). ``fault=`` adds to ``--fault``; a field that its own option already set
    to a value other than RunConfig's default is refused, so that no setting is silently overridden."""
    from dualarm_hil.sweep.grid import COMPONENTS, GridError, config_kwargs, parse_assignments, sweepable_fields
    from dualarm_hil.system.config import RunConfig

    own = {"case": "--case", "seed": "--seed", "t_max_s": "--t-max"}
    fields = sweepable_fields()
    for text in texts:
        name = text.partition("=")[0].strip().replace("-", "_")
        if name in own:
            raise UserError(f"--set {text}: use {own[name]} instead")
        if "=" in text and name not in fields and name not in ("fault", "faults"):
            valid = ", ".join(kind.describe() for kind in fields.values())
            raise UserError(f"--set {text}: no setting {name!r}; valid names: {valid}, fault")
    try:
        fixed = parse_assignments(texts)
    except GridError as exc:
        msg = str(exc)
        raise UserError(msg if msg.startswith("--set") else f"--set: {msg}") from None
    defaults = RunConfig()
    out = dict(kwargs)
    for name, value in fixed.items():
        if name == "faults":
            out["faults"] = tuple(out.get("faults", ())) + tuple(value)
            continue
        field = COMPONENTS[name][0] if name in COMPONENTS else name
        if field in kwargs and kwargs[field] != getattr(defaults, field):
            raise UserError(f"--set {name}={value!r}: {field} is already set by its own option "
                            f"(to {kwargs[field]!r}); give it once")
        out[name] = value
    return config_kwargs(out)


def bus_options(args: argparse.Namespace) -> dict[str, Any]:
    """The RunConfig fields of the bus options (``--jitter-us`` split into all-node and per-node values)."""
    every = [us for node, us in args.jitter_us or () if node is None]
    if len(every) > 1:
        raise UserError(f"--jitter-us without a node given more than once: {every}")
    return {"bus": args.bus, "bitrate": args.bitrate, "queue_policy": args.queue_policy,
            "worst_case_stuffing": args.worst_case_stuffing, "jitter_us": every[0] if every else 0.0,
            "node_jitter_us": tuple((node, us) for node, us in args.jitter_us or () if node is not None),
            "loss": args.loss, "channel_latency_us": args.channel_latency_us, "jc_drift_ppm": args.jc_drift_ppm,
            "jc_drift_spread_ppm": args.jc_drift_spread_ppm, "counter_tolerance": args.counter_tolerance,
            "jc_watchdog_periods": args.jc_watchdog_periods, "recover_safe_hold": args.recover_safe_hold,
            "bus_off_recovery": args.bus_off_recovery}


@contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """SIGTERM stops the run as Ctrl-C does (the run writes its folder and ends ``interrupted``), in the main
    thread; elsewhere nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class Pacer:
    """Holds virtual time to ``factor`` × real time (None: as fast as possible)."""

    def __init__(self, factor: float | None) -> None:
        self.factor = factor
        self.start = time.monotonic()

    def wait_for(self, t_sim: float) -> None:
        """Sleep until the wall clock has caught up with simulated time ``t_sim``."""
        if self.factor is not None:
            ahead = t_sim / self.factor - (time.monotonic() - self.start)
            if ahead > 0:
                time.sleep(ahead)


def run(args: argparse.Namespace) -> int:
    """Run, show progress, print the summary, write the run folder."""
    from rich.console import Console

    from dualarm_hil.cli.run_progress import RunProgress
    from dualarm_hil.system.lockstep_run import run_capture

    cfg = config_from_args(args)
    if args.realtime:
        from dualarm_hil.cli.run_realtime import run_realtime_command

        return run_realtime_command(args, cfg)
    out = make_out_dir(args.out or Path("runs") / f"{cfg.case}-seed{cfg.seed}-{time.strftime('%Y%m%d-%H%M%S')}")
    err = Console(stderr=True)
    dash = None
    if args.dashboard:
        from dualarm_hil.dashboard.app import attach

        dash = attach()
    pace = Pacer(args.pace)
    try:
        with RunProgress(err, f"case {cfg.case}", cfg.t_max_s, disable=dash is not None) as bar:

            def progress(t: float, total: float) -> None:
                bar.time(t, total)
                pace.wait_for(t)

            with sigterm_interrupts():
                result = run_capture(cfg, out_dir=out, plots=not args.no_plots, render=not args.no_render,
                                     progress=progress, render_progress=bar.pictures,
                                     listeners=[dash.listener] if dash is not None else [])
    finally:
        if dash is not None:
            dash.stop()
    if args.json:
        print(json.dumps(result.summary))
    else:
        print_summary(result.summary, out, report_console())
    return exit_status(result.summary)
