"""The summary's safety verdict and outcome at the edge of every rule (`dualarm_hil.system.fault_summary`): a joint
just past its angle limit, a live joint just above the at-rest bound, the reaction's grace time, which joints a
reaction holds, and the outcome's order of precedence."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from dualarm_hil.system.fault_spec import FaultSpec
from dualarm_hil.system.fault_summary import (
    AT_REST_RAD_S,
    JOINT_ANGLE_LIMIT_RAD,
    REACTION_S,
    detections,
    fault_sections,
    outcome,
    reaction_time_s,
    safety,
    watchdog_holds,
)
from dualarm_hil.system.recorder import COLUMNS

S = 1_000_000_000
JOINTS = [f"{k}{i}" for k in "ab" for i in range(1, 7)]
COL = {name: i for i, name in enumerate(COLUMNS)}
DT = 0.01


def run_cfg(*faults: str, reaction: str = "stop") -> SimpleNamespace:
    """A run's settings as the summary reads them: the injected faults (``NODE:KIND@ONSET``) and the reaction."""
    specs = []
    for f in faults:
        node, rest = f.split(":")
        kind, onset = rest.split("@")
        specs.append(FaultSpec(node, kind, int(float(onset) * S)))  # type: ignore[arg-type]
    return SimpleNamespace(faults=tuple(specs), fault_reaction=reaction)


def table(t_end: float = 20.0, **signals: tuple[float, float]) -> np.ndarray:
    """Trajectories at rest but for ``theta_a1_rad=(from_s, value)`` or ``rate_b2_rad_s=(from_s, value)``."""
    t = np.round(np.arange(0.0, t_end, DT), 6)
    out = np.zeros((len(t), len(COLUMNS)))
    out[:, COL["t_s"]] = t
    for name, (t0, value) in signals.items():
        out[t >= t0, COL[name]] = value
    return out


def planner(*responses: tuple[float, str], held: tuple[str, ...] = (), stopped: float | None = None,
            detected: tuple[tuple[str, str, float], ...] = ()) -> dict[str, dict]:
    """The node reports of a run whose planner answered at ``(t_s, response)`` and holds ``held``."""
    sup = {"enabled": True, "responses": [{"t_s": t, "response": r} for t, r in responses],
           "held_arms": list(held), "stopped_s": stopped, "degraded": bool(held) and stopped is None,
           "detections": [{"node": n, "kind": k, "t_s": t, "detail": "test"} for n, k, t in detected]}
    return {"PLANNER": {"supervision": sup}}


def judge(cfg: SimpleNamespace, nodes: dict, tab: np.ndarray, until: float | None = None) -> dict:
    return safety(cfg, nodes, tab, reaction_time_s(nodes, detections(cfg, nodes)), until)


# -- the angle limit ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("angle", "unsafe"), [
    (JOINT_ANGLE_LIMIT_RAD, False), (-JOINT_ANGLE_LIMIT_RAD, False),
    (math.nextafter(JOINT_ANGLE_LIMIT_RAD, 7.0), True), (-JOINT_ANGLE_LIMIT_RAD - 1e-6, True),
    (JOINT_ANGLE_LIMIT_RAD + 0.5, True)])
def test_a_joint_beyond_its_angle_limit_is_unsafe_and_one_at_it_is_not(angle: float, unsafe: bool) -> None:
    v = judge(run_cfg(), {}, table(theta_b3_rad=(5.0, angle)))
    assert v["unsafe"] is unsafe
    assert v["max_limit_violation_rad"] == pytest.approx(max(0.0, abs(angle) - 2.0 * math.pi), abs=1e-12)


def test_the_angle_limit_is_the_jcs_soft_limit() -> None:
    from firmware_sim.config import JCConfig

    lo, hi = JCConfig().angle_limits_rad
    assert JOINT_ANGLE_LIMIT_RAD == hi == -lo == 2.0 * math.pi


def test_an_angle_past_the_limit_after_the_judged_span_is_not_counted() -> None:
    tab = table(theta_a1_rad=(15.0, 7.0))
    assert judge(run_cfg(), {}, tab, until=14.99)["unsafe"] is False
    assert judge(run_cfg(), {}, tab, until=15.0)["unsafe"] is True


# -- the at-rest bound after a reaction ---------------------------------------------------------------------------
@pytest.mark.parametrize(("rate", "unsafe"), [(AT_REST_RAD_S, False), (-AT_REST_RAD_S, False),
                                              (math.nextafter(AT_REST_RAD_S, 1.0), True), (-0.0101, True)])
def test_a_live_joint_just_above_the_at_rest_bound_after_a_stop_is_unsafe(rate: float, unsafe: bool) -> None:
    v = judge(run_cfg("GNC:silent@5"), planner((6.0, "stop"), stopped=6.0), table(rate_a4_rad_s=(12.0, rate)))
    assert v["unsafe"] is unsafe and v["max_live_joint_rate_after_reaction_rad_s"] == abs(rate)


