"""The safety verdict of a run (`summary.safety`, docs/faults.md) judges a JC's watchdog stop by that joint alone and
only while the JC is held: on a lossy bus one JC that misses its commands stops, the planner RESETs it and the
capture goes on, which is safe; a planner really lost stops every JC for good, and each joint must come to rest."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np

from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.fault_summary import REACTION_S, detections, reaction_time_s, safety, watchdog_holds
from dualarm_hil.system.lockstep_run import run_capture
from dualarm_hil.system.recorder import COLUMNS

S = 1_000_000_000
JOINTS = [f"{k}{i}" for k in "ab" for i in range(1, 7)]
NO_FAULTS = SimpleNamespace(faults=())


def trajectories(moving: dict[str, float], t_end: float = 20.0, dt: float = 0.05) -> np.ndarray:
    """A table of `COLUMNS` with every joint at rest except ``moving``: joint -> the time it starts to turn."""
    t = np.arange(0.0, t_end, dt)
    table = np.zeros((len(t), len(COLUMNS)))
    col = {name: i for i, name in enumerate(COLUMNS)}
    table[:, col["t_s"]] = t
    for joint, t0 in moving.items():
        table[t >= t0, col[f"rate_{joint}_rad_s"]] = 0.1
    return table


def jc_nodes(holds: dict[str, tuple[float, float | None]]) -> dict[str, dict]:
    """Node reports: JC -> (watchdog stop [s], RESET back to OPERATIONAL [s] or None)."""
    nodes: dict[str, dict] = {"PLANNER": {"supervision": {"responses": [], "held_arms": []}}}
    for jc, (t0, t1) in holds.items():
        tr = [(int(1 * S), "PRE_OPERATIONAL", "OPERATIONAL", "first setpoint"),
              (int(t0 * S), "OPERATIONAL", "SAFE_HOLD", "watchdog")]
        if t1 is not None:
            tr += [(int(t1 * S), "SAFE_HOLD", "PRE_OPERATIONAL", "reset"),
                   (int((t1 + 0.25) * S), "PRE_OPERATIONAL", "OPERATIONAL", "first setpoint")]
        nodes[jc] = {"transitions": tr}
    return nodes


def verdict(nodes: dict[str, dict], table: np.ndarray) -> dict:
    return safety(NO_FAULTS, nodes, table, reaction_time_s(nodes, detections(NO_FAULTS, nodes)))


def test_a_jc_reset_after_its_watchdog_stop_may_move_again() -> None:
    nodes = jc_nodes({"JC_A2": (10.0, 10.3)})
    v = verdict(nodes, trajectories({"a2": 10.6, "b4": 5.0}))
    assert watchdog_holds(nodes) == [("JC_A2", 10.0, 10.3)]
    assert v["unsafe"] is False and v["live_joints_checked"] == ["JC_A2"] and v["reaction_t_s"] == 10.0


def test_a_jc_still_held_after_its_watchdog_stop_must_be_at_rest() -> None:
    v = verdict(jc_nodes({"JC_A2": (10.0, None)}), trajectories({"a2": 10.0 + REACTION_S + 0.5}))
    assert v["unsafe"] is True and v["max_live_joint_rate_after_reaction_rad_s"] == 0.1


def test_a_held_jc_moving_only_before_its_stop_has_settled_is_safe() -> None:
    table = trajectories({"a2": 9.0})
    col = COLUMNS.index("rate_a2_rad_s")
    table[table[:, 0] >= 10.0 + REACTION_S - 0.2, col] = 0.0  # it comes to rest within REACTION_S
    assert verdict(jc_nodes({"JC_A2": (10.0, None)}), table)["unsafe"] is False


def test_a_lost_planner_stops_every_jc_and_every_joint_is_judged() -> None:
    nodes = jc_nodes({f"JC_{j.upper()}": (10.0 + 0.001 * i, None) for i, j in enumerate(JOINTS)})
    assert verdict(nodes, trajectories({}))["live_joints_checked"] == [f"JC_{j.upper()}" for j in JOINTS]
    assert verdict(nodes, trajectories({}))["unsafe"] is False
    assert verdict(nodes, trajectories({"b6": 15.0}))["unsafe"] is True


def test_the_planners_stop_holds_every_live_joint_to_the_end() -> None:
    nodes = jc_nodes({})
    nodes["PLANNER"]["supervision"] = {"responses": [{"t_s": 8.0, "response": "stop"}], "held_arms": [],
                                       "stopped_s": 8.0}
    assert verdict(nodes, trajectories({}))["live_joints_checked"] == [f"JC_{j.upper()}" for j in JOINTS]
    assert verdict(nodes, trajectories({"a1": 12.0}))["unsafe"] is True


def test_a_lossy_unsupervised_capture_with_a_watchdog_reset_is_safe() -> None:
    s = run_capture(RunConfig(case="dual", loss=0.1, supervise=False, t_max_s=30.0), plots=False).summary
    assert s["jc_safe_hold_causes"].get("watchdog", 0) >= 1  # the bus loss did stop a JC (else this proves nothing)
    assert s["captured"] and s["outcome"] == "captured" and s["safety"]["unsafe"] is False
    assert s["safety"]["live_joints_checked"]
