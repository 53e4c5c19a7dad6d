"""The latency knobs of `dualarm-hil run` reach the components: bus model, bitrate, queues, jitter, loss,
JC clock drift, counter tolerance, watchdog; each run's summary records them and the measured latencies.

The runs with frame loss switch supervision off: they study what the bus, the counters and the JCs do with lost
frames, and with supervision on the planner would stop at the first node to miss two cycles in a row."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dualarm_hil.bus import load_database
from dualarm_hil.bus.busmodel import BusModel, QueuePolicy
from dualarm_hil.bus.channel import IdealChannel
from dualarm_hil.cli import main
from dualarm_hil.system.assembly import build_system
from dualarm_hil.system.config import RunConfig
from dualarm_hil.system.lockstep_run import make_channel, run_capture
from firmware_sim.states import State

US = 1_000


def frame_id(name: str) -> int:
    return load_database().get_message_by_name(name).frame_id


def records_of(result, name: str):
    fid = frame_id(name)
    return [r for r in result.channel.records if r.frame_id == fid]


def test_the_default_run_is_on_the_bit_level_bus_model_at_1_mbit_s():
    result = run_capture(RunConfig(t_max_s=0.6))
    assert isinstance(result.channel, BusModel)
    assert result.channel.bitrate == 1_000_000
    bus = result.summary["bus"]
    assert bus["model"] == "bit-level" and bus["delivered"] > 0
    assert result.summary["config"]["bus"] == "model"


def test_bus_ideal_gives_the_ideal_channel_and_says_so():
    result = run_capture(RunConfig(t_max_s=0.6, bus="ideal", channel_latency_us=50.0))
    assert isinstance(result.channel, IdealChannel)
    assert result.summary["bus"] == {"model": "ideal", "latency_us": 50.0}


def test_bitrate_scales_the_measured_transmission_times():
    tx = {}
    for bitrate in (1_000_000, 125_000):
        s = run_capture(RunConfig(t_max_s=1.1, bitrate=bitrate)).summary
        tx[bitrate] = s["bus"]["frames"]["SYNC"]["transmission_us"]["mean"]
    # same frames (same seed), eight times the bit time
    assert tx[125_000] == pytest.approx(8 * tx[1_000_000], rel=1e-9)
    assert 108 <= tx[1_000_000] <= 132  # SOF to EOF of an 8-byte frame: 108 bits unstuffed, 132 at worst


def test_queue_policy_and_stuffing_reach_the_bus_model():
    rng = np.random.default_rng(0)
    bus = make_channel(RunConfig(queue_policy="fifo", worst_case_stuffing=True), None, rng)
    assert bus.default_policy is QueuePolicy.FIFO and bus.worst_case_stuffing


def test_worst_case_stuffing_makes_every_8_byte_frame_135_bits():
    result = run_capture(RunConfig(t_max_s=0.6, worst_case_stuffing=True))
    assert {r.bits for r in records_of(result, "SYNC")} == {135}


def test_jitter_delays_every_frame_into_its_queue_by_at_most_the_jitter():
    result = run_capture(RunConfig(t_max_s=1.1, jitter_us=500.0, seed=3))
    delays = np.array([r.t_queued_ns - r.t_submit_ns for r in result.channel.records])
    assert delays.min() >= 0 and delays.max() <= 500 * US
    assert len(np.unique(delays)) > len(delays) // 2  # drawn, not fixed
    assert result.summary["bus"]["analysis"]["jitter_us"] == 500.0


def test_node_jitter_applies_to_that_node_only():
    result = run_capture(RunConfig(t_max_s=1.1, node_jitter_us=(("CAM_A", 2000.0),)))
    delays: dict[bool, list[int]] = {True: [], False: []}
    for r in result.channel.records:
        delays[r.node == "CAM_A"].append(r.t_queued_ns - r.t_submit_ns)
    assert set(delays[False]) == {0}
    assert max(delays[True]) > 0 and max(delays[True]) <= 2000 * US


def test_jitter_and_loss_are_drawn_from_the_run_seed(tmp_path):
    for name, seed in (("one", 5), ("two", 5), ("three", 6)):
        run_capture(RunConfig(t_max_s=1.1, jitter_us=300.0, loss=0.1, seed=seed), out_dir=tmp_path / name, plots=False)
    logs = {n: (tmp_path / n / "bus.log").read_bytes() for n in ("one", "two", "three")}
    assert logs["one"] == logs["two"] and logs["one"] != logs["three"]


def test_the_bus_stream_leaves_the_sensor_noise_as_it_was():
    """The bus rng is spawned after the plant's: switching jitter on does not change what the camera sees."""
    a, b = build_system(RunConfig(seed=4)), build_system(RunConfig(seed=4, jitter_us=100.0))
    assert a.plant.cameras["a"].read().position_m.tolist() == b.plant.cameras["a"].read().position_m.tolist()