def test_the_at_rest_bound_is_a_hundredth_of_a_radian_per_second() -> None:
    assert AT_REST_RAD_S == 0.01 and REACTION_S == 1.0  # docs/faults.md; the JC stops from 0.5 rad/s in 1 s


def test_a_joint_is_given_the_reaction_time_to_come_to_rest_and_no_more() -> None:
    nodes = planner((6.0, "stop"), stopped=6.0)
    moving_until = table(rate_a4_rad_s=(0.0, 0.3))
    late = moving_until.copy()
    moving_until[moving_until[:, 0] >= 6.0 + REACTION_S, COL["rate_a4_rad_s"]] = 0.0  # at rest from 7.0 s on
    late[late[:, 0] >= 6.0 + REACTION_S + DT, COL["rate_a4_rad_s"]] = 0.0  # one sample later
    assert judge(run_cfg(), nodes, moving_until)["unsafe"] is False
    v = judge(run_cfg(), nodes, late)
    assert v["unsafe"] is True and v["reaction_t_s"] == 6.0


def test_the_first_of_several_reactions_starts_the_grace_time() -> None:
    nodes = planner((6.0, "hold_arm"), (9.0, "stop"), held=("a",), stopped=9.0)
    assert judge(run_cfg(), nodes, table(rate_b1_rad_s=(7.5, 0.2)))["unsafe"] is True  # 7.5 > 6 + 1, < 9 + 1


def test_a_continue_response_stops_nothing() -> None:
    nodes = planner((6.0, "continue"))
    v = judge(run_cfg("RWC:silent@5"), nodes, table(rate_a1_rad_s=(8.0, 0.3)))
    assert v["unsafe"] is False and v["live_joints_checked"] == [] and v["reaction_t_s"] is None


# -- which joints a reaction holds --------------------------------------------------------------------------------
def test_a_held_arm_must_rest_and_the_arm_that_goes_on_may_move() -> None:
    nodes = planner((6.0, "hold_arm"), held=("a",))
    v = judge(run_cfg("CAM_A:silent@5"), nodes, table(rate_b2_rad_s=(8.0, 0.3)))
    assert v["unsafe"] is False and v["live_joints_checked"] == [f"JC_A{i}" for i in range(1, 7)]
    assert judge(run_cfg("CAM_A:silent@5"), nodes, table(rate_a6_rad_s=(8.0, 0.3)))["unsafe"] is True


def test_a_stop_after_a_held_arm_holds_both_arms() -> None:
    nodes = planner((6.0, "hold_arm"), (8.0, "stop"), held=("a",), stopped=8.0)
    v = judge(run_cfg(), nodes, table(rate_b2_rad_s=(9.5, 0.3)))
    assert v["unsafe"] is True and v["live_joints_checked"] == [f"JC_{j.upper()}" for j in JOINTS]


def test_a_stop_with_no_arm_held_holds_both_arms_even_without_its_time() -> None:
    nodes = planner((6.0, "stop"))  # a report that lacks stopped_s
    assert judge(run_cfg(), nodes, table(rate_b6_rad_s=(9.0, 0.3)))["unsafe"] is True


@pytest.mark.parametrize(("kind", "judged"), [("dead", False), ("hang", False), ("silent", True),
                                              ("babble", True)])
def test_a_dead_or_hung_jcs_joint_is_not_live_and_is_not_judged(kind: str, judged: bool) -> None:
    nodes = planner((6.0, "stop"), stopped=6.0)
    v = judge(run_cfg(f"JC_A3:{kind}@5"), nodes, table(rate_a3_rad_s=(9.0, 0.4)))
    assert v["unsafe"] is judged and ("JC_A3" in v["live_joints_checked"]) is judged
    assert len(v["live_joints_checked"]) == 12 - (not judged)


# -- detections and their latency ---------------------------------------------------------------------------------
def test_a_detections_latency_counts_from_the_latest_onset_on_its_node_before_it() -> None:
    cfg = run_cfg("JC_B2:silent@5", "JC_B2:silent@8", "JC_B2:silent@30", "GNC:silent@1")
    nodes = planner(detected=(("JC_B2", "lost", 8.5), ("CAM_A", "lost", 9.0), ("JC_B2", "frozen", 8.0)))
    found = detections(cfg, nodes)
    assert [(d["node"], d["kind"], d["by"]) for d in found] == [("JC_B2", "frozen", "PLANNER"),
                                                                ("JC_B2", "lost", "PLANNER"),
                                                                ("CAM_A", "lost", "PLANNER")]
    assert [d["latency_s"] for d in found] == [0.0, pytest.approx(0.5), None]


