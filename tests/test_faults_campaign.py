"""The fault campaign (`dualarm-hil faults`) and faults in sweeps (`--set fault=SPEC`)."""

from __future__ import annotations

import csv
import json

import pytest

from dualarm_hil.cli import main
from dualarm_hil.sweep.campaign import COLUMNS, CampaignSpec, campaign_points, fault_text, worst
from dualarm_hil.sweep.grid import GridError, parse_assignment, parse_assignments
from dualarm_hil.system.fault_spec import parse_fault


def test_the_campaign_has_one_run_per_case_node_kind_onset_and_seed() -> None:
    spec = CampaignSpec(("dual", "balance"), ("JC_A3", "GNC"), ("silent", "babble"), (5.0, 10.0), (0, 1))
    points = campaign_points(spec)
    assert len(points) == 2 * 2 * 2 * 2 * 2
    assert [p.index for p in points] == list(range(len(points)))
    assert {p.value for p in points} == {"JC_A3:silent@5", "JC_A3:silent@10", "JC_A3:babble@5+5",
                                         "JC_A3:babble@10+5", "GNC:silent@5", "GNC:silent@10", "GNC:babble@5+5",
                                         "GNC:babble@10+5"}
    assert all(p.config is not None and p.config.faults == (parse_fault(p.value),) for p in points)


def test_a_combination_the_config_refuses_is_an_invalid_point_not_an_error() -> None:
    points = campaign_points(CampaignSpec(("dual",), ("CAM_A",), ("silent", "corrupt"), (5.0,),
                                          fixed={"bus": "ideal"}))
    silent, corrupt = points
    assert silent.config is not None and corrupt.config is None
    assert "corrupt acts on the wire and needs bus='model'" in (corrupt.error or "")


def test_a_cell_shows_its_worst_outcome() -> None:
    assert worst(["captured", "fault_stop", "captured"]) == "fault_stop"
    assert worst(["fault_stop", "undetected"]) == "undetected"
    assert worst(["undetected", "unsafe", "captured_degraded"]) == "unsafe"
    assert fault_text("CAM_A", "babble", 10.0) == "CAM_A:babble@10+5" and fault_text("GNC", "dead", 5) == "GNC:dead@5"


def test_the_command_runs_the_matrix_and_writes_csv_json_and_plot(tmp_path, capsys) -> None:
    out = tmp_path / "campaign"
    rc = main(["faults", "--case", "dual", "--nodes", "JC_B1,CAM_B", "--kinds", "silent,hang", "--onsets", "2",
               "--t-max", "8", "--workers", "1", "--out", str(out)])
    assert rc == 0
    with (out / "faults.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == list(COLUMNS) and len(rows) == 4
    for row in rows:
        assert row["outcome"] == "fault_stop" and row["detected_as"] == "lost" and row["unsafe"] == "False"
        assert 0 < float(row["detection_latency_s"]) <= 0.5
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["completed"] == meta["runs"] == 4 and meta["interrupted"] is False
    assert meta["matrix"]["dual"]["JC_B1"]["hang"] == {"worst": "fault_stop", "counts": {"fault_stop": 1}}
    assert meta["command"][:2] == ["dualarm-hil", "faults"]
    assert (out / "fault_matrix.png").stat().st_size > 1000 and len(list((out / "runs").glob("*.json"))) == 4
    assert "| JC_B1 | fault_stop 1F | fault_stop 1F |" in (out / "matrix.md").read_text()
    text = capsys.readouterr().out
    assert "fault campaign — case dual" in text and "JC_B1" in text and "finished 4/4 runs" in text


@pytest.mark.parametrize(("argv", "words"), [
    (["--nodes", "JC_Z1"], "--nodes: JC_Z1 not among"), (["--kinds", ""], "--kinds: empty"),
    (["--onsets", "5,x"], "--onsets"), (["--set", "fault=JC_A3:silent@1"], "sets each run's fault itself"),
    (["--workers", "2", "--scheduler", "tcp://x:1"], "--workers is for the local pool")])
def test_bad_campaign_options_are_one_line_and_exit_2(argv, words, capsys, tmp_path) -> None:
    assert main(["faults", *argv, "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err
    assert words in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "c").exists()


def test_a_sweep_takes_faults_with_set_and_they_add_up() -> None:
    assert parse_assignment("fault=JC_A3:silent@10") == ("faults", (parse_fault("JC_A3:silent@10"),))
    fixed = parse_assignments(["fault=JC_A3:silent@10", "t_max_s=20", "fault=GNC:hang@12+1", "t_max_s=30"])
    assert fixed == {"faults": (parse_fault("JC_A3:silent@10"), parse_fault("GNC:hang@12+1")), "t_max_s": 30.0}
    with pytest.raises(GridError, match="unknown kind"):
        parse_assignment("fault=JC_A3:melt@10")


def test_a_sweep_row_carries_the_runs_fault_outcome(tmp_path) -> None:
    from dualarm_hil.sweep.engine import SweepSpec, run_sweep

    spec = SweepSpec(("dual",), "fault_reaction", ("stop", "report"), fixed=parse_assignments(
        ["fault=JC_A5:silent@2", "t_max_s=6"]), workers=1, plots=False)
    rows = {r["value"]: r for r in run_sweep(spec, tmp_path).rows}
    assert rows["stop"]["outcome"] == "fault_stop" and rows["report"]["outcome"] == "no_capture"
    assert rows["stop"]["faults_detected"] == rows["report"]["faults_detected"] == 1
    assert 0 < rows["stop"]["detection_latency_s"] <= 0.5 and rows["stop"]["unsafe"] is False
