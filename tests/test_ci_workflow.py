"""The GitHub Actions workflow: valid for GitHub, and it runs the vcan tests natively on a vcan0 it creates.

GitHub's runners cannot be reached from here, so this is what can be checked of the workflow before it runs:
the schema GitHub's own workflow syntax is published as (SchemaStore's, vendored by check-jsonschema), and the
steps that make it the native counterpart of `.ci/run`'s guest.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
WORKFLOW = ROOT / ".github" / "workflows" / "ci.yml"


def test_the_workflow_is_valid_github_actions_syntax():
    pytest.importorskip("check_jsonschema", reason="check-jsonschema is in the test extra")
    result = subprocess.run([sys.executable, "-m", "check_jsonschema", "--builtin-schema",
                             "vendor.github-workflows", str(WORKFLOW)], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_workflow_creates_vcan0_requires_it_and_runs_the_vcan_tests_then_ci():
    yaml = pytest.importorskip("yaml")
    wf = yaml.safe_load(WORKFLOW.read_text())
    (job,) = wf["jobs"].values()
    assert job["env"]["DUALARM_REQUIRE_VCAN"] == "1"  # a missing vcan0 fails instead of skipping
    runs = [step.get("run", "") for step in job["steps"]]
    setup = next(r for r in runs if "modprobe vcan" in r)
    assert "ip link add dev vcan0 type vcan" in setup and "ip link set up vcan0" in setup
    order = [i for i, r in enumerate(runs) if "pytest -m vcan" in r] + [runs.index(".ci/run")]
    assert order[0] > runs.index(setup) and order == sorted(order)
    assert (ROOT / ".ci" / "run").exists()
