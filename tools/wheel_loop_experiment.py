#!/usr/bin/env python3
"""Case B's base attitude against our wheel-loop choices (issue 14, item 5): one case-balance run with the
reaction-wheel controller changed for the experiment only (the product's RWC is not touched).

  base    the product's RWC: τ = J_w dΩ_ref/dt + k_p (Ω_ref − Ω), Ω_ref ramped over one planner cycle
  step    Ω_ref jumps to each new Eq. (80) setpoint (no ramp)
  noff    no torque feed-forward J_w dΩ_ref/dt: the speed loop alone (lag J_w / k_p)
with ``--kp`` the speed-loop gain [N·m·s/rad] (product: 0.5, so J_w / k_p = 57 ms).
Run: PYTHONPATH=src:. python3 tools/wheel_loop_experiment.py {base,step,noff} [--kp KP]
"""

from __future__ import annotations

import argparse
from typing import Any

from dualarm_hil.nodes import controllers
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture


def patch(mode: str, kp: float | None) -> None:
    """Change the RWC class for this process: its gain, its ramp (``step``) or its feed-forward (``noff``)."""
    cls = controllers.ReactionWheelController
    init, reference = cls.__init__, cls._reference

    def patched_init(self: Any, *args: Any, **kwargs: Any) -> None:
        if kp is not None:
            kwargs["kp"] = kp
        init(self, *args, **kwargs)
        if mode == "step":
            self.ramp_ns = 1

    def patched_reference(self: Any, t_ns: int) -> tuple[list[float], list[float]]:
        ref, rate = reference(self, t_ns)
        return (ref, [0.0, 0.0, 0.0]) if mode == "noff" else (ref, rate)

    cls.__init__ = patched_init  # type: ignore[method-assign]
    cls._reference = patched_reference  # type: ignore[method-assign]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("mode", choices=("base", "step", "noff"))
    p.add_argument("--kp", type=float, default=None, help="speed-loop gain [N·m·s/rad] (product: 0.5)")
    args = p.parse_args()
    patch(args.mode, args.kp)
    s = run_capture(RunConfig(case="balance")).summary
    print(f"{args.mode} kp={args.kp}: capture {s['capture_time_s']} s, max base attitude deviation "
          f"{s['max_base_attitude_deviation_deg']:.4f} deg, wheel torque to capture "
          f"{s['rw_torque_sampled_to_capture_nm']} N·m, base position {s['max_base_position_deviation_m']:.2e} m")


if __name__ == "__main__":
    main()