def _expected_skip_rejections(outcomes: list[str], tolerance: int) -> int:
    """A run of >= ``tolerance`` lost commands between two delivered ones makes the second a skipped counter."""
    n, run, seen = 0, 0, False
    for o in outcomes:
        if o == "lost":
            run += 1
            continue
        if o == "delivered":
            if seen and run >= tolerance:
                n += 1
            seen, run = True, 0
    return n


@pytest.mark.parametrize("tolerance", [1, 3])
def test_lost_commands_are_rejected_exactly_as_the_counter_tolerance_says(tolerance):
    result = run_capture(RunConfig(t_max_s=4.0, loss=0.3, seed=1, counter_tolerance=tolerance, supervise=False))
    lost = 0
    for jc in result.system.joints:
        outcomes = [r.outcome for r in records_of(result, jc.cmd_name)]
        lost += outcomes.count("lost")
        assert jc.config.counter_tolerance == tolerance
        assert jc.stats.rejected.get("skipped_counter", 0) == _expected_skip_rejections(outcomes, tolerance)
    s = result.summary
    assert lost > 0 and s["frames"]["lost"] >= lost
    assert sum(s["planner"]["stale_inputs"].values()) > 0  # lost telemetry and camera frames age the inputs


def test_loss_with_the_default_tolerance_rejects_nothing_at_a_few_percent():
    s = run_capture(RunConfig(t_max_s=4.0, loss=0.05, seed=0, supervise=False)).summary
    assert s["frames"]["lost"] > 0
    assert s["frames"]["rejected"] == 0 and s["jc_safe_hold"] == 0


def test_safe_hold_entries_are_counted_and_the_planner_resets_them_unless_told_not_to():
    """30 % loss with the strict tolerance trips the JC watchdogs; without recovery every JC stays stopped."""
    kept = run_capture(RunConfig(t_max_s=6.0, loss=0.3, seed=1, counter_tolerance=1, recover_safe_hold=False,
                                        supervise=False)).summary
    assert kept["jc_safe_hold"] == len(kept["jc_safe_hold_at_end"]) == 12  # each JC once, never reset
    assert kept["jc_safe_hold_causes"] == {"watchdog": 12} and kept["planner"]["jc_resets"] == {}
    recovered = run_capture(RunConfig(t_max_s=6.0, loss=0.3, seed=1, counter_tolerance=1, supervise=False))
    reset = recovered.summary
    assert sum(reset["planner"]["jc_resets"].values()) > 0
    assert len(reset["jc_safe_hold_at_end"]) < reset["jc_safe_hold"]
    # each reset brings the JC out of SAFE_HOLD, and the next TRACK command back to OPERATIONAL, tracking again
    back = 0
    for jc in recovered.system.joints:
        moves = jc.stats.transitions
        for i, (_t, old, new, why) in enumerate(moves):
            if why != "RESET":
                continue
            assert (old, new) == (State.SAFE_HOLD, State.PRE_OPERATIONAL), jc.name
            if i + 1 < len(moves) and moves[i + 1][2] is State.OPERATIONAL:
                assert moves[i + 1][3] == "TRACK"
                back += 1
        if jc.state is State.OPERATIONAL:
            assert abs(jc.q_ref - jc.q) < 1e-3, jc.name  # tracking its reference again (0.4 mrad at most here)
    assert back >= 8  # 10 resets led back to OPERATIONAL in this run (seed 1), in 9 of the 12 JCs


