#!/usr/bin/env python3
"""Mutation testing of one safety module with mutmut, on only the tests that cover it (docs/testing.md).

Why a script: mutmut reads its settings from pyproject.toml and writes its mutants beside the sources, so this
copies the work tree to a scratch folder, gives the copy a ``[tool.mutmut]`` section for the one module and its
tests, runs ``mutmut run`` there and reports the score. Run by hand (minutes, too slow for every CI run):

    python3 tools/mutants.py supervision            # one module, by its short name
    python3 tools/mutants.py --all --json out.json  # every module of MODULES
    python3 tools/mutants.py --list                 # the modules and the tests that cover each

A survivor is either killed by a new test or listed in docs/testing.md's table of equivalent mutants (module,
mutant name, why); the report counts those apart and names every other survivor, and the exit status is 1
while any is left unaccounted for.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "testing.md"
#: Module short name -> (source file, the test files that cover it). Only fast, single-process tests: mutmut
#: forks one worker per mutant from a warm pytest and runs, per mutant, the tests that called its function.
MODULES: dict[str, tuple[str, tuple[str, ...]]] = {
    "supervision": ("src/dualarm_hil/planner/supervision.py",
                    ("tests/test_supervision.py",)),
    "reaction": ("src/dualarm_hil/planner/reaction.py",
                 ("tests/test_reaction.py",)),
    "fault_summary": ("src/dualarm_hil/system/fault_summary.py",
                      ("tests/test_safety_watchdog_holds.py", "tests/test_fault_summary.py")),
    "busmodel_errors": ("src/dualarm_hil/bus/busmodel_errors.py",
                        ("tests/test_busmodel_errors.py",)),
    "jc": ("firmware_sim/jc.py",
           ("tests/test_firmware_jc.py", "tests/test_firmware_jc_rules.py", "tests/test_firmware_parts.py")),
    "arguments": ("src/dualarm_hil/cli/arguments.py",
                  ("tests/test_cli_arguments.py", "tests/test_cli_bad_input.py")),
}
#: What mutmut cannot reach: it mutates function bodies only, not module-level constants or dataclass defaults.
#: Each (text, replacement) is applied alone to a fresh copy of the module, and the module's tests must fail.
#: Left out as equivalent: jc's LATCHED without _ENCODER (a RESET is refused while the encoder fault is set, so
#: the clear that LATCHED serves never meets that bit).
CONSTANTS: dict[str, tuple[tuple[str, str], ...]] = {
    "supervision": (
        ("    misses: int = 2\n", "    misses: int = 3\n"),
        ("heartbeat_timeout_periods: float = 2.5", "heartbeat_timeout_periods: float = 2.4"),
        ("heartbeat_timeout_periods: float = 2.5", "heartbeat_timeout_periods: float = 1.5"),
        ("boot_timeout_ns: int = 2_000_000_000", "boot_timeout_ns: int = 20_000_000_000"),
        ("babble_factor: float = 4.0", "babble_factor: float = 5.0"),
        ("babble_slack: int = 4", "babble_slack: int = 5"),
        ("frozen_repeats: int = 2", "frozen_repeats: int = 3"),
        ("angle_limit_rad: float = 2.0 * math.pi", "angle_limit_rad: float = 4.0 * math.pi"),
        ("angle_margin_rad: float = 1e-3", "angle_margin_rad: float = 1e-2"),
        ("rate_limit_rad_s: float = 0.5", "rate_limit_rad_s: float = 0.6"),
        ('COUNTER_SIGNALS = ("Alive", "Seq")', 'COUNTER_SIGNALS = ("Alive",)'),
        ('CYCLIC_CLASSES = ("Telemetry", "Measurement")', 'CYCLIC_CLASSES = ("Telemetry",)'),
    ),
    "reaction": (
        ('"babbling": "BUS_FAULT"', '"babbling": "OTHER"'),
        ('"frozen": "NODE_LOST"', '"frozen": "OTHER"'),
        ('"hold_arm": "HOLD_ARM"', '"hold_arm": "STOP"'),
        ("JC_(?P<jc>[AB])[1-6]", "JC_(?P<jc>[AB])[1-7]"),
    ),
    "fault_summary": (
        ("JOINT_ANGLE_LIMIT_RAD = 2.0 * math.pi", "JOINT_ANGLE_LIMIT_RAD = 4.0 * math.pi"),
        ("REACTION_S = 1.0", "REACTION_S = 2.0"),
        ("AT_REST_RAD_S = 0.01", "AT_REST_RAD_S = 0.05"),
        ('NOT_LIVE_KINDS = ("dead", "hang")', 'NOT_LIVE_KINDS = ("dead",)'),
    ),
    "busmodel_errors": (
        ("TEC_ERROR_STEP = 8", "TEC_ERROR_STEP = 7"),
        ("REC_ERROR_STEP = 1", "REC_ERROR_STEP = 2"),
        ("ERROR_PASSIVE_LIMIT = 127", "ERROR_PASSIVE_LIMIT = 128"),
        ("BUS_OFF_LIMIT = 255", "BUS_OFF_LIMIT = 250"),
        ("REC_AFTER_PASSIVE_RECEPTION = 119", "REC_AFTER_PASSIVE_RECEPTION = 127"),
        ("RECOVERY_SEQUENCES = 128", "RECOVERY_SEQUENCES = 127"),
        ("RECOVERY_SEQUENCE_BITS = 11", "RECOVERY_SEQUENCE_BITS = 10"),
        ("SUSPEND_TRANSMISSION_BITS = 8", "SUSPEND_TRANSMISSION_BITS = 7"),
    ),
    "jc": (
        ("DEFAULT_TORQUE_LIMIT_NM = 80.0", "DEFAULT_TORQUE_LIMIT_NM = 60.0"),
        ("Reason.REPEATED_COUNTER, Reason.SKIPPED_COUNTER,", "Reason.REPEATED_COUNTER,"),
    ),
    "arguments": (
        ("MAX_SEED = 2**32 - 1", "MAX_SEED = 2**32"),
        ("MAX_T_MAX_S = 86_400.0", "MAX_T_MAX_S = 86_401.0"),
        ("probability = number(0.0, 1.0)", "probability = number(0.0, 1.5)"),
        ('t_max = number(0.0, MAX_T_MAX_S, low_open=True, unit="s")', 't_max = number(0.0, MAX_T_MAX_S, unit="s")'),
    ),
}
#: What the copy of the work tree needs besides the sources and tests mutmut copies itself.
ALSO_COPY = ["dbc", "tools", "docs", "README.md", "benchmarks", ".ci", ".github"]
_ROW = re.compile(r"^\|\s*`?(?P<module>[a-z_]+)`?\s*\|\s*`(?P<mutant>[^`]+)`\s*\|(?P<why>.*)\|\s*$")


@dataclass
class Result:
    """One module's run: mutmut's counts, its survivors, which of them docs/testing.md calls equivalent, and the
    verdict on each constant mutant of `CONSTANTS` (text, replacement, killed)."""

    module: str
    source: str
    counts: dict[str, int]
    survivors: list[str]
    equivalent: list[str]
    stale: list[str]
    seconds: float
    constants: list[tuple[str, str, bool]]

    @property
    def unaccounted(self) -> list[str]:
        """Survivors (and mutants no test reached) that no equivalence row names, and surviving constants."""
        return [m for m in self.survivors if m not in self.equivalent] + [
            f"constant {old.strip()!r} -> {new.strip()!r}" for old, new, killed in self.constants if not killed]

    @property
    def score(self) -> float:
        """Killed over the non-equivalent mutants."""
        judged = self.counts.get("total", 0) - len(self.equivalent) - self.counts.get("skipped", 0)
        return self.counts.get("killed", 0) / judged if judged > 0 else 1.0


def equivalents(module: str, doc: Path = DOC) -> dict[str, str]:
    """docs/testing.md's rows ``| module | `mutant` | why |`` for ``module``: mutant name -> why."""
    rows: dict[str, str] = {}
    if doc.exists():
        for line in doc.read_text(encoding="utf-8").splitlines():
            m = _ROW.match(line)
            if m and m["module"] == module:
                rows[m["mutant"]] = m["why"].strip()
    return rows


