"""The real-time HIL on SocketCAN vcan0, recorded by can-utils' candump (vcan-marked: runs inside tools/vcan-vm
in CI, natively where vcan0 is up).

Inside the TCG guest Python runs 15-50x slower, so the run is slowed by a time scale (``VCAN_TIME_SCALE``,
default 20 in the guest, 1 natively: at 10 the guest's plant falls behind and the run does not capture, 15
captured with little margin; docs/realtime.md) and uses the compact layout (3 node processes) to keep the
guest's start-up short. One run checks everything, to pay for it once, and the lockstep baseline runs meanwhile
at the lowest priority (nice 19) on the CPU the slowed real-time run leaves idle. About 10 minutes in the guest.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

IN_VM = os.environ.get("VCAN_VM") == "1"
REQUIRED = IN_VM or os.environ.get("DUALARM_REQUIRE_VCAN") == "1"
TIME_SCALE = float(os.environ.get("VCAN_TIME_SCALE", "20" if IN_VM else "1"))
BASELINE = ("import json, sys; from dualarm_hil.system.config import RunConfig; "
            "from dualarm_hil.system.lockstep_run import run_capture; "
            "s = run_capture(RunConfig(case='dual'), plots=False).summary; "
            "print(json.dumps({k: s[k] for k in ('captured', 'capture_time_s')}))")
LAYOUT = os.environ.get("VCAN_LAYOUT", "compact" if IN_VM else "per-node")


def vcan_up() -> bool:
    try:
        return bool(int(Path("/sys/class/net/vcan0/flags").read_text(), 16) & 0x1)
    except (OSError, ValueError):
        return False


pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(not REQUIRED and not vcan_up(),
                       reason="no vcan0 up here: run inside `tools/vcan-vm -- python3 -m pytest -m vcan`"),
]


#: Where a failing run's folder and recordings are kept (pytest's own tmp dirs rotate away after 3 sessions).
KEEP_FAILED = Path(os.environ.get("DUALARM_KEEP_FAILED", Path.home() / ".cache" / "dualarm-hil" / "failed-tests"))


@contextlib.contextmanager
def kept_on_failure(folder: Path, evidence: dict[str, Any]) -> Iterator[None]:
    """On any failure inside, copy ``folder`` (run folder, recordings) and ``evidence`` to `KEEP_FAILED`."""
    try:
        yield
    except BaseException:
        kept = KEEP_FAILED / f"vcan-capture-{time.strftime('%Y%m%d-%H%M%S')}"
        shutil.copytree(folder, kept, dirs_exist_ok=True)
        (kept / "evidence.json").write_text(json.dumps(evidence, indent=2, default=repr))
        print(f"kept the failing run's folder and recordings in {kept}")
        raise


def test_realtime_dual_capture_on_vcan0_matches_lockstep_and_candump_records_every_cycle(tmp_path):
    from dualarm_hil.realtime.launcher import RealtimeOptions, run_realtime
    from dualarm_hil.realtime.recording import check_recording
    from dualarm_hil.system.config import RunConfig

    evidence: dict[str, Any] = {}
    with kept_on_failure(tmp_path, evidence):
        if not vcan_up():
            pytest.fail("vcan0 is required here (VCAN_VM or DUALARM_REQUIRE_VCAN is set) but is not up")
        candump_bin = shutil.which("candump")
        if candump_bin is None:
            if REQUIRED:
                pytest.fail("candump is missing: apt-get install can-utils on the host (the guest sees its "
                            "root)")
            pytest.skip("can-utils' candump is not installed")
        # The subject here is the vcan0 transport and the capture it carries. Inside the TCG guest the loops run
        # seconds late (JC lateness p99 7.3 s of bus time at time scale 20), so frames miss their planning
        # windows and supervision, rightly, stops the run (fault_stop, seen in CI on 2026-12-17): it only
        # reports here. For the same reason the drives' watchdogs (250 ms of bus time) would rightly switch
        # late JCs' drives off: none there.
        cfg = RunConfig(case="dual", fault_reaction="report" if IN_VM else "stop",
                        drive_watchdog_ms=0.0 if IN_VM else RunConfig().drive_watchdog_ms)
        baseline = subprocess.Popen(["nice", "-n", "19", sys.executable, "-c", BASELINE],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            recording = tmp_path / "candump.log"
            # -d: candump says where it dropped frames (starved of CPU); -r: an 8 MiB socket receive buffer
            with open(recording, "w") as sink:
                candump = subprocess.Popen([candump_bin, "-L", "-d", "-r", str(8 << 20), "vcan0"], stdout=sink,
                                           stderr=subprocess.PIPE)
                try:
                    time.sleep(0.5)
                    assert candump.poll() is None, candump.stderr.read().decode() if candump.stderr else ""
                    # normal scheduling: under TCG the loops need most of the guest's two vCPUs even slowed
                    # down, and SCHED_FIFO loops would starve candump, the launcher's logger and the baseline
                    options = RealtimeOptions(interface="socketcan", channel="vcan0", time_scale=TIME_SCALE,
                                              layout=LAYOUT, out_dir=tmp_path / "run", plots=False,
                                              startup_timeout_s=900.0, rt_priority="off")
                    rt = run_realtime(cfg, options)
                finally:
                    candump.send_signal(signal.SIGINT)
                    candump.wait(timeout=30)
            s = rt.summary
            jcs = s["timing"]["joint_controllers"]
            print(f"vcan0, time scale {TIME_SCALE:g}, layout {LAYOUT}: capture {s['capture_time_s']} s (bus "
                  f"time), {s['wall_time_s']:.0f} s wall, JC worst p99 {jcs.get('lateness_p99_us')} µs, overruns "
                  f"{jcs.get('overrun_pct')} %")
            evidence.update(status=s["status"], error=s.get("error"), capture_time_s=s["capture_time_s"])
            assert s["status"] == "completed", s["error"]
            assert s["bus"]["interface"] == "socketcan" and s["timing"]["time_scale"] == TIME_SCALE
            out, err = baseline.communicate(timeout=1800)
        finally:
            if baseline.poll() is None:
                baseline.kill()
                baseline.wait()
        assert baseline.returncode == 0, err[-2000:]
        lockstep = json.loads(out)
        assert s["captured"] and lockstep["captured"]
        assert s["capture_time_s"] == pytest.approx(lockstep["capture_time_s"], rel=0.15)

        check = check_recording(recording)
        drops = check.recorder_drops
        ours = check_recording(tmp_path / "run" / "bus.log")  # the launcher's python-can logger on the same bus
        from dualarm_hil.bus import load_database
        from dualarm_hil.realtime.diagnostics.stalls import load_traces, unexplained_missing

        db = load_database()
        traces = load_traces(tmp_path / "run" / "nodes", TIME_SCALE)

        def unexplained(rec: Any) -> list[tuple[float, list[str]]]:
            return unexplained_missing(rec.missing_cycles(), traces, s["timing"]["epoch_wall_ns"],
                                       lambda f: db.get_message_by_name(f).senders)

        left = unexplained(check)
        if drops:  # candump was starved and lost frames: a cycle it lacks must then be whole in our own log
            left = [c for c in left if not ours.holds(next(m for m in check.missing_cycles() if m[0] == c[0]))]
        evidence.update(candump=check.as_dict(), python_can_log=ours.as_dict(), unexplained=left,
                        ours_unexplained=unexplained(ours))
        assert check.frames > 0 and check.decoded == check.frames, evidence
        assert check.complete_cycles >= s["planner"]["cycles"] - 3, evidence
        # a cycle may lack a frame only where the host held its sender past the cycle's end (the run's own
        # traces), or where candump dropped it and our own log has it (ours_unexplained: evidence only, as
        # python-can's socket, like candump's, can overflow in a starved guest without saying so)
        assert left == [], evidence
        assert abs(ours.frames - check.frames) <= 5 + drops, evidence  # both saw the same bus