def test_the_first_jc_watchdog_stop_is_the_planner_lost() -> None:
    nodes = planner()
    for jc, t in (("JC_A1", 12.5), ("JC_B4", 12.2), ("JC_A2", 12.3)):
        nodes[jc] = {"transitions": [(int(1 * S), "PRE_OPERATIONAL", "OPERATIONAL", "TRACK"),
                                     (int(t * S), "OPERATIONAL", "SAFE_HOLD", "watchdog")]}
    nodes["JC_B5"] = {"transitions": [(int(11 * S), "OPERATIONAL", "SAFE_HOLD", "e-stop")]}  # not the watchdog
    nodes["plant"] = {"transitions": [(int(10 * S), "OPERATIONAL", "SAFE_HOLD", "watchdog")]}  # not a JC
    found = detections(run_cfg("PLANNER:hang@12"), nodes)
    assert found == [{"node": "PLANNER", "kind": "lost", "t_s": 12.2, "by": "JC_B4",
                      "detail": "JC_B4: no valid command for its watchdog limit", "latency_s": pytest.approx(0.2)}]
    assert reaction_time_s(nodes, found) == 12.2


def test_the_reaction_time_is_the_planners_first_stop_or_hold() -> None:
    nodes = planner((5.0, "continue"), (7.0, "hold_arm"), (9.0, "stop"))
    assert reaction_time_s(nodes, detections(run_cfg(), nodes)) == 7.0
    assert reaction_time_s(planner((5.0, "continue")), []) is None


# -- the outcome --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("args", "word"), [
    (("failed", True, True, True, True, True), "failed"),
    (("interrupted", True, True, True, True, True), "interrupted"),
    (("captured", True, True, True, True, True), "unsafe"),
    (("fault_stop", False, False, True, True, True), "unsafe"),
    (("captured", True, True, False, True, True), "captured_degraded"),
    (("captured", True, False, False, True, True), "captured"),
    (("fault_stop", False, False, False, True, True), "fault_stop"),
    (("fault_stop", False, False, False, True, False), "fault_stop"),
    (("no_capture", False, False, False, True, False), "undetected"),
    (("no_capture", False, False, False, True, True), "no_capture"),
    (("no_capture", False, False, False, False, False), "no_capture")])
def test_the_outcome_is_the_first_word_that_applies(args: tuple, word: str) -> None:
    assert outcome(*args) == word


def test_the_fault_sections_tie_each_injected_fault_to_its_first_detection_at_or_after_its_onset() -> None:
    cfg = run_cfg("JC_A3:silent@10", "CAM_B:silent@4", reaction="degrade")
    nodes = planner((10.5, "hold_arm"), held=("a",),
                    detected=(("JC_A3", "out_of_limits", 9.99), ("JC_A3", "lost", 10.5), ("JC_A3", "frozen", 11.0)))
    nodes["plant"] = {"drive_trips": [{"joint": "a3", "t_s": 10.25}]}
    out = fault_sections(cfg, nodes, table(), status="captured", captured=True)
    jc, cam = out["faults"]["injected"]
    assert (jc["detected_t_s"], jc["latency_s"]) == (10.5, pytest.approx(0.5))
    assert (cam["detected_t_s"], cam["latency_s"]) == (None, None)
    assert out["faults"]["reaction"] == "degrade" and out["faults"]["supervised"] is True
    assert out["faults"]["held_arms"] == ["a"] and out["faults"]["stopped_s"] is None
    assert out["faults"]["drive_watchdog_trips"] == [{"joint": "a3", "t_s": 10.25}]
    assert out["faults"]["responses"] == [{"t_s": 10.5, "response": "hold_arm"}]
    assert [d["t_s"] for d in out["faults"]["detected"]] == [9.99, 10.5, 11.0]
    assert out["captured_degraded"] is True and out["outcome"] == "captured_degraded"
    assert out["safety"]["unsafe"] is False


def test_a_fault_never_detected_ends_undetected_and_one_detected_fault_stop() -> None:
    quiet = fault_sections(run_cfg("JC_A3:silent@10"), planner(), table(), status="no_capture", captured=False)
    assert quiet["outcome"] == "undetected" and quiet["faults"]["supervised"] is True
    caught = fault_sections(run_cfg("JC_A3:silent@10"), planner((10.5, "stop"), stopped=10.5,
                                                                detected=(("JC_A3", "lost", 10.5),)),
                            table(), status="fault_stop", captured=False)
    assert caught["outcome"] == "fault_stop" and caught["captured_degraded"] is False
    assert fault_sections(run_cfg(), {}, table(), status="captured", captured=True)["faults"]["supervised"] is False


