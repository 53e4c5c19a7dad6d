"""The summary's capture_analysis: each mission arm's first time in its box, and the arm that decided capture."""

from __future__ import annotations

from dualarm_hil.cli.summary_table import capture_analysis_rows
from dualarm_hil.system.capture_analysis import capture_analysis

S = 1_000_000_000


def test_the_arm_that_entered_its_box_last_is_critical() -> None:
    ca = capture_analysis({"in_box_ns": {"a": 15_040_000_000, "b": 22_540_000_000}}, "dual")
    assert ca == {"in_box_time_by_arm_s": {"a": 15.04, "b": 22.54}, "critical_arm": "b"}
    assert capture_analysis({"in_box_ns": {"a": 9 * S, "b": 3 * S}}, "dual")["critical_arm"] == "a"


def test_a_mission_arm_never_in_its_box_is_critical() -> None:
    ca = capture_analysis({"in_box_ns": {"a": 15 * S}}, "dual")
    assert ca == {"in_box_time_by_arm_s": {"a": 15.0, "b": None}, "critical_arm": "b"}
    assert capture_analysis({}, "dual")["critical_arm"] == "a"


def test_case_balance_reports_only_its_mission_arm() -> None:
    ca = capture_analysis({"in_box_ns": {"a": 15 * S}}, "balance")
    assert ca == {"in_box_time_by_arm_s": {"a": 15.0}, "critical_arm": "a"}


def test_the_summary_table_row_gives_each_arms_time_and_the_critical_arm() -> None:
    summary = {"capture_analysis": {"in_box_time_by_arm_s": {"a": 15.04, "b": None}, "critical_arm": "b"}}
    assert capture_analysis_rows(summary) == [("first in capture box [s]", "arm-a 15.04, arm-b never   "
                                                                           "(critical: arm-b)")]
    assert capture_analysis_rows({}) == []
