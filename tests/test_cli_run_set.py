"""`run --set NAME=VALUE`: any RunConfig field by the name `sweep --param` takes, so that one row of a sweep can
be repeated as a single run; a setting given twice or a bad one is a one-line error before any work."""

from __future__ import annotations

import pytest

from dualarm_hil.cli import UserError, build_parser
from dualarm_hil.cli.run import config_from_args
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.fault_spec import parse_fault


def config(*argv: str) -> RunConfig:
    return config_from_args(build_parser().parse_args(["run", *argv]))


def test_set_reaches_a_field_that_has_no_option_of_its_own() -> None:
    cfg = config("--set", "telemetry_stream_hz=200", "--set", "record_hz=10")
    assert cfg.telemetry_stream_hz == 200.0 and cfg.record_hz == 10.0
    assert config().telemetry_stream_hz == RunConfig().telemetry_stream_hz


def test_set_of_one_component_keeps_the_others_at_their_defaults() -> None:
    vx, _, vz = RunConfig().target_velocity
    assert config("--set", "target_velocity_y=0").target_velocity == (vx, 0.0, vz)


def test_set_fault_adds_to_the_fault_options() -> None:
    cfg = config("--fault", "JC_A3:dead@4", "--set", "fault=CAM_A:silent@6")
    assert cfg.faults == (parse_fault("JC_A3:dead@4"), parse_fault("CAM_A:silent@6"))


def test_set_of_a_bool_and_a_choice_parse_as_sweep_does() -> None:
    cfg = config("--set", "balance_feedback=false", "--set", "method=gjm")
    assert cfg.balance_feedback is False and cfg.method == "gjm"


@pytest.mark.parametrize(("argv", "message"), [
    (["--k-position", "1", "--set", "k_position=2"], "already set by its own option"),
    (["--target-velocity", "0.01,0,0", "--set", "target_velocity_x=0.02"], "target_velocity is already set"),
    (["--set", "k_position=abc"], "k_position: 'abc' is not a number"),
    (["--set", "nope=1"], "no setting 'nope'"),
    (["--set", "nope"], "expects NAME=VALUE"),
    (["--set", "seed=3"], "use --seed instead"),
    (["--set", "t_max_s=3"], "use --t-max instead"),
    (["--set", "fault=JC_Z9:dead@1"], "unknown node 'JC_Z9'"),
    (["--set", "loss=2"], "loss"),
])
def test_bad_set_is_one_clear_error(argv: list[str], message: str) -> None:
    with pytest.raises(UserError, match=message):
        config(*argv)
