#!/usr/bin/env python3
"""Fingerprint the lockstep bus logs of a fixed set of capture runs, to show a refactor changed no behaviour.

Each configuration (both cases, both methods, latency, loss, jitter, cycle rates, the ideal bus) is run to its
end in lockstep; its bus log's SHA-256, capture time and status are printed, and the summary's SHA-256 (without
its wall-clock figures) is recorded too. ``--save FILE`` records them,
``--check FILE`` compares with a recording and exits 1 naming every configuration that differs.

    python3 tools/bus_log_fingerprints.py --save /tmp/before.json     # on the old code
    python3 tools/bus_log_fingerprints.py --check /tmp/before.json    # on the new code
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import run_capture

#: name -> RunConfig keyword arguments
CONFIGURATIONS: dict[str, dict[str, Any]] = {
    "dual": {"case": "dual"},
    "balance": {"case": "balance"},
    "dual-gjm": {"case": "dual", "method": "gjm"},
    "balance-gjm": {"case": "balance", "method": "gjm"},
    "dual-camera-200ms": {"case": "dual", "camera_latency_ms": 200.0},
    "dual-loss-5pct": {"case": "dual", "loss": 0.05, "seed": 3},
    "dual-jitter-300us": {"case": "dual", "jitter_us": 300.0, "seed": 2},
    "balance-2hz": {"case": "balance", "cycle_hz": 2.0},
    "dual-8hz": {"case": "dual", "cycle_hz": 8.0},
    "dual-ideal-bus": {"case": "dual", "bus": "ideal"},
}


def fingerprint(name: str, kwargs: dict[str, Any]) -> dict[str, Any]:
    """Run one configuration; its bus log's SHA-256, capture time and status."""
    with tempfile.TemporaryDirectory(prefix=f"fp-{name}-") as tmp:
        result = run_capture(RunConfig(**kwargs), out_dir=Path(tmp), plots=False)
        digest = hashlib.sha256((Path(tmp) / "bus.log").read_bytes()).hexdigest()
    s = result.summary
    return {"bus_log_sha256": digest, "capture_time_s": s["capture_time_s"], "status": s["status"],
            "summary_sha256": summary_digest(s)}


#: Summary keys that measure the machine, not the run: left out of the summary's digest (``jobs`` holds the
#: wall-clock durations of each declared job's steps).
WALL_CLOCK_KEYS = ("wall_time_s", "real_time_factor", "jobs")


def summary_digest(summary: dict[str, Any]) -> str:
    """SHA-256 of the summary as JSON (sorted keys), without the wall-clock figures."""
    kept = {k: v for k, v in summary.items() if k not in WALL_CLOCK_KEYS}
    return hashlib.sha256(json.dumps(kept, sort_keys=True, default=str).encode()).hexdigest()


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    g = p.add_mutually_exclusive_group()
    g.add_argument("--save", type=Path, metavar="FILE", help="record the fingerprints here")
    g.add_argument("--check", type=Path, metavar="FILE", help="compare with a recording; exit 1 on a difference")
    p.add_argument("--only", nargs="+", choices=sorted(CONFIGURATIONS), help="run only these configurations")
    args = p.parse_args(argv)
    expected = json.loads(args.check.read_text()) if args.check else None
    names = args.only or list(CONFIGURATIONS)
    got: dict[str, Any] = {}
    differ = []
    for name in names:
        t0 = time.monotonic()
        got[name] = fp = fingerprint(name, CONFIGURATIONS[name])
        verdict = ""
        if expected is not None:
            same = expected.get(name) == fp
            verdict = "  same" if same else f"  DIFFERS (was {expected.get(name)})"
            if not same:
                differ.append(name)
        print(f"{name:<20} {fp['bus_log_sha256'][:16]}  capture {fp['capture_time_s']}  {fp['status']}  "
              f"({time.monotonic() - t0:.1f} s){verdict}", flush=True)
    if args.save:
        args.save.write_text(json.dumps(got, indent=1) + "\n")
    if expected is not None:
        print(f"{len(names) - len(differ)} of {len(names)} configurations byte-identical"
              + (f"; differ: {', '.join(differ)}" if differ else ""))
        return 1 if differ else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
