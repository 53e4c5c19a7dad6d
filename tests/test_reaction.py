"""The planner's safe reaction, rule by rule: every node, case, reaction and held arm (docs/faults.md's table)."""

from __future__ import annotations

import pytest

from dualarm_hil.bus import Codec
from dualarm_hil.planner.reaction import ESTOP_REASON, REPORT_REACTION, arm_of, fault_report, respond
from dualarm_hil.planner.supervision import Detection

JCS_A = [f"JC_A{i}" for i in range(1, 7)]
JCS_B = [f"JC_B{i}" for i in range(1, 7)]
NODES = [*JCS_A, *JCS_B, "CAM_A", "CAM_B", "EEC_A", "EEC_B", "GNC", "RWC", "PLANNER"]
HELD = [frozenset(), frozenset("a"), frozenset("b"), frozenset("ab")]


def found(node: str, kind: str = "lost") -> Detection:
    return Detection(node, kind, 10_000_000_000, "test")  # type: ignore[arg-type]


def degrade_dual(node: str, held: frozenset[str]) -> tuple[str, str | None]:
    """docs/faults.md, case dual: the wheels are not used; the GNC or the planner stops; a fault on an arm holds
    that arm while the other is whole, is already answered when the arm holds, and stops when the other holds."""
    if node == "RWC":
        return "continue", None
    if node in ("GNC", "PLANNER"):
        return "stop", None
    arm = "a" if node in (*JCS_A, "CAM_A", "EEC_A") else "b"
    if arm in held:
        return "continue", None
    return ("stop", None) if held else ("hold_arm", arm)


def degrade_balance(node: str, held: frozenset[str]) -> tuple[str, str | None]:
    """docs/faults.md, case balance: arm-b's JCs hold their arm (the wheels balance alone), arm-b's camera and
    gripper are not needed; anything else (arm-a, the GNC, the wheels, the planner) stops."""
    if node in JCS_B:
        return ("continue", None) if "b" in held else ("hold_arm", "b")
    if node in ("CAM_B", "EEC_B"):
        return "continue", None
    return "stop", None


@pytest.mark.parametrize("held", HELD, ids=lambda h: "held=" + ("".join(sorted(h)) or "none"))
@pytest.mark.parametrize("node", NODES)
def test_degrade_holds_the_faulty_arm_where_the_other_is_whole_and_stops_otherwise(node: str,
                                                                                  held: frozenset[str]) -> None:
    assert respond(found(node), "dual", "degrade", held) == degrade_dual(node, held)
    assert respond(found(node), "balance", "degrade", held) == degrade_balance(node, held)


@pytest.mark.parametrize("case", ["dual", "balance"])
@pytest.mark.parametrize("node", NODES)
def test_stop_always_stops_and_report_always_goes_on(node: str, case: str) -> None:
    for held in HELD:
        assert respond(found(node), case, "stop", held) == ("stop", None)
        assert respond(found(node), case, "report", held) == ("continue", None)


def test_each_branch_of_degrade_is_reached_by_some_node() -> None:
    answers = {respond(found(n), c, "degrade", h) for n in NODES for c in ("dual", "balance") for h in HELD}
    assert answers == {("stop", None), ("continue", None), ("hold_arm", "a"), ("hold_arm", "b")}


@pytest.mark.parametrize(("node", "arm"), [*((n, "a") for n in JCS_A), *((n, "b") for n in JCS_B),
                                           ("CAM_A", "a"), ("CAM_B", "b"), ("EEC_A", "a"), ("EEC_B", "b"),
                                           ("GNC", None), ("RWC", None), ("PLANNER", None), ("JC_A7", None),
                                           ("JC_C1", None), ("CAM_AB", None), ("XJC_A1", None), ("EEC_a", None)])
def test_a_node_belongs_to_the_arm_its_name_gives(node: str, arm: str | None) -> None:
    assert arm_of(node) == arm


def test_the_estop_reason_of_each_kind_is_the_dbcs() -> None:
    assert ESTOP_REASON == {"lost": "NODE_LOST", "frozen": "NODE_LOST", "babbling": "BUS_FAULT",
                            "out_of_limits": "OTHER"}
    choices = {str(v) for v in Codec().db.get_message_by_name("ESTOP").get_signal_by_name("Reason").choices.values()}
    assert set(ESTOP_REASON.values()) <= choices


def test_the_report_reaction_of_each_response_is_the_dbcs() -> None:
    assert REPORT_REACTION == {"continue": "CONTINUE", "hold_arm": "HOLD_ARM", "stop": "STOP"}


@pytest.mark.parametrize(("node", "sent"), [("JC_B3", "JC_B3"), ("PLANNER", "PLANNER"), ("TOOL", "UNKNOWN")])
def test_a_fault_report_names_node_kind_reaction_and_count(node: str, sent: str) -> None:
    codec = Codec(node="PLANNER")
    signals = fault_report(found(node, "babbling"), "hold_arm", 3, codec)
    assert signals == {"Node": sent, "Kind": "BABBLING", "Reaction": "HOLD_ARM", "Count": 3}
    msg = codec.encode("FAULT_REPORT", signals)  # strict on encode: every value is the DBC's
    assert msg.arbitration_id == codec.frame_id("FAULT_REPORT")


@pytest.mark.parametrize(("count", "sent"), [(254, 254), (255, 255), (256, 255), (10_000, 255)])
def test_a_fault_reports_count_saturates_at_the_dbcs_maximum(count: int, sent: int) -> None:
    assert fault_report(found("GNC"), "stop", count, Codec())["Count"] == sent
