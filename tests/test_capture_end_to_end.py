"""End-to-end capture runs in lockstep: the paper's two cases (Sect. 4) and what #4 requires of them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dualarm_hil.cli import main
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = {}
    for case in ("dual", "balance"):
        folder = tmp_path_factory.mktemp(case)
        out[case] = (run_capture(RunConfig(case=case), out_dir=folder, plots=False), folder)
    return out


@pytest.mark.slow
def test_both_cases_capture_within_60_s_and_balance_is_faster(runs):
    dual, balance = runs["dual"][0].summary, runs["balance"][0].summary
    assert dual["captured"] and balance["captured"]
    assert dual["capture_time_s"] < 60 and balance["capture_time_s"] < 60
    assert balance["capture_time_s"] < dual["capture_time_s"]


# Regression pins of commit 0987778 (the figures docs/reproduction.md compares with the paper): both runs are
# deterministic, so a capture time moves only by whole planner cycles (0.25 s) and a base change only when the
# dynamics, the planner or the schedule change. The paper's own figures are given beside each for reference.
CYCLE_S = 0.25


@pytest.mark.slow
def test_capture_times_are_pinned_to_the_planner_cycle(runs):
    # paper: case A captures within its 30 s run (Figs. 7-8), case B faster (Figs. 13-14)
    dual, balance = runs["dual"][0].summary["capture_time_s"], runs["balance"][0].summary["capture_time_s"]
    assert dual == pytest.approx(22.54, abs=CYCLE_S)
    assert balance == pytest.approx(15.04, abs=CYCLE_S)
    # independent of our own output: the paper's 22.5 s (K was fitted to it) and 15.7 s +- 10 %, B before A
    assert dual == pytest.approx(22.5, abs=CYCLE_S) and balance == pytest.approx(15.7, rel=0.10) and balance < dual


@pytest.mark.slow
def test_arm_b_decides_case_dual_capture_time_and_arm_a_is_in_its_box_first(runs):
    # regression pins: arm-a is in its box at the same 15.04 s as case B's arm-a, arm-b's larger initial
    # attitude error keeps it out until 22.54 s (docs/reproduction.md)
    dual, balance = runs["dual"][0].summary["capture_analysis"], runs["balance"][0].summary["capture_analysis"]
    assert dual["critical_arm"] == "b" and balance["critical_arm"] == "a"
    assert dual["in_box_time_by_arm_s"]["a"] == pytest.approx(15.04, abs=CYCLE_S)
    assert dual["in_box_time_by_arm_s"]["b"] == pytest.approx(22.54, abs=CYCLE_S)
    assert balance["in_box_time_by_arm_s"] == {"a": pytest.approx(15.04, abs=CYCLE_S)}


@pytest.mark.slow
def test_case_dual_disturbs_the_free_floating_base_as_pinned(runs):
    s = runs["dual"][0].summary
    att = np.array(s["base_attitude_change_deg"])
    # paper: 4.93 deg; ours 2.73 deg, its yaw and pitch signs as the paper's (docs/reproduction.md)
    assert float(np.linalg.norm(att)) == pytest.approx(2.732, rel=0.03)
    assert att == pytest.approx([-2.493, 0.892, -0.672], abs=0.08)
    assert float(np.linalg.norm(s["base_position_change_m"])) == pytest.approx(0.02705, rel=0.03)
    assert s["rw_torque_nm"] is None  # the wheels are off in case A
    # independent: yaw and pitch with the paper's signs ([-4.72, 0.49, 1.34] deg), the norm below its 4.93 deg
    # (docs/reproduction.md: no reconstruction of the frames reaches it)
    assert att[0] < 0 < att[1] and float(np.linalg.norm(att)) < 4.93


@pytest.mark.slow
def test_case_balance_holds_the_base_attitude_and_its_wheels_stay_in_the_papers_band(runs):
    s = runs["balance"][0].summary
    # paper: < 0.75 deg; ours 0.060 deg with the wheels limited to 0.8 N m (0.035 deg with 2 N m;
    # docs/reproduction.md)
    assert s["max_base_attitude_deviation_deg"] == pytest.approx(0.0600, rel=0.05)
    assert s["max_base_attitude_deviation_deg"] < 0.75  # independent: the paper's bound
    lo, hi = s["rw_torque_nm"]
    # the wheels reach their 0.8 N m limit both ways, inside the paper's Fig. 15 band [-0.75, 0.85] N m +-10 %
    # (with the 2 N m limit before 2026-12-17 they went to -1.864 and 2.0 N m)
    assert lo == pytest.approx(-0.8, abs=1e-9) and hi == pytest.approx(0.8, abs=1e-9)
    assert -0.83 <= lo and hi <= 0.94


@pytest.mark.slow
def test_case_balance_keeps_the_base_cm_within_the_papers_bound(runs):
    """Sect. 4.3: the base CM varies by less than 6e-5 m; ours 8.6 µm with Eq. (78) held by feedback."""
    s = runs["balance"][0].summary
    assert s["config"]["balance_feedback"] is True
    assert s["max_base_position_deviation_m"] < 6e-5
    assert s["max_base_position_deviation_m"] == pytest.approx(8.65e-6, rel=0.1)  # regression pin


@pytest.mark.slow
def test_case_balance_base_drifts_only_along_the_half_turn_axis_without_the_feedback():
    """docs/robot-model.md: with a half-turn mount Eq. (76) fails in y only, so with Eq. (77) alone (no
    position-level feedback) the base moves in y alone."""
    s = run_capture(RunConfig(case="balance", balance_feedback=False)).summary
    dx, dy, dz = s["base_position_change_m"]
    assert abs(dx) < 1e-6 and abs(dz) < 1e-6  # 6e-9 and 1e-8 m at 0987778
    assert dy == pytest.approx(-5.437e-3, rel=0.03)  # regression pin of 0987778 (paper: < 6e-5 m, docs explain)
    assert abs(dy) > 6e-5  # independent: without the feedback the paper's bound is not held (the feedback's point)


@pytest.mark.slow
def test_momentum_is_conserved_through_the_whole_capture(runs):
    for case in ("dual", "balance"):
        drift = runs[case][0].summary["momentum_drift"]
        assert drift["linear"] <= 1e-6
        assert drift["angular"] <= 1e-5


@pytest.mark.slow
def test_run_folder_holds_summary_trajectories_and_bus_log(runs):
    result, folder = runs["dual"]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["capture_time_s"] == result.summary["capture_time_s"]
    header = (folder / "trajectories.csv").read_text().splitlines()[0].split(",")
    assert header[0] == "t_s" and "rel_angle_b_deg" in header
    log = (folder / "bus.log").read_text().splitlines()
    assert log and log[0].startswith("(") and " vcan0 " in log[0]
    assert summary["frames"]["rejected"] == 0
    assert summary["planner"]["stale_inputs"] == {}


def test_mirrored_balance_arm_keeps_the_base_cm_still():
    """Eq. (76) holds exactly for the mirror-image arm: the base CM moves far less than 1e-3 m."""
    s = run_capture(RunConfig(case="balance", balance_arm="mirrored", t_max_s=6.0)).summary
    assert s["max_base_position_deviation_m"] < 1e-3


def test_an_interrupted_run_still_writes_its_log_and_summary(tmp_path):
    def interrupt(t_s: float, _total: float) -> None:
        if t_s >= 1.0:
            raise KeyboardInterrupt

    result = run_capture(RunConfig(case="dual", t_max_s=10.0), out_dir=tmp_path, progress=interrupt, plots=False)
    assert result.summary["status"] == "interrupted"
    assert 1.0 <= result.summary["sim_time_s"] < 2.0
    assert json.loads((tmp_path / "summary.json").read_text())["status"] == "interrupted"
    assert len((tmp_path / "bus.log").read_text().splitlines()) > 100


def test_two_runs_with_the_same_seed_write_identical_bus_logs(tmp_path):
    for name in ("one", "two"):
        run_capture(RunConfig(case="dual", t_max_s=1.5, seed=7), out_dir=tmp_path / name, plots=False)
    assert (tmp_path / "one" / "bus.log").read_bytes() == (tmp_path / "two" / "bus.log").read_bytes()


def test_another_seed_changes_the_sensor_noise_and_so_the_log(tmp_path):
    for name, seed in (("one", 1), ("two", 2)):
        run_capture(RunConfig(case="dual", t_max_s=1.0, seed=seed), out_dir=tmp_path / name, plots=False)
    assert (tmp_path / "one" / "bus.log").read_bytes() != (tmp_path / "two" / "bus.log").read_bytes()


def test_run_json_has_the_promised_keys(tmp_path, capsys):
    assert main(["run", "--t-max", "1", "--json", "--no-plots", "--out", str(tmp_path)]) == 3  # ended, no capture
    s = json.loads(capsys.readouterr().out)
    for key in ("case", "captured", "capture_time_s", "sim_time_s", "wall_time_s", "base_position_change_m",
                "base_attitude_change_deg", "max_base_position_deviation_m", "max_base_attitude_deviation_deg",
                "rw_torque_nm", "momentum_drift", "frames"):
        assert key in s
    assert s["captured"] is False and s["capture_time_s"] is None
    assert len(s["base_position_change_m"]) == 3 and len(s["base_attitude_change_deg"]) == 3
    assert set(s["momentum_drift"]) >= {"linear", "angular"} and set(s["frames"]) >= {"sent", "rejected"}


def test_run_rejects_bad_values_with_one_clear_line(capsys):
    assert main(["run", "--compute-ms", "300"]) == 2
    err = capsys.readouterr().err
    assert "compute_ms" in err and "shorter than the cycle" in err


def test_the_summary_says_whether_each_close_was_truly_in_the_box():
    """At 3 s of camera latency the planner closes on an old measurement: the plant's true pose was outside."""
    s = run_capture(RunConfig(case="dual", camera_latency_ms=3000, t_max_s=30.0), plots=False).summary
    assert s["captured"] and not s["captured_in_box"]
    assert any(not c["in_box"] for c in s["true_pose_at_close"].values())


