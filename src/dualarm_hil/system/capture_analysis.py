"""What decided a run's capture time: when each arm first got into its capture box, and which arm came last.

Under capture policy "together" the grippers close in the first plan that finds every open mission arm inside
its box, so the mission arm that entered last (the critical arm) sets the capture time; under "each" every arm
closes on entering, and the critical arm is again the last one. A mission arm that never entered is critical.
"""

from __future__ import annotations

from typing import Any

from dualarm_hil.robot.params import mission_arms


def capture_analysis(planner: dict[str, Any], case: str) -> dict[str, Any]:
    """``capture_analysis`` of the summary, from the planner's report (`system.reports.planner_report`).

    ``in_box_time_by_arm_s``: per mission arm, the time [s] of the first plan that found it inside its box
    (None: never); ``critical_arm``: the mission arm that entered last, or one that never entered.
    """
    in_box = planner.get("in_box_ns", {})
    times = {k: (in_box[k] / 1e9 if k in in_box else None) for k in mission_arms(case)}
    never = [k for k, t in times.items() if t is None]
    entered = {k: t for k, t in times.items() if t is not None}
    critical = never[0] if never else max(entered, key=lambda k: (entered[k], k)) if entered else None
    return {"in_box_time_by_arm_s": times, "critical_arm": critical}
