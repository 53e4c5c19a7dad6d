"""tools/joint_axes_search.py --criterion capture: its candidates become the model's `Frames`, its angles are the
model's, and it refuses bad options before it runs anything (issue 14)."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from dualarm_hil.robot.params import (
    EE_ROTATION,
    FRAMES,
    JOINT_AXES,
    JOINT_ROTATIONS,
    MOUNT_ROTATION_A,
    MOUNT_ROTATION_B_DUAL,
    Frames,
    build_robot,
)
from dualarm_hil.robot.summary import model_summary

TOOL = Path(__file__).resolve().parents[1] / "tools" / "joint_axes_search.py"


@pytest.fixture(scope="module")
def search() -> ModuleType:
    """tools/joint_axes_search.py as a module (it is a script, not a package)."""
    spec = importlib.util.spec_from_file_location("joint_axes_search", TOOL)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up while the class is made
    spec.loader.exec_module(module)
    return module


def ee_poses(frames: str | Frames, case: str) -> list[tuple[list[float], list[float], float]]:
    """Each arm's EE position, EE z-y-x attitude and handle-relative angle at Θ0 (`dualarm-hil model`)."""
    arms = model_summary(build_robot(case, frames=frames))["arms"]  # type: ignore[arg-type]
    return [(arms[k]["ee_position_m"], arms[k]["ee_euler_zyx_deg"], arms[k]["handle_relative_angle_deg"])
            for k in ("a", "b")]


def candidate_2026_12(search: ModuleType) -> object:
    """The search's representation of our 2026-12 chain: family P, its mounts and C_E, Σ_B at the CM."""
    chain = search.Candidate("P", MOUNT_ROTATION_A, list(JOINT_ROTATIONS), list(JOINT_AXES), "2026-12")
    return search.FrameCandidate("cm", chain, MOUNT_ROTATION_B_DUAL, EE_ROTATION, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_the_search_candidate_of_the_2026_12_chain_is_the_default_model(search: ModuleType) -> None:
    frames = candidate_2026_12(search).frames()
    assert frames == FRAMES["2026-12"]
    for case in ("dual", "balance"):
        for got, want in zip(ee_poses(frames, case), ee_poses("2026-12", case), strict=True):
            np.testing.assert_allclose(got[0], want[0], atol=1e-12)
            np.testing.assert_allclose(got[1], want[1], atol=1e-9)
            assert got[2] == pytest.approx(want[2], abs=1e-9)


def test_the_search_angles_at_theta0_are_the_models(search: ModuleType) -> None:
    """The search ranks by the EE-to-handle angles it computes itself: they must be those `model` prints."""
    theta = np.deg2rad(search.THETA0_DEG)
    fc = candidate_2026_12(search)
    a6a = search.chain(search.BASE_B0, fc.chain, theta)[3]
    cand_b = search.Candidate("P", fc.mount_b, fc.chain.rotations, fc.chain.axes, "")
    a6b = search.chain(search.MOUNT_POSITION_B_DUAL, cand_b, theta)[3]
    angles = [float(np.rad2deg(np.linalg.norm(search.Rotation.from_matrix(a6 @ fc.ee_rotation).as_rotvec())))
              for a6 in (a6a, a6b)]
    model = [pose[2] for pose in ee_poses("2026-12", "dual")]
    np.testing.assert_allclose(angles, model, atol=1e-9)
    assert model == pytest.approx([47.02, 80.95], abs=0.01)  # docs/robot-model.md


def test_the_capture_search_refuses_bad_options_before_any_work(search: ModuleType, monkeypatch: pytest.MonkeyPatch,
                                                                capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(search, "capture_search", lambda *a: pytest.fail("the search ran on bad options"))
    for bad in (["--workers", "0"], ["--t-max", "nan"], ["--top", "0"], ["--smin", "-1"]):
        monkeypatch.setattr(sys, "argv", [str(TOOL), "--criterion", "capture", *bad])
        with pytest.raises(SystemExit) as exc:
            search.main()
        assert exc.value.code == 2, bad
        assert f"{bad[0]} out of range" in capsys.readouterr().err


def results(capture_a: float | None, attitude: float, capture_b: float | None) -> dict[str, object]:
    """What `run_cases` returns, made up."""
    return {"outcome_a": "captured" if capture_a else "no_capture", "end_a_s": capture_a or 30.0,
            "capture_a_s": capture_a, "in_box_a_s": {"a": 15.0, "b": capture_a}, "critical_arm_a": "b",
            "attitude_a_zyx_deg": [attitude, 0.0, 0.0], "attitude_a_deg": attitude,
            "outcome_b": "captured" if capture_b else "no_capture", "end_b_s": capture_b or 30.0,
            "capture_b_s": capture_b}


def test_the_attitude_band_counts_only_with_a_case_a_capture(search: ModuleType) -> None:
    """Without a capture the summary's attitude change is the one at t_max, not the done-when's figure."""
    fc = candidate_2026_12(search)
    row = search.capture_row(1, fc, results(22.5, 4.9, 15.7), FRAMES)
    assert row["named"] == "2026-12" and row["meets_all"]
    row = search.capture_row(1, fc, results(None, 4.9, 15.7), FRAMES)
    assert row["meets"] == {"attitude_a_deg": False, "capture_a_s": False, "capture_b_s": True}
    row = search.capture_row(1, fc, results(24.8, 3.4, 14.1), FRAMES)  # each just outside its band
    assert not any(row["meets"].values())


def test_a_capture_table_is_printed_again_from_its_json(search: ModuleType, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    rows = [search.capture_row(1, candidate_2026_12(search), results(22.54, 2.73, 15.04), FRAMES)]
    path = tmp_path / "capture.json"
    path.write_text(json.dumps({"rows": rows}))
    monkeypatch.setattr(sys, "argv", [str(TOOL), "--table", str(path)])
    search.main()
    out = capsys.readouterr().out
    assert "A  22.54 s (b)  2.73°  B  15.04 s  ✗✓✓  = 2026-12" in out
    assert "0 candidate(s) meet all three bands" in out
    path.write_text(json.dumps({"rows": [{"rank": 1}]}))
    with pytest.raises(SystemExit) as exc:
        search.main()
    assert exc.value.code == 2 and "not a capture search's --json file" in capsys.readouterr().err


def test_an_interrupted_capture_search_keeps_the_rows_it_ran(search: ModuleType, tmp_path: Path,
                                                             monkeypatch: pytest.MonkeyPatch) -> None:
    fc = candidate_2026_12(search)
    monkeypatch.setattr(search, "capture_candidates", lambda *a: [fc, fc, fc])
    outcomes = iter([results(22.54, 2.73, 15.04)])

    def run_cases(*_a: object) -> dict[str, object]:
        try:
            return next(outcomes)
        except StopIteration:
            raise KeyboardInterrupt from None

    monkeypatch.setattr(search, "run_cases", run_cases)
    path = tmp_path / "capture.json"
    with pytest.raises(KeyboardInterrupt):
        search.capture_search(np.zeros(6), 0.06, ["cm"], None, 0.05, 30.0, 1, str(path))
    saved = json.loads(path.read_text())
    assert saved["complete"] is False and saved["candidates"] == 3 and saved["run"] == 1
    assert [r["capture_a_s"] for r in saved["rows"]] == [22.54]