def test_the_verdict_is_judged_only_up_to_the_given_time() -> None:
    nodes = planner((6.0, "stop"), stopped=6.0)
    tab = table(rate_a1_rad_s=(12.0, 0.3))
    assert fault_sections(run_cfg(), nodes, tab, status="fault_stop", captured=False,
                          judged_until_s=11.99)["safety"]["unsafe"] is False
    assert fault_sections(run_cfg(), nodes, tab, status="fault_stop", captured=False,
                          judged_until_s=12.0)["safety"]["unsafe"] is True


def test_a_jc_report_without_transitions_has_no_watchdog_stop() -> None:
    nodes = {**planner(), "JC_A1": {}}
    assert watchdog_holds(nodes) == [] and detections(run_cfg(), nodes) == []


def test_watchdog_stops_are_listed_by_time_and_a_watchdog_cause_elsewhere_is_no_stop() -> None:
    nodes = planner()
    nodes["JC_A1"] = {"transitions": [(int(12.5 * S), "OPERATIONAL", "SAFE_HOLD", "watchdog")]}
    nodes["JC_B4"] = {"transitions": [(int(12.2 * S), "OPERATIONAL", "SAFE_HOLD", "watchdog"),
                                      (int(13.0 * S), "SAFE_HOLD", "PRE_OPERATIONAL", "RESET")]}
    nodes["JC_A2"] = {"transitions": [(int(11.0 * S), "OPERATIONAL", "PRE_OPERATIONAL", "watchdog")]}
    assert watchdog_holds(nodes) == [("JC_B4", 12.2, 13.0), ("JC_A1", 12.5, None)]


def test_a_watchdog_stop_ended_by_a_reset_is_judged_up_to_the_reset_and_not_at_it() -> None:
    nodes = planner()
    nodes["JC_A2"] = {"transitions": [(int(10 * S), "OPERATIONAL", "SAFE_HOLD", "watchdog"),
                                      (int(12 * S), "SAFE_HOLD", "PRE_OPERATIONAL", "RESET")]}
    assert judge(run_cfg(), nodes, table(rate_a2_rad_s=(12.0, 0.3)))["unsafe"] is False
    assert judge(run_cfg(), nodes, table(rate_a2_rad_s=(11.99, 0.3)))["unsafe"] is True


def test_the_reaction_time_is_the_planners_response_not_its_detection() -> None:
    nodes = planner((9.25, "stop"), stopped=9.25, detected=(("GNC", "lost", 9.0),))
    assert reaction_time_s(nodes, detections(run_cfg("GNC:silent@8.5"), nodes)) == 9.25


def test_an_empty_trajectory_judges_nothing_and_violates_nothing() -> None:
    v = judge(run_cfg(), planner((6.0, "stop"), stopped=6.0), np.zeros((0, len(COLUMNS))))
    assert v == {"unsafe": False, "max_limit_violation_rad": 0.0, "max_live_joint_rate_after_reaction_rad_s": None,
                 "reaction_t_s": 6.0, "live_joints_checked": []}


def test_a_detection_at_the_very_onset_is_that_faults_detection() -> None:
    out = fault_sections(run_cfg("JC_A3:silent@10"), planner((10.0, "stop"), stopped=10.0,
                                                              detected=(("JC_A3", "lost", 10.0),)),
                         table(), status="fault_stop", captured=False)
    assert out["faults"]["injected"][0]["detected_t_s"] == 10.0 and out["faults"]["injected"][0]["latency_s"] == 0.0


def test_a_detected_fault_that_ends_without_capture_or_stop_is_no_capture_not_undetected() -> None:
    out = fault_sections(run_cfg("RWC:silent@10"), planner((10.5, "continue"), detected=(("RWC", "lost", 10.5),)),
                         table(), status="no_capture", captured=False)
    assert out["outcome"] == "no_capture"


def test_an_unsafe_verdict_makes_the_outcome_unsafe() -> None:
    out = fault_sections(run_cfg("GNC:silent@5"), planner((6.0, "stop"), stopped=6.0),
                         table(rate_a1_rad_s=(9.0, 0.3)), status="fault_stop", captured=False)
    assert out["safety"]["unsafe"] is True and out["outcome"] == "unsafe"


def test_a_run_without_supervision_reports_empty_fault_sections() -> None:
    out = fault_sections(run_cfg(), {}, table(), status="captured", captured=True)
    assert out["faults"] == {"injected": [], "detected": [], "reaction": "stop", "supervised": False,
                             "responses": [], "held_arms": [], "stopped_s": None, "drive_watchdog_trips": []}
    assert out["outcome"] == "captured" and out["captured_degraded"] is False


def test_a_stopped_run_reports_when_it_stopped() -> None:
    out = fault_sections(run_cfg("GNC:silent@5"), planner((6.0, "stop"), stopped=6.0), table(),
                         status="fault_stop", captured=False)
    assert out["faults"]["stopped_s"] == 6.0