def test_the_rwc_and_grippers_use_the_counter_tolerance_too():
    system = build_system(RunConfig(case="balance", counter_tolerance=5))
    assert system.rwc.codec.counter_tolerance == 5
    assert all(e.codec.counter_tolerance == 5 for e in system.eecs.values())


def test_jc_drift_sets_every_jc_tick_and_its_heartbeat_period_on_the_bus():
    result = run_capture(RunConfig(t_max_s=3.1, jc_drift_ppm=200.0))
    assert {jc.period_ns for jc in result.system.joints} == {5_001_000}
    sends = [r.t_submit_ns for r in records_of(result, "HB_JC_A1")]
    assert np.diff(sends).tolist() == [200 * 5_001_000] * (len(sends) - 1)  # 1 s of JC time = 1.0002 s


def test_jc_drift_spread_draws_a_repeatable_crystal_error_per_jc():
    drifts = [[jc.config.clock_drift_ppm for jc in build_system(RunConfig(seed=s, jc_drift_ppm=10.0,
                                                                          jc_drift_spread_ppm=50.0)).joints]
              for s in (1, 1, 2)]
    assert drifts[0] == drifts[1] != drifts[2]
    assert len(set(drifts[0])) == 12 and all(-40.0 <= d <= 60.0 for d in drifts[0])


def test_the_watchdog_knob_reaches_the_jcs():
    assert {jc.config.watchdog_periods for jc in build_system(RunConfig(jc_watchdog_periods=5.0)).joints} == {5.0}


def test_summary_records_the_knobs_and_per_frame_latencies_beside_the_wcrt():
    s = run_capture(RunConfig(t_max_s=1.1, bitrate=500_000, jitter_us=100.0, loss=0.02, supervise=False)).summary
    cfg = s["config"]
    assert (cfg["bitrate"], cfg["jitter_us"], cfg["loss"], cfg["queue_policy"]) == (500_000, 100.0, 0.02, "priority")
    f = s["bus"]["frames"]["JC_CMD_A1"]
    for key in ("queueing_us", "transmission_us", "latency_us", "response_us"):
        assert set(f[key]) == {"mean", "p99", "max"}
        assert f[key]["mean"] <= f[key]["p99"] <= f[key]["max"]
    assert f["wcrt_us"] > 0 and f["within_wcrt"] is True
    assert s["bus"]["load_pct"]["mean_pct"] > 0
    assert set(s["bus"]["classes"]) == {"Sync", "Command", "Measurement", "Telemetry", "Heartbeat"}