def test_camera_halves_reordered_by_jitter_are_still_paired():
    """With per-frame jitter a camera's ATT frame can overtake its POS frame; the measurement must not be lost."""
    s = run_capture(RunConfig(case="dual", jitter_us=500, t_max_s=5.0), plots=False).summary
    assert s["planner"]["max_input_age_ms"]["CAM_A"] < 100


def test_the_exit_status_says_how_the_run_ended(tmp_path, capsys):
    """0 captured, 3 ended without capture, 1 failed (error on stderr), 130 interrupted (README, run --help)."""
    from dualarm_hil.cli.summary_table import exit_status

    assert main(["run", "--case", "balance", "--no-plots", "--json", "--out", str(tmp_path / "b")]) == 0
    assert json.loads(capsys.readouterr().out)["captured"] is True
    assert exit_status({"status": "completed", "captured": False}) == 3
    assert exit_status({"status": "interrupted", "captured": False}) == 130
    assert exit_status({"status": "failed", "captured": False, "error": "ComponentError: boom"}) == 1
    assert "error: ComponentError: boom" in capsys.readouterr().err
    assert exit_status({"status": "completed", "captured": True}) == 0


@pytest.mark.timing
def test_sigterm_of_a_lockstep_run_writes_what_sigint_writes(tmp_path):
    """SIGTERM mid-run (held to real time by --pace 1): summary.json says interrupted, trajectories and the log
    are there, exit 130."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from interrupts import default_sigint

    out = tmp_path / "run"
    root = Path(__file__).resolve().parents[1]
    path = [str(root / "src"), str(root), os.environ.get("PYTHONPATH", "")]  # this checkout's code, as the test's
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(path)}
    proc = subprocess.Popen([sys.executable, "-m", "dualarm_hil", "run", "--t-max", "60", "--pace", "1", "--no-plots",
                             "--json", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, preexec_fn=default_sigint)
    try:
        deadline = time.monotonic() + 300  # a wait for the run to be under way; the bound only stops a hang
        log = out / "bus.log"
        while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 20_000):
            time.sleep(0.1)
        assert proc.poll() is None, proc.communicate()[1][-2000:]
        proc.send_signal(signal.SIGTERM)
        stdout, stderr = proc.communicate(timeout=300)
    finally:
        proc.kill()
    assert proc.returncode == 130, stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "interrupted" and 0 < summary["sim_time_s"] < 60
    assert json.loads(stdout)["status"] == "interrupted"
    rows = (out / "trajectories.csv").read_text().splitlines()
    assert rows[0].startswith("t_s") and len(rows) > 2
