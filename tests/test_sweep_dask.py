"""`dualarm-hil sweep --scheduler`: the same sweep on a Dask distributed cluster (a local one here)."""

from __future__ import annotations

import csv
import json

import pytest

distributed = pytest.importorskip("dask.distributed", reason="dask[distributed] is not installed: "
                                  "pip install -e '.[test]' (or the [dask] extra) to test the --scheduler path")

from dualarm_hil.cli import main  # noqa: E402
from dualarm_hil.sweep.engine import SweepSpec, run_sweep  # noqa: E402

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops


@pytest.fixture(scope="module")
def cluster():
    """One in-process worker thread: the test process's code (and its monkeypatches) runs the tasks."""
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None,
                                  silence_logs=40) as c:
        yield c


def test_a_sweep_runs_on_the_dask_cluster_and_a_failing_run_is_a_row(cluster, tmp_path, monkeypatch):
    from dualarm_hil.system import lockstep_run

    real = lockstep_run.run_capture

    def fails_at_20_ms(cfg, **kwargs):
        if cfg.camera_latency_ms == 20.0:
            raise RuntimeError("camera on fire")
        return real(cfg, **kwargs)

    monkeypatch.setattr(lockstep_run, "run_capture", fails_at_20_ms)
    spec = SweepSpec(("dual",), "camera_latency_ms", (0.0, 20.0, 40.0), (0,), {"t_max_s": 1.0},
                     scheduler=cluster.scheduler_address, plots=False)
    outcome = run_sweep(spec, tmp_path)
    with (tmp_path / "sweep.csv").open() as f:
        rows = {r["value"]: r for r in csv.DictReader(f)}
    assert set(rows) == {"0", "20", "40"} and not outcome.interrupted
    assert rows["20"]["status"] == "failed" and rows["20"]["error"] == "RuntimeError: camera on fire"
    for v in ("0", "40"):
        assert rows[v]["status"] == "completed" and float(rows[v]["sim_time_s"]) == pytest.approx(1.0)
    # the parameter reached the runs: at 40 ms the camera frame misses the plan 40 ms after SYNC (a cycle older)
    age = {}
    for path in (tmp_path / "runs").glob("*.json"):
        summary = json.loads(path.read_text())
        age[summary["config"]["camera_latency_ms"]] = summary["planner"]["max_input_age_ms"]["CAM_A"]
    assert set(age) == {0.0, 40.0} and age[40.0] > age[0.0] + 200.0


def test_a_task_that_raises_on_the_worker_is_a_row_too(cluster, tmp_path, monkeypatch):
    from dualarm_hil.sweep import backends

    def explodes(point):
        raise MemoryError("worker out of memory")

    monkeypatch.setattr(backends, "run_point", explodes)
    spec = SweepSpec(("balance",), "loss", (0.0, 0.1), (0, 1), {"t_max_s": 1.0},
                     scheduler=cluster.scheduler_address, plots=False)
    outcome = run_sweep(spec, tmp_path)
    assert len(outcome.rows) == 4
    assert all(r["status"] == "failed" and "MemoryError: worker out of memory" in r["error"] for r in outcome.rows)


def test_cli_sweep_with_scheduler(cluster, tmp_path, capsys):
    code = main(["sweep", "--case", "balance", "--param", "activation", "--values", "on_receipt,next_sync",
                 "--t-max", "1", "--scheduler", cluster.scheduler_address, "--out", str(tmp_path)])
    assert code == 0
    out = capsys.readouterr().out
    assert "finished 2/2 runs" in out
    assert (tmp_path / "success_rate.png").exists()


def test_an_unreachable_scheduler_is_a_user_error(tmp_path, capsys):
    import dask

    with dask.config.set({"distributed.comm.timeouts.connect": "1s"}):
            code = main(["sweep", "--param", "loss", "--values", "0", "--t-max", "1", "--scheduler",
                     "tcp://127.0.0.1:9", "--out", str(tmp_path)])
    assert code == 2
    assert "tcp://127.0.0.1:9" in capsys.readouterr().err
