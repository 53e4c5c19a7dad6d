"""Node processes started by hand, as beside real hardware: `dualarm-hil node` and `python -m firmware_sim`."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.timing  # on the machine's real clock: stress-checked beside busy loops

ROOT = Path(__file__).resolve().parents[1]


def env() -> dict[str, str]:
    path = [str(ROOT / "src"), str(ROOT), os.environ.get("PYTHONPATH", "")]  # this checkout's code
    return {**os.environ, "PYTHONPATH": os.pathsep.join(path)}


def start_when_ready(procs: dict[str, subprocess.Popen], ready: dict[str, int], lead_ns: int) -> int:
    """Wait for every process's ``ready`` line (the launcher's protocol), then hand them one epoch ``lead_ns`` on.

    The epoch follows the processes' readiness, not a guess of how long they take to import and build, so a
    loaded machine can only delay the start, never make a process miss its first releases."""
    for name, fd in ready.items():
        with os.fdopen(fd, "rb") as pipe:
            line = pipe.readline().decode()
        assert line.startswith("ready"), f"{name} never got ready: {procs[name].communicate(timeout=60)[0][-1500:]}"
    epoch = time.time_ns() + lead_ns
    for p in procs.values():
        assert p.stdin is not None
        p.stdin.write(f"start {epoch}\n".encode())
        p.stdin.flush()
    return epoch


@pytest.mark.slow
def test_nodes_started_by_hand_share_an_epoch_and_the_planner_commands_the_jcs(tmp_path):
    """Load-proof: the epoch is handed out once every process is ready; a plan the planner skipped is one its
    own report explains by an input that had not arrived yet."""
    shm = f"dualarm-test-{uuid.uuid4().hex[:8]}"
    bus = ["-i", "udp_multicast", "--bus-kwargs", f"port={random.randint(40000, 60000)}"]
    common = ["--shm", shm, "--duration", "1.5"]
    cmds = {
        "plant": [sys.executable, "-m", "dualarm_hil", "node", "plant", *bus, *common],
        "planner": [sys.executable, "-m", "dualarm_hil", "node", "planner", *bus, *common],
        "sensors": [sys.executable, "-m", "dualarm_hil", "node", "sensors", *bus, *common],
        "jc": [sys.executable, "-m", "firmware_sim", "--joints", "all", *bus, *common],
    }
    procs, ready = {}, {}
    for name, cmd in cmds.items():
        r, w = os.pipe()
        procs[name] = subprocess.Popen([*cmd, "--results", str(tmp_path / f"{name}.json"), "--ready-fd", str(w)],
                                       env=env(), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                       stderr=subprocess.STDOUT, pass_fds=(w,))
        os.close(w)
        ready[name] = r
    start_when_ready(procs, ready, lead_ns=2_000_000_000)
    logs = {}
    for name, p in procs.items():
        logs[name] = p.communicate(timeout=300)[0].decode()
        assert p.returncode == 0, f"{name}: {logs[name][-1500:]}"
    plant = json.loads((tmp_path / "plant.json").read_text())
    planner = json.loads((tmp_path / "planner.json").read_text())
    jc = json.loads((tmp_path / "jc.json").read_text())
    assert "created the wire block" in logs["plant"]
    assert plant["status"] == planner["status"] == jc["status"] == "completed"
    assert plant["nodes"]["plant"]["t_ns"] == 1_500_000_000 and plant["nodes"]["plant"]["drives_applied"] > 100
    rep = planner["nodes"]["PLANNER"]
    assert rep["cycles"] == 7  # SYNC at 0, 0.25, ..., 1.5 s
    # plan releases at 0.04, 0.29, ..., 1.29 s: a plan is made where every input has come at least once; each one
    # skipped had an input missing, as its report counts them (a late process may make one miss the first ones)
    missing = rep["missing_inputs"]
    skipped = 6 - rep["planned"]
    assert max(missing.values(), default=0) <= skipped <= sum(missing.values()), rep
    assert rep["planned"] >= 1, rep  # it commanded the JCs
    for node, r in jc["nodes"].items():
        # every command reached every JC; the last one may come after a late JC has ended its 1.5 s
        assert r["state"] == "OPERATIONAL" and rep["planned"] - 1 <= r["accepted"] <= rep["planned"], node
        assert r["rejections"] == {}, node
    assert len(jc["nodes"]) == 12 and jc["timing"]["JC_A1"]["cycles"] == 301
    assert not Path("/dev/shm", shm).exists()  # the plant created the block and unlinked it


@pytest.mark.slow
def test_a_node_started_by_hand_runs_on_the_epoch_it_is_given(tmp_path):
    """--epoch-ns 3 s ahead: the planner cannot end its 0.5 s of bus time before 3.5 s of wall time (a lower
    bound, which load cannot break)."""
    epoch = time.time_ns() + 3_000_000_000
    cmd = [sys.executable, "-m", "dualarm_hil", "node", "planner", "-i", "udp_multicast", "--bus-kwargs",
           f"port={random.randint(40000, 60000)}", "--epoch-ns", str(epoch), "--duration", "0.5",
           "--results", str(tmp_path / "planner.json")]
    out = subprocess.run(cmd, env=env(), capture_output=True, text=True, timeout=300)
    ended = time.time_ns()
    assert out.returncode == 0, out.stdout[-1500:] + out.stderr[-1500:]
    assert ended >= epoch + 500_000_000
    rep = json.loads((tmp_path / "planner.json").read_text())
    assert rep["status"] == "completed" and rep["nodes"]["PLANNER"]["cycles"] == 3  # SYNC at 0, 0.25, 0.5 s


def test_a_firmware_process_without_its_wire_block_fails_clearly(tmp_path):
    out = subprocess.run([sys.executable, "-m", "firmware_sim", "--joint", "A1", "--shm", "dualarm-none-such",
                          "--shm-timeout", "0", "-i", "udp_multicast", "--results", str(tmp_path / "r.json")],
                         env=env(), capture_output=True, text=True, timeout=60)
    assert out.returncode == 1
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["status"] == "failed" and "no shared-memory block 'dualarm-none-such'" in report["error"]


def test_node_refuses_unknown_roles_and_misplaced_options():
    out = subprocess.run([sys.executable, "-m", "dualarm_hil", "node", "plant,wings"], env=env(),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "unknown role(s) wings" in out.stderr
    out = subprocess.run([sys.executable, "-m", "dualarm_hil", "node", "planner", "--follow", "A1"], env=env(),
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "--follow is a plant option" in out.stderr