def work_tree_files() -> list[str]:
    """The files of the work tree as git sees them: tracked, and untracked but not ignored."""
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard", "-z"], cwd=ROOT, check=True,
                         capture_output=True).stdout.decode()
    return [f for f in out.split("\0") if f and (ROOT / f).is_file()]


def prepare(module: str, scratch: Path) -> Path:
    """A fresh copy of the work tree under ``scratch`` with the ``[tool.mutmut]`` section for ``module``."""
    source, tests = MODULES[module]
    copy = scratch / module
    if copy.exists():
        shutil.rmtree(copy)
    for rel in work_tree_files():
        dst = copy / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, dst)
    section = "\n".join([
        "", "[tool.mutmut]",
        'source_paths = ["src/dualarm_hil", "firmware_sim"]',
        f"only_mutate = [{json.dumps(source)}]",
        f"pytest_add_cli_args_test_selection = {json.dumps(list(tests))}",
        'pytest_add_cli_args = ["-p", "no:cacheprovider", "-q", "-x"]',
        f"also_copy = {json.dumps(ALSO_COPY)}", ""])
    with open(copy / "pyproject.toml", "a", encoding="utf-8") as f:
        f.write(section)
    return copy


def run_module(module: str, scratch: Path, max_children: int | None) -> Result:
    """Run mutmut on ``module`` in a fresh copy and collect its verdicts."""
    source, _ = MODULES[module]
    copy = prepare(module, scratch)
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    cmd = [sys.executable, "-m", "mutmut", "run"]
    if max_children:
        cmd += ["--max-children", str(max_children)]
    start = time.monotonic()
    print(f"mutants: {module} ({source}) in {copy}", file=sys.stderr, flush=True)
    proc = subprocess.run(cmd, cwd=copy, env=env, stdout=sys.stderr)  # its progress; the report is ours
    if proc.returncode != 0:
        raise SystemExit(f"mutants: mutmut run failed on {module} (exit {proc.returncode}); see the output above")
    seconds = time.monotonic() - start
    subprocess.run([sys.executable, "-m", "mutmut", "export-cicd-stats"], cwd=copy, env=env, check=True,
                   capture_output=True)
    counts = json.loads((copy / "mutants" / "mutmut-cicd-stats.json").read_text())
    listing = subprocess.run([sys.executable, "-m", "mutmut", "results"], cwd=copy, env=env, check=True,
                             capture_output=True, text=True).stdout
    survivors = [line.split(":")[0].strip() for line in listing.splitlines()
                 if line.strip() and not line.strip().endswith(": killed")]
    known = equivalents(module)
    return Result(module, source, counts, survivors, [m for m in survivors if m in known],
                  [m for m in known if m not in survivors], seconds, run_constants(module, copy))


