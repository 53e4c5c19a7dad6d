"""RunConfig holds the ranges of every numeric setting (issue 23, item 6): the command line's options take the
same bounds, and ``run --set``, a sweep's values, a campaign's settings and the Python API meet them too, each
bad value one line and exit 2 before any work."""

from __future__ import annotations

import math
import re

import pytest
from test_cli_bad_input import call, no_work  # noqa: F401 - the fixture that fails any work started

from dualarm_hil.cli.arguments import MAX_T_MAX_S
from dualarm_hil.system import config
from dualarm_hil.system.config import UPPER_BOUNDS, RunConfig

#: Settings a bound can be probed on alone (the others depend on the cycle: compute_ms, cycle_hz, latencies)
ALONE = ["t_max_s", "k_position", "k_orientation", "jc_watchdog_periods", "record_hz", "channel_latency_us",
         "startup_ramp_s", "wheel_torque_limit_nm", "base_feedback_gain"]


@pytest.mark.parametrize("name", ALONE)
def test_each_setting_takes_its_upper_bound_and_refuses_just_past_it(name: str) -> None:
    limit = UPPER_BOUNDS[name]
    assert getattr(RunConfig(**{name: limit}), name) == limit
    with pytest.raises(ValueError, match=re.escape(f"{name} must be at most {limit:g}, got ")):
        RunConfig(**{name: math.nextafter(limit, math.inf)})


def test_the_latencies_take_a_minute_where_the_cycle_allows_it() -> None:
    assert RunConfig(camera_latency_ms=60_000.0, gnc_latency_ms=60_000.0).camera_latency_ms == 60_000.0
    with pytest.raises(ValueError, match="camera_latency_ms must be at most 60000"):
        RunConfig(camera_latency_ms=60_000.5)
    assert RunConfig(cycle_hz=1000.0, compute_ms=0.0).cycle_hz == 1000.0
    with pytest.raises(ValueError, match="cycle_hz must be at most 1000"):
        RunConfig(cycle_hz=1000.5, compute_ms=0.0)


def test_the_command_lines_t_max_bound_is_run_configs() -> None:
    assert MAX_T_MAX_S == config.MAX_T_MAX_S == UPPER_BOUNDS["t_max_s"]


@pytest.mark.parametrize(("name", "limit"), [("target_velocity", 10.0), ("target_angular_velocity_deg", 360.0)])
def test_each_component_of_the_targets_motion_is_bounded(name: str, limit: float) -> None:
    assert getattr(RunConfig(**{name: (limit, -limit, 0.0)}), name) == (limit, -limit, 0.0)
    with pytest.raises(ValueError, match=rf"{name} must be three finite numbers within ±{limit:g}"):
        RunConfig(**{name: (0.0, math.nextafter(-limit, -math.inf), 0.0)})


@pytest.mark.parametrize(("name", "value", "ok"), [
    ("telemetry_stream_hz", 200.0, True), ("telemetry_stream_hz", 40.0, True), ("telemetry_stream_hz", 20.0, True),
    ("telemetry_stream_hz", 3.0, False), ("telemetry_stream_hz", 150.0, False),
    ("drive_watchdog_ms", 0.0, True), ("drive_watchdog_ms", 1.0, True), ("drive_watchdog_ms", 250.0, True),
    ("drive_watchdog_ms", 0.5, False), ("drive_watchdog_ms", 250.25, False)])
def test_a_telemetry_stream_is_whole_jc_ticks_and_a_drive_watchdog_whole_plant_steps(name: str, value: float,
                                                                                     ok: bool) -> None:
    words = {"telemetry_stream_hz": "telemetry_stream_hz must give a whole number of 5 ms JC ticks",
             "drive_watchdog_ms": "drive_watchdog_ms must be a whole number of the plant's 1 ms steps"}
    if ok:
        assert getattr(RunConfig(**{name: value}), name) == value
    else:
        with pytest.raises(ValueError, match=re.escape(words[name])):
            RunConfig(**{name: value})


def test_a_fault_must_start_before_the_run_ends() -> None:
    assert RunConfig(t_max_s=30.0, faults=("JC_A1:silent@29.999",)).faults[0].onset_ns == 29_999_000_000
    with pytest.raises(ValueError, match=r"fault JC_A1:silent@30 starts at or after the run's end \(t_max 30 s\)"):
        RunConfig(t_max_s=30.0, faults=("JC_A1:silent@30",))


@pytest.mark.parametrize(("argv", "words"), [
    (["run", "--set", "record_hz=1e9"], "record_hz must be at most 1000, got 1000000000.0"),
    (["run", "--set", "target_velocity_x=1e308"], "target_velocity must be three finite numbers within ±10"),
    (["run", "--set", "k_position=1001"], "k_position must be at most 1000"),
    (["run", "--drive-watchdog-ms", "0.5"], "drive_watchdog_ms must be a whole number of the plant's 1 ms steps"),
    (["run", "--set", "telemetry_stream_hz=3"], "telemetry_stream_hz must give a whole number of 5 ms JC ticks"),
    (["run", "--t-max", "30", "--fault", "JC_A1:silent@30"], "starts at or after the run's end (t_max 30 s)"),
    (["sweep", "--case", "dual", "--param", "loss", "--values", "1.5"],
     "--param loss --values 1.5: 1 of 1 runs invalid, nothing was run; the first (dual, loss=1.5): loss must be"),
    (["sweep", "--case", "both", "--param", "cycle_hz", "--values", "4,3"], "2 of 4 runs invalid, nothing was run"),
    (["sweep", "--case", "dual", "--param", "loss", "--values", "0.1", "--set", "record_hz=2000"],
     "record_hz must be at most 1000"),
    (["faults", "--case", "dual", "--set", "loss=2"], "the campaign: 285 of 285 runs invalid, nothing was run"),
    (["faults", "--case", "dual", "--onsets", "5,40", "--t-max", "30"], "starts at or after the run's end"),
])
def test_a_setting_run_config_refuses_is_one_line_and_exit_2_before_any_work(argv: list[str], words: str) -> None:
    code, err = call(argv)
    assert code == 2 and len(err.splitlines()) == 1 and words in err, err


@pytest.mark.parametrize(("misses", "periods"), [(1, 1.5), (2, 2.5), (5, 5.5)])
def test_the_heartbeat_misses_allowed_set_the_supervisors_timeout(misses: int, periods: float) -> None:
    from dualarm_hil.system.assembly import supervision_config

    assert supervision_config(RunConfig(heartbeat_misses=misses)).heartbeat_timeout_periods == periods
    assert RunConfig().heartbeat_misses == 2


@pytest.mark.parametrize("bad", [0, 41, 2.0, True])
def test_heartbeat_misses_is_a_whole_number_from_1_to_40(bad: object) -> None:
    with pytest.raises(ValueError, match="heartbeat_misses must be an integer in 1..40"):
        RunConfig(heartbeat_misses=bad)  # type: ignore[arg-type]
