"""The frame reconstructions are selectable (issue 14, item 1): the 2026-12 one stays the default, so earlier
results reproduce, and the alignment search's winner is there by name (docs/robot-model.md)."""

from __future__ import annotations

import numpy as np
import pytest

from dualarm_hil.robot.params import BASE_A0, HANDLE_POSITIONS, build_robot
from dualarm_hil.robot.summary import model_summary
from dualarm_hil.system.assembly import robot_for
from dualarm_hil.system.config import RunConfig


def relative(frames: str) -> dict[str, tuple[float, float]]:
    """Per arm of case dual at Θ0: the EE-to-handle distance [mm] and angle [°]."""
    arms = model_summary(build_robot("dual", frames=frames))["arms"]  # type: ignore[arg-type]
    return {k: (a["handle_distance_m"] * 1e3, a["handle_relative_angle_deg"]) for k, a in arms.items()}


def test_the_default_reconstruction_is_the_2026_12_one() -> None:
    assert RunConfig().frames == "2026-12"
    rel = relative("2026-12")
    assert rel["a"] == pytest.approx((46.2, 47.02), abs=0.05)  # docs/robot-model.md's table
    assert rel["b"] == pytest.approx((57.0, 80.95), abs=0.05)
    default = model_summary(build_robot("dual"))
    assert default == model_summary(build_robot("dual", frames="2026-12"))


def test_the_alignment_winner_puts_sigma_b_at_the_paf_and_both_arms_nearer_their_handles_in_the_worst_angle() -> None:
    robot = build_robot("dual", frames="2026-12-17")
    for k in ("a", "b"):
        np.testing.assert_allclose(robot.target.handle_positions[k], HANDLE_POSITIONS[k] - BASE_A0)
    rel = relative("2026-12-17")
    assert rel["a"] == pytest.approx((38.5, 64.36), abs=0.05)
    assert rel["b"] == pytest.approx((32.0, 41.22), abs=0.05)
    assert max(a for _, a in rel.values()) < max(a for _, a in relative("2026-12").values())


def test_a_run_builds_the_robot_of_its_frames_and_refuses_unknown_ones() -> None:
    robot = robot_for(RunConfig(frames="2026-12-17"))
    np.testing.assert_allclose(robot.target.handle_positions["a"], HANDLE_POSITIONS["a"] - BASE_A0)
    with pytest.raises(ValueError, match="frames"):
        RunConfig(frames="2027")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="frames"):
        build_robot("dual", frames="2027")  # type: ignore[arg-type]
