#!/usr/bin/env python3
"""Run the test suite (or its timing-marked tests) N times in a row with busy-loop processes beside it.

A test that passes only on an idle machine is a bug (DEVELOPERS.md): this is how the suite is checked for it.
Each run is a fresh ``python3 -m pytest``; the busy loops (one pure-Python spin each, as many as ``--busy``)
run for the whole session and are stopped however it ends. A table of runs (exit status, wall time, pytest's
closing line) is printed as runs finish, and with ``--json FILE`` written there after each run.

    python3 tools/stress_suite.py --runs 10                 # the whole suite, 10 times, 2 busy loops
    python3 tools/stress_suite.py --runs 5 -m timing        # only the tests on the machine's real clock
    python3 tools/stress_suite.py --runs 3 -- tests/test_realtime_capture.py -x

Exit status: 0 when every run passed, 1 when any failed, 2 on a bad command line, 130 when interrupted.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SPIN = "while True:\n    pass\n"
#: pytest's closing line, e.g. "568 passed, 14 skipped in 109.20s (0:01:49)"
CLOSING = re.compile(r"^=*\s*(\d+ (passed|failed|error).*) in [\d.]+s.*$")


def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, list[str]]:
    p = argparse.ArgumentParser(prog="stress_suite.py", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--runs", type=int, default=10, help="runs of the suite, one after another [%(default)s]")
    p.add_argument("--busy", type=int, default=2, help="busy-loop processes beside the suite [%(default)s]")
    p.add_argument("-m", dest="marker", default=None, metavar="MARKEXPR",
                   help="run only the tests this pytest marker expression selects (e.g. timing)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the runs here (after each)")
    p.add_argument("--log-dir", type=Path, default=None, metavar="DIR",
                   help="write each failed run's whole pytest output here (run-K.log)")
    p.add_argument("--stop-on-failure", action="store_true", help="stop after the first failed run")
    argv = list(sys.argv[1:] if argv is None else argv)
    extra: list[str] = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    args = p.parse_args(argv)
    if args.runs < 1:
        p.error(f"--runs must be >= 1, got {args.runs}")
    if args.busy < 0:
        p.error(f"--busy must be >= 0, got {args.busy}")
    return args, extra


def closing_line(output: str) -> str:
    """pytest's closing summary ("N passed, M skipped"), or the last line when there is none."""
    for line in reversed(output.splitlines()):
        m = CLOSING.match(line.strip())
        if m:
            return m.group(1)
    lines = [ln for ln in output.splitlines() if ln.strip()]
    return lines[-1] if lines else "(no output)"


def _as_from_a_terminal() -> None:
    """The suite's SIGINT as a terminal gives it: a shell starts a background job (``nohup … &``) with SIGINT
    ignored, and the ignore would reach every test's subprocess."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def main(argv: list[str] | None = None) -> int:
    args, extra = parse_args(argv)
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
    if args.marker:
        cmd += ["-m", args.marker]
    cmd += extra
    busy = [subprocess.Popen([sys.executable, "-c", SPIN], stdin=subprocess.DEVNULL) for _ in range(args.busy)]
    runs: list[dict[str, object]] = []
    interrupted = False

    def on_term(signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_term)
    print(f"stress: {args.runs} run(s) of `{' '.join(cmd[1:])}` beside {args.busy} busy loop(s), "
          f"{os.cpu_count()} CPU(s)", flush=True)
    try:
        for k in range(1, args.runs + 1):
            t0 = time.monotonic()
            proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                  check=False, preexec_fn=_as_from_a_terminal)
            wall = time.monotonic() - t0
            run = {"run": k, "exit": proc.returncode, "wall_s": round(wall, 1), "result": closing_line(proc.stdout)}
            runs.append(run)
            print(f"run {k:>3}/{args.runs}: exit {proc.returncode}  {wall:7.1f} s  {run['result']}", flush=True)
            if proc.returncode != 0:
                failures = [ln for ln in proc.stdout.splitlines() if ln.startswith(("FAILED", "ERROR"))]
                for line in failures[:20]:
                    print(f"    {line}", flush=True)
                run["failures"] = failures
                if args.log_dir is not None:
                    args.log_dir.mkdir(parents=True, exist_ok=True)
                    (args.log_dir / f"run-{k}.log").write_text(proc.stdout)
                    run["log"] = str(args.log_dir / f"run-{k}.log")
            if args.json is not None:
                args.json.write_text(json.dumps({"command": cmd, "busy": args.busy, "runs": runs}, indent=1) + "\n")
            if proc.returncode != 0 and args.stop_on_failure:
                break
    except KeyboardInterrupt:
        interrupted = True
        print("stress: interrupted", flush=True)
    finally:
        for b in busy:
            b.kill()
        for b in busy:
            b.wait()
    passed = sum(1 for r in runs if r["exit"] == 0)
    walls = [float(r["wall_s"]) for r in runs]  # type: ignore[arg-type]
    if walls:
        print(f"stress: {passed} of {len(runs)} run(s) passed; wall {min(walls):.1f}-{max(walls):.1f} s "
              f"(mean {sum(walls) / len(walls):.1f} s)", flush=True)
    if interrupted:
        return 130
    return 0 if passed == len(runs) else 1


if __name__ == "__main__":
    sys.exit(main())
