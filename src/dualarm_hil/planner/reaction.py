"""The planner's safe reaction to a detected fault (the state machine of docs/faults.md).

``stop`` (the default): ESTOP, no more commands; every live JC brings its joint to rest and holds it, the wheels
hold their speed, the grippers stay as they are. ``degrade``: where the fault leaves the mission an arm that is
whole, that arm captures alone (the paper's one-arm capture) while the faulty arm's live JCs hold; a fault the
mission does not depend on is only recorded; anything else stops. ``report``: detect and record only (the
emulator's behaviour without supervision, for studying what a fault does unchecked).
"""

from __future__ import annotations

import re
from typing import Any, Literal

from dualarm_hil.planner.supervision import Detection

FaultReaction = Literal["stop", "degrade", "report"]
REACTIONS: tuple[FaultReaction, ...] = ("stop", "degrade", "report")
Response = Literal["stop", "hold_arm", "continue"]
_ARM_NODE = re.compile(r"^(?:JC_(?P<jc>[AB])[1-6]|CAM_(?P<cam>[AB])|EEC_(?P<eec>[AB]))$")
#: ESTOP.Reason for each detection kind (the DBC's VAL_ table)
ESTOP_REASON = {"lost": "NODE_LOST", "frozen": "NODE_LOST", "babbling": "BUS_FAULT", "out_of_limits": "OTHER"}


#: FAULT_REPORT.Reaction for each response (the DBC's VAL_ table)
REPORT_REACTION: dict[Response, str] = {"continue": "CONTINUE", "hold_arm": "HOLD_ARM", "stop": "STOP"}


def fault_report(detection: Detection, response: Response, count: int, codec: Any) -> dict[str, object]:
    """The FAULT_REPORT signals of one detection, the ``count``-th of the run (saturated at the DBC's maximum);
    a node the DBC's Node table does not name is sent as UNKNOWN."""
    message = codec.db.get_message_by_name("FAULT_REPORT")
    signals = {s.name: s for s in message.signals}
    names = {str(v) for v in signals["Node"].choices.values()}
    node = detection.node if detection.node in names else "UNKNOWN"
    return {"Node": node, "Kind": detection.kind.upper(), "Reaction": REPORT_REACTION[response],
            "Count": min(count, int(signals["Count"].maximum))}


def arm_of(node: str) -> str | None:
    """The arm a node belongs to ("a", "b"), None for the GNC, the wheels and the planner."""
    m = _ARM_NODE.match(node)
    if m is None:
        return None
    return next(g for g in m.groups() if g is not None).lower()


def respond(detection: Detection, case: str, reaction: FaultReaction,
            held: frozenset[str]) -> tuple[Response, str | None]:
    """What the planner does about ``detection`` in ``case`` with the arms ``held`` already: stop, hold an arm
    (returned) and go on with the other, or go on (the fault does not touch the mission, or ``report``)."""
    if reaction == "report":
        return "continue", None
    if reaction == "stop":
        return "stop", None
    node, arm = detection.node, arm_of(detection.node)
    if case == "dual":
        if node == "RWC":
            return "continue", None  # case dual commands no wheels
        if arm is None:
            return "stop", None  # the GNC: neither arm can plan without the base attitude
        if arm in held:
            return "continue", None  # that arm holds already
        if held:
            return "stop", None  # the other arm was lost before: nothing whole is left
        return "hold_arm", arm
    # case balance: arm-a captures, arm-b and the wheels balance
    if node.startswith("JC_B"):
        return ("continue", None) if "b" in held else ("hold_arm", "b")  # the wheels balance alone
    if node in ("CAM_B", "EEC_B"):
        return "continue", None  # arm-b balances without its camera and gripper
    return "stop", None
