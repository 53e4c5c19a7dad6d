"""`dualarm-hil model`: the robot model at the ready-capture configuration Θ0 (Eq. 81)."""

from __future__ import annotations

import argparse
import json

from rich.table import Table

from dualarm_hil.cli import report_console

HELP = "print the robot model at Θ0: total mass, system CM, EE poses and handle poses relative to each EE"


def add_parser(p: argparse.ArgumentParser) -> None:
    """Declare the options of `model`."""
    from dualarm_hil.robot.params import DEFAULT_FRAMES, FRAMES

    p.add_argument("--case", choices=("dual", "balance"), default="dual",
                   help="dual: Sect. 4.2 mounting (both arms capture); balance: Sect. 4.3 centrosymmetric mounting")
    p.add_argument("--frames", choices=tuple(FRAMES), default=DEFAULT_FRAMES,
                   help="the joint-axis and frame reconstruction (docs/robot-model.md) [%(default)s]")
    p.add_argument("--json", action="store_true", help="print one JSON object instead of tables")


def _vec(values: list[float], fmt: str = "{:+.4f}") -> str:
    return "[" + ", ".join(fmt.format(v) for v in values) + "]"


def run(args: argparse.Namespace) -> int:
    """Print the model summary."""
    from dualarm_hil.robot.params import build_robot
    from dualarm_hil.robot.summary import model_summary

    summary = model_summary(build_robot(args.case, frames=args.frames))
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    console = report_console()
    console.print(f"[bold]dualarm-hil model[/bold] — case [cyan]{summary['case']}[/cyan] at Θ0 (Eq. 81), base at Σ_B")
    console.print(f"total mass: {summary['total_mass_kg']:.1f} kg   system CM: {_vec(summary['system_cm_m'])} m   "
                  f"cond(H_s): {summary['H_s_condition_number']:.2f}")
    table = Table(title="end-effectors and handles")
    for col in ("arm", "EE position [m]", "EE z-y-x Euler [°]", "handle in EE frame [m]", "distance [mm]",
                "relative angle [°]"):
        table.add_column(col)
    for k, arm in summary["arms"].items():
        table.add_row(k, _vec(arm["ee_position_m"]), _vec(arm["ee_euler_zyx_deg"], "{:+.2f}"),
                      _vec(arm["handle_relative_position_m"]), f"{arm['handle_distance_m'] * 1000:.1f}",
                      f"{arm['handle_relative_angle_deg']:.2f}")
    console.print(table)
    return 0