def run_constants(module: str, copy: Path) -> list[tuple[str, str, bool]]:
    """Apply each constant mutant of ``module`` alone to the copy's source and run the module's tests on it."""
    source_rel, tests = MODULES[module]
    source = copy / source_rel
    original = source.read_text(encoding="utf-8")
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", PYTHONPATH=f"{copy / 'src'}{os.pathsep}{copy}")
    verdicts = []
    try:
        for old, new in CONSTANTS.get(module, ()):
            if original.count(old) != 1:
                raise SystemExit(f"mutants: {source_rel} holds {old!r} {original.count(old)} times, not once")
            source.write_text(original.replace(old, new), encoding="utf-8")
            proc = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
                                  cwd=copy, env=env, capture_output=True, text=True)
            verdicts.append((old, new, proc.returncode != 0))
            print(f"mutants: {module}: {old.strip()!r} -> {new.strip()!r}: "
                  f"{'killed' if proc.returncode else 'SURVIVED'}", file=sys.stderr, flush=True)
    finally:
        source.write_text(original, encoding="utf-8")
    return verdicts


def show(module: str, scratch: Path, mutant: str) -> str:
    """The diff of one mutant, from the module's last run."""
    return subprocess.run([sys.executable, "-m", "mutmut", "show", mutant], cwd=scratch / module,
                          capture_output=True, text=True).stdout


def commit() -> str:
    """The work tree's commit, with ``+dirty`` when it has changes."""
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                          text=True).stdout.strip()
    dirty = subprocess.run(["git", "status", "--porcelain"], cwd=ROOT, capture_output=True, text=True).stdout
    return head + ("+dirty" if dirty.strip() else "")


def main(argv: list[str] | None = None) -> int:
    """Parse the command line, run the modules asked for, print a report per module."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("modules", nargs="*", help=f"short names: {', '.join(MODULES)}")
    p.add_argument("--all", action="store_true", help="every module")
    p.add_argument("--list", action="store_true", help="print the modules and their tests, run nothing")
    p.add_argument("--scratch", type=Path, default=Path(os.environ.get("TMPDIR", "/tmp")) / "dualarm-mutants",
                   help="where the copies go (default: %(default)s)")
    p.add_argument("--max-children", type=int, default=None, help="mutmut's parallel workers (default: its own)")
    p.add_argument("--diffs", action="store_true", help="print each unaccounted survivor's diff")
    p.add_argument("--json", type=Path, default=None, help="write the results here")
    args = p.parse_args(argv)
    if args.list:
        for name, (source, tests) in MODULES.items():
            print(f"{name:16} {source}\n{'':16} tests: {' '.join(tests)}")
        return 0
    if importlib.util.find_spec("mutmut") is None:
        print("mutants: mutmut is not installed: python3 -m pip install -e '.[mutants]'", file=sys.stderr)
        return 2
    names = list(MODULES) if args.all else args.modules
    unknown = [n for n in names if n not in MODULES]
    if not names or unknown:
        p.error(f"name modules from: {', '.join(MODULES)}" + (f" (unknown: {', '.join(unknown)})" if unknown else ""))
    rev, date = commit(), time.strftime("%Y-%m-%d")
    results = []
    for name in names:
        r = run_module(name, args.scratch, args.max_children)
        results.append(r)
        c = r.counts
        killed_constants = sum(k for _o, _n, k in r.constants)
        print(f"{name}: {c.get('killed', 0)} killed of {c.get('total', 0)} mutants, {len(r.equivalent)} equivalent "
              f"(docs/testing.md), score {r.score:.1%}; constants {killed_constants} killed of {len(r.constants)}; "
              f"{len(r.unaccounted)} unaccounted; {r.seconds:.0f} s at {rev} on {date}")
        for m in r.unaccounted:
            print(f"  unaccounted: {m}")
            if args.diffs and not m.startswith("constant "):
                print("    " + show(name, args.scratch, m).replace("\n", "\n    "))
        for m in r.stale:
            print(f"  stale equivalence row (no such survivor now): {m}")
    if args.json:
        args.json.write_text(json.dumps([dict(vars(r), unaccounted=r.unaccounted, score=r.score, commit=rev,
                                              date=date) for r in results], indent=2) + "\n")
    return 1 if any(r.unaccounted for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