@pytest.mark.parametrize("bitrate", [1_000_000, 125_000])
def test_measured_response_times_stay_within_the_bus_load_wcrt(bitrate):
    s = run_capture(RunConfig(t_max_s=3.1, bitrate=bitrate, jitter_us=300.0, seed=2)).summary
    frames = s["bus"]["frames"]
    assert s["bus"]["all_within_wcrt"] is True
    assert all(f["response_us"]["max"] <= f["wcrt_us"] for f in frames.values() if f["delivered"])
    # OnSync telemetry is measured from the cycle start: the SYNC, the JC's 5 ms tick and the queue
    assert 5000 < frames["JC_TLM_A1"]["response_us"]["max"] < frames["JC_TLM_A1"]["wcrt_us"]


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"bitrate": 100_000}, "bitrate must be a whole number of bit/s in 125000..1000000"),
    ({"bitrate": 300_000}, "no whole-nanosecond bit time"),
    ({"bus": "ideal", "loss": 0.1}, "loss: only with bus='model'"),
    ({"loss": 1.5}, "loss must be a probability"),
    ({"jitter_us": -1.0}, "jitter_us must be >= 0"),
    ({"node_jitter_us": (("NOPE", 1.0),)}, "unknown node 'NOPE'"),
    ({"counter_tolerance": 0}, "counter_tolerance must be an integer in 1..14"),
    ({"jc_drift_ppm": 9e4, "jc_drift_spread_ppm": 2e4}, "must stay below 100000 ppm"),
    ({"queue_policy": "lifo"}, "queue_policy must be one of priority, fifo"),
    ({"compute_ms": 40.5}, "compute_ms must be a whole number of milliseconds"),
    ({"camera_latency_ms": float("inf")}, "camera_latency_ms must be a finite number >= 0"),
    ({"drive_watchdog_ms": float("inf")}, "drive_watchdog_ms must be a finite number >= 0"),
    ({"k_position": float("inf")}, "k_position must be a finite number > 0"),
    ({"t_max_s": float("inf")}, "t_max_s must be a finite number > 0"),
])
def test_bad_knobs_are_clear_errors(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        RunConfig(**kwargs)


def test_cli_knobs_land_in_the_summary_config(tmp_path, capsys):
    argv = ["run", "--t-max", "0.6", "--json", "--no-plots", "--out", str(tmp_path), "--bitrate", "250k",
            "--jitter-us", "50", "--jitter-us", "CAM_B=120", "--loss", "0.01", "--queue-policy", "fifo",
            "--jc-drift-ppm", "30", "--jc-drift-spread-ppm", "5", "--counter-tolerance", "2",
            "--jc-watchdog-periods", "4", "--worst-case-stuffing"]
    assert main(argv) == 3  # 0.6 s: ended without capture
    cfg = json.loads(capsys.readouterr().out)["config"]
    assert cfg["bitrate"] == 250_000 and cfg["jitter_us"] == 50.0 and cfg["node_jitter_us"] == {"CAM_B": 120.0}
    assert (cfg["loss"], cfg["queue_policy"], cfg["jc_drift_ppm"], cfg["jc_drift_spread_ppm"]) == (0.01, "fifo", 30.0,
                                                                                                    5.0)
    assert (cfg["counter_tolerance"], cfg["jc_watchdog_periods"], cfg["worst_case_stuffing"]) == (2, 4.0, True)


def test_cli_rejects_an_unreadable_bitrate(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["run", "--bitrate", "fast"])
    assert exc.value.code == 2 and "expected a bitrate such as 500000, 500k or 1M" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "message"), [
    (["--bus", "ideal", "--jitter-us", "10"], "jitter_us: only with bus='model'"),
    (["--jitter-us", "FOO=3"], "unknown node 'FOO'"),
    (["--jitter-us", "10", "--jitter-us", "20"], "--jitter-us without a node given more than once"),
])
def test_cli_rejects_bad_knobs_with_one_line(argv, message, capsys):
    assert main(["run", "--t-max", "0.1", "--no-plots", *argv]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


@pytest.mark.slow
def test_the_bus_model_run_captures_with_default_knobs_as_the_ideal_channel_does():
    model = run_capture(RunConfig(case="balance")).summary
    ideal = run_capture(RunConfig(case="balance", bus="ideal")).summary
    assert model["captured"] and ideal["captured"]
    assert abs(model["capture_time_s"] - ideal["capture_time_s"]) <= 0.25  # within one planner cycle
    assert model["bus"]["all_within_wcrt"] and model["bus"]["load_pct"]["mean_pct"] < 5.0
    assert model["frames"]["rejected"] == 0 and model["frames"]["lost"] == 0


@pytest.mark.slow
@pytest.mark.parametrize("hz", [1.0, 2.0, 4.0, 8.0])
def test_case_balance_at_any_cycle_rate_never_trips_the_wheel_watchdog(hz):
    """On a healthy bus the planner commands the wheels every cycle; the RWC's watchdog follows the cycle
    (before, it was fixed at 3 × 250 ms, so at 1 Hz it tripped 0.755 s into every cycle)."""
    result = run_capture(RunConfig(case="balance", cycle_hz=hz, t_max_s=12.0))
    rwc = result.system.rwc
    assert rwc.watchdog_ns == 3 * round(1e9 / hz)
    assert rwc.watchdog_trips == 0 and not rwc.watchdog_fault
    assert result.summary["rw_torque_nm"] is not None  # the wheels were driven
