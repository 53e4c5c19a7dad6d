"""The planner's settings: its schedule, joint-rate method, gains and limits (shared by the core and the node)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from dualarm_hil.planner.inverse import BalanceLaw, Method
from dualarm_hil.planner.reaction import REACTIONS, FaultReaction
from dualarm_hil.planner.sspdr import DampingParams
from dualarm_hil.planner.supervision import SupervisionConfig
from dualarm_hil.planner.target_estimator import EstimatorParams
from dualarm_hil.planner.velocity import VelocityGains
from dualarm_hil.robot.params import Limits


@dataclass(frozen=True)
class PlannerConfig:
    """Everything the planner needs besides the robot: schedule, method, gains and limits."""

    case: Literal["dual", "balance"] = "dual"
    method: Method = "decomposed"
    balance_law: BalanceLaw = "eq77"
    #: Case balance: hold Eq. (78) at position level, with feedback on the base CM's measured offset from its
    #: start, on top of the balance law (`inverse.position_level_balance`); False: the rate law alone.
    balance_feedback: bool = True
    #: That feedback's gain K_b [1/s]
    base_feedback_gain: float = 2.0
    cycle_ns: int = 250_000_000
    compute_ns: int = 40_000_000
    tick_ns: int = 1_000_000
    gains: VelocityGains = field(default_factory=VelocityGains)
    damping: DampingParams = field(default_factory=DampingParams)
    estimator: EstimatorParams = field(default_factory=EstimatorParams)
    #: θ̇_max of Eq. (87), from `dualarm_hil.robot.params.Limits` (the one source)
    joint_rate_limit: float = Limits.joint_rate_max
    #: Θ_d stays inside the joints' angle range, the DBC's JC_CMD_*.AngleSetpoint range [-2π, 2π] (a test checks
    #: the two agree): a joint planned past it is held at it, so no command leaves the range (or fails to encode)
    angle_limit_rad: float = float(2 * np.pi)
    stale_after_cycles: float = 1.5
    #: Beyond the paper: the planned rates rise linearly to their full value over this long after the first
    #: plan [s] (`rate_shaping`); 0 commands them as planned from the first plan on.
    startup_ramp_s: float = 0.0
    #: Beyond the paper: plan for the middle of the interval each command acts over (docs/planner.md).
    compensate_latency: bool = False
    #: "together": in case dual the grippers close in the first cycle that finds every open arm in its capture
    #: box (the coordinated capture of Sect. 4.2); "each": an arm closes as soon as it is inside its own box.
    capture_policy: Literal["together", "each"] = "together"
    #: Send RESET to a JC that reports SAFE_HOLD and re-plan its joint from the measured angle (counted).
    recover_safe_hold: bool = True
    #: How the other nodes are watched (docs/faults.md), and what the planner does on a detected fault
    #: (`reaction.respond`: stop with ESTOP, degrade to a one-arm capture where possible, or report only).
    supervision: SupervisionConfig = field(default_factory=SupervisionConfig)
    fault_reaction: FaultReaction = "stop"

    def __post_init__(self) -> None:
        if self.case not in ("dual", "balance"):
            raise ValueError(f"case must be 'dual' or 'balance', got {self.case!r}")
        if self.method not in ("decomposed", "gjm"):
            raise ValueError(f"method must be 'decomposed' or 'gjm', got {self.method!r}")
        if self.capture_policy not in ("together", "each"):
            raise ValueError(f"capture_policy must be 'together' or 'each', got {self.capture_policy!r}")
        if self.fault_reaction not in REACTIONS:
            raise ValueError(f"fault_reaction must be one of {', '.join(REACTIONS)}; got {self.fault_reaction!r}")
        if not (np.isfinite(self.startup_ramp_s) and self.startup_ramp_s >= 0):
            raise ValueError(f"startup_ramp_s must be >= 0, got {self.startup_ramp_s!r}")
        if not (np.isfinite(self.base_feedback_gain) and self.base_feedback_gain >= 0):
            raise ValueError(f"base_feedback_gain must be >= 0, got {self.base_feedback_gain!r}")
        if self.balance_law not in ("eq77", "eq78"):
            raise ValueError(f"balance_law must be 'eq77' or 'eq78', got {self.balance_law!r}")
        if self.cycle_ns <= 0 or self.tick_ns <= 0 or self.cycle_ns % self.tick_ns:
            raise ValueError(f"cycle {self.cycle_ns} ns must be a positive multiple of the tick {self.tick_ns} ns")
        if not 0 <= self.compute_ns < self.cycle_ns or self.compute_ns % self.tick_ns:
            raise ValueError(f"compute time {self.compute_ns} ns must be a multiple of the tick {self.tick_ns} ns "
                             f"and shorter than the cycle {self.cycle_ns} ns")

    @property
    def mission_arms(self) -> tuple[str, ...]:
        """The arms that capture a handle: both in case dual, arm-a in case balance (arm-b balances, Sect. 3.2)."""
        return ("a", "b") if self.case == "dual" else ("a",)
